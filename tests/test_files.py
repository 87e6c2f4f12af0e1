"""Files a new user brings (issue 18): the documented HDF5/npz layouts written
with h5py/numpy alone (the code of docs/files.md is run), partial FRFs,
UFF entity names, 58b, frequency snapping and the scan, Assembly with arrays
and its line tolerance, reversed labels, SDynPy and pyFBS layouts."""

import os
import re
import warnings
from pathlib import Path

import h5py
import numpy as np
import peers
import pytest
import pyuff

import fbsfast.io as fio
from fbsfast import FRF, Assembly

DOCS = Path(__file__).resolve().parent.parent / "docs" / "files.md"


def doc_blocks():
    return re.findall(r"```python\n(.*?)```", DOCS.read_text(encoding="utf-8"), flags=re.S)


def doc_block(marker):
    found = [b for b in doc_blocks() if marker in b]
    assert len(found) == 1, f"docs/files.md must hold exactly one python block with {marker!r}"
    return found[0]


def run_in(tmp_path, code, env=None):
    ns = dict(env or {})
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(code, str(DOCS), "exec"), ns)
    finally:
        os.chdir(cwd)
    return ns


def pyuff_write(path, datasets):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ResourceWarning)
        pyuff.UFF(str(path)).write_sets(list(datasets), mode="add")


def foreign_58(rsp_node, rsp_dir, ref_node, ref_dir, data, x, spacing=1, **kw):
    return pyuff.prepare_58(binary=kw.pop("binary", 0), func_type=4, rsp_node=rsp_node, rsp_dir=rsp_dir,
                            ref_node=ref_node, ref_dir=ref_dir, data=data, x=x, abscissa_spacing=spacing,
                            abscissa_spec_data_type=18, ordinate_spec_data_type=8, orddenom_spec_data_type=13,
                            **kw)


def random_frf(n_lines=40, labels=("1:+X", "2:+X", "3:+X"), seed=0, freq=None):
    rng = np.random.default_rng(seed)
    n = len(labels)
    f = np.arange(1, n_lines + 1) * 2.0 if freq is None else freq
    Y = rng.standard_normal((f.size, n, n)) + 1j * rng.standard_normal((f.size, n, n))
    Y = Y + np.swapaxes(Y, 1, 2) + 4 * np.eye(n)
    return FRF(f, Y, list(labels), list(labels))


# ---------------------------------------------------------------------------
# the documented layouts, written as the page says
# ---------------------------------------------------------------------------


def test_docs_h5py_example_is_read(tmp_path):
    code = doc_block('h5py.File("measured.h5"')
    assert "fbsfast" not in code.split("import fbsfast.io")[0], "the file must be written with h5py alone"
    ns = run_in(tmp_path, code)
    Y = ns["Y"]
    assert isinstance(Y, FRF)
    assert Y.outputs == ("1:+X", "2:+X") and Y.inputs == ("1:+X", "2:+X")
    assert Y.quantity == "receptance"
    np.testing.assert_array_equal(Y.freq, ns["freq"])
    np.testing.assert_array_equal(Y.data[:, :, 0], ns["frf"][:, :, 0])
    np.testing.assert_array_equal(Y.data[:, :, 1], -ns["frf"][:, :, 1])  # "2:-X": negated into +X
    # the lazy reader agrees, in blocks too
    with fio.open_hdf5(tmp_path / "measured.h5") as lazy:
        assert lazy.format == "minimal"
        np.testing.assert_array_equal(lazy.read_block(slice(3, 9), ["2:+X"], ["2:-X", "1:+X"]).data,
                                      Y.sel(["2:+X"], ["2:+X", "1:+X"]).data[3:9])
    assert fio.scan(tmp_path / "measured.h5").outputs == Y.outputs


def test_docs_npz_example_is_read(tmp_path):
    ns = run_in(tmp_path, doc_block('np.savez("measured.npz"'))
    Y = fio.read(tmp_path / "measured.npz")
    assert Y.quantity == "accelerance" and Y.outputs == ("7:+Z",)
    np.testing.assert_array_equal(Y.freq, ns["freq"])


