"""What-if studies (issue 34, points 3 and 4): edits of paths in one call,
with the confidence of every level and delta.

Proofs: muting a path equals the re-synthesis without it (coupled and
component TPA); a connector-stiffness edit equals a full re-coupling with the
new stiffness (1e-10) and the direct solve of the vehicle's matrices with it;
the ranking equals the path contributions computed independently, per band
and operating case; the ±2σ of every band level and delta covers 95 % ± 2 %
of Monte Carlo samples of the FRF (and force) errors on the generator, and
the delta's σ accounts for the correlation of the baseline and the edit.
"""

from __future__ import annotations

import numpy as np
import pytest

from fbsfast import FRF, Operating
from fbsfast.app.jobs import whatif_report
from fbsfast.coupling.paths import path_contributions
from fbsfast.data.bands import band_integral, band_rms, band_weights
from fbsfast.datasets import geometry, road_noise
from fbsfast.datasets.roadnoise import _modal_damping_matrix, _solve_outputs, _vehicle
from fbsfast.models.connectors import Bushing, Rigid, Scaled, Spring
from fbsfast.uncertainty import FRFUncertainty, propagate, propagate_blocked_forces
from fbsfast.whatif import (
    CoupledBaseline,
    Mute,
    Replace,
    Scale,
    ScaleStiffness,
    TPABaseline,
    rank_paths,
    whatif,
)

MIC = "B/mic:reri:S"
BANDS = [40, 60, 80, 100, 125, 160, 200, 250, 315, 400]


@pytest.fixture(scope="module")
def ds():
    return road_noise("S")


@pytest.fixture(scope="module")
def run(ds):
    return ds.operating(n_cases=4)


@pytest.fixture(scope="module")
def measured():
    """A body measured like an H1 estimate (10 averages, 40 dB SNR) with its known error model."""
    ds = road_noise("S", h1_averages=10, h1_snr_db=40.0)
    return ds, ds.operating(n_cases=4)


def _levels(freq, u, bands, ref=2e-5):
    """Band levels by band_rms of the line amplitudes' PSD (mean |u|² over cases / Δf): the independent reference."""
    psd = np.mean(np.abs(u) ** 2, axis=-1) / np.gradient(freq)
    return np.array([20 * np.log10(band_rms(freq, psd, (a, b)) / ref) for a, b in zip(bands[:-1], bands[1:])])


def _coupled_target(asm, inputs, F):
    H = asm.couple([MIC], inputs).data[:, 0, :]
    return np.einsum("kq,kqc->kc", H, F)


def rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ------------------------------------------------------------------ bands
def test_band_weights_are_the_trapezoid_of_band_integral():
    f = np.sort(np.random.default_rng(0).uniform(0, 100, 60))
    y = np.random.default_rng(1).standard_normal((60, 3))
    for band in [(10.0, 70.0), None, (f[3], f[4])]:
        np.testing.assert_allclose(band_weights(f, band) @ y, band_integral(f, y, band), rtol=1e-13)
    assert np.all(band_weights(f, (200.0, 300.0)) == 0)


# ------------------------------------------------------------------ proofs of the edits
def test_mute_equals_resynthesis_without_the_path_coupled(ds, run):
    asm = ds.assembly()
    F = run.patch_loads
    base = CoupledBaseline(asm, MIC, run.patch_inputs, F)
    r = whatif(base, [Mute("FRLI1"), Scale("SARL", 0.5)], bands=BANDS)
    # the baseline is the coupled response
    assert rel(r.baseline, _coupled_target(asm, run.patch_inputs, F)) < 1e-12
    # re-synthesis from the path contributions, case by case, without FRLI1 and with SARL halved
    expect = np.zeros_like(r.baseline)
    for c in range(F.shape[2]):
        pc = path_contributions(asm, MIC, run.patch_inputs, F[:, :, c])
        w = np.array([0.0 if n == "FRLI1" else 0.5 if n == "SARL" else 1.0 for n in pc.connection_names])
        expect[:, c] = pc.direct + pc.by_connection @ w
    assert rel(r.edited, expect) < 1e-12
    np.testing.assert_allclose(r.edited_level, _levels(ds.freq, expect, BANDS), atol=1e-10)
    np.testing.assert_allclose(r.delta, _levels(ds.freq, expect, BANDS) - _levels(ds.freq, r.baseline, BANDS),
                               atol=1e-10)
    assert r.delta_std is None and r.significant is None


