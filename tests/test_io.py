"""File I/O: UFF dataset 58 (ASCII and binary), HDF5 (whole, lazy, chunked), npz.

Round trips must restore labels, quantity, frequencies and data; writers are
atomic and never replace a file unasked; readers refuse bad input with a
``ValueError`` naming the file and never modify it.
"""

from __future__ import annotations

import builtins
import io
import os
import pickle
import re
import struct
import warnings
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import pyuff

import fbsfast.io as fio
from fbsfast.data.frf import FRF

# UFF ASCII precision (the format, as pyuff writes it): the abscissa is E13.5
# (6 significant digits, relative error <= 5e-6) and the ordinates E20.11
# (12 significant digits, relative error <= 5e-12 per real / imaginary part).
# Binary 58b stores IEEE doubles: exact.
ASCII_FREQ_RTOL = 5e-6
ASCII_DATA_RTOL = 5.1e-12

OUTPUTS = ["10:+X", "ti_l:INP:+RX", "mic:reri:S", "a_very_long_component_name:sensor 17:+Z"]
INPUTS = ["10:+X", "ti_l:INP:-RY", "7:+Z", "Ünïcode;node%41:+Y"]


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


@pytest.fixture
def raw():
    rng = np.random.default_rng(7)
    freq = np.linspace(2.0, 500.0, 64)
    data = crandn(rng, 64, len(OUTPUTS), len(INPUTS)) * np.logspace(-8, 3, 64)[:, None, None]
    return freq, data


def make_frf(raw, quantity="receptance"):
    freq, data = raw
    return FRF(freq, data, OUTPUTS, INPUTS, quantity)


def snapshot(path: Path):
    st = path.stat()
    return path.read_bytes(), st.st_mtime_ns


def assert_unchanged(path: Path, snap) -> None:
    assert snapshot(path) == snap, f"{path} was modified by reading it"


def assert_close_rel(a, b, rtol):
    """Every real and imaginary part within rtol of the reference's own magnitude."""
    a, b = np.asarray(a), np.asarray(b)
    for x, y in ((a.real, b.real), (a.imag, b.imag)):
        assert np.all(np.abs(x - y) <= rtol * np.abs(y)), float(np.max(np.abs(x - y) / np.abs(y)))


def only_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def pyuff_write(path: Path, datasets) -> None:
    """A file written by pyuff's own writer ("add" mode: pyuff's "overwrite"
    mode truncates binary datasets)."""
    with warnings.catch_warnings():  # pyuff's 58b writer leaks a file handle
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets(list(datasets), mode="add")


def foreign_58(rsp_node, rsp_dir, ref_node, ref_dir, data, x, binary=0, ordinate=12, **kw):
    return pyuff.prepare_58(binary=binary, func_type=4, rsp_node=rsp_node, rsp_dir=rsp_dir, ref_node=ref_node,
                            ref_dir=ref_dir, data=data, x=x, abscissa_spacing=1, abscissa_spec_data_type=18,
                            ordinate_spec_data_type=ordinate, orddenom_spec_data_type=13, **kw)


# ---------------------------------------------------------------------------
# atomic writes
# ---------------------------------------------------------------------------


def test_atomic_path_commits_on_success_and_cleans_up_on_error(tmp_path):
    final = tmp_path / "out.bin"
    with fio.atomic_path(final) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".") and tmp != final
        tmp.write_bytes(b"new")
        assert not final.exists()
    assert final.read_bytes() == b"new"
    with pytest.raises(KeyboardInterrupt):
        with fio.atomic_path(final) as tmp:
            tmp.write_bytes(b"partial")
            raise KeyboardInterrupt
    assert final.read_bytes() == b"new"
    assert only_files(tmp_path) == ["out.bin"]
    with pytest.raises(FileExistsError, match="overwrite=True"):
        with fio.atomic_path(final, overwrite=False):
            pass
    assert only_files(tmp_path) == ["out.bin"]


