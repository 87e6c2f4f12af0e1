"""The noisy ``fbsfast demo``: the table of conditioning steps is recomputed
here from the exact answer, independently of the demo's own code."""

from __future__ import annotations

import re

import numpy as np

from fbsfast import conditioning
from fbsfast.datasets import road_noise
from fbsfast.demo import TOLERANCE_DB, run


def errors(Y, exact):
    with np.errstate(divide="ignore"):
        e = np.abs(20 * np.log10(np.abs(Y)) - 20 * np.log10(np.abs(exact)))
    rel = max(np.linalg.norm(Y[k] - exact[k]) / np.linalg.norm(exact[k]) for k in range(Y.shape[0]))
    return e.max(), np.median(e), np.percentile(e, 95), rel


def test_noisy_table_recomputed_from_the_exact_answer(tmp_path, capsys):
    r = run("S", tmp_path, noise=0.01, plots=False, progress=False)
    ds = road_noise("S", seed=0, noise=0.01)                 # the same data, generated again
    exact = ds.exact.data
    # the raw step: coupled here by hand
    raw = ds.assembly().couple(ds.compared_outputs, ds.compared_inputs).data
    # the symmetrised step: the interface blocks (connection DoFs) of A and B made reciprocal per 64-line band
    subs = {}
    for sub, frf, side in (("A", ds.A, 1), ("B", ds.B, 3)):
        labels = [d for c in ds.connections for d in c[side]]
        oi = [frf.outputs.index(x) for x in labels]
        ii = [frf.inputs.index(x) for x in labels]
        d = frf.data.copy()
        ix = np.ix_(np.arange(d.shape[0]), oi, ii)
        d[ix] = conditioning.symmetrise(d[ix], bands=ds.freq.size // 64)
        subs[sub] = type(frf)(frf.freq, d, frf.outputs, frf.inputs, frf.quantity)
    sym = ds.assembly(subs["A"], subs["B"]).couple(ds.compared_outputs, ds.compared_inputs).data
    names = [s["step"] for s in r["steps"]]
    assert names[:3] == ["raw", "symmetrised", "+ PCA smoothing"] and names[3].startswith("+ truncation rtol=")
    expected = {"raw": errors(raw, exact), "symmetrised": errors(sym, exact)}
    for name in names[2:]:                                   # smoothed/truncated: their FRFs against the exact answer
        expected[name] = errors(r["coupled"][name].data, exact)
    assert np.allclose(r["coupled"]["raw"].data, raw) and np.allclose(r["coupled"]["symmetrised"].data, sym)
    md = (tmp_path / "report.md").read_text()
    for s in r["steps"]:
        mx, med, p95, rel = expected[s["step"]]
        assert np.isclose(s["max_db"], mx) and np.isclose(s["median_db"], med) and np.isclose(s["p95_db"], p95)
        assert np.isclose(s["max_rel"], rel)
        # the report's row shows these numbers
        assert f"| {s['step']} | {mx:.2f} | {med:.3f} | {p95:.3f} | {rel:.2e} |" in md
    # the verdict follows the stated tolerance
    final = expected[names[-1]][0]
    assert r["check"]["ok"] == (final <= TOLERANCE_DB)
    assert f"<= {TOLERANCE_DB:g} dB" in r["check"]["tolerance"] and r["check"]["tolerance"] in md
    if not r["check"]["ok"]:
        assert "Tolerance not met" in md and "**OK**" not in md and "Why:" in md and "What to do:" in md
    # the raw step differs from the exact answer by more than rounding: the noise is there
    assert expected["raw"][3] > 1e-3


def test_noiseless_demo_report_and_3d_view(tmp_path):
    r = run("S", tmp_path, plots=True, progress=False)
    assert r["check"]["ok"] and r["steps"][0]["max_rel"] < 1e-8
    assert "model_3d.html" in r["files"] and (tmp_path / "model_3d.html").stat().st_size > 1_000_000
    md = (tmp_path / "report.md").read_text()
    assert re.search(r"band 0\.\d+–500 Hz", md) and "[3-D view of the model](model_3d.html)" in md