def test_mute_equals_resynthesis_without_the_path_tpa(ds, run):
    Y = ds.assembly().couple(run.targets, run.interface)
    forces = Operating.spectra(ds.freq, run.blocked_forces, [x.partition("/")[2] for x in run.interface],
                               quantity="force")
    T = FRF(Y.freq, Y.data, [x.partition("/")[2] for x in Y.outputs], [x.partition("/")[2] for x in Y.inputs])
    base = TPABaseline(T, forces, "mic:reri:S")
    node = base.paths[1]
    r = whatif(base, Mute(node), bands=BANDS)
    keep = [j for j, g in enumerate(base.groups) if g != node]
    assert len(keep) == len(base.labels) - 3
    expect = np.einsum("kj,kjc->kc", T.sel(["mic:reri:S"], [base.labels[j] for j in keep]).data[:, 0, :],
                       run.blocked_forces[:, keep, :])
    assert rel(r.edited, expect) < 1e-12
    # the component-TPA baseline predicts the vehicle's operating response (the generator's exact answer)
    mic_exact = run.responses_exact.sel([MIC]).data[:, 0, :]
    assert rel(r.baseline, mic_exact) < 1e-8
    np.testing.assert_allclose(r.edited_level, _levels(ds.freq, expect, BANDS), atol=1e-10)
    # a replaced force and transfer enter the sum in place of the old ones
    j = base.labels.index(base.labels[0])
    f2 = 2.0 * run.blocked_forces[:, [j], :]
    y2 = 0.5 * T.sel(["mic:reri:S"], [base.labels[j]]).data[:, 0, :]
    r2 = whatif(base, [Replace(base.labels[j], f2, kind="force"), Replace(base.labels[j], y2, kind="transfer")],
                bands=BANDS)
    assert rel(r2.edited, r.baseline) < 1e-12      # 2 f · Y/2 = the same contribution


def test_stiffness_edit_equals_full_recoupling(ds, run):
    asm = ds.assembly()
    F = run.patch_loads
    base = CoupledBaseline(asm, MIC, run.patch_inputs, F)
    conns = {c.name: c.connector for c in asm.connections}
    K = conns["SARL"].K
    edits = [ScaleStiffness("GUIL", 0.5), Replace("SARL", Bushing(0.3 * K, freq=ds.freq)), Mute("FRLI2")]
    r = whatif(base, edits, bands=BANDS)
    new = asm.replace(connectors={"GUIL": Spring(0.5e5), "SARL": Bushing(0.3 * K, freq=ds.freq)})
    lam, x, d, _ = new.forces(run.patch_inputs, outputs=[MIC])
    pair = -x[:, 0, :, None] * np.einsum("kmq,kqc->kmc", lam, F)
    names = [c.name for c in new.connections for _ in c.a_dofs]
    keep = np.array([n != "FRLI2" for n in names])
    expect = np.einsum("kq,kqc->kc", d[:, 0, :], F) + pair[:, keep].sum(axis=1)
    assert rel(r.edited, expect) < 1e-10
    # the stiffness edit alone equals the full re-coupling ...
    r1 = whatif(base, ScaleStiffness("GUIL", 0.5), bands=BANDS)
    recoupled = _coupled_target(asm.replace(connectors={"GUIL": Spring(0.5e5)}), run.patch_inputs, F)
    assert rel(r1.edited, recoupled) < 1e-10
    # a new stiffness given as a number (a Spring) or per line (a Bushing) is the same edit
    assert rel(whatif(base, Replace("GUIL", 0.5e5)).edited, recoupled) < 1e-10
    assert rel(whatif(base, Replace("GUIL", np.full(ds.freq.size, 0.5e5))).edited, recoupled) < 1e-10
    assert rel(whatif(base, Replace("SARL", 0.3 * K)).edited,
               _coupled_target(asm.replace(connectors={"SARL": Bushing(0.3 * K, freq=ds.freq)}), run.patch_inputs,
                               F)) < 1e-10
    # ... and the direct solve of the vehicle's own matrices with the softer bushing (no coupling formula)
    mck_a, mck_b = ds.models["A"], ds.models["B"]
    assert ds.connections[2][5] == "GUIL" and ds.connections[2][4] == Spring(1e5)
    connections = [c if c[5] != "GUIL" else c[:4] + (Spring(0.5e5), c[5]) for c in ds.connections]
    Ca = _modal_damping_matrix(mck_a.M, ds.models["A_modal"])
    veh = _vehicle(mck_a.M, mck_a.K, Ca, list(mck_a.dofs), mck_b.M, mck_b.K, mck_b.C, list(mck_b.dofs), connections,
                   ds.freq)
    H = _solve_outputs(veh, list(mck_b.dofs), ds.mic_coefficients, ds.freq, [MIC], run.patch_inputs, None).data
    direct = np.einsum("kq,kqc->kc", H[:, 0, :], F)
    assert np.max(np.abs(r1.edited - direct) / np.abs(direct).max(axis=0)) < 1e-8
    assert rel(r1.edited, r1.baseline) > 1e-2      # the edit changes the answer