def test_docs_assembly_blocks_run():
    ns = run_in(Path.cwd(), doc_block("freq_rtol=1e-4"))
    assert ns["asm"].freq_rtol == 1e-4
    freq = np.arange(1, 11) * 1.0
    Y = np.ones((10, 2, 1), dtype=complex)
    ns = run_in(Path.cwd(), doc_block('asm.add("A", Y'), {"asm": Assembly(), "Y": Y, "freq": freq})
    assert ns["asm"].substructure("A").outputs == ("1:+X", "2:+X")


def test_hdf5_minimal_layouts_and_their_errors(tmp_path):
    freq = np.array([1.0, 2.0, 3.0])
    Y = np.arange(12.0).reshape(3, 2, 2)  # real numbers are read as complex
    grp_file = tmp_path / "group.h5"
    with h5py.File(grp_file, "w") as f:  # /frf without 'format': schema version 1 minimal
        g = f.create_group("frf")
        g["freq"], g["data"] = freq, Y
        g["outputs"] = np.array([b"1:+X", b"2:+Y"])
        g["inputs"] = ["1:+X", "3:+Z"]
        g.attrs["quantity"] = "mobility"
    frf = fio.read(grp_file)
    assert frf.quantity == "mobility" and frf.data.dtype == np.complex128
    np.testing.assert_array_equal(frf.data, Y)

    no_q = tmp_path / "noq.h5"
    with h5py.File(no_q, "w") as f:
        f["freq"], f["frf"], f["outputs"], f["inputs"] = freq, Y, ["1:+X", "2:+Y"], ["1:+X", "3:+Z"]
    with pytest.raises(ValueError, match=r"noq\.h5.*does not record the quantity.*quantity="):
        fio.read(no_q)
    assert fio.read(no_q, quantity="accelerance").quantity == "accelerance"
    with pytest.raises(ValueError, match="quantity='receptance' was given but the file holds 'mobility'"):
        fio.read(grp_file, quantity="receptance")

    for name in ("freq", "outputs", "inputs"):
        bad = tmp_path / f"no_{name}.h5"
        with h5py.File(bad, "w") as f:
            for k, v in (("freq", freq), ("frf", Y), ("outputs", ["1:+X", "2:+Y"]), ("inputs", ["1:+X", "3:+Z"])):
                if k != name:
                    f[k] = v
            f.attrs["quantity"] = "receptance"
        with pytest.raises(ValueError, match=rf"missing dataset\(s\) /{name} "):
            fio.read(bad)
    sd = tmp_path / "sdynpy_order.h5"
    with h5py.File(sd, "w") as f:
        f["freq"], f["frf"] = freq, np.moveaxis(Y, 0, -1)
        f["outputs"], f["inputs"] = ["1:+X", "2:+Y"], ["1:+X", "3:+Z"]
        f.attrs["quantity"] = "receptance"
    with pytest.raises(ValueError, match=r"/frf has shape \(2, 2, 3\).*SDynPy"):
        fio.read(sd)
    with pytest.raises(ValueError, match=r"no group /frf .*root holds x"):
        with h5py.File(tmp_path / "x.h5", "w") as f:
            f["x"] = 1
        fio.read(tmp_path / "x.h5")


def test_npz_minimal_layout(tmp_path):
    p = tmp_path / "m.npz"
    np.savez(p, freq=[1.0, 2.0], frf=np.ones((2, 1, 2)), outputs=np.array([b"1:-X"]), inputs=["1:+X", "2:S"])
    with pytest.raises(ValueError, match="does not record the quantity"):
        fio.read(p)
    frf = fio.read(p, quantity="receptance")
    assert frf.outputs == ("1:+X",)
    np.testing.assert_array_equal(frf.data, -np.ones((2, 1, 2)))
    bad = tmp_path / "bad.npz"
    np.savez(bad, freq=[1.0], outputs=["1:+X"], inputs=["1:+X"])
    with pytest.raises(ValueError, match=r"lacks 'data \(or frf\)'"):
        fio.read(bad, quantity="receptance")


# ---------------------------------------------------------------------------
# partial FRFs
# ---------------------------------------------------------------------------


def partial_frf():
    full = random_frf()
    present = np.ones((3, 3), dtype=bool)
    present[1, 0] = False  # output 2:+X per input 1:+X not measured
    return full, FRF(full.freq, full.data, full.outputs, full.inputs, present=present)


