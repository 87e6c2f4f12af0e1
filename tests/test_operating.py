"""Operating data (issue 14): the Operating container's validation and
selection, and its files — HDF5 ``/operating``, npz, UFF 58 (spectra as
function type 12, CSDs as auto/cross-spectra 2/3) — round trips, corruption,
overwrite refusal, inputs never modified, the documented layouts."""

import hashlib
import re
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import pyuff

import fbsfast.io as fio
from fbsfast.data.operating import Operating

DOCS = Path(__file__).resolve().parent.parent / "docs" / "files.md"
CHANNELS = ["knuckle:+Z", "7:-Y", "mic:S"]
SUFFIXES = [".h5", ".npz", ".uff"]


def spectra(n_lines=12, channels=CHANNELS, n_cases=2, seed=0, quantity="acceleration"):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n_lines, len(channels), n_cases)) + 1j * rng.standard_normal(
        (n_lines, len(channels), n_cases))
    return Operating(np.arange(1, n_lines + 1) * 2.5, u, list(channels), [f"run {j}" for j in range(n_cases)],
                     quantity=quantity)


def hermitian(n_lines=12, n=3, seed=1):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n_lines, n, n + 1)) + 1j * rng.standard_normal((n_lines, n, n + 1))
    s = a @ a.conj().transpose(0, 2, 1)
    return 0.5 * (s + s.conj().transpose(0, 2, 1))


def digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def doc_block(marker):
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(encoding="utf-8"), flags=re.S)
    found = [b for b in blocks if marker in b]
    assert len(found) == 1, f"docs/files.md must hold exactly one python block with {marker!r}"
    return found[0]


# ---------------------------------------------------------------------------
# Operating itself
# ---------------------------------------------------------------------------


