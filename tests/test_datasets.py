"""The generated road-noise dataset: exact answers, physics, determinism."""

import importlib

import numpy as np
import pytest

from fbsfast import Bushing, Spring
from fbsfast.datasets import road_noise
from fbsfast.identities import vibroacoustic_from_volume_source

roadnoise = importlib.import_module("fbsfast.datasets.roadnoise")


def per_line(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(1, 2)) / np.linalg.norm(b, axis=(1, 2))))


@pytest.fixture(scope="module")
def S():
    return road_noise("S")


@pytest.fixture(scope="module")
def M():
    return road_noise("M")


@pytest.mark.parametrize("name", ["S", "M"])
def test_coupling_the_components_reproduces_the_exact_assembly(name, S, M):
    ds = {"S": S, "M": M}[name]
    n, ch, iface = roadnoise.SIZES[name]
    assert ds.freq.size == n and len(ds.body_channels) == ch and ds.interface_dofs == iface
    Yc = ds.assembly().couple(ds.compared_outputs, ds.compared_inputs)
    assert per_line(Yc.data, ds.exact.data) <= 1e-8


def test_the_components_are_reciprocal_and_the_microphone_too(S):
    for frf in (S.A, S.B):
        sq = frf.sel(outputs=list(frf.inputs))
        d = np.abs(sq.data - sq.data.transpose(0, 2, 1)).max() / np.abs(sq.data).max()
        assert d < 1e-10
    # vibro-acoustic: p/F from body motion per volume velocity at the microphone
    pF = vibroacoustic_from_volume_source(S.B_volume_source)
    ref = S.B.sel(outputs=["mic:reri:S"])
    assert per_line(pF.sel(inputs=ref.inputs).data, ref.data) < 1e-10


def test_the_body_is_dense_in_modes_with_a_density_growing_with_frequency(M):
    f = M.models["B"].modal().freq_hz
    low, high = np.count_nonzero((f > 1) & (f <= 250)), np.count_nonzero((f > 250) & (f <= 500))
    assert high > 1.5 * low > 0
    assert np.count_nonzero((f > 1) & (f <= 500)) > 50


def test_the_frfs_have_resonances_in_the_band(S):
    fa = S.models["A_modal"].freq_hz
    assert np.count_nonzero((fa > 1) & (fa < 500)) >= 20  # tyre ring, links, knuckle
    H = np.abs(S.exact.sel(outputs=["B/mic:reri:S"], inputs=["A/ti_l:INP:+Z"]).data[:, 0, 0])
    peaks = np.flatnonzero((H[1:-1] > H[:-2]) & (H[1:-1] > H[2:]))
    assert peaks.size >= 5


def test_connectors_follow_chapter_7_5(S):
    kinds = {name: conn for *_, conn, name in S.connections}
    assert isinstance(kinds["FRLI1"], Spring) and kinds["FRLI1"].k == 1e6
    assert isinstance(kinds["FRLI2"], Spring) and kinds["FRLI2"].k == 1e6
    assert isinstance(kinds["GUIL"], Spring) and kinds["GUIL"].k == 1e5
    assert isinstance(kinds["SARL"], Bushing)
    K = np.asarray(kinds["SARL"].K)
    assert K.shape == (S.freq.size,) and np.all(np.diff(K.real) > 0) and np.all(K.imag > 0)


def test_determinism_and_noise(S):
    again = road_noise("S")
    assert np.array_equal(again.A.data, S.A.data) and np.array_equal(again.B.data, S.B.data)
    other = road_noise("S", seed=1)
    assert not np.allclose(other.B.data, S.B.data)
    noisy = road_noise("S", noise=0.02)
    rel = np.abs(noisy.B.data - S.B.data) / np.abs(S.B.data)
    assert 0.005 < np.median(rel) < 0.05
    assert np.array_equal(noisy.exact.data, S.exact.data)
    sq = noisy.A.sel(outputs=list(noisy.A.inputs)).data
    assert np.abs(sq - sq.transpose(0, 2, 1)).max() > 1e-3 * np.abs(sq).max()  # a reciprocity error


def test_the_XL_path_streams_the_body_to_hdf5(tmp_path, monkeypatch):
    # the XL code path on a small grid: the body is written chunk by chunk, complex64, read back lazily
    monkeypatch.setitem(roadnoise.SIZES, "XL", (1536, 40, 12))
    ds = road_noise("XL", path=tmp_path)
    from fbsfast.io import LazyFRF

    assert isinstance(ds.B, LazyFRF) and (tmp_path / "road_noise_XL_B.h5").exists()
    out = tmp_path / "coupled.h5"
    ds.assembly().couple_to_hdf5(out, ds.compared_outputs, ds.compared_inputs, chunk_lines=512)
    from fbsfast.io import read_hdf5

    got = read_hdf5(out)
    assert per_line(got.data, ds.exact.data) < 1e-4  # complex64 on disk
    ds.B.close()


def test_bad_arguments():
    with pytest.raises(ValueError, match="size must be one of"):
        road_noise("XXL")
    with pytest.raises(ValueError, match="give path="):
        road_noise("XL")
    with pytest.raises(ValueError, match="noise"):
        road_noise("S", noise=-0.1)