# ------------------------------------------------------------------ ranking
def test_ranking_per_band_and_operating_case(ds):
    asm = ds.assembly()
    runs = {"C 20 m/s": ds.operating(n_cases=3, road_class="C", speed=20.0, seed=1),
            "D 10 m/s": ds.operating(n_cases=3, road_class="D", speed=10.0, seed=2)}
    bases = {n: CoupledBaseline(asm, MIC, r.patch_inputs, r.patch_loads) for n, r in runs.items()}
    rk = rank_paths(bases, bands=BANDS)
    assert rk.cases == tuple(runs) and rk.paths == ("FRLI1", "FRLI2", "GUIL", "SARL")
    df = np.gradient(ds.freq)
    for c, (name, r) in enumerate(runs.items()):
        F = r.patch_loads
        by = np.stack([path_contributions(asm, MIC, r.patch_inputs, F[:, :, k]).by_connection
                       for k in range(F.shape[2])], axis=-1)        # (n_lines, n_paths, n_cases)
        P = np.mean(np.abs(by) ** 2, axis=-1) / df[:, None]
        for b, (lo, hi) in enumerate(zip(BANDS[:-1], BANDS[1:])):
            S = band_integral(ds.freq, P, (lo, hi))
            np.testing.assert_allclose(rk.level[c, b], 10 * np.log10(S / 4e-10), atol=1e-9)
            assert rk.order(name, b) == [rk.paths[i] for i in np.argsort(-S, kind="stable")]
            np.testing.assert_allclose(rk.share[c, b].sum(), 1.0, rtol=1e-12)
        for p, path in enumerate(rk.paths):
            np.testing.assert_allclose(rk.mute_delta[c, :, p], whatif(bases[name], Mute(path), bands=BANDS).delta,
                                       atol=1e-12)
        np.testing.assert_allclose(rk.target_level[c], _levels(ds.freq, _coupled_target(asm, r.patch_inputs, F),
                                                                BANDS), atol=1e-10)
    # the road and speed change the levels, so each case has its own table
    assert not np.allclose(rk.level[0], rk.level[1])
    assert "FRLI2" in rk.table("D 10 m/s", 2)


def test_ranking_tpa_groups_are_the_connections(ds, run):
    Y = ds.assembly().couple(run.targets, run.interface)
    forces = Operating.spectra(ds.freq, run.blocked_forces, run.interface, quantity="force")
    groups = {y: c[5] for c in ds.connections for y in (f"B/{b}" for b in c[3])}
    base = TPABaseline(Y, forces, MIC, groups=groups)
    assert base.paths == ["FRLI1", "FRLI2", "GUIL", "SARL"]
    rk = rank_paths(base, bands=BANDS)
    part = Y.sel([MIC], run.interface).data[:, 0, :, None] * run.blocked_forces
    df = np.gradient(ds.freq)
    for b, (lo, hi) in enumerate(zip(BANDS[:-1], BANDS[1:])):
        S = np.array([band_integral(ds.freq, np.mean(np.abs(part[:, [i for i, x in enumerate(run.interface)
                                                                      if groups[x] == g]].sum(1)) ** 2, -1) / df,
                                    (lo, hi)) for g in base.paths])
        np.testing.assert_allclose(rk.level[0, b], 10 * np.log10(S / 4e-10), atol=1e-9)