@pytest.mark.parametrize("suffix", [".uff", ".h5", ".npz"])
def test_writers_refuse_to_overwrite_unless_asked(tmp_path, raw, suffix):
    path = tmp_path / f"x{suffix}"
    path.write_bytes(b"precious")
    frf = make_frf(raw)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        fio.write(path, frf)
    assert path.read_bytes() == b"precious"
    fio.write(path, frf, overwrite=True)
    back = fio.read(path)
    assert back.outputs == frf.outputs and back.inputs == frf.inputs
    assert only_files(tmp_path) == [path.name]


# ---------------------------------------------------------------------------
# UFF
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("quantity", ["receptance", "mobility", "accelerance"])
@pytest.mark.parametrize("binary", [False, True])
def test_uff_round_trip(tmp_path, raw, quantity, binary):
    frf = make_frf(raw, quantity)
    # the reversed input was canonicalised on construction: its column negated
    assert frf.inputs[1] == "ti_l:INP:+RY"
    assert np.array_equal(frf.data[:, :, 1], -raw[1][:, :, 1])
    path = tmp_path / "frf.uff"
    fio.write_uff(path, frf, binary=binary)
    snap = snapshot(path)
    back = fio.read_uff(path)
    assert_unchanged(path, snap)
    assert back.outputs == frf.outputs
    assert back.inputs == frf.inputs
    assert back.quantity == quantity
    assert back.data.dtype == np.complex128 and back.shape == frf.shape
    if binary:
        assert np.array_equal(back.freq, frf.freq)
        assert np.array_equal(back.data, frf.data)
        assert np.array_equal(back.data[:, :, 1], -raw[1][:, :, 1])
    else:
        assert np.all(np.abs(back.freq - frf.freq) <= ASCII_FREQ_RTOL * frf.freq)
        assert_close_rel(back.data, frf.data, ASCII_DATA_RTOL)
        assert_close_rel(back.data[:, :, 1], -raw[1][:, :, 1], ASCII_DATA_RTOL)
    assert only_files(tmp_path) == ["frf.uff"]


def test_uff_fields_written(tmp_path, raw):
    """Node numbers, directions, entity names, specific data types, units."""
    frf = make_frf(raw, "accelerance")
    path = tmp_path / "frf.uff"
    fio.write_uff(path, frf)
    sets = pyuff.UFF(str(path)).read_sets()
    assert sets[0]["type"] == 164 and sets[0]["units_code"] == 1
    ds = [s for s in sets if s["type"] == 58]
    assert len(ds) == len(OUTPUTS) * len(INPUTS)
    nodes = {}
    for s in ds:
        assert s["func_type"] == 4 and s["ord_data_type"] == 6 and s["abscissa_spacing"] == 0
        assert s["abscissa_spec_data_type"] == 18 and s["abscissa_axis_units_lab"] == "Hz"
        assert s["orddenom_spec_data_type"] == 13
        assert len(s["rsp_ent_name"]) <= 10 and len(s["ref_ent_name"]) <= 10
        for key in ("id1", "id2", "id3", "id4", "id5"):
            assert 0 < len(s[key]) <= 80 and s[key].isascii()
        nodes.setdefault(s["rsp_ent_name"], set()).add(s["rsp_node"])
        nodes.setdefault(s["ref_ent_name"], set()).add(s["ref_node"])
    first = ds[0]  # 10:+X / 10:+X: an integer node is its own number, no entity name
    assert (first["rsp_node"], first["rsp_dir"], first["rsp_ent_name"]) == (10, 1, "NONE")
    assert (first["ordinate_spec_data_type"], first["ordinate_axis_units_lab"]) == (12, "m/s^2")
    mic = next(s for s in ds if s["rsp_ent_name"] == "mic:reri")
    assert mic["rsp_dir"] == 0 and mic["ordinate_spec_data_type"] == 15 and mic["ordinate_axis_units_lab"] == "Pa"
    rot = next(s for s in ds if s["rsp_ent_name"] == "ti_l:INP" and s["ref_ent_name"] == "ti_l:INP")
    assert (rot["rsp_dir"], rot["ref_dir"]) == (4, 5)
    assert rot["orddenom_axis_units_lab"] == "N m" and rot["ordinate_axis_units_lab"] == "rad/s^2"
    named = {k: v for k, v in nodes.items() if k != "NONE"}
    assert nodes["NONE"] == {7, 10}
    assert all(len(v) == 1 for v in named.values())  # one number per name, on both sides
    numbers = [n for v in named.values() for n in v]
    assert len(set(numbers)) == len(numbers) and not {7, 10} & set(numbers)