def test_to_csd_is_the_mean_of_u_u_hermitian():
    op = spectra(n_cases=4)
    s = op.to_csd()
    assert s.kind == "csd" and s.cases == () and s.channels == op.channels
    for k in (0, 5, 11):
        u = op.data[k]
        expected = sum(np.outer(u[:, j], u[:, j].conj()) for j in range(4)) / 4
        np.testing.assert_allclose(s.data[k], expected, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(op.auto(), np.einsum("kii->ki", s.data).real, rtol=1e-12)


def test_reversed_channels_are_flipped_into_the_canonical_direction():
    u = np.ones((3, 2, 1), dtype=complex)
    op = Operating([1.0, 2.0, 3.0], u, ["1:+X", "2:-Y"])
    assert op.channels == ("1:+X", "2:+Y")
    np.testing.assert_array_equal(op.data[:, 1, 0], -1)
    s = hermitian(3, 2)
    c = Operating.csd([1.0, 2.0, 3.0], s, ["1:-X", "2:+Y"])
    np.testing.assert_array_equal(c.data[:, 0, 1], -s[:, 0, 1])
    np.testing.assert_array_equal(c.data[:, 0, 0], s[:, 0, 0])  # sign squared
    assert np.all(u == 1) and np.array_equal(c.data[:, 1, 1], s[:, 1, 1])  # the input was not touched


def test_operating_validation_names_what_is_wrong():
    f = [1.0, 2.0, 3.0]
    s = hermitian(3, 2)
    bad = s.copy()
    bad[1, 0, 1] += 0.5
    with pytest.raises(ValueError, match=r"not Hermitian at line 1 \(2.0 Hz\).*'1:\+X', '2:\+Y'"):
        Operating.csd(f, bad, ["1:+X", "2:+Y"])
    u = np.ones((3, 2, 2), dtype=complex)
    u[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match=r"not finite at line 2 \(3.0 Hz\), channel '2:\+Y'"):
        Operating(f, u, ["1:+X", "2:+Y"])
    with pytest.raises(ValueError, match="data has 2 lines but freq has 3"):
        Operating(f, np.ones((2, 2, 1)), ["1:+X", "2:+Y"])
    with pytest.raises(ValueError, match="3 channel labels for 2 channels"):
        Operating(f, np.ones((3, 2, 1)), ["1:+X", "2:+Y", "3:+Z"])
    with pytest.raises(ValueError, match=r"n_channels, n_channels"):
        Operating.csd(f, np.ones((3, 2, 3)), ["1:+X", "2:+Y"])
    with pytest.raises(ValueError, match="1:"):  # the same DoF twice, once reversed
        Operating(f, np.ones((3, 2, 1)), ["1:+X", "1:-X"])
    with pytest.raises(ValueError, match="case names must be unique"):
        Operating(f, np.ones((3, 2, 2)), ["1:+X", "2:+Y"], ["a", "a"])
    with pytest.raises(ValueError, match="quantity must be one of"):
        Operating(f, np.ones((3, 2, 1)), ["1:+X", "2:+Y"], quantity="mobility")


def test_selection_by_channels_and_cases():
    op = spectra(n_cases=3)
    sub = op.sel(["mic:S", "knuckle:+Z"], ["run 2", "run 0"])
    assert sub.channels == ("mic:S", "knuckle:+Z") and sub.cases == ("run 2", "run 0")
    np.testing.assert_array_equal(sub.data, op.data[:, [2, 0]][:, :, [2, 0]])
    c = op.to_csd().sel(["7:+Y", "mic:S"])
    np.testing.assert_array_equal(c.data, op.to_csd().data[:, [1, 2]][:, :, [1, 2]])
    with pytest.raises(ValueError, match="channel 'nope:S' is not in the operating data"):
        op.sel(["nope:S"])
    with pytest.raises(ValueError, match="case 'run 9' is not in the operating data"):
        op.sel(cases=["run 9"])
    with pytest.raises(ValueError, match="a CSD has no cases"):
        op.to_csd().sel(cases=["run 0"])


# ---------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------


def _write_args(suffix, binary):
    return {"binary": binary} if suffix == ".uff" else {}


@pytest.mark.parametrize("suffix,binary", [(".h5", False), (".npz", False), (".uff", False), (".uff", True)])
@pytest.mark.parametrize("kind", ["spectra", "csd"])
def test_round_trip(tmp_path, suffix, binary, kind):
    op = spectra(channels=["knuckle:-Z", "7:+Y", "mic:S"])  # one reversed: stored as +Z, negated
    if kind == "csd":
        op = op.to_csd()
    before = op.data.copy()
    path = tmp_path / f"op{suffix}"
    fio.write_operating(path, op, **_write_args(suffix, binary))
    np.testing.assert_array_equal(op.data, before)  # the input is not modified
    back = fio.read_operating(path)
    assert (back.kind, back.quantity, back.channels, back.cases) == (op.kind, op.quantity, op.channels, op.cases)
    assert back.channels[0] == "knuckle:+Z"
    np.testing.assert_array_equal(back.freq, op.freq)
    assert back.data.dtype == np.complex128
    exact = suffix != ".uff" or binary
    if kind == "csd" and suffix == ".uff":
        # the upper triangle is stored; the lower one is its conjugate
        iu = np.triu_indices(3)
        np.testing.assert_allclose(back.data[:, iu[0], iu[1]], op.data[:, iu[0], iu[1]], rtol=0 if exact else 1e-10,
                                   atol=0 if exact else 1e-10)
        il = np.tril_indices(3, -1)
        np.testing.assert_array_equal(back.data[:, il[0], il[1]], back.data[:, il[1], il[0]].conj())
    elif exact:
        np.testing.assert_array_equal(back.data, op.data)
    else:
        np.testing.assert_allclose(back.data, op.data, rtol=1e-10, atol=1e-10)


def test_hdf5_complex64_and_layout(tmp_path):
    op = spectra(quantity="pressure")
    path = tmp_path / "op.h5"
    fio.write_operating_hdf5(path, op, dtype=np.complex64)
    with h5py.File(path, "r") as f:
        g = f["operating"]
        assert g["data"].dtype == np.complex64 and g["data"].fletcher32 and g["channels"].fletcher32
        assert g.attrs["format"] == b"fbsfast-operating-1" and g.attrs["kind"] == b"spectra"
        assert [x.decode() for x in g["cases"][()]] == list(op.cases)
    back = fio.read_operating(path)
    np.testing.assert_array_equal(back.data, op.data.astype(np.complex64).astype(np.complex128))
    assert not np.array_equal(back.data, op.data)  # the precision really was reduced
    with pytest.raises(ValueError, match="dtype must be complex128 or complex64"):
        fio.write_operating_hdf5(tmp_path / "x.h5", op, dtype=np.float32)


def test_hdf5_frf_and_operating_in_one_file(tmp_path):
    from fbsfast import FRF

    path = tmp_path / "both.h5"
    frf = FRF([1.0, 2.0], np.ones((2, 1, 1)), ["1:+X"], ["1:+X"], "receptance")
    fio.write_hdf5(path, frf)
    with h5py.File(path, "a") as f:
        g = f.create_group("operating")
        g["freq"], g["data"], g["channels"] = [1.0, 2.0], np.full((2, 1), 3.0), ["1:-X"]
        g.attrs["kind"], g.attrs["quantity"] = "spectra", "displacement"
    op = fio.read_operating(path)
    assert op.cases == ("case0",) and op.channels == ("1:+X",)
    np.testing.assert_array_equal(op.data[:, 0, 0], -3.0)
    assert fio.read(path).outputs == ("1:+X",)


# ---------------------------------------------------------------------------
# the documented layouts
# ---------------------------------------------------------------------------


def test_docs_operating_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = doc_block('h5py.File("road.h5"')
    assert "fbsfast" not in code.split("import fbsfast.io")[0]
    ns = {}
    exec(compile(code, str(DOCS), "exec"), ns)
    op, U = ns["op"], ns["U"]
    assert op.channels == ("mic:S", "knuckle:+Z") and op.cases == ("30 km/h", "50 km/h", "70 km/h")
    np.testing.assert_array_equal(op.data[:, 1], -U[:, 1])
    back = fio.read_operating(tmp_path / "road_csd.npz")
    np.testing.assert_allclose(back.data, op.to_csd().data)
    ns = {}
    exec(compile(doc_block('np.savez("psd.npz"'), str(DOCS), "exec"), ns)
    psd = fio.read_operating(tmp_path / "psd.npz")
    assert psd.kind == "csd" and psd.quantity == "acceleration" and psd.n_lines == 50


# ---------------------------------------------------------------------------
# refusals: overwrite, corruption, malformed content
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_overwrite_is_refused_and_the_file_kept(tmp_path, suffix):
    path = tmp_path / f"op{suffix}"
    fio.write_operating(path, spectra())
    before = digest(path)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        fio.write_operating(path, spectra(seed=5))
    assert digest(path) == before
    fio.write_operating(path, spectra(seed=5), overwrite=True)
    np.testing.assert_allclose(fio.read_operating(path).data, spectra(seed=5).data, rtol=1e-10, atol=1e-10)
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary file left


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_truncated_file_names_the_file(tmp_path, suffix):
    path = tmp_path / f"op{suffix}"
    fio.write_operating(path, spectra())
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match=re.escape(str(path)) + "(?s:.*)(corrupt|truncated)"):
        fio.read_operating(path)