@pytest.mark.parametrize("suffix", [".h5", ".npz", ".uff"])
def test_partial_frf_round_trips(tmp_path, suffix):
    _, part = partial_frf()
    assert part.missing() == [("2:+X", "1:+X")] and part.data[:, 1, 0].tolist() == [0] * part.n_lines
    path = tmp_path / f"p{suffix}"
    fio.write(path, part, **({"binary": True} if suffix == ".uff" else {}))
    back = fio.read(path)
    np.testing.assert_array_equal(back.present, part.present)
    np.testing.assert_array_equal(back.data, part.data)
    assert fio.scan(path).n_datasets == 8 and not fio.scan(path).complete


def test_incomplete_uff_couples_where_the_missing_entry_is_not_needed(tmp_path):
    full, part = partial_frf()
    path = tmp_path / "holes.uff"
    fio.write_uff(path, part)
    read = fio.read(path)
    assert read.is_partial and read.missing() == [("2:+X", "1:+X")]
    B = random_frf(seed=1)

    def assembly(a):
        return Assembly().add("A", a).add("B", B).connect("A", ["3:+X"], "B", ["3:+X"])

    # needs A[{1,3}, {2,3}] only
    np.testing.assert_allclose(assembly(read).couple(["A/1:+X"], ["A/2:+X", "B/1:+X"]).data,
                               assembly(full.sel(read.outputs, read.inputs)).couple(
                                   ["A/1:+X"], ["A/2:+X", "B/1:+X"]).data, rtol=1e-9)
    with pytest.raises(ValueError, match=r"substructure 'A': the FRF from input 1:\+X to output 2:\+X was not "
                                         r"measured"):
        assembly(read).couple(["A/2:+X"], ["A/1:+X"])
    # an interface that needs it is refused at once
    asm = Assembly().add("A", read).add("B", B).connect("A", ["1:+X", "2:+X"], "B", ["1:+X", "2:+X"])
    with pytest.raises(ValueError, match=r"input 1:\+X to output 2:\+X"):
        asm.couple(["B/3:+X"], ["B/3:+X"])
    with pytest.raises(ValueError, match="was not measured"):
        read.values()
    with pytest.raises(ValueError, match=r"incomplete FRF matrix: no dataset for output 2:\+X / input 1:\+X "
                                         r"\(8 of the 9 pairs"):
        fio.read_uff(path, missing="error")


# ---------------------------------------------------------------------------
# UFF: entity names, binary, frequency snapping, scan
# ---------------------------------------------------------------------------


def test_uff_entity_names_keep_and_drop(tmp_path):
    x = np.arange(1.0, 6.0)
    y = np.ones(5, dtype=complex)
    path = tmp_path / "ent.uff"
    pyuff_write(path, [foreign_58(1, 1, 1, 1, y, x, rsp_ent_name="chain", ref_ent_name="NONE"),
                       foreign_58(2, 1, 1, 1, y, x, rsp_ent_name="chain", ref_ent_name="NONE")])
    keep = fio.read(path)
    assert keep.outputs == ("chain:1:+X", "chain:2:+X") and keep.inputs == ("1:+X",)
    assert fio.read(path, entity="keep").outputs == keep.outputs  # the default
    drop = fio.read(path, entity="drop")
    assert drop.outputs == ("1:+X", "2:+X") and drop.inputs == ("1:+X",)
    assert fio.scan(path, entity="drop").outputs == drop.outputs
    assert fio.scan(path).outputs == keep.outputs
    two = tmp_path / "two.uff"
    pyuff_write(two, [foreign_58(1, 1, 1, 1, y, x, rsp_ent_name="left"),
                      foreign_58(1, 1, 1, 1, y, x, rsp_ent_name="right")])
    assert fio.read(two).outputs == ("left:1:+X", "right:1:+X")
    with pytest.raises(ValueError, match="appears twice.*entity='drop'"):
        fio.read(two, entity="drop")
    with pytest.raises(ValueError, match="entity must be one of 'keep', 'drop'"):
        fio.read(two, entity="prefix")