@pytest.mark.parametrize("binary", [0, 1])
def test_uff_written_by_pyuff_reads_with_node_labels(tmp_path, binary):
    rng = np.random.default_rng(3)
    x = np.arange(1, 41) * 0.5  # even spacing, exact in E13.5
    pairs = [(10, 1, 20, 3), (10, 1, 21, 2), (11, -3, 20, 3), (11, -3, 21, 2)]  # 11:-Z is reversed
    cols = crandn(rng, 4, x.size)
    path = tmp_path / "pyuff.unv"
    pyuff_write(path, [foreign_58(*p, data=c, x=x, binary=binary) for p, c in zip(pairs, cols)])
    snap = snapshot(path)
    frf = fio.read(path)
    assert_unchanged(path, snap)
    assert frf.outputs == ("10:+X", "11:+Z")
    assert frf.inputs == ("20:+Z", "21:+Y")
    assert frf.quantity == "accelerance"
    assert np.array_equal(frf.freq, x)
    expected = np.stack([cols[0], cols[1], -cols[2], -cols[3]], axis=-1).reshape(x.size, 2, 2)
    if binary:
        assert np.array_equal(frf.data, expected)
    else:
        assert_close_rel(frf.data, expected, ASCII_DATA_RTOL)


def test_uff_foreign_entity_names_and_unknown_quantity(tmp_path):
    x = np.arange(1.0, 11.0)
    y = np.ones(10, dtype=complex)
    path = tmp_path / "named.uff"
    pyuff_write(path, [foreign_58(1, 1, 2, 1, y, x, ordinate=0, rsp_ent_name="TestCase", ref_ent_name="TestCase"),
                       foreign_58(3, 2, 2, 1, y, x, ordinate=0, rsp_ent_name="TestCase", ref_ent_name="TestCase")])
    with pytest.raises(ValueError, match=r"named\.uff.*quantity="):
        fio.read_uff(path)
    frf = fio.read_uff(path, quantity="mobility")
    assert frf.outputs == ("TestCase:1:+X", "TestCase:3:+Y") and frf.inputs == ("TestCase:2:+X",)
    assert frf.quantity == "mobility"


def test_uff_scalar_outputs_keep_the_quantity(tmp_path):
    """Pressure outputs do not carry the quantity in the ordinate type; the
    fbsfast ID lines do."""
    frf = FRF([1.0, 2.0, 4.0], np.arange(6.0).reshape(3, 2, 1) + 1j, ["mic:1:S", "mic:2:S"], ["shaker:+Z"],
              "mobility")
    path = tmp_path / "mics.uff"
    fio.write_uff(path, frf, binary=True)
    back = fio.read_uff(path)
    assert back.quantity == "mobility" and back.outputs == frf.outputs
    assert np.array_equal(back.data, frf.data)
    with pytest.raises(ValueError, match="quantity='accelerance' was given but the file holds mobility"):
        fio.read_uff(path, quantity="accelerance")


def test_uff_ascii_refuses_lines_closer_than_its_precision(tmp_path):
    frf = FRF([1000.0, 1000.001], np.ones((2, 1, 1)), ["1:+X"], ["2:+X"])
    with pytest.raises(ValueError, match="6 significant digits"):
        fio.write_uff(tmp_path / "fine.uff", frf)
    assert only_files(tmp_path) == []
    fio.write_uff(tmp_path / "fine.uff", frf, binary=True)
    assert np.array_equal(fio.read_uff(tmp_path / "fine.uff").freq, frf.freq)