def _flip_in_label(path, suffix):
    raw = bytearray(path.read_bytes())
    needle = "knuckle".encode("utf-32-le") if suffix == ".npz" else b"knuckle"
    if suffix == ".uff":
        needle = b";knuckle;"  # in the ID lines (the exact names)
    at = raw.find(needle)
    assert at >= 0
    at += 1 if suffix == ".uff" else 0
    raw[at] ^= 0x01  # 'k' -> 'j'
    path.write_bytes(bytes(raw))


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("kind", ["spectra", "csd"])
def test_flipped_byte_in_the_labels_names_the_file(tmp_path, suffix, kind):
    op = spectra() if kind == "spectra" else spectra().to_csd()
    path = tmp_path / f"op{suffix}"
    fio.write_operating(path, op)
    _flip_in_label(path, suffix)
    before = digest(path)
    with pytest.raises(ValueError, match=re.escape(str(path)) + "(?s:.*)(corrupt|truncated)"):
        fio.read_operating(path)
    assert digest(path) == before  # reading never modifies its input


def test_readers_refuse_the_wrong_content(tmp_path):
    frf_file = tmp_path / "frf.h5"
    from fbsfast import FRF

    fio.write_hdf5(frf_file, FRF([1.0, 2.0], np.ones((2, 1, 1)), ["1:+X"], ["1:+X"], "receptance"))
    with pytest.raises(ValueError, match="no group /operating"):
        fio.read_operating(frf_file)
    op_file = tmp_path / "op.h5"
    fio.write_operating(op_file, spectra())
    with pytest.raises(ValueError, match="read_operating"):
        fio.read(op_file)
    npz = tmp_path / "op.npz"
    fio.write_operating(npz, spectra())
    with pytest.raises(ValueError, match="read_operating"):
        fio.read(npz)
    uff = tmp_path / "op.uff"
    fio.write_operating(uff, spectra())
    with pytest.raises(ValueError, match="found 6 × function type spectrum"):
        fio.read(uff)
    frf_uff = tmp_path / "frf.uff"
    fio.write(frf_uff, FRF([1.0, 2.0], np.ones((2, 1, 1)), ["1:+X"], ["1:+X"], "receptance"))
    with pytest.raises(ValueError, match="no operating data.*found 1 × function type FRF"):
        fio.read_operating(frf_uff)
    # malformed minimal layouts
    bad = tmp_path / "bad.npz"
    np.savez(bad, freq=[1.0, 2.0], data=np.ones((2, 2, 2)) + 1j, channels=["1:+X", "2:+X"], kind="csd",
             quantity="velocity")  # not Hermitian (imaginary diagonal)
    with pytest.raises(ValueError, match=re.escape(str(bad)) + ".*not Hermitian"):
        fio.read_operating(bad)
    noq = tmp_path / "noq.npz"
    np.savez(noq, freq=[1.0], data=np.ones((1, 1, 1)), channels=["1:+X"], kind="spectra")
    with pytest.raises(ValueError, match="lacks 'quantity'"):
        fio.read_operating(noq)
    shape = tmp_path / "shape.h5"
    with h5py.File(shape, "w") as f:
        g = f.create_group("operating")
        g["freq"], g["data"], g["channels"] = [1.0, 2.0], np.ones((2, 2, 3)), ["1:+X", "2:+X"]
        g.attrs["kind"], g.attrs["quantity"] = "csd", "force"
    with pytest.raises(ValueError, match=r"/operating/data has shape \(2, 2, 3\)"):
        fio.read_operating(shape)