def test_uff_ascii_axis_snaps_to_its_grid_and_binary_is_exact(tmp_path):
    freq = 0.390625 * np.arange(1, 2049)  # 6 significant digits in the step, 9-10 in the values
    frf = random_frf(freq=freq, labels=("1:+X",))
    ascii_, binary = tmp_path / "a.uff", tmp_path / "b.uff"
    fio.write_uff(ascii_, frf)
    fio.write_uff(binary, frf, binary=True)
    raw = fio.read_uff(ascii_, snap_freq=False).freq
    assert np.abs(raw - freq).max() > 1e-4  # what E13.5 keeps
    assert np.abs(raw - freq).max() <= 5e-6 * freq.max()
    np.testing.assert_array_equal(fio.read(ascii_).freq, freq)
    np.testing.assert_array_equal(fio.read(binary).freq, freq)
    np.testing.assert_array_equal(fio.read(binary).data, frf.data)
    np.testing.assert_array_equal(fio.scan(ascii_).freq, freq)
    # an axis the rounding cannot explain is left alone
    wobbly = freq.copy()
    wobbly[7] += 0.01
    np.testing.assert_array_equal(fio.snap_to_grid(wobbly), wobbly)


def test_uff_even_abscissa_from_pyuff_is_snapped(tmp_path):
    x = 100.0 + np.arange(400) * (1 / 3)  # record 7 keeps min and increment to 6 digits
    path = tmp_path / "even.uff"
    pyuff_write(path, [foreign_58(1, 1, 1, 1, np.ones(400, complex), x)])
    f = fio.read(path).freq
    assert np.allclose(np.diff(f), np.diff(f)[0], rtol=1e-12, atol=0)  # uniform again
    assert np.abs(f - x).max() <= 5e-6 * x.max()


def test_scan_matches_read_and_skips_the_data(tmp_path):
    frf = random_frf(n_lines=300, labels=("1:+X", "2:+Y", "3:+Z", "4:S"))
    for binary in (False, True):
        path = tmp_path / f"s{int(binary)}.uff"
        fio.write_uff(path, frf.sel(["1:+X", "2:+Y", "3:+Z", "4:S"], ["1:+X", "2:+Y"]), binary=binary)
        s = fio.scan(path)
        r = fio.read(path)
        assert (s.outputs, s.inputs, s.quantity, s.n_datasets) == (r.outputs, r.inputs, r.quantity, 8)
        np.testing.assert_array_equal(s.freq, r.freq)
        assert s.complete and s.n_lines == 300
    # the scan never parses the data records: garbage in the last dataset's ordinates
    # breaks a read, not a scan
    path = tmp_path / "s0.uff"
    lines = path.read_text().splitlines(keepends=True)
    starts = [i for i in range(len(lines) - 1) if lines[i].strip() == "-1" and lines[i + 1].strip() == "58"]
    first_data = starts[-1] + 2 + 11
    end = next(i for i in range(first_data, len(lines)) if lines[i].strip() == "-1")
    for i in range(first_data, end):
        lines[i] = "".join("x" if c.isdigit() else c for c in lines[i])
    bad = tmp_path / "garbage.uff"
    bad.write_text("".join(lines))
    scanned = fio.scan(bad)
    assert (scanned.outputs, scanned.inputs, scanned.n_datasets) == (r.outputs, r.inputs, 8)
    with pytest.raises(ValueError):
        fio.read(bad)


# ---------------------------------------------------------------------------
# Assembly: arrays, line tolerance, reversed labels
# ---------------------------------------------------------------------------


def test_assembly_add_array_couples_as_an_frf():
    A, B = random_frf(seed=2), random_frf(seed=3)
    by_frf = Assembly().add("A", A).add("B", B).connect("A", "3:+X", "B", "1:+X")
    by_array = (Assembly().add("A", A.data.copy(), outputs=list(A.outputs), inputs=list(A.inputs), freq=A.freq)
                .add("B", B.data, outputs=B.outputs, inputs=B.inputs, freq=B.freq, quantity="receptance")
                .connect("A", "3:+X", "B", "1:+X"))
    np.testing.assert_array_equal(by_array.couple(["A/1:+X", "B/3:+X"], ["A/2:+X"]).data,
                                  by_frf.couple(["A/1:+X", "B/3:+X"], ["A/2:+X"]).data)
    asm = Assembly()
    with pytest.raises(ValueError, match=r"substructure 'A': a plain array needs freq="):
        asm.add("A", A.data, outputs=A.outputs, inputs=A.inputs)
    with pytest.raises(ValueError, match=r"data has shape \(40, 3, 3\), expected \(lines, outputs, inputs\) = "
                                         r"\(40, 2, 3\)"):
        asm.add("A", A.data, outputs=A.outputs[:2], inputs=A.inputs, freq=A.freq)
    with pytest.raises(ValueError, match=r"expected .* = \(39, 3, 3\)"):
        asm.add("A", A.data, outputs=A.outputs, inputs=A.inputs, freq=A.freq[:-1])
    with pytest.raises(ValueError, match="outputs must be a sequence of labels, not one string"):
        asm.add("A", A.data[:, :1, :], outputs="1:+X", inputs=A.inputs, freq=A.freq)
    with pytest.raises(ValueError, match="freq given with an FRF"):
        asm.add("A", A, freq=A.freq)
    with pytest.raises(ValueError, match="quantity must be one of"):
        asm.add("A", A.data, outputs=A.outputs, inputs=A.inputs, freq=A.freq, quantity="stiffness")
    assert asm.substructures == []