def test_uff_refuses_non_finite_data(tmp_path, raw):
    freq, data = raw
    data = data.copy()
    data[5, 1, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite.*line 5"):
        fio.write_uff(tmp_path / "nan.uff", FRF(freq, data, OUTPUTS, INPUTS))
    assert only_files(tmp_path) == []


def test_uff_refuses_names_too_long_for_the_id_lines(tmp_path):
    frf = FRF([1.0, 2.0], np.ones((2, 1, 1)), ["x" * 200 + ":+X"], ["y" * 200 + ":+X"])
    with pytest.raises(ValueError, match="too long"):
        fio.write_uff(tmp_path / "long.uff", frf)
    assert only_files(tmp_path) == []


# ---------------------------------------------------------------------------
# UFF: bad input
# ---------------------------------------------------------------------------


def _check_refused(path: Path, match: str, **kw) -> None:
    snap = snapshot(path)
    with pytest.raises(ValueError) as info:
        fio.read_uff(path, **kw)
    assert str(path) in str(info.value)
    assert re.search(match, str(info.value)), str(info.value)
    assert_unchanged(path, snap)


def test_uff_malformed_text(tmp_path, raw):
    path = tmp_path / "bad.uff"
    fio.write_uff(path, make_frf(raw))
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    k = next(i for i, ln in enumerate(lines) if ln.startswith("  2.00000e+00"))
    lines[k] = lines[k][:20] + "abc" + lines[k][23:]
    path.write_text("".join(lines))
    _check_refused(path, "cannot be read")
    junk = tmp_path / "junk.uff"
    junk.write_text("this is not a universal file\n")
    _check_refused(junk, "not a UFF file")


def test_uff_truncated_binary(tmp_path, raw):
    path = tmp_path / "cut.uff"
    fio.write_uff(path, make_frf(raw), binary=True)
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) - 300])
    _check_refused(path, "truncated")


def test_uff_incomplete_matrix_and_duplicates(tmp_path):
    x = np.arange(1.0, 6.0)
    y = np.ones(5, dtype=complex)
    path = tmp_path / "holes.uff"
    pyuff_write(path, [foreign_58(1, 1, 5, 1, y, x), foreign_58(1, 1, 6, 1, y, x), foreign_58(2, 1, 5, 1, y, x)])
    # read as a partial FRF by default (tests/test_files.py); refused on request
    _check_refused(path, r"incomplete.*output 2:\+X / input 6:\+X \(3 of the 4 pairs", missing="error")
    dup = tmp_path / "dup.uff"
    pyuff_write(dup, [foreign_58(1, 1, 5, 1, y, x), foreign_58(1, 1, 5, 1, y, x)])
    _check_refused(dup, r"appears twice \(datasets 1 and 2\)")


def test_uff_mismatching_abscissa_and_mixed_quantities(tmp_path):
    y = np.ones(5, dtype=complex)
    path = tmp_path / "abscissa.uff"
    pyuff_write(path, [foreign_58(1, 1, 5, 1, y, np.arange(1.0, 6.0)), foreign_58(2, 1, 5, 1, y, np.arange(2.0, 7.0))])
    _check_refused(path, "dataset 2 .* does not have the abscissa of dataset 1")
    mixed = tmp_path / "mixed.uff"
    x = np.arange(1.0, 6.0)
    pyuff_write(mixed, [foreign_58(1, 1, 5, 1, y, x, ordinate=8), foreign_58(2, 1, 5, 1, y, x, ordinate=11)])
    _check_refused(mixed, "mixed quantities: dataset 1 is receptance, dataset 2 is mobility")


# ---------------------------------------------------------------------------
# HDF5
# ---------------------------------------------------------------------------


def test_hdf5_round_trip_and_layout(tmp_path, raw):
    frf = make_frf(raw, "mobility")
    path = tmp_path / "frf.h5"
    fio.write_hdf5(path, frf, chunk_lines=10)
    snap = snapshot(path)
    back = fio.read(path)
    assert back.outputs == frf.outputs and back.inputs == frf.inputs and back.quantity == "mobility"
    assert np.array_equal(back.freq, frf.freq) and np.array_equal(back.data, frf.data)
    with h5py.File(path, "r") as f:
        g = f["frf"]
        assert g.attrs["format"] == b"fbsfast-frf-2"
        assert [x.decode() for x in g["outputs"][()]] == list(frf.outputs)
        assert g["data"].dtype == np.complex128 and g["data"].chunks == (10,) + frf.shape[1:]
        assert g["freq"].dtype == np.float64
        assert all(g[k].fletcher32 for k in ("data", "freq", "outputs", "inputs"))
    assert_unchanged(path, snap)