# ------------------------------------------------------------------ confidence: Monte Carlo coverage
def _coverage(samples, nominal, std, k=2.0):
    return float(np.mean(np.abs(np.asarray(samples) - nominal) <= k * std))


def test_confidence_coupled_covers_monte_carlo(measured):
    """±2σ of the levels and deltas from the body's H1 error model against
    300 samples of that error × 9 bands (2,700 events: the binomial std of
    the coverage is 0.4 %, so 95 % ± 2 % is a meaningful test); each sample
    is re-coupled from scratch (baseline and edit), independent of the
    linear forms."""
    ds, run = measured
    F = run.patch_loads
    base = CoupledBaseline(ds.assembly(), MIC, run.patch_inputs, F, uncertainty={"B": ds.B_uncertainty})
    edits = [ScaleStiffness("GUIL", 0.5), Mute("FRLI1")]
    r = whatif(base, edits, bands=BANDS)
    sd = ds.B_uncertainty.std
    rng = np.random.default_rng(7)
    L0, L1, D = [], [], []
    for _ in range(300):
        e = sd * (rng.standard_normal(sd.shape) + 1j * rng.standard_normal(sd.shape)) / np.sqrt(2)
        a = ds.assembly(B=FRF(ds.freq, ds.B.data + e, ds.B.outputs, ds.B.inputs))
        u0 = _coupled_target(a, run.patch_inputs, F)
        lam, x, d, _ = a.replace(connectors={"GUIL": Spring(0.5e5)}).forces(run.patch_inputs, outputs=[MIC])
        pair = -x[:, 0, :, None] * np.einsum("kmq,kqc->kmc", lam, F)
        u1 = np.einsum("kq,kqc->kc", d[:, 0, :], F) + pair[:, 3:].sum(axis=1)     # FRLI1 (pairs 0-2) muted
        l0, l1 = _levels(ds.freq, u0, BANDS), _levels(ds.freq, u1, BANDS)
        L0.append(l0)
        L1.append(l1)
        D.append(l1 - l0)
    for what, s, nominal, std in (("baseline", L0, r.baseline_level, r.baseline_std),
                                  ("edited", L1, r.edited_level, r.edited_std),
                                  ("delta", D, r.delta, r.delta_std)):
        cov = _coverage(s, nominal, std)
        assert 0.93 <= cov <= 0.97, (what, cov)
    # the correlation matters: σ_Δ below √(σ_base² + σ_edit²), which would cover far more than 95 %
    naive = np.hypot(r.baseline_std, r.edited_std)
    assert np.all(r.delta_std < naive)
    assert _coverage(D, r.delta, naive) > 0.975
    assert "± " in r.summary(2) and "80–100 Hz" in r.summary(2)


def test_confidence_tpa_covers_monte_carlo(ds, run):
    """Component TPA with uncertain transfers (5 % relative) and forces (5 %):
    1,000 samples × 9 bands, edits that scale, mute and replace."""
    Y = ds.assembly().couple([MIC], run.interface)
    forces = Operating.spectra(ds.freq, run.blocked_forces, run.interface, quantity="force")
    ut = FRFUncertainty.relative(Y, 0.05)
    fs = 0.05 * np.abs(run.blocked_forces)
    base = TPABaseline(Y, forces, MIC, transfer_uncertainty=ut, force_std=fs)
    node = base.paths[0]
    j_rep = 4
    f_rep = 0.3 * run.blocked_forces[:, [j_rep], :]
    edits = [Mute(node), Scale(base.paths[2], 0.5), Replace(base.labels[j_rep], f_rep, kind="force")]
    r = whatif(base, edits, bands=BANDS)
    y = Y.data[:, 0, :]
    f = run.blocked_forces
    sy = ut.std[:, 0, :]
    sig = np.array([0.0 if g == node else 0.5 if g == base.paths[2] else 1.0 for g in base.groups])
    rng = np.random.default_rng(3)
    L0, L1, D = [], [], []
    for _ in range(1000):
        ys = y + sy * (rng.standard_normal(y.shape) + 1j * rng.standard_normal(y.shape)) / np.sqrt(2)
        fsm = f + fs * (rng.standard_normal(f.shape) + 1j * rng.standard_normal(f.shape)) / np.sqrt(2)
        u0 = np.einsum("kj,kjc->kc", ys, fsm)
        f1 = fsm.copy()
        f1[:, j_rep] = f_rep[:, 0]                     # a replacement is exact
        u1 = np.einsum("kj,kjc->kc", ys * sig, f1)
        l0, l1 = _levels(ds.freq, u0, BANDS), _levels(ds.freq, u1, BANDS)
        L0.append(l0)
        L1.append(l1)
        D.append(l1 - l0)
    for what, s, nominal, std in (("baseline", L0, r.baseline_level, r.baseline_std),
                                  ("edited", L1, r.edited_level, r.edited_std),
                                  ("delta", D, r.delta, r.delta_std)):
        cov = _coverage(s, nominal, std)
        assert 0.93 <= cov <= 0.97, (what, cov)


