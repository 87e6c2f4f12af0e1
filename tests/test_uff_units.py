"""Units, quantities and discovery in UFF files fbsfast did not write (issue 31 D).

- the units a dataset 58 declares (records 8-10 labels and exponents, the
  unit system of dataset 164) are converted to SI where the conversion is
  exact, and said (a :class:`~fbsfast.io.UnitsWarning`); a unit fbsfast
  cannot read, or a label and a unit system that disagree, is refused
  naming it — a PSD in g²/Hz is never read as (m/s²)²/Hz;
- the quantity comes from record 9's specific data type and the units
  labels where they agree (``(1/N)*(m/s^2)`` with types 0/1 is an
  accelerance); where they disagree the error names the dataset, both and
  ``quantity=``, which overrides;
- :func:`fbsfast.io.scan` and ``fbsfast info`` list every function type a
  file holds (time responses, spectra, PSDs, coherence, FRFs) with its
  channels, lines and units; ``scan(quantity=)`` works; ``info`` reports
  every bad file and goes on.

The files are written with pyuff's writer (any field it takes) and by hand
as Testlab / Simcenter / Artemis write them: even abscissa, real single
precision, E13.5 values six to a line, entity names ``NONE`` or a test name.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import pyuff
from hypothesis import given, settings
from hypothesis import strategies as st

import fbsfast.io as fio
from fbsfast.app.cli import main
from fbsfast.io._uff58 import PYUFF_FUNCS, pyuff_bytes, set_func_type
from fbsfast.io._uff_units import UNITS, parse

G = 9.80665
IN, LBF = 0.0254, 4.4482216152605
X = np.arange(1, 9) * 12.5  # Hz


def _pyuff(path: Path, datasets) -> Path:
    """The datasets as pyuff's writer writes them (a function type it refuses, 12 spectrum: written as 0
    and patched in record 6)."""
    raw = b""
    for ds in datasets:
        func = ds.get("func_type")
        if ds["type"] == 58 and func not in PYUFF_FUNCS:
            raw += set_func_type(pyuff_bytes({**ds, "func_type": 0}, str(path) + ".part", "test"), func)
        else:
            raw += pyuff_bytes(ds, str(path) + ".part", "test")
    Path(str(path) + ".part").unlink()
    path.write_bytes(raw)
    return path


def _units164(code: int, length: float, force: float, text: str = "") -> dict:
    return pyuff.prepare_164(units_code=code, units_description=text or f"code {code}", temp_mode=1,
                             length=length, force=force, temp=1.0, temp_offset=273.15)


def _ds58(func: int, node: int, data, *, rsp_dir: int = 3, ref_node: int = 0, ref_dir: int = 0, x=X,
          ordinate=(12, 1, 0, "NONE"), denom=(0, 0, 0, "NONE"), abscissa=(18, "Hz"), **kw) -> dict:
    """A dataset 58 as pyuff's writer takes it: ``ordinate``/``denom`` = (type, length exp, force exp, units label)."""
    return pyuff.prepare_58(
        binary=0, func_type=func, rsp_node=node, rsp_dir=rsp_dir, ref_node=ref_node, ref_dir=ref_dir, data=data,
        x=x, abscissa_spacing=1, abscissa_spec_data_type=abscissa[0], abscissa_axis_units_lab=abscissa[1],
        ordinate_spec_data_type=ordinate[0], ordinate_len_unit_exp=ordinate[1],
        ordinate_force_unit_exp=ordinate[2], ordinate_axis_units_lab=ordinate[3],
        orddenom_spec_data_type=denom[0], orddenom_len_unit_exp=denom[1], orddenom_force_unit_exp=denom[2],
        orddenom_axis_units_lab=denom[3], **kw)