def test_hdf5_complex64_and_default_chunks(tmp_path, raw):
    frf = make_frf(raw)
    path = tmp_path / "frf32.hdf5"
    fio.write_hdf5(path, frf, dtype=np.complex64)
    with fio.open_hdf5(path) as lazy:
        assert lazy.dtype == np.complex64 and lazy.chunk_lines == frf.n_lines  # small: one 8 MB chunk
        back = lazy.read()
    assert back.data.dtype == np.complex128
    assert np.array_equal(back.data, frf.data.astype(np.complex64).astype(np.complex128))
    assert np.max(np.abs(back.data - frf.data) / np.abs(frf.data)) < 1e-7


def test_hdf5_lazy_blocks_and_chunks(tmp_path, raw):
    frf = make_frf(raw, "accelerance")
    path = tmp_path / "lazy.h5"
    fio.write_hdf5(path, frf, chunk_lines=8)
    with fio.open_hdf5(path) as lazy:
        assert lazy.shape == frf.shape and lazy.n_lines == frf.n_lines
        assert lazy.outputs == frf.outputs and lazy.quantity == "accelerance"
        assert np.array_equal(lazy.freq, frf.freq)
        part = lazy.read(slice(5, 30, 3))
        assert np.array_equal(part.data, frf.data[5:30:3]) and np.array_equal(part.freq, frf.freq[5:30:3])
        outs = ["mic:reri:S", "10:+X"]
        ins = ["7:+Z", "ti_l:INP:-RY", "10:+X"]  # unsorted, one reversed: as FRF.sel
        for o, i in [(outs, ins), (outs, None), (None, ins), ("mic:reri:S", "7:+Z")]:
            block = lazy.read_block(slice(3, 40), o, i)
            ref = frf.lines(slice(3, 40)).sel(o, i)
            assert block.outputs == ref.outputs and block.inputs == ref.inputs
            assert np.array_equal(block.data, ref.data) and np.array_equal(block.freq, ref.freq)
        with pytest.raises(ValueError, match="unknown output"):
            lazy.read_block(None, ["nope:+X"])
        pieces = list(lazy.chunks(20))
        assert [s for s, _ in pieces] == [slice(0, 20), slice(20, 40), slice(40, 60), slice(60, 64)]
        assert np.array_equal(np.concatenate([p.data for _, p in pieces]), frf.data)
        assert [p.n_lines for _, p in lazy.chunks()] == [8] * 8  # the stored chunks
    assert lazy.closed
    with pytest.raises(ValueError, match="closed"):
        lazy.read()


@pytest.mark.parametrize("dtype", [np.complex128, np.complex64])
def test_hdf5_reads_into_a_reused_buffer(tmp_path, raw, dtype):
    orig = raw[1].copy()
    frf = make_frf(raw)
    path = tmp_path / "buf.h5"
    fio.write_hdf5(path, frf, dtype=dtype, chunk_lines=8)
    ref = frf.data.astype(dtype).astype(np.complex128)
    buf = np.full((16,) + frf.shape[1:], np.nan + 0j)
    with fio.open_hdf5(path) as lazy:
        for lo in (0, 16, 48):                      # the same buffer for every chunk
            part = lazy.read(slice(lo, lo + 16), out=buf)
            assert np.shares_memory(part.data, buf)
            assert np.array_equal(part.data, ref[lo:lo + 16])
        tail = lazy.read(slice(60, 64), out=buf[:4])  # a shorter last chunk: a prefix view
        assert np.array_equal(tail.data, ref[60:64])
        o = ["10:+X", "mic:reri:S"]                  # a block in file order reads into the buffer too
        oi = sorted(frf.outputs.index(x) for x in o)
        small = np.empty((10, len(oi), len(frf.inputs)), dtype=complex)
        blk = lazy.read_block(slice(5, 15), outputs=[frf.outputs[i] for i in oi], out=small)
        assert np.array_equal(blk.data, ref[5:15][:, oi]) and np.shares_memory(blk.data, small)
        for bad, what in [(np.empty((16,) + frf.shape[1:], np.complex64), "complex128"),
                          (np.empty((15,) + frf.shape[1:], complex), "shape"),
                          (np.empty(frf.shape[1:] + (16,), complex).transpose(2, 0, 1), "C-contiguous")]:
            with pytest.raises(ValueError, match=what):
                lazy.read(slice(0, 16), out=bad)
    assert np.array_equal(orig, raw[1])              # the input is untouched