def test_summary_sentence(measured):
    ds, run = measured
    base = CoupledBaseline(ds.assembly(), MIC, run.patch_inputs, run.patch_loads, uncertainty={"B": ds.B_uncertainty})
    r = whatif(base, ScaleStiffness("GUIL", 0.5), bands=[80, 100])
    s = r.summary()
    d, sd = float(r.delta[0]), 2 * float(r.delta_std[0])
    assert s.startswith("Softening GUIL to 0.5 × its stiffness ")
    assert ("lowers" if d < 0 else "raises") in s and "B/mic:reri:S" in s and s.endswith("in 80–100 Hz") \
        or "not significant" in s
    assert f"{abs(d):.1f}" in s or f"{abs(d):.2f}" in s
    lo, hi = r.interval()
    np.testing.assert_allclose(hi - lo, 2 * sd)
    assert "baseline [dB]" in r.table()


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_levels_hold_at_any_scale_of_the_loads(ds, run, scale):
    """Loads of 1e-200 N were 'no power (every path muted?)', 1e200 N an overflow: the levels move by
    20 log10(scale), the deltas not at all."""
    asm = ds.assembly()
    edits = [Scale("SARL", 0.5), Mute("FRLI2")]
    r0 = whatif(CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads), edits, bands=BANDS)
    r = whatif(CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads * scale), edits, bands=BANDS)
    np.testing.assert_allclose(r.baseline_level, r0.baseline_level + 20 * np.log10(scale), rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.delta, r0.delta, rtol=0, atol=1e-9)
    k0 = rank_paths(CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads), bands=BANDS)
    k = rank_paths(CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads * scale), bands=BANDS)
    np.testing.assert_allclose(k.level, k0.level + 20 * np.log10(scale), rtol=0, atol=1e-9)
    np.testing.assert_allclose(k.share, k0.share, rtol=1e-12, atol=0)
    # a path scaled far beyond float64's squares still has a level
    big = whatif(CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads), Scale("SARL", 1e300), bands=BANDS)
    assert np.all(np.isfinite(big.delta)) and np.all(big.delta > 5000)
    assert ScaleStiffness("GUIL", -1).describe() == "scaling the stiffness of GUIL by -1"