def _handwritten(func: int, rsp: tuple[str, int, int], ref: tuple[str, int, int], y, *, x0: float = X[0],
                 dx: float = X[1] - X[0], rec8=(18, 0, 0, "Frequency", "Hz"), rec9=(12, 1, 0, "Acceleration", "g"),
                 rec10=(0, 0, 0, "NONE", "NONE"), id1: str = "Testlab export") -> str:
    """A dataset 58 the way the measurement systems write it: even
    abscissa (record 7 holds the minimum and increment), real single
    (type 2) or complex single (5) ordinates, E13.5 six to a line."""
    y = np.asarray(y)
    cplx = np.iscomplexobj(y)
    head = [
        "    -1", "    58", id1, "NONE", "25-Dec-26 08:00:00", "NONE", "NONE",
        f"{func:5d}{1:10d}{1:5d}{0:10d} {rsp[0]:<10s}{rsp[1]:10d}{rsp[2]:4d} {ref[0]:<10s}{ref[1]:10d}{ref[2]:4d}",
        f"{5 if cplx else 2:10d}{y.size:10d}{1:10d}{x0:13.5E}{dx:13.5E}{0.0:13.5E}",
    ]
    for r in (rec8, rec9, rec10, (0, 0, 0, "NONE", "NONE")):
        head.append(f"{r[0]:10d}{r[1]:5d}{r[2]:5d}{0:5d} {r[3]:<20s} {r[4]:<20s}")
    vals = np.column_stack([y.real, y.imag]).ravel() if cplx else y.real
    body = ["".join(f"{v:13.5E}" for v in vals[i:i + 6]) for i in range(0, vals.size, 6)]
    return "\n".join(head + body + ["    -1"]) + "\n"


def _units_text(code: int, length: float, force: float, text: str) -> str:
    return (f"    -1\n   164\n{code:10d}{text:<20s}{1:10d}\n"
            + "".join(f"{v:25.16E}".replace("E", "D") for v in (length, force, 1.0)) + "\n"
            + f"{273.15:25.16E}".replace("E", "D") + "\n    -1\n")