def test_hdf5_writer_chunk_by_chunk(tmp_path, raw):
    frf = make_frf(raw)
    path = tmp_path / "stream.h5"
    with fio.HDF5Writer(path, frf.freq, frf.outputs, frf.inputs, frf.quantity, chunk_lines=16) as w:
        for a in range(0, frf.n_lines, 16):
            assert not path.exists()  # nothing under the final name until closed
            w.write(slice(a, a + 16), frf.data[a:a + 16] if a % 32 else frf.lines(slice(a, a + 16)))
    back = fio.read_hdf5(path)
    assert np.array_equal(back.data, frf.data) and back.outputs == frf.outputs
    assert only_files(tmp_path) == ["stream.h5"]
    # reversed labels given to the writer: stored canonically, arrays negated as by FRF
    path2 = tmp_path / "signs.h5"
    with fio.create_hdf5(path2, [1.0, 2.0], ["a:-X"], ["b:+Y"], "receptance") as w:
        w.write(slice(0, 2), np.ones((2, 1, 1)))
    back = fio.read_hdf5(path2)
    assert back.outputs == ("a:+X",) and np.array_equal(back.data, -np.ones((2, 1, 1)))


def test_hdf5_writer_crash_leaves_nothing(tmp_path, raw):
    frf = make_frf(raw)
    path = tmp_path / "crash.h5"
    with pytest.raises(RuntimeError, match="simulated"):
        with fio.HDF5Writer(path, frf.freq, frf.outputs, frf.inputs, chunk_lines=16) as w:
            w.write(slice(0, 16), frf.data[:16])
            raise RuntimeError("simulated crash")
    assert only_files(tmp_path) == []
    # lines never written: refused at close, no file
    with pytest.raises(ValueError, match="never written"):
        with fio.HDF5Writer(path, frf.freq, frf.outputs, frf.inputs) as w:
            w.write(slice(0, 16), frf.data[:16])
    assert only_files(tmp_path) == []
    # a crash while replacing an existing file leaves the old one intact
    fio.write_hdf5(path, frf)
    snap = snapshot(path)
    with pytest.raises(RuntimeError):
        with fio.HDF5Writer(path, frf.freq, frf.outputs, frf.inputs, overwrite=True) as w:
            w.write(slice(0, 8), np.zeros((8,) + frf.shape[1:]))
            raise RuntimeError("simulated crash")
    assert_unchanged(path, snap)
    assert only_files(tmp_path) == ["crash.h5"]
    with pytest.raises(ValueError, match="shape"):
        with fio.HDF5Writer(tmp_path / "shape.h5", frf.freq, frf.outputs, frf.inputs) as w:
            w.write(slice(0, 4), np.zeros((4, 1, 1)))
    assert only_files(tmp_path) == ["crash.h5"]


def test_hdf5_many_labels(tmp_path):
    """Label attributes beyond HDF5's 64 kB compact limit."""
    outs = [f"component_{k:05d}:+X" for k in range(6000)]
    frf = FRF([1.0, 2.0], np.ones((2, 6000, 1)), outs, ["drive:+Z"])
    fio.write_hdf5(tmp_path / "wide.h5", frf)
    with fio.open_hdf5(tmp_path / "wide.h5") as lazy:
        assert lazy.outputs == tuple(outs)


def test_hdf5_bad_files(tmp_path, raw):
    frf = make_frf(raw)
    path = tmp_path / "nofreq.h5"
    fio.write_hdf5(path, frf)
    with h5py.File(path, "r+") as f:
        del f["frf/freq"]
    snap = snapshot(path)
    with pytest.raises(ValueError, match=r"nofreq\.h5.*/frf/freq"):
        fio.open_hdf5(path)
    assert_unchanged(path, snap)

    cut = tmp_path / "cut.h5"
    fio.write_hdf5(cut, frf)
    cut.write_bytes(cut.read_bytes()[:3000])
    snap = snapshot(cut)
    with pytest.raises(ValueError, match=r"cut\.h5"):
        with fio.open_hdf5(cut) as lazy:
            lazy.read()
    assert_unchanged(cut, snap)

    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(ValueError, match=r"other\.h5.*no group /frf"):
        fio.open_hdf5(other)
    with h5py.File(other, "a") as f:
        g = f.create_group("frf")
        g.attrs["format"] = "fbsfast-frf-1"
    with pytest.raises(ValueError, match=r"other\.h5.*quantity"):
        fio.open_hdf5(other)