# ---------------------------------------------------------------------------
# UFF from other writers: triangles, missing entries, reversed directions
# ---------------------------------------------------------------------------


def _pyuff_csd(path, entries, freq):
    sets = [pyuff.prepare_58(func_type=3 if a != b else 2, rsp_node=a[0], rsp_dir=a[1], ref_node=b[0],
                             ref_dir=b[1], data=y, x=freq, abscissa_spacing=0, abscissa_spec_data_type=18,
                             ordinate_spec_data_type=12, orddenom_spec_data_type=0, binary=1)
            for a, b, y in entries]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets(sets, mode="add")


def test_uff_lower_triangle_from_another_writer_is_completed(tmp_path):
    freq = np.arange(1, 9) * 1.0
    s = hermitian(8, 3)
    nodes = [(10, 1), (20, -2), (30, 3)]  # node 20 measured along -Y
    entries = [(nodes[i], nodes[j], s[:, i, j]) for i in range(3) for j in range(i + 1)]  # lower triangle
    path = tmp_path / "foreign.uff"
    _pyuff_csd(path, entries, freq)
    op = fio.read_operating(path)
    assert op.kind == "csd" and op.quantity == "acceleration"
    assert op.channels == ("10:+X", "20:+Y", "30:+Z")
    sign = np.array([1, -1, 1])
    np.testing.assert_allclose(op.data, s * sign[None, :, None] * sign[None, None, :], rtol=1e-14, atol=1e-14)

    missing = tmp_path / "missing.uff"
    _pyuff_csd(missing, [e for e in entries if not (e[0] == nodes[2] and e[1] == nodes[0])], freq)
    with pytest.raises(ValueError, match=re.escape(str(missing)) + r".*no dataset for the entry 10:\+X / 30:\+Z "
                       r"nor for 30:\+Z / 10:\+X"):
        fio.read_operating(missing)


def test_uff_missing_spectrum_and_count_are_refused(tmp_path):
    path = tmp_path / "op.uff"
    fio.write_operating(path, spectra())
    text = path.read_bytes()
    # drop the last dataset (a whole, well-delimited one): the announced count catches it
    tags = [m.start() for m in re.finditer(rb"^    -1 *$", text, flags=re.M)]
    assert len(tags) == 14  # the units dataset and 6 spectra, each opened and closed
    cut = text[:tags[-2]]
    short = tmp_path / "short.uff"
    short.write_bytes(cut)
    with pytest.raises(ValueError, match=re.escape(str(short)) + ".*announces 6 operating datasets but holds 5"):
        fio.read_operating(short)


def test_uff_writer_refuses_what_it_cannot_store(tmp_path):
    op = spectra()
    long = Operating(op.freq, op.data[:, :1], ["x" * 200 + ":+X"], ["c" * 200, "d"], quantity="velocity")
    with pytest.raises(ValueError, match="too long for the 4 UFF ID lines"):
        fio.write_operating(tmp_path / "long.uff", long)
    close = Operating([1.0, 1.000001], np.ones((2, 1, 1)), ["1:+X"])
    with pytest.raises(ValueError, match="coincide once rounded"):
        fio.write_operating(tmp_path / "close.uff", close)
    fio.write_operating(tmp_path / "close.uff", close, binary=True)  # exact doubles
    np.testing.assert_array_equal(fio.read_operating(tmp_path / "close.uff").freq, close.freq)
    assert not list(tmp_path.glob("long.uff"))