def test_assembly_line_tolerance_accepts_and_refuses():
    A = random_frf(seed=4)
    for rel, rtol, ok in ((5e-6, None, True), (5e-5, None, False), (5e-5, 1e-4, True), (1e-9, 0.0, False)):
        B = random_frf(seed=5, freq=A.freq * (1 + rel))
        asm = Assembly() if rtol is None else Assembly(freq_rtol=rtol)
        asm.add("A", A)
        if ok:
            asm.add("B", B)
            assert asm.substructures == ["A", "B"]
        else:
            with pytest.raises(ValueError, match=r"frequency lines differ .*the tolerance is"):
                asm.add("B", B)
    for bad in (-1e-5, 0.5, float("nan"), "1e-5", True):
        with pytest.raises(ValueError, match="freq_rtol must be"):
            Assembly(freq_rtol=bad)


def test_reversed_labels_name_the_dof_and_values_gives_the_sign():
    A = random_frf(seed=6)
    sel = A.sel(["1:-X"], ["2:+X"])
    assert sel.outputs == ("1:+X",)
    np.testing.assert_array_equal(sel.data, A.data[:, :1, 1:2])  # the +X response, labelled +X
    np.testing.assert_array_equal(A.values(["1:-X"], ["2:+X"]), -A.data[:, :1, 1:2])
    np.testing.assert_array_equal(A.values(["1:-X"], ["2:-X"]), A.data[:, :1, 1:2])
    B = random_frf(seed=7)
    asm = Assembly().add("A", A).add("B", B).connect("A", "3:+X", "B", "1:+X")
    plus = asm.couple(["A/1:+X"], ["B/2:+X"])
    minus = asm.couple(["A/1:-X"], ["B/2:+X"])
    assert minus.outputs == ("A/1:+X",)
    np.testing.assert_array_equal(minus.data, plus.data)
    np.testing.assert_array_equal(minus.values(["A/1:-X"], ["B/2:+X"]), -plus.data)


# ---------------------------------------------------------------------------
# the peers
# ---------------------------------------------------------------------------


def sdynpy():
    return peers.require("sdynpy", "SDynPy is installed by scripts/test.sh, not by the test extra")