def _convert(fn, *args, **kw):
    """Call a reader, returning its result and the UnitsWarning texts."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = fn(*args, **kw)
    return out, [str(m.message) for m in w if issubclass(m.category, fio.UnitsWarning)]


# ---------------------------------------------------------------------------
# D1: units
# ---------------------------------------------------------------------------


def test_unit_labels_parse_to_exact_si_factors():
    assert parse("g^2/Hz").factor == G**2 and parse("g²/Hz").dims == parse("(m/s^2)^2/Hz").dims
    assert parse("in/s/lbf").factor == IN / LBF and parse("mm/mN").factor == 1.0
    assert parse("(1/N)*(m/s^2)").dims == parse("m/s^2/N").dims == parse("g/N").dims
    assert parse("N m").dims == parse("Nm").dims and parse("µm").factor == 1e-6 and parse("HZ").factor == 1.0
    assert parse("NONE") is None and parse("") is None
    for bad in ("V", "EU", "m/s^", "2 m", "°C", "kPa^999", "(kPa^12)^12", "(" * 500 + "m" + ")" * 500):
        with pytest.raises(ValueError):
            parse(bad)


@pytest.mark.parametrize("style", ["pyuff", "testlab"])
def test_a_psd_in_g2_per_hz_is_converted_to_si_and_said(tmp_path, style):
    """The reproducer: a PSD in g²/Hz came back as (m/s²)²/Hz, 96.2 times too small."""
    psd = np.linspace(1e-4, 8e-4, X.size)
    path = tmp_path / f"psd_{style}.uff"
    if style == "pyuff":
        _pyuff(path, [_units164(1, 1.0, 1.0, "SI"),
                      _ds58(9, 7, psd, ref_node=7, ref_dir=3, ordinate=(12, 2, 0, "g^2/Hz"))])
    else:  # Testlab: the unit in the label only, exponents 0, SI unit system
        path.write_text(_units_text(1, 1.0, 1.0, "SI") + _handwritten(
            9, ("NONE", 7, 3), ("NONE", 7, 3), psd, rec9=(12, 0, 0, "PSD", "g^2/Hz")))
    op, said = _convert(fio.read_operating_uff, path)
    assert (op.kind, op.quantity, op.channels) == ("csd", "acceleration", ("7:+Z",))
    np.testing.assert_allclose(op.data[:, 0, 0].real, psd * G**2, rtol=1e-5)
    assert len(said) == 1 and "g^2/Hz → SI ×96.17038422" in said[0] and str(path) in said[0]


def test_mm_and_mN_unit_systems_convert_by_the_exponents(tmp_path):
    """Dataset 164 MM (length factor 1000, force 1000): a displacement
    spectrum (length exponent 1) is ÷1000; a receptance mm/mN is unchanged."""
    y = np.arange(1.0, 9.0) + 0.5j
    path = _pyuff(tmp_path / "mm.uff", [_units164(5, 1000.0, 1000.0, "MM"),
                                          _ds58(12, 3, y, ordinate=(8, 1, 0, "NONE"))])
    op, said = _convert(fio.read_operating_uff, path)
    np.testing.assert_allclose(op.data[:, 0, 0], y * 1e-3, rtol=1e-10)
    assert op.quantity == "displacement" and "MM units (dataset 1)" in said[0]
    # the label says the same as the unit system: converted once
    path = _pyuff(tmp_path / "mm_lab.uff", [_units164(5, 1000.0, 1000.0, "MM"),
                                              _ds58(12, 3, y, ordinate=(8, 1, 0, "mm"))])
    np.testing.assert_allclose(_convert(fio.read_operating_uff, path)[0].data[:, 0, 0], y * 1e-3, rtol=1e-10)
    frf_path = _pyuff(tmp_path / "rec.uff", [_units164(5, 1000.0, 1000.0, "MM"),
                                               _ds58(4, 3, y, ref_node=9, ref_dir=3, ordinate=(8, 1, 0, "mm"),
                                                     denom=(13, 0, 1, "mN"))])
    frf, said = _convert(fio.read_uff, frf_path)
    np.testing.assert_allclose(frf.data[:, 0, 0], y, rtol=1e-10)
    assert frf.quantity == "receptance" and said == []
    # an SI label under a mm unit system: which is it? refused, naming both
    clash = _pyuff(tmp_path / "clash.uff", [_units164(5, 1000.0, 1000.0, "MM"),
                                              _ds58(12, 3, y, ordinate=(8, 1, 0, "m"))])
    with pytest.raises(ValueError, match=r"dataset 2: the ordinate \(record 9\) units label 'm' .*dataset 1 \(164, "
                                         r"units MM.*disagree"):
        fio.read_operating_uff(clash)


def test_inch_and_pound_force_frfs_are_converted(tmp_path):
    y = np.linspace(1.0, 2.0, X.size) * (1 + 1j)
    path = tmp_path / "ips.uff"
    path.write_text(_handwritten(4, ("NONE", 1, 3), ("NONE", 2, 3), y, rec9=(11, 1, 0, "Velocity", "in/s"),
                                 rec10=(13, 0, 1, "Force", "lbf")))
    frf, said = _convert(fio.read_uff, path)
    np.testing.assert_allclose(frf.data[:, 0, 0], y * IN / LBF, rtol=1e-5)
    assert frf.quantity == "mobility" and "in/s / lbf → SI ×0.005710147" in said[0]


def test_a_unit_fbsfast_cannot_read_is_refused_naming_it(tmp_path):
    path = _pyuff(tmp_path / "volts.uff", [_ds58(12, 3, np.ones(X.size), ordinate=(12, 0, 0, "V"))])
    with pytest.raises(ValueError, match=re.escape(f"{path}: dataset 1: the ordinate (record 9) units label 'V' "
                                                   "is not a unit fbsfast reads")):
        fio.read_operating_uff(path)


def test_a_units_file_without_dataset_58_says_so(tmp_path):
    """The mm/mN units dataset is no reason to refuse a file that holds no data: say what it lacks."""
    nodes = pyuff.prepare_15(node_nums=[1, 2], def_cs=[0, 0], disp_cs=[0, 0], color=[1, 1],
                             x=[0.0, 1.0], y=[0.0, 0.0], z=[0.0, 0.0])
    path = _pyuff(tmp_path / "geometry.uff", [_units164(5, 1000.0, 1000.0, "MM"), nodes])
    for read in (fio.read_uff, fio.read_operating_uff, fio.scan):
        with pytest.raises(ValueError, match=re.escape(f"{path}: no dataset 58 in the file (it holds datasets "
                                                       "164 (units), 15 (nodes))")):
            read(path)


# ---------------------------------------------------------------------------
# D2: the quantity from what the file says
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("types", [(0, 1), (1, 0), (1, 1)])
def test_the_quantity_comes_from_the_units_label(tmp_path, types):
    """Simcenter/Artemis: record 9 and 10 say 0 or 1 (unknown, general); the
    label ``(1/N)*(m/s^2)`` says accelerance."""
    y = np.linspace(1.0, 2.0, X.size) + 1j
    path = tmp_path / "acc.uff"
    path.write_text(_handwritten(4, ("NONE", 1, 3), ("NONE", 2, -3), y,
                                 rec9=(types[0], 0, 0, "FRF", "(1/N)*(m/s^2)"),
                                 rec10=(types[1], 0, 0, "NONE", "NONE")))
    frf, said = _convert(fio.read_uff, path)
    assert (frf.quantity, frf.outputs, frf.inputs, said) == ("accelerance", ("1:+Z",), ("2:+Z",), [])
    np.testing.assert_allclose(frf.data[:, 0, 0], -y, rtol=1e-5)  # the reversed reference
    assert fio.scan(path).quantity == "accelerance"
    # g/N in the label: an accelerance in SI once converted
    path.write_text(_handwritten(4, ("NONE", 1, 3), ("NONE", 2, 3), y, rec9=(types[0], 0, 0, "FRF", "g/N"),
                                 rec10=(types[1], 0, 0, "NONE", "NONE")))
    np.testing.assert_allclose(_convert(fio.read_uff, path)[0].data[:, 0, 0], y * G, rtol=1e-5)


def test_a_spectrum_of_general_type_takes_its_quantity_from_the_label(tmp_path):
    y = np.linspace(1.0, 2.0, X.size)
    path = _pyuff(tmp_path / "spec.uff", [_ds58(12, 4, y, ordinate=(1, 0, 0, "g"))])
    op, said = _convert(fio.read_operating_uff, path)
    assert op.quantity == "acceleration" and said
    np.testing.assert_allclose(op.data[:, 0, 0].real, y * G, rtol=1e-10)
    silent = _pyuff(tmp_path / "silent.uff", [_ds58(12, 4, y, ordinate=(1, 0, 0, "NONE"))])
    with pytest.raises(ValueError, match=re.escape("(dataset 1: record 9's specific data type is 1 (general) and "
                                                   "its units label 'NONE' names no response): pass quantity=")):
        fio.read_operating_uff(silent)
    assert fio.read_operating_uff(silent, quantity="force").quantity == "force"


def test_a_type_and_a_label_that_disagree_ask_naming_the_channel(tmp_path):
    y = np.ones(X.size, complex)
    path = _pyuff(tmp_path / "clash.uff", [_ds58(4, 5, y, ref_node=6, ordinate=(11, 1, 0, "m/s^2"),
                                                 denom=(13, 0, 1, "N"))])
    with pytest.raises(ValueError, match=re.escape(f"{path}: dataset 1 (5:+Z / 6:S): record 9's specific data type "
                                                   "11 (velocity) says mobility but its units 'm/s^2 / N' say "
                                                   "accelerance: pass quantity=")):
        fio.read_uff(path)
    assert fio.read_uff(path, quantity="mobility").quantity == "mobility"
    spec = _pyuff(tmp_path / "clash_op.uff", [_ds58(12, 5, y, ordinate=(8, 1, 0, "Pa"))])
    with pytest.raises(ValueError, match=r"dataset 1 \(5:\+Z, spectrum\): .* says displacement but its units 'Pa' "
                                         r"say pressure: pass quantity="):
        fio.read_operating_uff(spec)
    assert fio.read_operating_uff(spec, quantity="pressure").quantity == "pressure"


# ---------------------------------------------------------------------------
# D3: what a file holds, for every function type
# ---------------------------------------------------------------------------


def _mixed(tmp_path: Path) -> Path:
    """A measurement file: time responses, an auto-spectrum and a PSD, a coherence and FRFs."""
    t = np.linspace(0.0, 0.07, 8)
    rng = np.random.default_rng(0)
    c = rng.standard_normal(X.size) + 1j * rng.standard_normal(X.size)
    return _pyuff(tmp_path / "run.uff", [
        _units164(1, 1.0, 1.0, "SI"),
        _ds58(1, 1, np.sin(t), x=t, ordinate=(12, 1, 0, "g"), abscissa=(17, "s"), load_case_id=1),
        _ds58(1, 2, np.cos(t), x=t, ordinate=(12, 1, 0, "g"), abscissa=(17, "s"), load_case_id=1),
        _ds58(2, 1, np.abs(c), ref_node=1, ref_dir=3, ordinate=(12, 2, 0, "g^2")),
        _ds58(9, 2, np.abs(c), ref_node=2, ref_dir=3, ordinate=(12, 2, 0, "g^2/Hz")),
        _ds58(6, 1, np.full(X.size, 0.9), ref_node=9, ref_dir=3, ordinate=(0, 0, 0, "NONE")),
        _ds58(4, 1, c, ref_node=9, ref_dir=3, ordinate=(12, 1, 0, "m/s^2"), denom=(13, 0, 1, "N")),
        _ds58(4, 2, c, ref_node=9, ref_dir=3, ordinate=(12, 1, 0, "m/s^2"), denom=(13, 0, 1, "N")),
    ])


def test_scan_lists_every_function_type_with_channels_lines_and_units(tmp_path):
    path = _mixed(tmp_path)
    s = fio.scan(path)
    assert (s.outputs, s.inputs, s.quantity, s.n_datasets) == (("1:+Z", "2:+Z"), ("9:+Z",), "accelerance", 2)
    got = {g.func: g for g in s.contents}
    assert list(got) == [1, 2, 9, 6, 4]
    time = got[1]
    assert (time.name, time.datasets, time.channels, time.references, time.n_points) == (
        "time response", 2, ("1:+Z", "2:+Z"), ("case1",), 8)
    assert (time.abscissa, time.units, time.quantity) == ("s", "g", "acceleration")
    assert (got[9].name, got[9].units, got[9].quantity, got[9].references) == ("PSD", "g^2/Hz", "acceleration",
                                                                                  ("2:+Z",))
    assert (got[6].name, got[6].quantity) == ("coherence", None)
    assert (got[4].units, got[4].quantity) == ("m/s^2 / N", "accelerance")
    assert s.datasets == {164: 1, 58: 7}
    text = s.summary()
    for needle in ("time response: 2 datasets", "PSD: 1 dataset", "g^2/Hz", "coherence", "FRF: 2 datasets",
                   "8 points, 0 – 0.07 s"):
        assert needle in text, needle


def test_scan_of_a_file_without_frfs_and_scan_quantity(tmp_path):
    y = np.linspace(1.0, 2.0, X.size)
    spectra = _pyuff(tmp_path / "spectra.uff", [_ds58(12, 4, y, ordinate=(12, 1, 0, "g"))])
    s = fio.scan(spectra)
    assert (s.outputs, s.n_datasets, s.quantity, [g.name for g in s.contents]) == ((), 0, None, ["spectrum"])
    assert "spectrum: 1 dataset" in s.summary() and "no FRF" in repr(s)
    # quantity= as the other readers take it: fills in what the file does not say, must agree with what it says
    silent = _pyuff(tmp_path / "silent.uff", [_ds58(4, 4, y + 0j, ordinate=(0, 0, 0, "NONE"))])
    assert fio.scan(silent).quantity is None and fio.scan(silent, quantity="mobility").quantity == "mobility"
    path = _mixed(tmp_path)
    assert fio.scan(path, quantity="accelerance").quantity == "accelerance"
    with pytest.raises(ValueError, match=re.escape("quantity='receptance' was given but the file holds "
                                                   "accelerance")):
        fio.scan(path, quantity="receptance")
    with pytest.raises(ValueError, match="quantity must be one of"):
        fio.scan(path, quantity="speed")


def test_info_lists_every_file_and_goes_on_past_a_bad_one(tmp_path, capsys):
    good = _mixed(tmp_path)
    bad = tmp_path / "bad.uff"
    bad.write_text("    -1\n    58\nnot a dataset\n")
    assert main(["info", str(bad), str(good), str(tmp_path / "missing.uff")]) == 2
    out, err = capsys.readouterr()
    assert "time response: 2 datasets" in out and "PSD: 1 dataset" in out and str(good) in out
    assert f"fbsfast info: error: {bad}:" in err and f"fbsfast info: error: {tmp_path / 'missing.uff'}:" in err
    assert "2 of 3 files could not be read" in err
    assert main(["info", str(good)]) == 0


def test_a_psd_of_two_entity_names_says_entity_drop_fixes_it(tmp_path):
    """Artemis/MPSTD write the test name as the response entity and the reference's own."""
    psd = np.linspace(1.0, 2.0, X.size)
    path = tmp_path / "psd.uff"
    path.write_text(_handwritten(9, ("RUN1", 7, 3), ("REF", 7, 3), psd, rec9=(12, 2, 0, "PSD", "(m/s^2)^2/Hz")))
    with pytest.raises(ValueError, match=re.escape("its response is RUN1:7:+Z and its reference another, REF:7:+Z; "
                                                   "they name the same node and direction under different entity "
                                                   "names: entity='drop' reads them as one DoF, 7:+Z")):
        fio.read_operating_uff(path)
    op = fio.read_operating_uff(path, entity="drop")
    assert op.channels == ("7:+Z",) and op.quantity == "acceleration"