# ---------------------------------------------------------------------------
# npz and dispatch
# ---------------------------------------------------------------------------


def test_npz_round_trip(tmp_path, raw):
    frf = make_frf(raw, "mobility")
    path = tmp_path / "frf.npz"
    fio.write_npz(path, frf)
    snap = snapshot(path)
    back = fio.read_npz(path)
    assert back.outputs == frf.outputs and back.inputs == frf.inputs and back.quantity == "mobility"
    assert np.array_equal(back.freq, frf.freq) and np.array_equal(back.data, frf.data)
    assert_unchanged(path, snap)
    other = tmp_path / "archive"  # no suffix: numpy would add ".npz", the writer does not
    fio.write_npz(other, frf, compressed=True)
    assert only_files(tmp_path) == ["archive", "frf.npz"]
    assert np.array_equal(fio.read_npz(other).data, frf.data)


class _Trap:
    """Unpickling this creates a marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return builtins.open, (self.marker, "w")


def test_npz_object_array_is_refused_without_unpickling(tmp_path):
    marker = tmp_path / "unpickled"
    path = tmp_path / "evil.npz"
    trap = np.empty(1, dtype=object)
    trap[0] = _Trap(marker)
    np.savez(path, freq=np.array([1.0]), data=np.ones((1, 1, 1)), outputs=trap, inputs=np.array(["b:+X"]),
             quantity=np.array("receptance"))
    snap = snapshot(path)
    with pytest.raises(ValueError, match=r"evil\.npz.*'outputs' is an object array"):
        fio.read_npz(path)
    assert not marker.exists()
    assert_unchanged(path, snap)
    pickled = tmp_path / "pickle.npz"
    pickled.write_bytes(pickle.dumps(_Trap(marker)))
    with pytest.raises(ValueError, match=r"pickle\.npz"):
        fio.read_npz(pickled)
    assert not marker.exists()


def test_npz_bad_archives(tmp_path):
    path = tmp_path / "labels.npz"
    np.savez(path, freq=np.array([1.0]), data=np.ones((1, 1, 1)), outputs=np.array(["a:"]),
             inputs=np.array(["b:+X"]), quantity=np.array("receptance"))
    with pytest.raises(ValueError, match=r"labels\.npz.*'a:' has no direction"):
        fio.read_npz(path)
    cut = tmp_path / "cut.npz"
    fio.write_npz(cut, FRF([1.0, 2.0], np.ones((2, 1, 1)), ["a:+X"], ["b:+X"]))
    cut.write_bytes(cut.read_bytes()[:200])
    with pytest.raises(ValueError, match=r"cut\.npz"):
        fio.read_npz(cut)


def test_dispatch_by_suffix(tmp_path, raw):
    frf = make_frf(raw)
    for name in ["a.UFF", "b.58", "c.hdf5", "d.npz"]:
        fio.write(tmp_path / name, frf, **({"binary": True} if name == "b.58" else {}))
        back = fio.read(tmp_path / name)
        assert back.outputs == frf.outputs and back.quantity == frf.quantity
    with pytest.raises(ValueError, match="unknown file type '.txt'"):
        fio.write(tmp_path / "e.txt", frf)
    with pytest.raises(ValueError, match="unknown file type"):
        fio.read(tmp_path / "e.mat")
    with pytest.raises(FileNotFoundError):
        fio.read(tmp_path / "missing.h5")
    assert "e.txt" not in os.listdir(tmp_path)


# ---------------------------------------------------------------------------
# issue 31 C4: a damaged npz archive is an error, never other data
# ---------------------------------------------------------------------------

def _zip_structure(raw: bytes) -> list[int]:
    """The offsets of an npz archive's structure: each member's local header
    (its name), its .npy header (magic, dtype, shape; not the padding after
    it), the central directory (the names listed) and its end record -- and
    every 211th byte besides (the array data: the zip's CRC-32 guards it)."""
    offsets: set[int] = set(range(0, len(raw), 211))
    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        infos = z.infolist()
    cd_start = struct.unpack("<I", raw[-6:-2])[0]          # the end record (no comment): the directory's offset
    for info in infos:
        start = info.header_offset
        name_len, extra_len = struct.unpack("<HH", raw[start + 26:start + 30])
        data = start + 30 + name_len + extra_len
        offsets.update(range(start, raw.index(b"}", data) + 1))     # the header dict ends at its only '}'

    offsets.update(range(cd_start, len(raw)))
    return sorted(offsets)


def _same(a, b) -> bool:
    fields = ("freq", "data", "outputs", "inputs", "quantity", "present", "channels", "cases", "kind")
    for k in fields:
        x, y = getattr(a, k, None), getattr(b, k, None)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is None or y is None or x.shape != y.shape or not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def test_every_flipped_byte_of_an_npz_structure_reads_the_same_or_is_refused(tmp_path):
    """Issue 31 C4: a flipped byte in the ``cases`` member's name (11 of
    2,406 flips) renamed the cases ``case0, …`` silently (the member was
    not read); the same in ``present`` made a partial FRF complete. Every
    byte of the zip and .npy headers and the member names, flipped, now
    reads the same data or is a ValueError naming the file."""
    from fbsfast.data.operating import Operating

    rng = np.random.default_rng(0)
    c = lambda *s: rng.standard_normal(s) + 1j * rng.standard_normal(s)    # noqa: E731
    f = np.arange(1, 9) * 10.0
    present = np.ones((3, 2), bool)
    present[1, 0] = False
    written = {
        "operating": (Operating(f, c(8, 3, 2), ["o0:+Z", "o1:-Y", "mic:S"], ["idle", "2000rpm"],
                                quantity="acceleration"), fio.write_operating_npz, fio.read_operating),
        "frf": (FRF(f, c(8, 3, 2), ["o0:+Z", "o1:+Y", "o2:+X"], ["b0:+Z", "b1:+Z"], present=present),
                fio.write_npz, fio.read),
    }
    for what, (obj, write, read) in written.items():
        src = tmp_path / f"{what}.npz"
        write(src, obj)
        raw = src.read_bytes()
        assert _same(read(src), obj)
        damaged = tmp_path / f"damaged_{what}.npz"
        counts = {"same": 0, "refused": 0}
        for i in _zip_structure(raw):
            b = bytearray(raw)
            b[i] ^= 0xFF
            damaged.write_bytes(bytes(b))
            try:
                got = read(damaged)
            except ValueError as e:
                assert str(damaged) in str(e), (what, i, e)
                counts["refused"] += 1
                continue
            assert _same(got, obj), (what, i, raw[max(i - 12, 0):i + 12])
            counts["same"] += 1
        assert counts["refused"] > 100, counts


def test_an_npz_header_that_reads_less_than_its_member_is_refused(tmp_path):
    """A .npy header changed to a smaller dtype reads fewer bytes than the
    member holds: numpy stops there, the zip's CRC-32 is never reached (in
    a member larger than zipfile reads ahead) and the spectra came back as
    other numbers (complex64 read from complex128 bytes); now refused."""
    from fbsfast.data.operating import Operating

    p = tmp_path / "op.npz"
    data = np.arange(600.0).reshape(2, 1, 300) * (1 + 1j)    # 9,600 bytes: more than zipfile reads ahead (4,096)
    fio.write_operating_npz(p, Operating([1.0, 2.0], data, ["a:+X"]))
    raw = p.read_bytes()
    assert raw.count(b"'descr': '<c16',") == 1               # the data's .npy header
    i = raw.index(b"'descr': '<c16',")
    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes(raw[:i] + b"'descr': '<c8',  " + raw[i + 17:])
    with pytest.raises(ValueError, match=re.escape(str(damaged)) + ".*'data' cannot be read"):
        fio.read_operating(damaged)
