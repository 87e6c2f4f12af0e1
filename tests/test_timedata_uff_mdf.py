"""Time data through UFF 58 type 1 both ways (``write_timedata_uff``) and
MDF through the optional ``asammdf`` (``read_mdf``) — issue 32, point 1."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import fbsfast
from fbsfast import io
from fbsfast.app.cli import main

pyuff = pytest.importorskip("pyuff")

LABELS = ["hammer:+Z", "7:-Y", "mic:S", "hub:+RX"]
QUANTITIES = ["force", "acceleration", "pressure", "velocity"]


def _td(n=3000, dtype=np.float64, fs=2048.0, start=0.5):
    x = np.random.default_rng(0).standard_normal((4, n)).astype(dtype)
    return fbsfast.TimeData(x, LABELS, fs, quantities=QUANTITIES, start=start)


@pytest.mark.parametrize("binary", [True, False])
def test_uff_time_data_round_trips_with_labels_units_and_sampling(tmp_path, binary):
    td = _td()
    p = tmp_path / "t.uff"
    io.write_timedata_uff(p, td, binary=binary)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                 # SI written, SI read: no conversion said
        back = io.read_timedata_uff(p)
    assert back.channels == ("hammer:+Z", "7:+Y", "mic:S", "hub:+RX") == td.channels
    assert back.quantities == td.quantities and back.units == ("N", "m/s^2", "Pa", "rad/s")
    assert back.fs == 2048.0 and back.start == 0.5 and back.n_samples == 3000
    if binary:
        assert np.array_equal(back.data, td.data)
    else:                                              # pyuff's E20.11: 12 significant digits
        np.testing.assert_allclose(back.data, td.data, rtol=1e-11, atol=1e-11)
    # and the other direction through the suffix
    assert io.read_timedata(p).channels == td.channels


def test_pyuff_reads_what_fbsfast_writes(tmp_path):
    td = _td(n=1000)
    p = tmp_path / "t.uff"
    io.write_timedata_uff(p, td)
    sets = [s for s in pyuff.UFF(str(p)).read_sets() if s["type"] == 58]
    assert len(sets) == 4
    for s, lab, y in zip(sets, td.channels, td.data):
        assert s["func_type"] == 1 and s["ref_node"] == 0
        np.testing.assert_array_equal(np.asarray(s["data"]), y)
        np.testing.assert_allclose(np.asarray(s["x"]), td.time, rtol=1e-5)   # the 6-digit increment
    assert [s["rsp_dir"] for s in sets] == [3, 2, 0, 4]
    assert [s["ordinate_spec_data_type"] for s in sets] == [13, 12, 15, 11]
    assert sets[1]["rsp_node"] == 7


def test_float32_is_written_as_doubles(tmp_path):
    td = _td(dtype=np.float32)
    io.write_timedata_uff(tmp_path / "a.uff", td)
    back = io.read_timedata_uff(tmp_path / "a.uff")
    assert back.dtype == np.float64 and np.array_equal(back.data, td.data.astype(np.float64))


def test_a_changed_sample_or_a_missing_record_is_named(tmp_path):
    td = _td(n=500)
    p = tmp_path / "t.uff"
    io.write_timedata_uff(p, td)
    raw = bytearray(p.read_bytes())
    at = raw.rindex(b"    58b") + 1500        # inside the samples of the last record
    raw[at] ^= 0x40
    bad = tmp_path / "bad.uff"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="dataset 5: its checksum does not match its content"):
        io.read_timedata_uff(bad)
    text = p.read_bytes()
    cut = tmp_path / "cut.uff"
    cut.write_bytes(text[:text.rindex(b"    -1\n    58b")])
    with pytest.raises(ValueError, match="announces 4 time response datasets but holds 3"):
        io.read_timedata_uff(cut)


def test_the_uff_writer_refuses_what_it_cannot_hold(tmp_path):
    p = tmp_path / "t.uff"
    volts = fbsfast.TimeData(np.zeros((1, 10)), ["1:+X"], 100.0, quantities="voltage")
    with pytest.raises(ValueError, match="channel '1:\\+X' is a voltage"):
        io.write_timedata_uff(p, volts)
    with pytest.raises(ValueError, match="a UFF time record needs two"):
        io.write_timedata_uff(p, fbsfast.TimeData(np.zeros((1, 1)), ["1:+X"], 100.0))
    long = fbsfast.TimeData(np.zeros((1, 10)), ["n" * 400 + ":+X"], 100.0)
    with pytest.raises(ValueError, match="too long for the 4 UFF ID lines"):
        io.write_timedata_uff(p, long)
    with pytest.raises(ValueError, match="expected a TimeData"):
        io.write_timedata_uff(p, np.zeros((1, 10)))
    assert list(tmp_path.iterdir()) == []
    io.write_timedata_uff(p, _td(n=100))
    with pytest.raises(FileExistsError):
        io.write_timedata_uff(p, _td(n=100))


def test_fbsfast_frf_on_uff_time_files_it_wrote(tmp_path, capsys):
    rng = np.random.default_rng(3)
    x = rng.standard_normal((1, 8192))
    y = np.convolve(x[0], [1.0, 0.5, 0.25])[:8192][None] + 0.01 * rng.standard_normal((1, 8192))
    td = fbsfast.TimeData(np.vstack([x, y]), ["1:+Z", "2:+Z"], 1024.0, quantities=["force", "acceleration"])
    io.write_timedata_uff(tmp_path / "run.uff", td)
    assert main(["frf", str(tmp_path / "run.uff"), "-o", str(tmp_path / "o.h5"), "--references", "1:+Z",
                 "--quiet"]) == 0, capsys.readouterr().err
    frf = io.read_hdf5(tmp_path / "o.h5")
    f = frf.freq
    exact = 1 + 0.5 * np.exp(-2j * np.pi * f / 1024) + 0.25 * np.exp(-4j * np.pi * f / 1024)
    assert frf.quantity == "accelerance" and np.max(np.abs(frf.data[:, 0, 0] - exact)) < 0.05


# ---------------------------------------------------------------------------
# MDF (asammdf, optional)
# ---------------------------------------------------------------------------


def _mdf(path, groups):
    """groups: [(timestamps, [(name, samples, unit), ...]), ...]"""
    asammdf = pytest.importorskip("asammdf", reason="asammdf (the optional extra fbsfast[mdf]) is not installed")
    m = asammdf.MDF(version="4.10")
    for t, chans in groups:
        m.append([asammdf.Signal(samples=y, timestamps=t, name=n, unit=u) for n, y, u in chans])
    m.save(str(path), overwrite=True)
    m.close()


def test_mdf_is_read_with_labels_units_and_sampling(tmp_path):
    rng = np.random.default_rng(4)
    fs, n = 2048.0, 4000
    t = 1.25 + np.arange(n) / fs
    acc = rng.standard_normal(n).astype(np.float32)
    force = rng.standard_normal(n)
    p = tmp_path / "run.mf4"
    _mdf(p, [(t, [("acc_front", acc, "g"), ("hammer", force, "N")])])
    with pytest.warns(io.UnitsWarning, match=r"acc_front \[g\] ×9.80665"):
        td = io.read_mdf(p, ["7:+Z", "hammer:+Z"])
    assert td.channels == ("7:+Z", "hammer:+Z") and td.quantities == ("acceleration", "force")
    assert td.fs == fs and td.start == 1.25 and td.n_samples == n and td.dtype == np.float64
    np.testing.assert_allclose(td.data[0], acc.astype(np.float64) * 9.80665, rtol=1e-7)
    assert np.array_equal(td.data[1], force)
    # by name, in the order given; float32 kept when every channel read is
    with pytest.warns(io.UnitsWarning):
        one = io.read_mdf(p, {"acc_front": "7:+Z"})
    assert one.channels == ("7:+Z",) and one.dtype == np.float32
    with pytest.warns(io.UnitsWarning):
        assert io.read_timedata(p, channels=["7:+Z", "hammer:+Z"]).channels == td.channels


# asammdf's own __del__ fails on the half-opened damaged file (its bug, after fbsfast's error)
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
# asammdf's half-built MDF4 used to warn from __del__ on a damaged file: the check before it makes that an error
@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_mdf_refuses_what_it_cannot_read_as_one_sampling(tmp_path):
    rng = np.random.default_rng(5)
    t = np.arange(1000) / 1000.0
    p = tmp_path / "two.mf4"
    _mdf(p, [(t, [("a", rng.standard_normal(1000), "m/s^2")]),
             (np.arange(500) / 500.0, [("b", rng.standard_normal(500), "N")])])
    with pytest.raises(ValueError, match=r"channel 'b' \(500 samples from 0 s\) does not share the sampling of 'a'"):
        io.read_mdf(p, ["1:+X", "2:+X"])
    assert io.read_mdf(p, {"b": "2:+X"}).fs == 500.0
    with pytest.raises(ValueError, match=r"no channel 'c' \(the file holds \['a', 'b'\]\)"):
        io.read_mdf(p, {"c": "1:+X"})
    with pytest.raises(ValueError, match="1 channel labels for the file's 2 channels"):
        io.read_mdf(p, ["1:+X"])
    uneven = t.copy()
    uneven[300] += 1e-4
    q = tmp_path / "uneven.mf4"
    _mdf(q, [(uneven, [("a", rng.standard_normal(1000), "")])])
    with pytest.raises(ValueError, match=r"timestamp 300 .* is off the even grid"):
        io.read_mdf(q, ["1:+X"], quantity="acceleration")
    r = tmp_path / "blank.mf4"
    _mdf(r, [(t, [("a", rng.standard_normal(1000), "")])])
    with pytest.raises(ValueError, match="channel 'a' \\(1:\\+X\\) has no unit: pass quantity="):
        io.read_mdf(r, ["1:+X"])
    assert io.read_mdf(r, ["1:+X"], quantity="velocity").units == ("m/s",)
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(b"MDF     4.10    " + b"\0" * 100)
    with pytest.raises(ValueError, match="not a readable MDF file"):
        io.read_mdf(bad, ["1:+X"])
    for content, what in [(b"MDF     4.10    " + b"\0" * 100, "no header block at byte 64"),
                          (b"PK\3\4" + b"\0" * 100, "file identifier"), (b"MDF", "3 bytes")]:
        bad.write_bytes(content)
        with pytest.raises(ValueError, match=f"bad.mf4: not a readable MDF file .*{what}"):
            io.read_mdf(bad, ["1:+X"])
    with pytest.raises(FileNotFoundError):
        io.read_mdf(tmp_path / "none.mf4", ["1:+X"])
