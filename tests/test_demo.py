"""The noisy ``fbsfast demo``: the table of conditioning steps is recomputed
here from the exact answer, independently of the demo's own code."""

from __future__ import annotations

import re

import numpy as np

from fbsfast.coupling import conditioning
from fbsfast.datasets import road_noise
from fbsfast.app.demo import (DEFAULT_CHAIN, FLOOR_STEP, SMOOTHED_STEP, TOLERANCE_DB, interface_unit, level_error_db,
                              run)


def errors(Y, exact, freq, tol=TOLERANCE_DB):
    """The level error, written out here: |Y − exact| over the exact FRF's RMS
    level in the third octave around each line, as 20 log10(1 + ratio)."""
    level = np.empty(exact.shape)
    for k, fk in enumerate(freq):
        band = (freq >= fk / 2 ** (1 / 6)) & (freq <= fk * 2 ** (1 / 6))
        level[k] = np.sqrt(np.mean(np.abs(exact[band]) ** 2, axis=0))
    e = 20 * np.log10(1 + np.abs(Y - exact) / level)
    within = np.mean([e[k].max() <= tol for k in range(Y.shape[0])])
    rel = max(np.linalg.norm(Y[k] - exact[k]) / np.linalg.norm(exact[k]) for k in range(Y.shape[0]))
    return e.max(), np.percentile(e, 95), np.median(e), within, rel