def test_binary_58b_and_unicode_labels(tmp_path):
    """58b (pyuff's binary writer) declares its units the same way; a UTF-8 '²' is read in both
    paths, a Windows-1252 one is refused with the reason."""
    psd = np.linspace(1e-4, 8e-4, X.size)
    ds = _ds58(9, 7, psd, ref_node=7, ref_dir=3, ordinate=(12, 2, 0, "g²/Hz"))
    path = _pyuff(tmp_path / "psd_b.uff", [{**ds, "binary": 1}])
    op, said = _convert(fio.read_operating_uff, path)
    np.testing.assert_allclose(op.data[:, 0, 0].real, psd * G**2, rtol=1e-12)
    assert said and fio.scan(path).contents[0].units == "g²/Hz"
    y = np.linspace(1.0, 2.0, X.size) + 1j
    frf_path = _pyuff(tmp_path / "acc.uff", [_ds58(4, 1, y, ref_node=2, ref_dir=3, ordinate=(1, 0, 0, "(1/N)*(m/s²)"),
                                                   denom=(1, 0, 0, "NONE"))])
    assert fio.read_uff(frf_path).quantity == fio.scan(frf_path).quantity == "accelerance"
    cp1252 = tmp_path / "cp1252.uff"
    cp1252.write_bytes(frf_path.read_bytes().replace("²".encode(), b"\xb2"))
    with pytest.raises(ValueError, match=re.escape("is not a unit fbsfast reads (a character that is not UTF-8 "
                                                   "text, e.g. a Windows-1252 '²': write ^2)")):
        fio.read_uff(cp1252)
    # the scan still lists the file, saying why a reader would refuse it
    assert "not readable" in fio.scan(cp1252).contents[0].note


