"""The UFF dataset 58 record codec and its one record walk
(``fbsfast.io._uff58``), shared by the FRF and the operating-data readers:

- one file holding FRF and operating records reads with both assemblers,
  each taking its own records and skipping the other's;
- a record error names the file and the record number the same way from
  both paths (checksum, abscissa type, point count);
- the walk is generic: a reader of another function type (time responses,
  type 1) is a :class:`Kind` and an assembler, nothing more;
- the header scan reads fbsfast's ID lines 2-5 (exact node names), as the
  reader does.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import pyuff

import fbsfast.io as fio
from fbsfast.data.frf import FRF
from fbsfast.data.operating import Operating
from fbsfast.io._uff58 import Kind, Record, direction, pairs, read_records, scan_records, values

FREQ = np.linspace(10.0, 200.0, 20)


def _frf() -> FRF:
    rng = np.random.default_rng(0)
    data = rng.standard_normal((FREQ.size, 2, 2)) + 1j * rng.standard_normal((FREQ.size, 2, 2))
    return FRF(FREQ, data, ["hub:+X", "7:+Y"], ["arm:+Z", "1:+X"], "accelerance", layout="pyfbs")


def _spectra() -> Operating:
    rng = np.random.default_rng(1)
    data = rng.standard_normal((FREQ.size, 2, 2)) + 1j * rng.standard_normal((FREQ.size, 2, 2))
    return Operating(FREQ, data, ["a:+X", "b:+Y"], ["run", "idle"], kind="spectra", quantity="velocity")


def _csd() -> Operating:
    rng = np.random.default_rng(2)
    u = rng.standard_normal((FREQ.size, 2, 3)) + 1j * rng.standard_normal((FREQ.size, 2, 3))
    return Operating(FREQ, u @ np.conj(np.swapaxes(u, 1, 2)), ["a:+X", "b:+Y"], None, kind="csd", quantity="force")


def _joined(tmp_path: Path, *parts: tuple[str, object], binary: bool = False) -> Path:
    """One file holding the datasets of several files fbsfast wrote, in order."""
    raw = b""
    for name, obj in parts:
        p = tmp_path / f"{name}.uff"
        if isinstance(obj, FRF):
            fio.write_uff(p, obj, binary=binary, overwrite=True)
        else:
            fio.write_operating_uff(p, obj, binary=binary, overwrite=True)
        raw += p.read_bytes()
    out = tmp_path / "joined.uff"
    out.write_bytes(raw)  # replaced on each call
    return out


def _pyuff_write(path: Path, datasets) -> None:
    with warnings.catch_warnings():  # pyuff's 58b writer leaks a file handle
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets(list(datasets), mode="add")


def _foreign(func_type: int, node: int, data, x, **kw):
    fields = {"rsp_dir": 1, "ref_node": 0, "ref_dir": 0, "abscissa_spec_data_type": 18,
              "ordinate_spec_data_type": 12, "orddenom_spec_data_type": 13, **kw}
    return pyuff.prepare_58(binary=0, func_type=func_type, rsp_node=node, data=data, x=x, abscissa_spacing=1,
                            **fields)


@pytest.mark.parametrize("binary", [False, True])
def test_one_file_of_frf_and_operating_records_reads_with_both_assemblers(tmp_path, binary):
    frf, spec, csd = _frf(), _spectra(), _csd()
    for op in (spec, csd):
        path = _joined(tmp_path, ("frf", frf), ("op", op), binary=binary)
        got = fio.read_uff(path)
        assert (got.outputs, got.inputs, got.quantity) == (frf.outputs, frf.inputs, frf.quantity)
        np.testing.assert_allclose(got.data, frf.data, rtol=1e-10)
        back = fio.read_operating_uff(path)
        assert (back.kind, back.channels, back.cases, back.quantity) == (op.kind, op.channels, op.cases,
                                                                          op.quantity)
        np.testing.assert_allclose(back.data, op.data, rtol=1e-10)
        np.testing.assert_array_equal(got.freq, back.freq)
        s = fio.scan_uff(path)
        assert (s.outputs, s.inputs, s.n_datasets) == (frf.outputs, frf.inputs, 4)
    # operating records first: the count of each kind is its own
    path = _joined(tmp_path, ("op", spec), ("frf", frf), binary=binary)
    assert fio.read_uff(path).outputs == frf.outputs and fio.read_operating_uff(path).cases == spec.cases


def test_each_reader_names_what_it_skipped(tmp_path):
    frf_only = tmp_path / "frf.uff"
    fio.write_uff(frf_only, _frf())
    with pytest.raises(ValueError, match=re.escape(f"{frf_only}: no operating data (dataset 58 with function "
                                                   "type 12 spectrum") + r".*; found 4 × function type FRF"):
        fio.read_operating_uff(frf_only)
    op_only = tmp_path / "op.uff"
    fio.write_operating_uff(op_only, _csd())
    with pytest.raises(ValueError, match=re.escape(f"{op_only}: no FRF (dataset 58 with function type 4) in the "
                                                   "file; found 2 × function type auto spectrum, 1 × function "
                                                   "type cross spectrum")):
        fio.read_uff(op_only)


def _corrupt_value(path: Path, k: int) -> None:
    """Change one ordinate digit of dataset ``k`` (1-based, the file's own numbering) of an ASCII file."""
    lines = path.read_text().splitlines(keepends=True)
    starts = [i for i in range(len(lines) - 1) if lines[i].strip() == "-1" and lines[i + 1].strip() != "-1"]
    first_data = starts[k - 1] + 2 + 11  # past '-1', the type line and records 1-11
    line = lines[first_data]
    j = line.rindex("e") - 2  # a digit of the last ordinate's mantissa
    lines[first_data] = line[:j] + ("1" if line[j] != "1" else "2") + line[j + 1:]
    path.write_text("".join(lines))


def test_a_record_error_names_the_file_and_the_record_from_both_paths(tmp_path):
    # the checksum: dataset 1 is the units dataset, 2-5 the FRF, 6 the units again, 7-10 the spectra
    path = _joined(tmp_path, ("frf", _frf()), ("op", _spectra()))
    _corrupt_value(path, 3)
    _corrupt_value(path, 9)
    with pytest.raises(ValueError, match=re.escape(f"{path}: dataset 3: its checksum does not match its content")):
        fio.read_uff(path)
    with pytest.raises(ValueError, match=re.escape(f"{path}: dataset 9: its checksum does not match its content")):
        fio.read_operating_uff(path)
    # a foreign file: the abscissa type, with the record's labels
    x, y = np.arange(1.0, 6.0), np.ones(5, complex)
    foreign = tmp_path / "foreign.uff"
    _pyuff_write(foreign, [_foreign(4, 1, y, x, ref_node=2, ref_dir=3, abscissa_spec_data_type=17),
                           _foreign(2, 5, y, x, abscissa_spec_data_type=17)])
    with pytest.raises(ValueError, match=re.escape(f"{foreign}: dataset 1 (1:+X / 2:+Z): the abscissa is 17 "
                                                   "(time), not frequency (18)")):
        fio.read_uff(foreign)
    with pytest.raises(ValueError, match=re.escape(f"{foreign}: dataset 2 (5:+X): the abscissa is 17 (time), "
                                                   "not frequency (18)")):
        fio.read_operating_uff(foreign)


def test_a_truncated_kind_is_refused_by_its_own_count(tmp_path):
    path = _joined(tmp_path, ("frf", _frf()), ("op", _csd()))
    raw = path.read_text().splitlines(keepends=True)
    # drop the last dataset (a CSD entry): delimited, so only the count can tell
    starts = [i for i in range(len(raw) - 1) if raw[i].strip() == "-1" and raw[i + 1].strip() == "58"]
    path.write_text("".join(raw[:starts[-1]]))
    assert fio.read_uff(path).outputs == _frf().outputs  # the FRF records are whole
    with pytest.raises(ValueError, match=re.escape(f"{path}: the file announces 3 operating datasets but holds "
                                                   "2: truncated or corrupt UFF file")):
        fio.read_operating_uff(path)


def _time_record(ds, k, where, votes, entity) -> Record:
    x, y = values(ds, k, where)
    rdir = direction(ds.get("rsp_dir"), k, "response", where)
    return Record(k, int(ds["func_type"]), f"{ds['rsp_node']}:{rdir}", f"case{ds.get('load_case_id', 0)}", x, y)


TIME = Kind("time", (1,), "fbsfast-time", "time response (dataset 58 with function type 1)", _time_record)


def test_the_walk_takes_any_function_type(tmp_path):
    """A time-response reader is a Kind and an assembler on the same walk."""
    t = np.linspace(0.0, 1.0, 8)
    path = tmp_path / "time.uff"
    _pyuff_write(path, [_foreign(1, 3, np.sin(t), t, abscissa_spec_data_type=17, load_case_id=1),
                        _foreign(4, 3, np.ones(8, complex), t + 1.0),  # an FRF: skipped
                        _foreign(1, 4, np.cos(t), t, abscissa_spec_data_type=17, load_case_id=1)])

    def assemble(found):
        m = pairs(found.records, lambda r: ((r.output, 1.0), (r.input, 1.0)), lambda *a: "twice")
        return m.rows, m.cols, [r.k for r in found.records], list(found.by_func()), m.take(found.abscissa().size)

    rows, cols, ks, funcs, data = read_records(path, TIME, assemble, snap=False)
    assert (rows, cols, ks, funcs) == (["3:+X", "4:+X"], ["case1"], [1, 3], [1])
    np.testing.assert_allclose(data[:, :, 0], np.c_[np.sin(t), np.cos(t)], rtol=1e-10)
    frf_only = tmp_path / "frf.uff"
    _pyuff_write(frf_only, [_foreign(4, 3, np.ones(8, complex), t + 1.0)])
    with pytest.raises(ValueError, match=re.escape(f"{frf_only}: no time response (dataset 58 with function type "
                                                   "1) in the file; found 1 × function type FRF")):
        read_records(frf_only, TIME, lambda found: found)


def test_pairs_refuse_a_pair_given_twice_and_share_labels_when_square():
    y = np.ones(3, complex)
    recs = [Record(k, 2, a, b, np.arange(3.0), y * k) for k, (a, b) in enumerate([("1:+X", "2:+X"),
                                                                                 ("2:+X", "2:+X")], start=1)]
    m = pairs(recs, lambda r: ((r.output, 1.0), (r.input, -1.0)), lambda *a: "", square=True)
    assert m.rows == m.cols == ["1:+X", "2:+X"] and m.present().tolist() == [[False, True], [False, True]]
    np.testing.assert_array_equal(m.take(3)[:, :, 1], -np.c_[y, 2 * y])
    with pytest.raises(ValueError, match="datasets 1 and 3: 1:\\+X / 2:\\+X"):
        pairs(recs + [Record(3, 2, "1:+X", "2:+X", np.arange(3.0), y)], lambda r: ((r.output, 1.0), (r.input, 1.0)),
              lambda first, r, a, b: f"datasets {first} and {r.k}: {a} / {b}")


@pytest.mark.parametrize("binary", [False, True])
def test_the_scan_reads_fbsfast_node_names_from_id_lines_2_to_5(tmp_path, binary):
    frf = _frf()  # node names that are not UFF node numbers: "hub", "arm"
    path = tmp_path / "named.uff"
    fio.write_uff(path, frf, binary=binary)
    s = fio.scan_uff(path)
    assert (s.outputs, s.inputs, s.quantity) == (frf.outputs, frf.inputs, "accelerance")
    assert fio.scan_uff(path, entity="drop").outputs == frf.outputs  # exact names ignore entity=
    headers = list(scan_records(path, str(path)))
    assert [h.k for h in headers] == [2, 3, 4, 5] and all(h.binary == binary for h in headers)