def test_noisy_table_recomputed_from_the_exact_answer(tmp_path):
    r = run("S", tmp_path, noise=0.01, plots=False, progress=False)
    ds = road_noise("S", seed=0, noise=0.01)                 # the same data, generated again
    ds0 = road_noise("S", seed=0, noise=0.0)                 # and without noise
    exact, f = ds.exact.data, ds.freq
    assert np.allclose(ds0.exact.data, exact)                # the exact answer is the noiseless model's
    raw = ds.assembly().couple(ds.compared_outputs, ds.compared_inputs).data
    # the interface blocks (connection DoFs) of A and B: symmetrised per 64-line band, or exact (the noise floor)
    sym_subs, floor_subs = {}, {}
    for sub, frf, frf0, side in (("A", ds.A, ds0.A, 1), ("B", ds.B, ds0.B, 3)):
        labels = [d for c in ds.connections for d in c[side]]
        oi = [frf.outputs.index(x) for x in labels]
        ii = [frf.inputs.index(x) for x in labels]
        ix = np.ix_(np.arange(f.size), oi, ii)
        d = frf.data.copy()
        d[ix] = conditioning.symmetrise(d[ix], bands=f.size // 64)
        sym_subs[sub] = type(frf)(frf.freq, d, frf.outputs, frf.inputs, frf.quantity)
        d = frf.data.copy()
        d[ix] = frf0.data[ix]
        floor_subs[sub] = type(frf)(frf.freq, d, frf.outputs, frf.inputs, frf.quantity)
    sym = ds.assembly(sym_subs["A"], sym_subs["B"]).couple(ds.compared_outputs, ds.compared_inputs).data
    floor = ds.assembly(floor_subs["A"], floor_subs["B"]).couple(ds.compared_outputs, ds.compared_inputs).data
    names = [s["step"] for s in r["steps"]]
    assert names[:2] == ["raw", "symmetrised"] and names[2].startswith(f"{DEFAULT_CHAIN} rtol=")
    assert names[3] == SMOOTHED_STEP and names[4].startswith(f"{SMOOTHED_STEP} + truncation rtol=")
    expected = {"raw": errors(raw, exact, f), "symmetrised": errors(sym, exact, f),
                FLOOR_STEP: errors(floor, exact, f)}
    for name in names[2:]:                                   # smoothed/truncated: their FRFs against the exact answer
        expected[name] = errors(r["coupled"][name].data, exact, f)
    assert np.allclose(r["coupled"]["raw"].data, raw) and np.allclose(r["coupled"]["symmetrised"].data, sym)
    assert np.allclose(r["floor_coupled"].data, floor)
    md = (tmp_path / "report.md").read_text()
    for s in r["steps"] + [r["floor"]]:
        mx, p95, med, within, rel = expected[s["step"]]
        assert np.isclose(s["max_db"], mx) and np.isclose(s["median_db"], med) and np.isclose(s["p95_db"], p95)
        assert np.isclose(s["max_rel"], rel) and np.isclose(s["within"], within)
        # the report's row shows these numbers
        assert f"| {s['step']} | {mx:.2f} | {p95:.3f} | {med:.3f} | {within:.1%} | {rel:.2e} |" in md
    # the verdict follows the stated tolerance, on the default chain (symmetrised and truncated)
    final = expected[names[2]][0]
    assert r["check"]["ok"] == (final <= TOLERANCE_DB)
    assert f"<= {TOLERANCE_DB:g} dB" in r["check"]["tolerance"] and r["check"]["tolerance"] in md
    if not r["check"]["ok"]:
        assert "Tolerance not met" in md and "**OK**" not in md and "Why:" in md and "What to do:" in md
        assert f"{expected[FLOOR_STEP][0]:.1f} dB" in r["check"]["text"]     # the floor is what it reports
    # the noise is there: the raw step differs from the exact answer by more than rounding, the floor less
    assert expected["raw"][4] > 1e-3 and expected[FLOOR_STEP][1] < expected["raw"][1]
    # issue 31 E3: the default chain helps on this data — it was worse than doing nothing (PCA smoothing
    # in the chain: on M a worst error of 79 dB against 36.8 dB raw, a final 95th percentile of 1.80 dB
    # against 1.46 dB); its worst error and its 95th percentile are no worse than the raw coupling's
    chain = expected[names[2]]
    assert chain[0] <= expected["raw"][0] and chain[1] <= expected["raw"][1], (chain, expected["raw"])
    assert r["check"]["text"].startswith("after conditioning") or f"({DEFAULT_CHAIN})" in r["check"]["text"]


def test_the_singular_values_unit_fits_the_interface_dofs():
    """Issue 31 E2: the interface matrix's singular values were labelled m/N whatever the DoFs; a matrix
    mixing translations and rotations has no single unit, and the axis says which it mixes."""
    from types import SimpleNamespace

    def asm(*dofs):
        return SimpleNamespace(connections=[SimpleNamespace(a_dofs=list(dofs))])

    assert interface_unit(road_noise("S").assembly()) == "m/N"
    assert interface_unit(asm("A/1:+X", "A/1:+Z")) == "m/N"
    assert interface_unit(asm("A/1:+RX", "A/1:+RY")) == "rad/(N·m)"
    assert interface_unit(asm("A/1:+X", "A/1:+RX")) == "mixed units: m/(N·m), m/N, rad/(N·m), rad/N"


def test_level_error_ignores_an_antiresonance():
    f = np.linspace(1.0, 100.0, 200)
    exact = np.ones((200, 1, 1), dtype=complex)
    exact[100] = 1e-6                                         # an antiresonance line
    Y = exact + 0.01                                          # an error of 1 % of the level everywhere
    e = level_error_db(Y, exact, f)
    assert np.allclose(e, 20 * np.log10(1.01), rtol=0.05) and e[100] < 0.1  # plain dB error: ~80 dB at line 100
    assert np.isclose(np.median(level_error_db(exact * 1.41, exact, f)), 20 * np.log10(1.41))


def test_noiseless_demo_report_and_3d_view(tmp_path):
    r = run("S", tmp_path, plots=True, progress=False)
    assert r["check"]["ok"] and r["steps"][0]["max_rel"] < 1e-8
    assert "model_3d.html" in r["files"] and (tmp_path / "model_3d.html").stat().st_size > 1_000_000
    md = (tmp_path / "report.md").read_text()
    assert re.search(r"band 0\.\d+–500 Hz", md) and "[3-D view of the model](model_3d.html)" in md
    # the confidence bands: an assumed 1 % error on noiseless data, coupled FRFs and path contributions
    assert r["band_level"] == 0.01 and "1.0% relative random error" in md and "assumed" in md
    assert "path_contributions_bands.png" in r["files"]
    assert (tmp_path / "path_contributions_bands.png").stat().st_size > 10_000