def test_a_kHz_abscissa_reads_in_hz_in_both_paths(tmp_path):
    y = np.linspace(1.0, 2.0, X.size) + 0j
    path = _pyuff(tmp_path / "khz.uff", [_ds58(4, 1, y, ref_node=2, x=X / 1000, abscissa=(18, "kHz"),
                                               ordinate=(12, 1, 0, "m/s^2"), denom=(13, 0, 1, "N"))])
    frf, said = _convert(fio.read_uff, path)
    np.testing.assert_allclose(frf.freq, X, rtol=1e-12)
    np.testing.assert_allclose(fio.scan(path).freq, X, rtol=1e-12)
    assert "abscissa ×1000" in said[0]


def test_an_excitation_given_twice_is_refused(tmp_path):
    """``g/lbf`` over ``lbf`` would divide by the force twice: ask, never guess."""
    path = _pyuff(tmp_path / "twice.uff", [_ds58(4, 1, np.ones(X.size, complex), ref_node=2,
                                                 ordinate=(12, 1, -1, "g/lbf"), denom=(13, 0, 1, "lbf"))])
    with pytest.raises(ValueError, match=re.escape("the ordinate units label 'g/lbf' already holds the excitation "
                                                   "and record 10 gives it again ('lbf')")):
        fio.read_uff(path)


# ---------------------------------------------------------------------------
# the class of bug: any label either parses to the product of its units' factors, or is refused cleanly
# ---------------------------------------------------------------------------

_SYMBOLS = sorted(UNITS)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(_SYMBOLS), st.integers(-3, 3).filter(bool), st.booleans()),
                min_size=1, max_size=4))
def test_any_product_of_units_parses_to_the_product_of_its_factors(terms):
    text, factor, dims = "", 1.0, np.zeros(4, dtype=int)
    for i, (sym, n, divide) in enumerate(terms):
        op = "" if i == 0 else ("/" if divide else "*")
        text += f"{op}({sym})^{n}" if n != 1 else f"{op}{sym}"
        sign = -1 if divide and i else 1
        factor *= UNITS[sym][0] ** (sign * n)
        dims += sign * n * np.array(UNITS[sym][1])
    u = parse(text)
    assert u is not None and math.isclose(u.factor, factor, rel_tol=1e-12) and u.dims == tuple(dims), text


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.text(max_size=20))
def test_any_label_parses_or_is_refused_with_a_value_error(text):
    try:
        u = parse(text)
    except ValueError:
        return
    assert u is None or (math.isfinite(u.factor) and u.factor > 0)