def test_bad_input_is_a_clear_error(ds, run):
    asm = ds.assembly()
    base = CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads)
    with pytest.raises(ValueError, match="unknown path 'FRLX1'"):
        whatif(base, Mute("FRLX1"))
    with pytest.raises(ValueError, match=r"fits neither the connection's 3 pairs"):
        whatif(base, Replace("GUIL", np.ones(5)))
    with pytest.raises(ValueError, match="takes a Connector or a stiffness"):
        whatif(base, Replace("GUIL", "soft"))
    with pytest.raises(ValueError, match="not kind='force'"):
        whatif(base, Replace("GUIL", 1e5, kind="force"))
    with pytest.raises(ValueError, match="not an Edit"):
        whatif(base, ["GUIL"])
    with pytest.raises(ValueError, match="edits must be"):
        whatif(base, "GUIL")
    with pytest.raises(ValueError, match="factor must be finite"):
        Scale("GUIL", np.nan)
    with pytest.raises(ValueError, match="factor must be a number"):
        Scale("GUIL", "half")
    with pytest.raises(ValueError, match="non-zero"):
        ScaleStiffness("GUIL", 0)
    with pytest.raises(ValueError, match="Rigid joint has no stiffness"):
        Scaled(Rigid(), 0.5)
    with pytest.raises(ValueError, match="holds 0 frequency line"):
        whatif(base, Mute("GUIL"), bands=[600, 700])
    with pytest.raises(ValueError, match="f_lo < f_hi"):
        whatif(base, Mute("GUIL"), bands=[[100, 50]])
    with pytest.raises(ValueError, match="reference must be a positive"):
        whatif(base, Mute("GUIL"), reference=0)
    with pytest.raises(ValueError, match="k must be a positive"):
        whatif(base, Mute("GUIL"), k=-1)
    with pytest.raises(ValueError, match="spectrum has shape"):
        CoupledBaseline(asm, MIC, run.patch_inputs, run.patch_loads[:, :1])
    bad = run.patch_loads.copy()
    bad[5, 1, 0] = np.nan
    with pytest.raises(ValueError, match="not finite at line 5"):
        CoupledBaseline(asm, MIC, run.patch_inputs, bad)
    with pytest.raises(ValueError, match="no uncertainty"):
        whatif(base, Mute("GUIL")).interval()
    Y = asm.couple([MIC], run.interface)
    forces = Operating.spectra(ds.freq, run.blocked_forces, run.interface, quantity="force")
    tb = TPABaseline(Y, forces, MIC)
    with pytest.raises(ValueError, match="no connector to re-couple"):
        whatif(tb, ScaleStiffness(tb.paths[0], 0.5))
    with pytest.raises(ValueError, match="say kind='force' or 'transfer'"):
        whatif(tb, Replace(tb.labels[0], np.ones((ds.freq.size, 1))))
    with pytest.raises(ValueError, match="transfer has shape"):
        whatif(tb, Replace(tb.labels[0], np.ones((3, 1)), kind="transfer"))
    with pytest.raises(ValueError, match="neither a force DoF nor a group"):
        whatif(tb, Mute("B/NOPE:+X"))
    with pytest.raises(ValueError, match="force_std must be finite and >= 0"):
        TPABaseline(Y, forces, MIC, force_std=-1.0)
    with pytest.raises(ValueError, match="not an output of the transfers"):
        TPABaseline(Y, forces, "B/BODY0_0:+X")
    with pytest.raises(ValueError, match="CSD"):
        TPABaseline(Y, forces.to_csd(), MIC)
    with pytest.raises(ValueError, match="other paths or lines"):
        rank_paths({"a": base, "b": tb})
    with pytest.raises(ValueError, match=r"the edited target has no power in band 0 \(40–60 Hz\)"):
        whatif(tb, [Mute(p) for p in tb.paths], bands=BANDS)


# ------------------------------------------------------------------ the report and the 3-D view show the edit
def test_report_and_view_show_the_edit(measured, tmp_path):
    ds, run = measured
    base = CoupledBaseline(ds.assembly(), MIC, run.patch_inputs, run.patch_loads, uncertainty={"B": ds.B_uncertainty})
    r = whatif(base, [ScaleStiffness("GUIL", 0.5), Mute("FRLI1")], bands=BANDS[:4])
    rk = rank_paths({"C 20 m/s": base}, bands=BANDS[:4])
    files = whatif_report(r, tmp_path, ranking=rk, geometry=geometry("S"))
    names = {p.name for p in files}
    assert {"whatif.md", "whatif.html", "whatif_1.png"} <= names
    md = (tmp_path / "whatif.md").read_text(encoding="utf-8")
    assert r.summary().splitlines()[1] in md and "softening GUIL to 0.5 × its stiffness and muting FRLI1" in md
    assert r.table() in md and rk.table(0, 0) in md
    pytest.importorskip("plotly")
    assert "whatif_3d.html" in names
    page = (tmp_path / "whatif_3d.html").read_text(encoding="utf-8")
    assert "edited connections" in page and "GUIL: softening GUIL" in page and "FRLI1: muting FRLI1" in page
    with pytest.raises(ValueError, match="must be a whatif.WhatIf"):
        whatif_report(rk, tmp_path)