def test_sdynpy_objects_and_archives(tmp_path):
    sdpy = sdynpy()
    frf = FRF(np.arange(1, 9) * 1.5, np.arange(48).reshape(8, 3, 2) + 0.5j, ["1:+X", "2:-Y", "3:S"],
              ["1:+X", "4:+RZ"], "mobility")
    tfa = fio.to_sdynpy(frf)
    assert isinstance(tfa, sdpy.TransferFunctionArray) and tfa.shape == (3, 2)
    assert [str(c) for c in tfa.response_coordinate[:, 0]] == ["1X+", "2Y+", "3"]
    back = fio.from_sdynpy(tfa, "mobility")
    assert (back.outputs, back.inputs) == (frf.outputs, frf.inputs)
    np.testing.assert_array_equal(back.data, frf.data)
    # SDynPy's own array with a reversed coordinate and a missing pair
    coord = np.stack([sdpy.coordinate_array([5, 6, 5], [-1, 1, 1]), sdpy.coordinate_array([7, 7, 8], [3, 3, 3])],
                     axis=-1)
    own = sdpy.data_array(sdpy.data.FunctionTypes.FREQUENCY_RESPONSE_FUNCTION, np.arange(4.0),
                          np.ones((3, 4), complex), coord)
    part = fio.from_sdynpy(own, "receptance")
    assert part.outputs == ("5:+X", "6:+X") and part.inputs == ("7:+Z", "8:+Z")
    np.testing.assert_array_equal(part.present, [[True, True], [True, False]])
    np.testing.assert_array_equal(part.data[:, 0, 0], -1)
    # .save() read by fbsfast; fbsfast's archive read by TransferFunctionArray.load
    saved = tmp_path / "sdynpy.npz"
    tfa.save(str(saved))
    with pytest.raises(ValueError, match="does not record the quantity"):
        fio.read(saved)
    np.testing.assert_array_equal(fio.read(saved, quantity="mobility").data, frf.data)
    mine = tmp_path / "mine.npz"
    fio.write_sdynpy_npz(mine, frf)
    loaded = sdpy.TransferFunctionArray.load(str(mine))
    np.testing.assert_array_equal(loaded.ordinate, tfa.ordinate)
    np.testing.assert_array_equal(loaded.abscissa, tfa.abscissa)
    assert [str(c) for c in loaded.coordinate.flatten()] == [str(c) for c in tfa.coordinate.flatten()]
    with pytest.raises(ValueError, match="SDynPy nodes are non-negative integers"):
        fio.to_sdynpy(FRF([1.0, 2.0], np.ones((2, 1, 1)), ["hub:+X"], ["1:+X"]))


def test_pyfbs_tables_both_ways():
    pd = pytest.importorskip("pandas")
    pyfbs = peers.require("pyfbs", "pyFBS is installed by scripts/test.sh (pip install pyFBS --no-deps)")
    sensors = pd.DataFrame({"Name": ["S1", "S2"], "Description": ["a", "b"], "Quantity": [None, None],
                            "Grouping": [1, 2], "Position_1": [0.0, 1.0], "Position_2": [0.0, 0.0],
                            "Position_3": [0.0, 0.0], "Orientation_1": [0.0, 0.0], "Orientation_2": [0.0, 0.0],
                            "Orientation_3": [0.0, 180.0]})
    channels = pyfbs.utility.generate_channels_from_sensors(sensors)  # pyFBS's own channel table
    impacts = pd.DataFrame({"Name": ["I1"], "Description": ["hammer"], "Quantity": ["Force"], "Grouping": [1],
                            "Position_1": [0.0], "Position_2": [0.0], "Position_3": [0.0],
                            "Direction_1": [0.0], "Direction_2": [0.0], "Direction_3": [-1.0]})
    freq = np.arange(1, 11) * 10.0
    Y = np.arange(60).reshape(10, 6, 1) * (1 + 1j)
    frf = fio.from_pyfbs(freq, Y, channels, impacts, quantity="accelerance")
    # S2 is turned 180° about z: its x and y channels point along -X and -Y
    assert frf.outputs == ("S1x:+X", "S1y:+Y", "S1z:+Z", "S2x:+X", "S2y:+Y", "S2z:+Z")
    assert frf.inputs == ("I1:+Z",)
    np.testing.assert_allclose(frf.data[:, :, 0], Y[:, :, 0] * [1, 1, 1, -1, -1, 1] * -1)
    f2, Y2, chn, imp = fio.to_pyfbs(frf, positions={"S2x": (1.0, 0.0, 0.0)})
    assert list(chn.columns) == ["Name", "Description", "Quantity", "Grouping", "Position_1", "Position_2",
                                 "Position_3", "Direction_1", "Direction_2", "Direction_3"]
    assert chn["Quantity"].tolist() == ["Acceleration"] * 6 and imp["Quantity"].tolist() == ["Force"]
    assert chn.loc[3, "Position_1"] == 1.0
    again = fio.from_pyfbs(f2, Y2, chn, imp, quantity="accelerance")
    assert (again.outputs, again.inputs) == (frf.outputs, frf.inputs)
    np.testing.assert_array_equal(again.data, frf.data)
    with pytest.raises(ValueError, match=r"Y has shape \(10, 6, 1\), expected .* \(10, 5, 1\)"):
        fio.from_pyfbs(freq, Y, channels.iloc[:5], impacts, quantity="accelerance")
