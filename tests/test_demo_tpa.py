"""``fbsfast demo --tpa``: the command line runs, and the report's numbers are
recomputed here from the public TPA API and the run's exact answer,
independently of the demo's own code."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import fbsfast
from fbsfast import tpa
from fbsfast.datasets import road_noise
from fbsfast.app.demo_tpa import MIC, N_CASES, NOISELESS_DB, TOLERANCE_DB, run


def cli(*args, timeout=180):
    env = dict(os.environ, FBSFAST_NUM_THREADS="2", MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "fbsfast.app.cli", "demo", "--tpa", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_cli_noiseless_passes_with_table_and_files(tmp_path):
    out = tmp_path / "tpa"
    res = cli("--size", "S", "--out", str(out), "--quiet")
    assert res.returncode == 0, res.stdout + res.stderr
    text = res.stdout
    assert "forces in situ vs exact: median / max rel. error" in text
    assert "transfer to B′ at the targets: median / max |dB|" in text and "band Hz" in text
    assert f"largest transfer error at the targets < {NOISELESS_DB:g} dB" in text
    assert "\nOK: the blocked forces identified in situ transfer" in text and "FAILED" not in text
    files = sorted(p.name for p in out.iterdir())
    for name in ["report.md", "report.html", "tpa_forces.png", "tpa_inversion.png", "tpa_validation.png",
                 "tpa_target_mic_reri_S.png", "tpa_mic_csd.png", "tpa_path_ranking.png"]:
        assert name in files, files
        assert (out / name).stat().st_size > 0
    assert not [f for f in files if f.startswith(".")]          # no stray temporary files


def test_cli_noisy_reports_regularisation_and_no_plots(tmp_path):
    res = cli("--noise", "0.01", "--out", str(tmp_path), "--quiet", "--no-plots")
    assert res.returncode in (0, 1), res.stdout + res.stderr
    text = res.stdout
    assert "Tikhonov/GCV, median λ/σmax" in text and "forces by pinv (no regularisation)" in text
    assert f"median transfer error at the targets <= {TOLERANCE_DB:g} dB" in text
    assert ("\nOK: " in text) == (res.returncode == 0)
    if res.returncode:
        assert "TOLERANCE NOT MET" in text and "Why:" in text and "What to do:" in text
    assert not list(tmp_path.glob("*.png"))                    # --no-plots writes no PNG
    assert (tmp_path / "report.md").exists() and (tmp_path / "report.html").exists()


def test_a_tight_tolerance_fails_honestly(tmp_path):
    res = cli("--noise", "0.01", "--out", str(tmp_path), "--quiet", "--no-plots", "--tolerance-db", "1e-4")
    assert res.returncode == 1, res.stdout + res.stderr
    assert "TOLERANCE NOT MET" in res.stdout and "\nOK:" not in res.stdout
    assert "Why:" in res.stdout and "What to do:" in res.stdout
    assert "**Tolerance not met**" in (tmp_path / "report.md").read_text()


def _per_line_rel(a, b):
    return np.array([np.linalg.norm(a[k] - b[k]) / np.linalg.norm(b[k]) for k in range(a.shape[0])])


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_report_numbers_are_recomputed_from_the_api(tmp_path, noise):
    r = run("S", tmp_path, seed=0, noise=noise, plots=False, progress=False)
    ds = road_noise("S", seed=0)                                # the same data, generated again
    orun = ds.operating(n_cases=N_CASES, seed=0, noise=noise)
    kw = {"method": "tikhonov", "choice": "gcv"} if noise > 0 else {}
    F = tpa.blocked_forces(ds.assembly(), orun.responses, orun.interface, indicators=orun.indicators,
                           validation=orun.validation, **kw)
    assert F.info.method == ("tikhonov" if noise > 0 else "pinv") and r["method"] == F.info.method
    rel = _per_line_rel(F.values, orun.blocked_forces)
    assert np.isclose(r["forces"]["median_rel"], np.median(rel)) and np.isclose(r["forces"]["max_rel"], rel.max())
    fv = _per_line_rel(tpa.free_velocity(orun.source_frf, orun.free_velocity).values, orun.blocked_forces)
    assert np.isclose(r["free_velocity"]["max_rel"], fv.max())
    # validation: power of the predicted over the measured validation channels, per line
    Yv = ds.assembly().couple(orun.validation, orun.interface).data
    pv = np.mean(np.abs(Yv @ F.values) ** 2, axis=2)
    mv = np.mean(np.abs(orun.responses.sel(orun.validation).data) ** 2, axis=2)
    ev = np.abs(10 * np.log10(pv / mv))
    assert np.isclose(r["validation"]["median_db"], np.median(ev)) and np.isclose(r["validation"]["max_db"], ev.max())
    # transfer to B′: the modified body's coupled paths times the forces, against the exact targets
    Y2 = orun.assembly2().couple(orun.targets, orun.interface).data
    pt = np.mean(np.abs(Y2 @ F.values) ** 2, axis=2)
    xt = np.mean(np.abs(orun.targets_exact2.data) ** 2, axis=2)
    et = np.abs(10 * np.log10(pt / xt))
    t = r["transfer"]
    assert np.isclose(t["median_db"], np.median(et)) and np.isclose(t["max_db"], et.max(), rtol=1e-6)
    for (c, med, mx), i in zip(t["per_target"], range(et.shape[1])):
        assert c == orun.targets[i] and np.isclose(med, np.median(et[:, i])) and np.isclose(mx, et[:, i].max(),
                                                                                          rtol=1e-6)
    # per band: band power ratio at the targets
    edges = np.geomspace(ds.freq[0], ds.freq[-1] * (1 + 1e-9), 11)
    for b in r["bands"]:
        sel = (ds.freq >= b["lo"]) & (ds.freq < b["hi"])
        assert sel.sum() == b["lines"] and np.isclose(edges, b["lo"], rtol=1e-12).any()
        assert np.isclose(b["transfer_db"], np.max(np.abs(10 * np.log10(pt[sel].sum(0) / xt[sel].sum(0)))),
                          rtol=1e-6, atol=1e-9)
        assert np.isclose(b["validation_db"], np.max(np.abs(10 * np.log10(pv[sel].sum(0) / mv[sel].sum(0)))),
                          rtol=1e-6, atol=1e-9)
    assert sum(b["lines"] for b in r["bands"]) == ds.freq.size
    # CSD form: S_ff from the run's CSD, S_tt = Y2 S_ff Y2ᴴ at the mic, its RMS √(Σ S Δf) — the rule of
    # the spectra's RMS √(Σ mean |u|²), so that both forms give the same level (issue 31 E2)
    Fc = tpa.blocked_forces(ds.assembly(), orun.responses_csd, orun.interface, indicators=orun.indicators, **kw)
    y = orun.assembly2().couple([MIC], orun.interface).data
    s_tt = np.einsum("kij,kjl,kml->kim", y, Fc.values, y.conj())[:, 0, 0].real
    df = ds.freq[1] - ds.freq[0]
    rms = np.sqrt(s_tt.sum() * df)
    rms_exact = np.sqrt(orun.targets_csd2.sel([MIC]).data[:, 0, 0].real.sum() * df)
    c = r["band_rms"]["csd"]
    assert np.isclose(c["rms"], rms) and np.isclose(c["rms_exact"], rms_exact)
    assert np.isclose(c["error_db"], 20 * np.log10(rms / rms_exact), atol=1e-9)
    sp = r["band_rms"]["spectra"]
    assert np.isclose(sp["rms_exact"], np.sqrt(np.mean(np.abs(orun.targets_exact2.sel([MIC]).data) ** 2,
                                                       axis=2).sum()))
    assert abs(20 * np.log10(sp["rms_exact"] / c["rms_exact"])) < 0.1       # the two forms agree
    for b in (sp, c):                                                         # a car's cabin, in dB re 20 µPa
        assert np.isclose(b["spl_exact_db"], 20 * np.log10(b["rms_exact"] / 20e-6)) and 60 <= b["spl_exact_db"] <= 90
    # path ranking at the mic on B′ over 20–500 Hz by connection: the power of each connection's DoFs
    m = (ds.freq >= 20) & (ds.freq <= 500)
    part = np.abs(y[:, 0, :, None] * F.values) ** 2                 # (lines, forces, cases)
    conn = {f"B/{d}": cn[5] for cn in ds.connections for d in cn[3]}
    power = {}
    for j, lab in enumerate(orun.interface):
        power[conn[lab]] = power.get(conn[lab], 0.0) + part[m, j].mean(axis=1).sum()
    total = sum(power.values())
    assert [n for n, *_ in r["ranking"]] == sorted(power, key=lambda n: -power[n])
    for n, share, v, _exact in r["ranking"]:
        assert np.isclose(share, power[n] / total) and np.isclose(v, np.sqrt(power[n]))
    # the report shows these numbers, and the verdict follows the stated tolerance
    md = (tmp_path / "report.md").read_text()
    fo = r["forces"]                                              # (equal to the recomputation above)
    assert f"| forces in situ vs exact: median / max rel. error | {fo['median_rel']:.3e} / {fo['max_rel']:.3e} |" in md
    assert f"| transfer to B′ at the targets: median / max |dB| | {t['median_db']:.3e} / {t['max_db']:.3e} |" in md
    assert f"| {r['ranking'][0][0]} | {power[r['ranking'][0][0]] / total:.1%} |" in md
    assert r["check"]["tolerance"] in md
    assert f"{c['rms']:.5g} / {c['rms_exact']:.5g} Pa ({c['spl_db']:.1f} / {c['spl_exact_db']:.1f} dB re 20 µPa)" in md
    for step in ("generate dataset", "identify in situ + validate", "transfer to B′", "plots"):
        assert f"{step} {r['timings'][step]:.3f} s" in md
    if noise == 0:
        assert r["check"]["ok"] == (et.max() < NOISELESS_DB) and r["check"]["ok"]
        assert rel.max() < 1e-8
    else:
        assert r["check"]["ok"] == (np.median(et) <= TOLERANCE_DB)
        assert "pinv" in r and rel.max() > 1e-4                  # the noise is there
        Fp = tpa.blocked_forces(ds.assembly(), orun.responses, orun.interface, indicators=orun.indicators)
        assert np.isclose(r["pinv"]["max_rel"], _per_line_rel(Fp.values, orun.blocked_forces).max())
    assert ("**OK**" in md) == r["check"]["ok"]


def test_each_demo_writes_its_own_folder(tmp_path):
    """Issue 31 E1: ``fbsfast demo --tpa`` overwrote the coupling demo's ``./fbsfast-demo/report.md``."""
    # run in tmp_path as a user would (the default folders are relative): this checkout's package first
    src = os.path.dirname(os.path.dirname(os.path.abspath(fbsfast.__file__)))
    env = dict(os.environ, FBSFAST_NUM_THREADS="2", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]))
    for extra in ([], ["--tpa"]):
        res = subprocess.run([sys.executable, "-m", "fbsfast.app.cli", "demo", "--quiet", "--no-plots", *extra],
                             capture_output=True, text=True, timeout=180, env=env, cwd=tmp_path)
        assert res.returncode == 0, res.stdout + res.stderr
    coupling = (tmp_path / "fbsfast-demo" / "report.md").read_text(encoding="utf-8")
    tpa_report = (tmp_path / "fbsfast-demo-tpa" / "report.md").read_text(encoding="utf-8")
    assert coupling.startswith("# fbsfast demo — road-noise dataset S"), coupling[:80]
    assert tpa_report.startswith("# fbsfast demo --tpa — component TPA"), tpa_report[:80]
    assert f"report: {os.path.join('fbsfast-demo-tpa', 'report.md')}" in res.stdout