# ------------------------------------------------------------------ the linear forms against the propagation
def test_level_variance_equals_the_propagated_covariance(ds, run):
    """The baseline level's variance from the what-if forms equals the one
    from ``uncertainty.propagate``'s covariance of ``Y_C[t, i]`` (another
    route: ``δP_k = Re(z_k δy_k)``, ``z = (2/n_c) Σ_c ū_c f_c``,
    ``E|z δy|² = z C zᴴ``), with independent, relative and gain errors on
    both substructures."""
    rng = np.random.default_rng(5)
    unc = {"A": FRFUncertainty.relative(ds.A, 0.03, output_gain=np.full(len(ds.A.outputs), 0.02)),
           "B": FRFUncertainty(0.02 * np.abs(ds.B.data) ** 2 * rng.uniform(0.5, 1.5, ds.B.data.shape),
                               input_gain=np.full(len(ds.B.inputs), 0.01), frf=ds.B)}
    asm = ds.assembly()
    F = run.patch_loads
    base = CoupledBaseline(asm, MIC, run.patch_inputs, F, uncertainty=unc)
    r = whatif(base, Scale("GUIL", 1.0), bands=BANDS)
    pr = propagate(asm, [MIC], run.patch_inputs, unc, covariance=True)
    u = np.einsum("kq,kqc->kc", pr.frf.data[:, 0, :], F)
    z = (2 / F.shape[2]) * np.einsum("kc,kqc->kq", np.conj(u), F)
    var_p = np.einsum("kq,kqr,kr->k", z, pr.covariance, np.conj(z)).real / 2      # var δP_k
    omega_df = np.gradient(ds.freq)
    P = np.mean(np.abs(u) ** 2, axis=1)
    for b, (lo, hi) in enumerate(zip(BANDS[:-1], BANDS[1:])):
        w = band_weights(ds.freq, (lo, hi)) / omega_df
        S = w @ P
        expect = (10 / np.log(10)) ** 2 * np.sum(w**2 * var_p) / S**2
        np.testing.assert_allclose(r.baseline_std[b] ** 2, expect, rtol=1e-9)
    # an edit that changes nothing has no delta and no delta variance
    np.testing.assert_allclose(r.delta, 0, atol=1e-12)
    np.testing.assert_allclose(r.delta_std, 0, atol=1e-9 * r.baseline_std.max())


def test_tpa_baseline_from_identified_forces_with_their_uncertainty(ds, run):
    """Blocked forces identified in situ with their first-order std
    (``propagate_blocked_forces``), sent through the modified body B2: the
    baseline predicts B2's exact target, and the force std enters every level
    and delta."""
    Yc = ds.assembly().couple(run.indicators, run.interface)
    fu = propagate_blocked_forces(Yc, run.responses_exact, frf_uncertainty=FRFUncertainty.relative(Yc, 0.01),
                                  indicators=run.indicators)
    Y2 = run.assembly2().couple([MIC], run.interface)
    base = TPABaseline(Y2, fu, MIC)
    assert [s.name for s in base.sources] == ["forces"]
    np.testing.assert_array_equal(base.sources[0].model, fu.std)
    r = whatif(base, Mute(base.paths[0]), bands=BANDS)
    assert rel(r.baseline, run.targets_exact2.sel([MIC]).data[:, 0, :]) < 1e-6
    assert np.all(r.baseline_std > 0) and np.all(r.delta_std > 0)
    with pytest.raises(ValueError, match="carries its own std"):
        TPABaseline(Y2, fu, MIC, force_std=1.0)


def test_scaled_connector(ds):
    conns = {c.name: c.connector for c in ds.assembly().connections}
    b = conns["SARL"]
    labels = ["x:+X", "x:+Y", "x:+Z"]
    s = Scaled(b, 0.4)
    np.testing.assert_allclose(s.stiffness(ds.freq, labels), 0.4 * b.stiffness(ds.freq, labels), rtol=1e-15)
    np.testing.assert_allclose(s.flexibility(ds.freq, labels), b.flexibility(ds.freq, labels) / 0.4, rtol=1e-15)
    part = s.restrict(slice(10, 20))
    np.testing.assert_allclose(part.stiffness(ds.freq[10:20], labels), 0.4 * b.stiffness(ds.freq, labels)[10:20])
    np.testing.assert_allclose(Scaled(Spring(2e5), 0.5).flexibility(ds.freq[:3], labels), 1e-5, rtol=1e-15)
    with pytest.raises(ValueError, match="must be a Connector"):
        Scaled(2e5, 0.5)
    with pytest.raises(ValueError, match="finite and non-zero"):
        Scaled(b, 0)
