"""Labelled FRFs: construction from both layouts, labels, selection, quantities."""

import numpy as np
import pytest

import fbsfast
from fbsfast import FRF


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


@pytest.fixture
def frf():
    rng = np.random.default_rng(0)
    freq = np.linspace(1.0, 100.0, 50)
    outs = ["FRLI1:+X", "SARL:+Z", "mic:reri:S", "ti_l:INP:+RX"]
    ins = ["ti_l:INP:+Z", "ti_l:INP:+RX", "FRLI1:+X"]
    return FRF(freq, crandn(rng, 50, 4, 3), outs, ins)


def test_pyfbs_and_sdynpy_layouts_give_the_same_frf(frf):
    sd = FRF.from_sdynpy(frf.freq, frf.sdynpy_layout, frf.outputs, frf.inputs)
    assert np.array_equal(sd.data, frf.data)
    assert np.shares_memory(sd.data, frf.data)  # no reshaping copy
    auto = FRF(frf.freq, np.ascontiguousarray(frf.sdynpy_layout), frf.outputs, frf.inputs)
    assert np.array_equal(auto.data, frf.data)


def test_ambiguous_or_wrong_layout_is_refused():
    d = np.zeros((3, 3, 3))
    with pytest.raises(ValueError, match="fits both layouts"):
        FRF([1, 2, 3], d, ["a:+X", "b:+X", "c:+X"], ["a:+X", "b:+X", "c:+X"])
    FRF([1, 2, 3], d, ["a:+X", "b:+X", "c:+X"], ["a:+X", "b:+X", "c:+X"], layout="sdynpy")
    with pytest.raises(ValueError, match="matches neither"):
        FRF([1, 2], np.zeros((2, 3, 4)), ["a:+X"], ["b:+X"])


def test_labels_are_validated():
    f = [1.0, 2.0]
    d = np.zeros((2, 2, 1))
    with pytest.raises(ValueError, match=r"duplicated outputs: \['a:\+X'\]"):
        FRF(f, d, ["a:+X", "a:-X"], ["b:+Z"])
    with pytest.raises(ValueError, match="direction 'W'"):
        FRF(f, d, ["a:W", "b:+X"], ["b:+Z"])
    with pytest.raises(ValueError, match="NODE:DIR"):
        FRF(f, d, ["noColon", "b:+X"], ["b:+Z"])
    with pytest.raises(ValueError, match="strictly increasing"):
        FRF([2.0, 1.0], d, ["a:+X", "b:+X"], ["b:+Z"])
    with pytest.raises(ValueError, match="quantity"):
        FRF(f, d, ["a:+X", "b:+X"], ["b:+Z"], quantity="stiffness")


def test_reversed_sensor_and_excitation_are_canonicalised(frf):
    rev = FRF(frf.freq, frf.data, ["FRLI1:-X", "SARL:+Z", "mic:reri:S", "ti_l:INP:+RX"], list(frf.inputs[:2]) + ["FRLI1:-X"])
    assert rev.outputs == frf.outputs and rev.inputs == frf.inputs
    assert np.array_equal(rev.data[:, 0, :2], -frf.data[:, 0, :2])
    assert np.array_equal(rev.data[:, 0, 2], frf.data[:, 0, 2])  # reversed twice
    assert np.array_equal(rev.data[:, 1:, 2], -frf.data[:, 1:, 2])
    # a reversed label in a selection names the same DoF; results stay canonical
    s = frf.sel(outputs=["SARL:-Z"])
    assert s.outputs == ("SARL:+Z",) and np.array_equal(s.data[:, 0], frf.data[:, 1])


def test_selection_by_labels_and_views(frf):
    s = frf.sel(outputs=["SARL:+Z", "mic:reri:S"], inputs=["ti_l:INP:+RX", "FRLI1:+X"])
    assert s.outputs == ("SARL:+Z", "mic:reri:S") and s.inputs == ("ti_l:INP:+RX", "FRLI1:+X")
    assert np.array_equal(s.data, frf.data[:, 1:3, 1:3])
    assert np.shares_memory(s.data, frf.data)  # contiguous: a view
    p = frf.sel(outputs=["ti_l:INP:+RX", "FRLI1:+X"])  # out of order: a copy, right values
    assert np.array_equal(p.data, frf.data[:, [3, 0], :])
    with pytest.raises(ValueError, match=r"unknown output 'SARL:\+Y' \(closest: SARL:\+Z"):
        frf.sel(outputs=["SARL:+Y"])
    b = frf.band(10.0, 20.0)
    assert b.freq.min() >= 10.0 and b.freq.max() <= 20.0 and np.shares_memory(b.data, frf.data)
    with pytest.raises(ValueError, match="no frequency line"):
        frf.band(200.0, 300.0)
    t = frf.T
    assert t.outputs == frf.inputs and np.array_equal(t.data, frf.data.transpose(0, 2, 1))


def test_quantity_conversion(frf):
    w = 2 * np.pi * frf.freq
    mob = frf.to("mobility")
    acc = frf.to("accelerance")
    motion = [0, 1, 3]
    assert np.allclose(mob.data[:, motion], frf.data[:, motion] * (1j * w)[:, None, None])
    assert np.allclose(acc.data[:, motion], -frf.data[:, motion] * (w**2)[:, None, None])
    assert np.array_equal(acc.data[:, 2], frf.data[:, 2])  # the pressure output is not a motion
    back = acc.to("receptance")
    assert np.allclose(back.data, frf.data, rtol=1e-14)
    z = FRF([0.0, 1.0], np.ones((2, 1, 1)), ["a:+X"], ["a:+X"], quantity="mobility")
    with pytest.raises(ValueError, match="0 Hz"):
        z.to("receptance")


def test_frequency_lines_must_match():
    a = FRF([1.0, 2.0], np.ones((2, 1, 1)), ["a:+X"], ["a:+X"])
    b = FRF([1.0, 2.5], np.ones((2, 1, 1)), ["a:+X"], ["a:+X"])
    with pytest.raises(ValueError, match=r"frequency lines differ \(first difference at line 1"):
        fbsfast.Assembly().add("A", a).add("B", b)
    # the same lines written with 6 significant digits (UFF 58 ASCII) are the same lines ...
    f = np.linspace(0.9765625, 500.0, 512)
    six = np.array([float(f"{x:.5e}") for x in f])
    assert not np.array_equal(f, six)
    fbsfast.Assembly().add("A", FRF(f, np.ones((512, 1, 1)), ["a:+X"], ["a:+X"])).add(
        "B", FRF(six, np.ones((512, 1, 1)), ["b:+X"], ["b:+X"]))
    # ... but a shift of 2 % of the spacing is not, and the message shows the digits that differ
    shifted = f + 0.02 * (f[1] - f[0])
    with pytest.raises(ValueError, match=r"line 0: 0.9765625 vs 0.99609375 Hz"):
        fbsfast.Assembly().add("A", FRF(f, np.ones((512, 1, 1)), ["a:+X"], ["a:+X"])).add(
            "B", FRF(shifted, np.ones((512, 1, 1)), ["b:+X"], ["b:+X"]))
