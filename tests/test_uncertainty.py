"""Uncertainty propagation: first-order std against Monte Carlo, where the
linearisation breaks down, coverage of the generator's known H1 noise,
blocked and interface forces, bad input, the confidence band of the plot."""

from __future__ import annotations

import re

import numpy as np
import pytest

import fbsfast
from fbsfast import models
from fbsfast import uncertainty as U
from fbsfast.coupling import paths
from conftest import rel_err
from fbsfast.datasets import road_noise

OUTS = ["B/mic:reri:S", "A/FRLI1:+X"]
INS = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]


@pytest.fixture(scope="module")
def ds():
    return road_noise("S")


def _lines(ds, sl):
    """The road-noise assembly on a few lines (connectors restricted)."""
    asm = fbsfast.Assembly().add("A", ds.A.lines(sl)).add("B", ds.B.lines(sl))
    for a, ad, b, bd, c, name in ds.connections:
        asm.connect(a, ad, b, bd, c.restrict(sl), name=name)
    return asm


def _chains(n_lines=400):
    tc = models.two_chains(n_lines=n_lines)
    la = [f"{k}:+X" for k in range(tc.Y_A.shape[1])]
    lb = [f"{k}:+X" for k in range(tc.Y_B.shape[1])]
    asm = (fbsfast.Assembly().add("A", tc.Y_A, outputs=la, inputs=la, freq=tc.freq)
           .add("B", tc.Y_B, outputs=lb, inputs=lb, freq=tc.freq))
    return asm.connect("A", [la[-1]], "B", [lb[0]])


def test_the_linear_std_agrees_with_monte_carlo_for_small_errors(ds):
    asm = _lines(ds, slice(100, 124))
    unc = {"A": U.FRFUncertainty.relative(asm.substructure("A"), 0.004),
           "B": U.FRFUncertainty.relative(asm.substructure("B"), 0.005)}
    lin = U.propagate(asm, OUTS, INS, unc)
    assert np.allclose(lin.frf.data, asm.couple(OUTS, INS).data, rtol=1e-12, atol=0)
    n = 10_000
    mc = U.monte_carlo(asm, OUTS, INS, unc, n=n, seed=7)
    # the FRF errors are < 1 % (0.4 %, 0.5 %): the small-perturbation regime; the coupled error is
    # larger near the outputs' antiresonances (up to 13 % of |Y_C| here) and a few % typically
    assert np.median(lin.std / np.abs(lin.frf.data)) < 0.05
    ratio = lin.std / mc.std
    # σ̂ of a complex circular Gaussian from n samples: relative standard error 1/(2√n) = 0.5 %
    se = 1 / (2 * np.sqrt(n))
    assert np.max(np.abs(ratio - 1)) < 4.5 * se, (ratio.min(), ratio.max())   # 96 entries: within 4.5 SE
    assert abs(np.median(ratio) - 1) < 1.5 * se
    # the MC mean is the nominal coupling to within its error, the median magnitude too
    assert np.max(np.abs(mc.mean - lin.frf.data) / (mc.std / np.sqrt(n))) < 6
    assert np.allclose(mc.percentile(50.0), np.abs(lin.frf.data), rtol=0.01)


def test_the_linearisation_breaks_down_near_an_interface_singularity():
    asm = _chains()
    outs, ins = ["A/0:+X"], ["B/4:+X"]
    level = 0.05
    unc = {n: U.FRFUncertainty.relative(asm.substructure(n), level) for n in "AB"}
    lin = U.propagate(asm, outs, ins, unc)
    mc = U.monte_carlo(asm, outs, ins, unc, n=10_000, seed=3)
    ratio = (lin.std / mc.std)[:, 0, 0]
    # the interface matrix Cc = H_A[c,c] + H_B[c,c] and its relative perturbation per line
    C = asm.blocks(outs, ins)[0][:, 0, 0]
    sC = np.sqrt(unc["A"].variance[:, -1, -1] + unc["B"].variance[:, 0, 0])
    rel = sC / np.abs(C)
    far, near = rel < 0.1, rel > 0.3
    assert far.sum() > 300 and near.sum() >= 1
    # far from the singularity the linear std is the Monte Carlo one to within ~3 %
    assert np.max(np.abs(ratio[far] - 1)) < 0.03, np.max(np.abs(ratio[far] - 1))
    # near it (a lightly damped coupled resonance: |Cc| ≈ 0.46 σ_C away from zero) the linear
    # std departs: measured lin/MC ≈ 0.70 at the worst line
    worst = int(np.argmax(rel))
    assert ratio[worst] < 0.8, (rel[worst], ratio[worst])
    assert np.max(np.abs(ratio[near] - 1)) > 0.2


def test_coverage_of_the_generators_h1_noise():
    n_avg = 20
    cov_mag, cov_complex = [], []
    for seed in (0, 1):
        ds = road_noise("S", seed=seed, h1_averages=n_avg)
        # the generator's noise follows its stored model: E|δH|²/var = 1
        err = np.abs(ds.B.data - ds.B_exact.data) ** 2 / ds.B_uncertainty.variance
        assert abs(err.mean() - 1) < 0.01
        assert np.allclose(ds.B_uncertainty.variance,
                           U.h1_variance(ds.B_exact, ds.B_coherence, n_avg), rtol=1e-10)
        asm = ds.assembly()                      # the measured-like (noisy) body
        outs = [x for x in ds.compared_outputs if x.startswith("B/")]
        lin = U.propagate(asm, outs, ds.compared_inputs, {"B": ds.B_uncertainty})
        truth = ds.exact.sel(outs, ds.compared_inputs).data
        lo, hi = lin.band(2)
        cov_mag.append(np.mean((np.abs(truth) >= lo) & (np.abs(truth) <= hi)))
        cov_complex.append(np.mean(np.abs(truth - lin.frf.data) <= 2 * lin.std))
    # measured: 95.5 % and 95.1 % of 5120 line·entries inside |Y| ± 2σ/√2 (normal: 95.4 %)
    assert all(0.92 <= c <= 0.98 for c in cov_mag), cov_mag
    # a complex circular error lies within 2σ with probability 1 − e⁻⁴ = 98.2 % (measured 98.1, 98.2 %)
    assert all(0.97 <= c <= 0.99 for c in cov_complex), cov_complex


def test_monte_carlo_is_reproducible_and_common_random_numbers_agree(ds):
    asm = _lines(ds, slice(300, 310))
    unc = {"B": U.FRFUncertainty.relative(asm.substructure("B"), 0.01)}
    a = U.monte_carlo(asm, OUTS[:1], INS, unc, n=400, seed=5, threads=1, keep_samples=True)
    b = U.monte_carlo(asm, OUTS[:1], INS, unc, n=400, seed=5, threads=2, keep_samples=True)
    assert np.array_equal(a.samples, b.samples)
    c = U.monte_carlo(asm, OUTS[:1], INS, unc, n=400, seed=6)
    assert c.samples is None and not np.allclose(c.std, a.std, rtol=1e-12, atol=0)  # another seed, other draws
    # the statistics computed in the core are those of its samples
    mag = np.abs(a.samples)
    assert np.allclose(a.mean, a.samples.mean(axis=0), rtol=1e-12, atol=0)
    assert np.allclose(a.std, np.sqrt(np.mean(np.abs(a.samples - a.mean) ** 2, axis=0)), rtol=1e-10, atol=0)
    assert np.allclose(a.magnitude_std, mag.std(axis=0), rtol=1e-9, atol=0)
    assert np.allclose(a.percentiles, np.percentile(mag, a.q, axis=0), rtol=1e-12, atol=0)
    # each line's samples are its own: the first 5 lines alone give the same draws
    e = U.monte_carlo(_lines(ds, slice(300, 305)), OUTS[:1], INS,
                      {"B": U.FRFUncertainty.relative(_lines(ds, slice(300, 305)).substructure("B"), 0.01)},
                      n=400, seed=5, keep_samples=True)
    assert np.array_equal(e.samples, a.samples[:, :5])
    d = U.monte_carlo(asm, OUTS[:1], INS, unc, n=4000, seed=5, common_random_numbers=True)
    lin = U.propagate(asm, OUTS[:1], INS, unc)
    assert np.max(np.abs(d.std / lin.std - 1)) < 0.05
    assert d.percentiles.shape == (3,) + lin.std.shape and np.all(d.percentile(2.5) <= d.percentile(97.5))


def test_interface_forces_std_matches_a_numpy_monte_carlo():
    asm = _chains(n_lines=60)
    ins = ["A/0:+X", "B/2:+X"]
    unc = {n: U.FRFUncertainty.relative(asm.substructure(n), 0.002) for n in "AB"}
    lam, sd = U.propagate_forces(asm, ins, unc)
    assert np.allclose(lam, asm.forces(ins)[0])
    # numpy reference: λ = (H_A[c,c] + H_B[c,c])⁻¹ (H_A[c, i_A], −H_B[c, i_B]) per sample
    rng = np.random.default_rng(0)
    HA, HB = asm.substructure("A").data, asm.substructure("B").data
    n = 4000
    draws = []
    for _ in range(n):   # test-side reference only
        dA = HA + np.sqrt(unc["A"].variance / 2) * (rng.standard_normal(HA.shape) + 1j * rng.standard_normal(HA.shape))
        dB = HB + np.sqrt(unc["B"].variance / 2) * (rng.standard_normal(HB.shape) + 1j * rng.standard_normal(HB.shape))
        C = dA[:, -1, -1] + dB[:, 0, 0]
        draws.append(np.stack([dA[:, -1, 0], -dB[:, 0, 2]], axis=1) / C[:, None])
    draws = np.array(draws)
    ref = np.sqrt(np.mean(np.abs(draws - draws.mean(0)) ** 2, axis=0))
    assert np.max(np.abs(sd[:, 0, :] / ref - 1)) < 0.06


def test_blocked_force_std_matches_a_numpy_monte_carlo():
    rng = np.random.default_rng(2)
    nf, m, n, cases = 12, 7, 3, 2
    freq = np.linspace(10, 120, nf)
    H = rng.standard_normal((nf, m, n)) + 1j * rng.standard_normal((nf, m, n))
    f_true = rng.standard_normal((nf, n, cases)) + 1j * rng.standard_normal((nf, n, cases))
    u = H @ f_true + 0.05 * (rng.standard_normal((nf, m, cases)) + 1j * rng.standard_normal((nf, m, cases)))
    outs = [f"r{k}:+Z" for k in range(m)]
    ins = [f"b{k}:+Z" for k in range(n)]
    frf = fbsfast.FRF(freq, H, outs, ins, layout="pyfbs")
    resp = fbsfast.Operating(freq, u, outs)
    vH = (0.01 * np.abs(H)) ** 2
    vu = (0.02 * np.abs(u)) ** 2
    res = U.propagate_blocked_forces(frf, resp, frf_uncertainty=vH, response_variance=vu)
    assert np.allclose(res.forces.values, np.linalg.pinv(H) @ u)
    N = 20_000
    dH = np.sqrt(vH / 2)[None] * (rng.standard_normal((N,) + H.shape) + 1j * rng.standard_normal((N,) + H.shape))
    du = np.sqrt(vu / 2)[None] * (rng.standard_normal((N,) + u.shape) + 1j * rng.standard_normal((N,) + u.shape))
    f = np.linalg.pinv(H[None] + dH) @ (u[None] + du)
    ref = np.sqrt(np.mean(np.abs(f - f.mean(0)) ** 2, axis=0))
    assert np.max(np.abs(res.std / ref - 1)) < 0.04, np.max(np.abs(res.std / ref - 1))
    # the residual term matters here (noisy, over-determined): without it the std is too small
    only_u = U.propagate_blocked_forces(frf, resp, response_variance=vu)
    assert np.all(only_u.std <= res.std + 1e-15)
    lo, hi = res.band()
    assert np.all(lo <= np.abs(res.forces.values)) and np.all(hi >= np.abs(res.forces.values))


def test_bad_input_is_named(ds):
    asm = _lines(ds, slice(0, 4))
    B = asm.substructure("B")
    good = U.FRFUncertainty.relative(B, 0.01)
    neg = good.variance.copy()
    neg[2, 1, 3] = -1e-9
    with pytest.raises(ValueError, match=r"variance is negative .* \(2, 1, 3\)"):
        U.FRFUncertainty(neg)
    nan = good.variance.copy()
    nan[0, 0, 1] = np.nan
    with pytest.raises(ValueError, match=r"NaN at \(line, output, input\) \(0, 0, 1\)"):
        U.propagate(asm, OUTS, INS, {"B": nan})
    with pytest.raises(ValueError, match=r"shape \(n_lines, n_outputs, n_inputs\)"):
        U.FRFUncertainty(np.ones((4, 3)))
    with pytest.raises(ValueError, match=r"uncertainty of 'B' has shape \(4, 2, 2\); its FRF has"):
        U.propagate(asm, OUTS, INS, {"B": np.ones((4, 2, 2))})
    with pytest.raises(ValueError, match=r"unknown substructure 'Bx'"):
        U.monte_carlo(asm, OUTS, INS, {"Bx": good}, n=10)
    with pytest.raises(ValueError, match="non-empty dict"):
        U.propagate(asm, OUTS, INS, {})
    with pytest.raises(ValueError, match="unknown output"):
        U.propagate(asm, ["B/nope:+X"], INS, {"B": good})
    with pytest.raises(ValueError, match=r"coherence must be in \(0, 1\]"):
        U.FRFUncertainty.from_coherence(B, 1.2, 10)
    with pytest.raises(ValueError, match="n_averages must be a positive integer"):
        U.h1_variance(B, 0.9, 0)
    with pytest.raises(ValueError, match="n must be an integer >= 2"):
        U.monte_carlo(asm, OUTS, INS, {"B": good}, n=1)
    with pytest.raises(ValueError, match="h1_averages must be a positive integer"):
        road_noise("S", h1_averages=0)
    with pytest.raises(ValueError, match="not with noise"):
        road_noise("S", noise=0.01, h1_averages=10)


def test_frf_figure_draws_the_band(ds):
    pytest.importorskip("matplotlib")
    from fbsfast import plots

    asm = _lines(ds, slice(0, 64))
    lin = U.propagate(asm, OUTS[:1], INS[:1], {"B": U.FRFUncertainty.relative(asm.substructure("B"), 0.05)})
    h, s = lin.frf.data[:, 0, 0], lin.std[:, 0, 0]
    fig = plots.frf_figure(asm.freq, {"coupled": h}, std={"coupled": s}, n_std=2)
    mag = fig.axes[0]
    bands = [c for c in mag.collections if c.get_label() == "coupled ±2σ"]
    assert len(bands) == 1
    y = bands[0].get_paths()[0].vertices[:, 1]
    lo, hi = lin.band(2)
    assert np.isclose(y.max(), plots.to_db(hi[:, 0, 0]).max()) and np.isclose(y.min(), plots.to_db(lo[:, 0, 0]).min())
    with pytest.raises(ValueError, match="not curves"):
        plots.frf_figure(asm.freq, {"coupled": h}, std={"other": s})
    import matplotlib.pyplot as plt

    plt.close("all")


# ------------------------------------------------------------------ lazy relative model, chunks, covariance, gains
def test_a_relative_model_is_lazy_and_propagates_as_its_variance(ds, monkeypatch):
    asm = _lines(ds, slice(40, 60))
    B = asm.substructure("B")
    lazy = U.FRFUncertainty.relative(B, 0.01)
    a = U.propagate(asm, OUTS, INS, {"B": lazy})
    eager = U.FRFUncertainty((0.01 * np.abs(B.data)) ** 2)
    b = U.propagate(asm, OUTS, INS, {"B": eager})
    assert np.allclose(a.std, b.std, rtol=1e-12, atol=0)
    assert np.array_equal(lazy.variance, eager.variance) and not lazy.variance.flags.writeable
    # the line chunks and the sorted-row views do not change the result (one line per chunk)
    monkeypatch.setattr("fbsfast.uncertainty._frf_uncertainty.CHUNK_BYTES", 1)   # where the moments read it
    c = U.propagate(asm, OUTS, INS, {"B": lazy})
    assert np.allclose(c.std, a.std, rtol=1e-12, atol=0)
    assert not np.any(a.std == 0)


def test_a_relative_model_allocates_no_full_size_variance():
    import tracemalloc

    rng = np.random.default_rng(0)
    nf, n_b = 200, 800                                          # a body with many response channels
    freq = np.linspace(10.0, 200.0, nf)
    la, lb = [f"a{k}:+X" for k in range(3)], [f"b{k}:+X" for k in range(n_b)]
    HA = _circular(rng, (nf, 3, 3)) + 3 * np.eye(3)
    HB = _circular(rng, (nf, n_b, 3))
    asm = (fbsfast.Assembly().add("A", HA, outputs=la, inputs=la, freq=freq)
           .add("B", HB, outputs=lb, inputs=lb[:3], freq=freq).connect("A", la[:1], "B", lb[:1]))
    B = asm.substructure("B")
    full = B.data.size * 8                                      # bytes of a full-size variance
    tracemalloc.start()
    lazy = U.FRFUncertainty.relative(B, 0.01)
    a = U.propagate(asm, ["B/b500:+X"], ["A/a1:+X"], {"B": lazy})
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # the model keeps the FRF and the level; the propagation reads only its rows and columns
    assert peak < 0.1 * full, (peak, full)
    b = U.propagate(asm, ["B/b500:+X"], ["A/a1:+X"], {"B": U.FRFUncertainty((0.01 * np.abs(HB)) ** 2)})
    assert np.allclose(a.std, b.std, rtol=1e-12, atol=0)


def test_the_covariance_matches_the_monte_carlo_sample_covariance(ds):
    asm = _lines(ds, slice(120, 130))
    unc = {"A": U.FRFUncertainty.relative(asm.substructure("A"), 0.003),
           "B": U.FRFUncertainty.relative(asm.substructure("B"), 0.004)}
    lin = U.propagate(asm, OUTS, INS, unc, covariance=True)
    nf, p, q = lin.std.shape
    C = lin.covariance
    assert C.shape == (nf, p * q, p * q)
    assert np.allclose(C, np.conj(C.transpose(0, 2, 1)), rtol=0, atol=1e-14 * np.abs(C).max())   # Hermitian
    assert np.allclose(np.einsum("nii->ni", C).real.reshape(nf, p, q), lin.std**2, rtol=1e-12)
    assert np.allclose(U.propagate(asm, OUTS, INS, unc).std, lin.std, rtol=1e-12)
    n = 6000
    mc = U.monte_carlo(asm, OUTS, INS, unc, n=n, seed=11, keep_samples=True)
    y = mc.samples.reshape(n, nf, p * q)
    d = y - y.mean(axis=0)
    S = np.einsum("sna,snb->nab", d, d.conj()) / n
    s = np.sqrt(np.einsum("nii->ni", S).real)
    err = np.abs(S - C) / (s[:, :, None] * s[:, None, :])
    # the sample covariance's standard error is ≤ √2 σ_a σ_b / √n
    assert err.max() < 6 / np.sqrt(n), err.max() * np.sqrt(n)
    # the entries are strongly correlated (the same interface errors reach all of them)
    rho = np.abs(lin.correlation())
    assert rho[:, 0, 1].max() > 0.5


def _numpy_coupled_samples(asm, outs, ins, draws):
    """Test-side reference: Y_C of perturbed FRFs (n, n_lines, ·, ·) per sample by fbsfast.lm_fbs on
    the samples stacked along the line axis (two chains joined at A's last and B's first DoF)."""
    YA, YB = draws["A"], draws["B"]
    n, nf, na, _ = YA.shape
    nb = YB.shape[2]
    Bu = np.zeros((1, na + nb))
    Bu[0, na - 1], Bu[0, na] = 1.0, -1.0
    Y = fbsfast.lm_fbs([YA.reshape(n * nf, na, na), YB.reshape(n * nf, nb, nb)], Bu, method="lu")
    pos = {f"A/{k}:+X": k for k in range(na)} | {f"B/{k}:+X": na + k for k in range(nb)}
    r = [pos[x] for x in outs]
    c = [pos[x] for x in ins]
    return Y[:, r][:, :, c].reshape(n, nf, len(r), len(c))


def _circular(rng, shape):
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2.0)


def test_gain_errors_propagate_with_their_correlation_as_a_numpy_monte_carlo():
    asm = _chains(n_lines=400)
    sl = slice(40, 400, 9)                          # 40 lines
    asm = (fbsfast.Assembly().add("A", asm.substructure("A").lines(sl)).add("B", asm.substructure("B").lines(sl))
           .connect("A", ["3:+X"], "B", ["0:+X"]))
    HA, HB = asm.substructure("A").data, asm.substructure("B").data
    nf = HA.shape[0]
    sA_out = np.array([0.01, 0.02, 0.005, 0.015])                      # per sensor of A
    sB_in = np.linspace(0.004, 0.02, nf)[:, None] * np.array([1.0, 0.5, 2.0, 1.0, 0.7])   # per line and input of B
    uA = U.FRFUncertainty.relative(asm.substructure("A"), 0.002, output_gain=sA_out)
    uB = U.FRFUncertainty.gain(asm.substructure("B"), inputs=sB_in)
    assert uA.has_gains and uB.has_gains and np.allclose(uB.input_gain, sB_in)
    outs, ins = ["A/0:+X", "B/3:+X"], ["A/1:+X", "B/4:+X"]
    lin = U.propagate(asm, outs, ins, {"A": uA, "B": uB}, covariance=True)
    rng = np.random.default_rng(4)
    n = 4000
    eA = _circular(rng, (n, nf, 4)) * sA_out                        # one gain error per (sample, line, sensor)
    dA = np.sqrt(uA.variance) * _circular(rng, (n,) + HA.shape)      # the independent part
    eB = _circular(rng, (n, nf, 5)) * sB_in                         # one per (sample, line, input)
    draws = {"A": HA[None] * (1 + eA[:, :, :, None]) + dA, "B": HB[None] * (1 + eB[:, :, None, :])}
    y = _numpy_coupled_samples(asm, outs, ins, draws)
    assert np.allclose(_numpy_coupled_samples(asm, outs, ins, {"A": HA[None], "B": HB[None]})[0],
                       lin.frf.data, rtol=1e-10)
    d = y - y.mean(axis=0)
    ref = np.sqrt(np.mean(np.abs(d) ** 2, axis=0))
    ratio = lin.std / ref
    se = 1 / (2 * np.sqrt(n))
    assert np.max(np.abs(ratio - 1)) < 5 * se, (ratio.min(), ratio.max())
    assert abs(np.median(ratio) - 1) < 1.5 * se
    p, q = lin.std.shape[1:]
    dd = d.reshape(n, nf, p * q)
    S = np.einsum("sna,snb->nab", dd, dd.conj()) / n
    s = np.sqrt(np.einsum("nii->ni", S).real)
    assert np.max(np.abs(S - lin.covariance) / (s[:, :, None] * s[:, None, :])) < 6 / np.sqrt(n)
    # the gains matter: without them the std is smaller, and a wrong correlation model would not match
    plain = U.propagate(asm, outs, ins, {"A": U.FRFUncertainty.relative(asm.substructure("A"), 0.002)})
    assert np.median(plain.std / lin.std) < 0.5
    marg = U.FRFUncertainty(uA.marginal_variance)                # same entry variances, independent
    indep = U.propagate(asm, outs, ins, {"A": marg, "B": U.FRFUncertainty(uB.marginal_variance)})
    assert np.max(np.abs(indep.std / ref - 1)) > 10 * se
    # the core's Monte Carlo samples the gains too: its std agrees with the numpy one within both MC errors
    mc = U.monte_carlo(asm, outs, ins, {"A": uA, "B": uB}, n=n, seed=2)
    assert np.max(np.abs(mc.std / ref - 1)) < 5 * np.sqrt(2) * se, (mc.std / ref).min()
    mc_indep = U.monte_carlo(asm, outs, ins, {"A": marg, "B": U.FRFUncertainty(uB.marginal_variance)}, n=n, seed=2)
    assert np.max(np.abs(mc_indep.std / ref - 1)) > 10 * se


def test_gain_errors_in_the_interface_forces_match_a_numpy_monte_carlo():
    asm = _chains(n_lines=60)
    ins = ["A/0:+X", "B/2:+X"]
    HA, HB = asm.substructure("A").data, asm.substructure("B").data
    uA = U.FRFUncertainty.gain(asm.substructure("A"), outputs=[0.01, 0.01, 0.02, 0.03], inputs=[0.02, 0, 0, 0.01])
    uB = U.FRFUncertainty.relative(asm.substructure("B"), 0.003, output_gain=[0.02, 0, 0.01, 0, 0])
    lam, sd = U.propagate_forces(asm, ins, {"A": uA, "B": uB})
    rng = np.random.default_rng(1)
    n = 4000
    oA, iA = _circular(rng, (n, 60, 4)) * uA.output_gain, _circular(rng, (n, 60, 4)) * uA.input_gain
    oB = _circular(rng, (n, 60, 5)) * uB.output_gain
    dA = HA[None] * (1 + oA[:, :, :, None]) * (1 + iA[:, :, None, :])
    dB = HB[None] * (1 + oB[:, :, :, None]) + np.sqrt(uB.variance) * _circular(rng, (n,) + HB.shape)
    C = dA[:, :, -1, -1] + dB[:, :, 0, 0]
    draws = np.stack([dA[:, :, -1, 0], -dB[:, :, 0, 2]], axis=2) / C[:, :, None]
    ref = np.sqrt(np.mean(np.abs(draws - draws.mean(0)) ** 2, axis=0))
    assert np.max(np.abs(sd[:, 0, :] / ref - 1)) < 5 / (2 * np.sqrt(n)) + 0.01


def test_bad_gain_input_is_named(ds):
    asm = _lines(ds, slice(0, 4))
    B = asm.substructure("B")
    nf, no, ni = B.data.shape
    with pytest.raises(ValueError, match=rf"output_gain has shape \(3,\); it must be \({no},\) or \({nf}, {no}\)"):
        U.FRFUncertainty.gain(B, outputs=[0.01, 0.02, 0.03])
    with pytest.raises(ValueError, match=r"input_gain is negative \(-0.1\) at channel \(2,\)"):
        U.FRFUncertainty.relative(B, 0.01, input_gain=np.where(np.arange(ni) == 2, -0.1, 0.01))
    with pytest.raises(ValueError, match="give frf= with output_gain"):
        U.FRFUncertainty(np.ones(B.data.shape), output_gain=np.ones(no))
    with pytest.raises(ValueError, match="give outputs= and/or inputs="):
        U.FRFUncertainty.gain(B)
    with pytest.raises(ValueError, match=r"variance has shape \(4, 2, 2\); frf has"):
        U.FRFUncertainty(np.ones((4, 2, 2)), frf=B)
    with pytest.raises(ValueError, match="level must be a finite"):
        U.FRFUncertainty.relative(B, -0.01)
    g = U.FRFUncertainty.gain(B, outputs=np.full(no, 0.01))
    assert np.all(g.variance == 0) and "gains=output" in repr(g)
    with pytest.raises(ValueError, match="frf_uncertainty has gain errors; blocked forces propagate"):
        U.propagate_blocked_forces(B, fbsfast.Operating(B.freq, np.ones((B.n_lines, no, 1)), B.outputs),
                                   frf_uncertainty=g)
    with pytest.raises(ValueError, match="no covariance"):
        U.propagate(asm, OUTS, INS, {"B": g}).correlation()


# ------------------------------------------------------------------ the rest of the chain
def _two_pair_chains(n_lines=40):
    """Two chains joined by two connections (A 3 – B 0, A 2 – B 1): two interface pairs."""
    tc = models.two_chains(n_lines=400)
    sl = slice(30, 400, 400 // n_lines)
    la = [f"{k}:+X" for k in range(4)]
    lb = [f"{k}:+X" for k in range(5)]
    asm = (fbsfast.Assembly().add("A", tc.Y_A[sl], outputs=la, inputs=la, freq=tc.freq[sl])
           .add("B", tc.Y_B[sl], outputs=lb, inputs=lb, freq=tc.freq[sl]))
    return asm.connect("A", ["3:+X"], "B", ["0:+X"], name="c1").connect("A", ["2:+X"], "B", ["1:+X"], name="c2")


def _perturbed(asm, unc, n, rng):
    """Test-side draws of both FRFs: independent part and gains, (n, n_lines, ·, ·)."""
    out = {}
    for name in "AB":
        H = asm.substructure(name).data
        u = unc[name]
        d = np.broadcast_to(H[None], (n,) + H.shape)
        if u.output_gain is not None:
            d = d * (1 + _circular(rng, (n,) + H.shape[:2]) * u.output_gain)[..., None]
        if u.input_gain is not None:
            d = d * (1 + _circular(rng, (n, H.shape[0], H.shape[2])) * u.input_gain)[:, :, None, :]
        out[name] = d + np.sqrt(u.variance) * _circular(rng, (n,) + H.shape)
    return out


def _blockdiag(draws):
    YA, YB = draws["A"], draws["B"]
    n, nf = YA.shape[:2]
    Y = np.zeros((n, nf, 9, 9), dtype=complex)
    Y[:, :, :4, :4], Y[:, :, 4:, 4:] = YA, YB
    return Y


def _ratio_ok(lin, ref, n, k=5.0):
    se = 1 / (2 * np.sqrt(n))
    r = lin / ref
    assert np.max(np.abs(r - 1)) < k * se, (r.min(), r.max())


@pytest.fixture(scope="module")
def chain_unc():
    asm = _two_pair_chains()
    unc = {"A": U.FRFUncertainty.relative(asm.substructure("A"), 0.003, output_gain=[0.01, 0.0, 0.005, 0.01]),
           "B": U.FRFUncertainty.relative(asm.substructure("B"), 0.002, input_gain=np.full(5, 0.008))}
    return asm, unc


def test_motion_and_force_transmissibility_match_a_numpy_monte_carlo(chain_unc):
    asm, unc = chain_unc
    outs, ins = ["A/0:+X", "A/1:+X"], ["B/3:+X", "B/4:+X"]
    lin = U.propagate_transmissibility(asm, ins, unc, kind="motion", outputs=outs, covariance=True)
    assert np.allclose(lin.frf.data, paths.motion_transmissibility(asm, outs, ins).data, rtol=1e-10)
    n = 4000
    Y = _blockdiag(_perturbed(asm, unc, n, np.random.default_rng(8)))
    Bm = np.zeros((2, 9))
    Bm[0, 3], Bm[0, 4], Bm[1, 2], Bm[1, 5] = 1, -1, 1, -1
    Yb = Y @ Bm.T
    Yc = Y - Yb @ np.linalg.solve(Bm @ Yb, Bm @ Y)           # LM-FBS per sample and line (test side)
    io, ii = [0, 1], [7, 8]
    T = Yc[:, :, io][:, :, :, ii] @ np.linalg.inv(Yc[:, :, ii][:, :, :, ii])
    ref = np.sqrt(np.mean(np.abs(T - T.mean(0)) ** 2, axis=0))
    # T divides by the driving points Y_C[i, i]: where their relative error is not small (a driving-point
    # antiresonance: 82 % at 20.5 Hz here) the linearisation does not hold (measured lin/MC = 0.59 there)
    rel = (U.propagate(asm, ins, ins, unc).std / np.abs(asm.couple(ins, ins).data)).max(axis=(1, 2))
    small = rel < 0.1
    assert small.sum() >= 35 and (~small).sum() >= 1
    _ratio_ok(lin.std[small], ref[small], n)
    assert np.min(lin.std[~small] / ref[~small]) < 0.8
    assert lin.covariance.shape == (T.shape[1], 4, 4)
    # the rows share the FRF errors: treating δY_C[o, i] and δY_C[i, i] as independent is wrong here
    Y_oi = U.propagate(asm, outs, ins, unc).std
    assert not np.allclose(lin.std, Y_oi / np.abs(np.diagonal(asm.couple(ins, ins).data, axis1=1, axis2=2))[:, None],
                           rtol=0.05)
    # the interface force transmissibility
    fl = U.propagate_transmissibility(asm, ins, unc, covariance=True)
    lam = np.linalg.solve(Bm @ Yb, Bm @ Y[:, :, :, ii])
    _ratio_ok(fl.std, np.sqrt(np.mean(np.abs(lam - lam.mean(0)) ** 2, axis=0)), n)
    assert np.allclose(fl.std, U.propagate_forces(asm, ins, unc)[1], rtol=1e-10)
    assert fl.frf.outputs == tuple(asm.pair_labels)


def test_response_psd_std_matches_a_numpy_monte_carlo(chain_unc):
    asm, unc = chain_unc
    outs, ins = ["A/0:+X", "B/2:+X"], ["A/1:+X", "B/4:+X"]
    nf = asm.freq.size
    rng = np.random.default_rng(3)
    G = _circular(rng, (nf, 2, 2))
    S_in = G @ np.conj(G.transpose(0, 2, 1)) + np.eye(2)        # a Hermitian input PSD per line
    res = U.propagate_response_psd(asm, outs, ins, S_in, unc, covariance=True)
    assert np.allclose(res.value, paths.response_psd(asm, outs, ins, S_in), rtol=1e-12)
    n = 4000
    Y = _blockdiag(_perturbed(asm, unc, n, np.random.default_rng(9)))
    Bm = np.zeros((2, 9))
    Bm[0, 3], Bm[0, 4], Bm[1, 2], Bm[1, 5] = 1, -1, 1, -1
    Yb = Y @ Bm.T
    Yc = Y - Yb @ np.linalg.solve(Bm @ Yb, Bm @ Y)
    H = Yc[:, :, [0, 6]][:, :, :, [1, 8]]
    S = H @ S_in[None] @ np.conj(np.swapaxes(H, -1, -2))
    _ratio_ok(res.std, np.sqrt(np.mean(np.abs(S - S.mean(0)) ** 2, axis=0)), n)
    assert not res.circular and np.all(np.diagonal(res.std, axis1=1, axis2=2) > 0)
    lo, hi = res.band(2)
    assert np.all(lo <= np.abs(res.value)) and np.all(hi >= np.abs(res.value))
    with pytest.raises(ValueError, match=r"psd has shape \(3, 2\)"):
        U.propagate_response_psd(asm, outs, ins, np.ones((3, 2)), unc)
    with pytest.raises(ValueError, match="excitation must be"):
        U.propagate_response_psd(asm, outs, ins, S_in, unc, excitation="base")


def test_path_contributions_std_matches_a_numpy_monte_carlo(chain_unc):
    asm, unc = chain_unc
    out, ins = "A/0:+X", ["A/1:+X", "B/4:+X"]
    nf = asm.freq.size
    f = _circular(np.random.default_rng(5), (nf, 2))
    res = U.propagate_contributions(asm, out, ins, f, unc)
    pc = res.contributions
    n = 4000
    Y = _blockdiag(_perturbed(asm, unc, n, np.random.default_rng(10)))
    Bm = np.zeros((2, 9))
    Bm[0, 3], Bm[0, 4], Bm[1, 2], Bm[1, 5] = 1, -1, 1, -1
    Yb = Y @ Bm.T
    lam = np.linalg.solve(Bm @ Yb, Bm @ Y[:, :, :, [1, 8]])  # (n, nf, 2 pairs, 2 inputs)

    def split(Y, Yb, lam):
        by_pair = -Yb[:, :, 0, :] * np.einsum("snkq,nq->snk", lam, f)      # −(Y Bᵀ)[o, k] (λ f)_k
        direct = np.einsum("snq,nq->sn", Y[:, :, 0, [1, 8]], f)
        return by_pair, direct, direct + by_pair.sum(axis=2)

    by_pair, direct, total = split(Y, Yb, lam)
    # the nominal decomposition is the reference's (signs and pairs)
    Y0 = _blockdiag({"A": asm.substructure("A").data[None], "B": asm.substructure("B").data[None]})
    Yb0 = Y0 @ Bm.T
    p0, d0, t0 = split(Y0, Yb0, np.linalg.solve(Bm @ Yb0, Bm @ Y0[:, :, :, [1, 8]]))
    assert np.allclose(pc.by_pair, p0[0], rtol=1e-10) and np.allclose(pc.total, t0[0], rtol=1e-10)

    def sd(a):
        return np.sqrt(np.mean(np.abs(a - a.mean(0)) ** 2, axis=0))

    _ratio_ok(res.by_pair_std, sd(by_pair), n)
    _ratio_ok(res.by_connection_std, sd(by_pair), n)            # one pair per connection here
    _ratio_ok(res.total_std, sd(total), n)
    _ratio_ok(res.direct_std, sd(direct), n)
    # the total is Y_C f: its std is the coupled FRF's covariance seen through f
    P = U.propagate(asm, [out], ins, unc, covariance=True)
    assert np.allclose(res.total_std ** 2, np.einsum("na,nab,nb->n", f, P.covariance[:, :, :], f.conj()).real,
                       rtol=1e-9)
    # the pairs are correlated: the total's std is not the root sum of squares of the parts
    rss = np.sqrt(res.direct_std ** 2 + (res.by_pair_std ** 2).sum(axis=1))
    assert np.max(np.abs(res.total_std / rss - 1)) > 0.1


@pytest.mark.parametrize("per_line", [False, True])
def test_vpt_std_is_the_transformation_of_the_frf_errors(per_line):
    from test_vpt import rotation, triax

    from fbsfast import vpt as V

    rng = np.random.default_rng(6)
    origin = np.array([0.3, -0.2, 0.1])
    labels, pos, dirs = triax(origin + 0.05 * rng.standard_normal((4, 3)))
    ch = V.Channels(tuple(labels) + ("far:+Z",), np.vstack([pos, [1.0, 1, 1]]), np.vstack([dirs, [0, 0, 1.0]]),
                    ("A",) * 12 + (None,))
    idir = rng.standard_normal((9, 3))
    imp = V.Channels(tuple(f"I{i}:S" for i in range(9)), origin + 0.05 * rng.standard_normal((9, 3)),
                     idir / np.linalg.norm(idir, axis=1)[:, None], ("A",) * 9)
    nf = 12
    Wu = rng.uniform(0.5, 2.0, (nf, 13)) if per_line else None
    T = V.VPT(ch, imp, V.VirtualPoint("VP", origin, rotation(rng), group="A"), Wu=Wu)
    assert T.per_line == per_line
    H = _circular(rng, (nf, 13, 9))
    frf = fbsfast.FRF(np.arange(1.0, nf + 1), H, ch.labels, imp.labels)
    Au, Af = T.operators()
    Au, Af = (np.broadcast_to(A, (nf,) + A.shape[-2:]) for A in (Au, Af))
    assert np.allclose(np.einsum("nij,njk,nlk->nil", Au, H, Af), T.transform(frf).data, rtol=1e-12)
    u = U.FRFUncertainty.relative(frf, 0.01, output_gain=np.linspace(0, 0.02, 13))
    lin = U.propagate_vpt(T, frf, u, covariance=True)
    n = 4000
    d = H[None] * (1 + _circular(rng, (n, nf, 13)) * u.output_gain)[..., None] \
        + np.sqrt(u.variance) * _circular(rng, (n,) + H.shape)
    y = np.array([T.transform(dk) for dk in d])                 # exactly linear: the MC is the exact std
    _ratio_ok(lin.std, np.sqrt(np.mean(np.abs(y - y.mean(0)) ** 2, axis=0)), n)
    assert np.allclose(np.einsum("nii->ni", lin.covariance).real.reshape(lin.std.shape), lin.std ** 2)
    with pytest.raises(ValueError, match=r"uncertainty has shape \(12, 13, 8\)"):
        U.propagate_vpt(T, frf, np.ones((nf, 13, 8)))
    with pytest.raises(ValueError, match="vpt must be an fbsfast.VPT"):
        U.propagate_vpt(object(), frf, u)


def test_bad_input_of_the_chain_is_named(chain_unc):
    asm, unc = chain_unc
    with pytest.raises(ValueError, match="kind must be 'force' or 'motion'"):
        U.propagate_transmissibility(asm, ["B/4:+X"], unc, kind="road")
    with pytest.raises(ValueError, match="needs outputs"):
        U.propagate_transmissibility(asm, ["B/4:+X"], unc, kind="motion")
    with pytest.raises(ValueError, match="give no outputs"):
        U.propagate_transmissibility(asm, ["B/4:+X"], unc, outputs=["A/0:+X"])
    with pytest.raises(ValueError, match="unknown output"):
        U.propagate_contributions(asm, "A/9:+X", ["B/4:+X"], np.ones((asm.freq.size, 1)), unc)
    with pytest.raises(ValueError, match="unknown substructure 'C'"):
        U.propagate_response_psd(asm, ["A/0:+X"], ["B/4:+X"], np.ones((asm.freq.size, 1)), {"C": unc["A"]})
    with pytest.raises(ValueError, match="gain errors; blocked forces"):
        frf = asm.substructure("A")
        U.propagate_blocked_forces(frf, fbsfast.Operating(frf.freq, np.ones((frf.n_lines, 4, 1)), frf.outputs),
                                   frf_uncertainty=unc["A"])


def test_contributions_figure_draws_the_spread(chain_unc):
    pytest.importorskip("matplotlib")
    from fbsfast import plots

    asm, unc = chain_unc
    f = np.ones((asm.freq.size, 1))
    res = U.propagate_contributions(asm, "A/0:+X", ["B/4:+X"], f, unc)
    pc = res.contributions
    curves = {"total": pc.total, **{n: pc.by_connection[:, k] for k, n in enumerate(pc.connection_names)}}
    sds = {"total": res.total_std, **{n: res.by_connection_std[:, k] for k, n in enumerate(pc.connection_names)}}
    fig = plots.contributions_figure(asm.freq, curves, std=sds, output="A/0:+X")
    bands = [c for c in fig.axes[0].collections if c.get_label().endswith("±2σ")]
    assert len(bands) == 3
    y = bands[0].get_paths()[0].vertices[:, 1]
    lo, hi = plots.band_edges(pc.total, res.total_std, 2)
    assert np.isclose(y.max(), plots.to_db(hi).max()) and np.isclose(y.min(), plots.to_db(lo).min())
    with pytest.raises(ValueError, match="not contributions"):
        plots.contributions_figure(asm.freq, curves, std={"c9": res.total_std})
    import matplotlib.pyplot as plt

    plt.close("all")


def test_assembly_adjoints_read_the_blocks_in_place(ds):
    """``Assembly.adjoints`` (the blocks read in place, what ``propagate`` uses) equals the adjoints of
    the gathered blocks and the coupling, on any thread count; a NaN names its label; a singular
    interface is refused, as for the gathered form."""
    from fbsfast.data.options import SolveOptions

    asm = _lines(ds, slice(40, 72))
    outs = OUTS + ["A/ti_l:INP:+Z"]
    opts = SolveOptions(method="lu", threads=1)
    C, X, Yy, D = asm.blocks(outs, INS)
    a_ref = np.linalg.solve(C.transpose(0, 2, 1), X.transpose(0, 2, 1)).transpose(0, 2, 1)   # x C⁻¹ (numpy)
    want = (D - a_ref @ Yy, a_ref, np.linalg.solve(C, Yy))
    for th in (1, 2):
        got = asm.adjoints(outs, INS, method="lu", threads=th)
        for g, w, name in zip(got, want, ("Y_C", "a", "b")):
            assert np.max(np.abs(g - w)) <= 1e-13 * np.max(np.abs(w)), name
    assert np.allclose(got[0], asm.couple(outs, INS, method="lu").data, rtol=1e-12, atol=0)
    # a = x C⁻¹, b = C⁻¹ y from the blocks, by numpy
    assert np.allclose(got[1], np.linalg.solve(C.transpose(0, 2, 1), X.transpose(0, 2, 1)).transpose(0, 2, 1),
                       rtol=1e-10, atol=1e-14 * np.abs(got[1]).max())
    assert np.allclose(got[2], np.linalg.solve(C, Yy), rtol=1e-10, atol=1e-14 * np.abs(got[2]).max())
    # a NaN in B's data is named with its label, as by the coupling
    bad = _lines(ds, slice(40, 72))
    B = bad.substructure("B")
    data = B.data.copy()
    iface = bad.interface_dofs("B")[0]
    data[5, B.output_index([iface])[0], B.input_index([iface])[0]] = np.nan
    bad2 = fbsfast.Assembly().add("A", bad.substructure("A")).add(
        "B", fbsfast.FRF(B.freq, data, B.outputs, B.inputs))
    for a, ad, b_, bd, c, name in ds.connections:
        bad2.connect(a, ad, b_, bd, c.restrict(slice(40, 72)), name=name)
    with pytest.raises(ValueError, match=rf"'B'.*{re.escape(iface)}.*not finite at line 5"):
        bad2.adjoints(outs, INS, options=opts)
    # a singular interface (two connections of the same DoF pair) is refused
    chains = _chains(n_lines=8)
    twice = chains.connect("A", ["0:+X"], "B", ["1:+X"]).connect("A", ["0:+X"], "B", ["1:+X"])
    with pytest.raises(Exception, match="invertible"):
        twice.adjoints(["A/1:+X"], ["B/4:+X"], method="svd", rtol=1e-10)


def test_core_monte_carlo_refuses_arrays_in_fortran_order(ds, monkeypatch):
    """A direct caller of the core's Monte Carlo (``CouplingProblem.monte_carlo``) handing an F-ordered
    array (which the core would read in C order) gets an error naming it, not silently wrong statistics."""
    asm = _lines(ds, slice(0, 4))
    unc = {"B": U.FRFUncertainty.relative(asm.substructure("B"), 0.01)}
    seen = {}
    real = type(asm).sampled_statistics

    def spy(self, *args):
        seen["args"] = args
        return real(self, *args)

    monkeypatch.setattr(type(asm), "sampled_statistics", spy)
    U.monte_carlo(asm, OUTS[:1], INS, unc, n=10, seed=1)
    outs, ins, parts, *rest = seen["args"]
    part = list(parts[0])
    std = part[6]
    assert std.ndim == 3 and std.shape[1] > 1 and std.shape[2] > 1
    part[6] = np.asfortranarray(std)                      # the same values, the other order
    rows, _ = asm.dof_indices(outs, "output")
    cols, _ = asm.dof_indices(ins, "input")
    with pytest.raises(ValueError, match="std must be C-contiguous"):
        asm.problem().monte_carlo(rows, cols, [tuple(part)], *rest)


def test_sweeps_and_monte_carlo_read_the_problem_in_place(ds, monkeypatch):
    """The sweep and the Monte Carlo ask the frozen coupling problem, which
    reads each line's blocks in place: no ``Cc, x, y, D`` stacks are gathered
    to numpy (``Assembly.blocks`` is never called); each variant equals its own
    coupling, and the Monte Carlo samples the nominal coupling."""
    asm = _lines(ds, slice(0, 6))
    spring = next(c.name for c in asm.connections if isinstance(c.connector, fbsfast.Spring))
    unc = {"B": U.FRFUncertainty.relative(asm.substructure("B"), 0.01)}
    variants = [{f"stiffness.{spring}": k} for k in (1e5, 1e6)]
    C, X, Yy, D = asm.blocks(OUTS, INS)          # the reference's gathered stacks, taken before
    # the Monte Carlo's reference: the gathered-block kernel on the same parts and seed
    seen = {}
    real = type(asm).sampled_statistics

    def spy(self, *args):
        seen["args"] = args
        return real(self, *args)

    def no_gather(self, *a, **k):
        raise AssertionError("blocks gathered to numpy")

    monkeypatch.setattr(type(asm), "sampled_statistics", spy)
    monkeypatch.setattr(type(asm), "blocks", no_gather)
    sw = asm.sweep(OUTS, INS, variants, method="lu")
    mc = U.monte_carlo(asm, OUTS, INS, unc, n=16, seed=3)
    monkeypatch.undo()
    for v, var in enumerate(variants):
        one = asm.replace(connectors={spring: fbsfast.Spring(var[f"stiffness.{spring}"])}).couple(OUTS, INS)
        assert np.allclose(sw.data[v], one.data, rtol=1e-10, atol=0)
    # the in-place samples are couplings of the perturbed blocks: their mean is the nominal
    # coupling to the sampling error, and a vanishing error samples the nominal itself
    assert seen["args"][3] == 16
    mean = mc.mean.data if hasattr(mc.mean, "data") else mc.mean
    nominal = asm.couple(OUTS, INS).data
    assert np.max(np.abs(mean - nominal)) < 0.05 * np.max(np.abs(nominal))
    tiny = U.monte_carlo(asm, OUTS, INS, {"B": U.FRFUncertainty.relative(asm.substructure("B"), 1e-12)},
                         n=4, seed=3)
    tm = tiny.mean.data if hasattr(tiny.mean, "data") else tiny.mean
    assert np.allclose(tm, nominal, rtol=1e-9, atol=1e-12 * np.abs(nominal).max())
    assert np.array_equal(np.asarray(C), np.asarray(asm.blocks(OUTS, INS)[0]))   # the problem unchanged


# ------------------------------------------------------------------ issue 31 C2
def _chain_at(scale, n_lines=12):
    tc = models.two_chains(n_lines=n_lines)
    la = [f"{k}:+X" for k in range(tc.Y_A.shape[1])]
    lb = [f"{k}:+X" for k in range(tc.Y_B.shape[1])]
    asm = (fbsfast.Assembly().add("A", tc.Y_A * scale, outputs=la, inputs=la, freq=tc.freq)
           .add("B", tc.Y_B * scale, outputs=lb, inputs=lb, freq=tc.freq))
    return asm.connect("A", [la[-1]], "B", [lb[0]])


def test_bad_arguments_of_the_entry_points_are_value_errors_naming_them():
    """Issue 31 C2: ``relative(B, 1e300)`` passed and ``propagate`` raised
    OverflowError; ``response_variance=np.inf`` gave "forces is not finite",
    ``=1j`` a TypeError."""
    rng = np.random.default_rng(0)
    f = np.arange(1, 9) * 10.0
    H = rng.standard_normal((8, 6, 3)) + 1j * rng.standard_normal((8, 6, 3))
    F = rng.standard_normal((8, 3, 2)) + 1j * rng.standard_normal((8, 3, 2))
    B = fbsfast.FRF(f, H, [f"o{i}:+Z" for i in range(6)], [f"b{i}:+Z" for i in range(3)])
    resp = fbsfast.Operating(f, H @ F, B.outputs)
    asm = _chain_at(1.0)
    A = asm.substructure("A")
    cases = [
        ("level must be a finite", lambda: U.FRFUncertainty.relative(B, np.inf)),
        ("level must be a finite", lambda: U.FRFUncertainty.relative(B, 0.01j)),
        ("level=1e+300: the error's std", lambda: U.FRFUncertainty.relative(B.data * 1e10, 1e300)),
        ("response_variance is infinite", lambda: U.propagate_blocked_forces(B, resp, response_variance=np.inf)),
        ("response_variance must be real", lambda: U.propagate_blocked_forces(B, resp, response_variance=1j)),
        ("response_variance must be a numeric", lambda: U.propagate_blocked_forces(B, resp, response_variance="a")),
        ("response_variance is negative", lambda: U.propagate_blocked_forces(B, resp, response_variance=-1.0)),
        ("frf_uncertainty: variance is infinite",
         lambda: U.propagate_blocked_forces(B, resp, frf_uncertainty=np.full(H.shape, np.inf))),
        ("std: the std 1e+200", lambda: U.FRFUncertainty.from_std(np.full(H.shape, 1e200))),
        ("std: the std 1e-200", lambda: U.FRFUncertainty.from_std(np.full(H.shape, 1e-200))),
        ("frf: the std", lambda: U.FRFUncertainty.from_coherence(B.data * 1e-200, 0.9, 10)),
        ("std must be real", lambda: U.FRFUncertainty.from_std(np.full(H.shape, 1j))),
        ("coherence must be real", lambda: U.h1_variance(B, 0.5j, 3)),
        ("output_gain must be real", lambda: U.FRFUncertainty.gain(B, outputs=np.full(6, 0.01j))),
        ("variance must be real", lambda: U.FRFUncertainty(np.full(H.shape, 1j))),
        ("q must be", lambda: U.monte_carlo(asm, ["A/0:+X"], ["B/4:+X"], {"A": np.ones(A.data.shape)}, n=4,
                                            q=["a"])),
        ("spectrum has shape", lambda: U.propagate_contributions(asm, "A/0:+X", ["B/4:+X"], np.ones(5),
                                                                 {"A": U.FRFUncertainty.relative(A, 0.01)})),
    ]
    for what, call in cases:
        with pytest.raises(ValueError, match=re.escape(what)):
            call()
    # relative(B, 1e300): its std is finite, and so is the propagation (it overflowed in level**2)
    sd = U.propagate(asm, ["A/0:+X"], ["B/4:+X"], {"A": U.FRFUncertainty.relative(A, 1e300)}).std
    assert np.all(np.isfinite(sd)) and np.all(sd > 0)
    # a relative level whose variance overflows is allowed where its std does not: propagate needs no variance
    big = U.FRFUncertainty.relative(B, 1e160)
    with pytest.raises(ValueError, match=r"overflows float64.*read \.std"):
        big.variance
    assert np.all(np.isfinite(big.std))


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e-150, 1e150, 1e300])
def test_the_propagation_is_invariant_under_scaling_the_frfs(scale):
    """Issue 31 C2: the moments are formed in units of the largest error
    (a power of two), so σ(s·H) = s·σ(H) from 1e-300 to 1e300 (the
    variances alone hold only stds of 1e-154 … 1e154)."""
    ref_asm, asm = _chain_at(1.0), _chain_at(scale)
    outs, ins = ["A/0:+X", "B/3:+X"], ["B/4:+X", "A/1:+X"]

    def models_of(a):
        return {"A": U.FRFUncertainty.relative(a.substructure("A"), 0.01),
                "B": U.FRFUncertainty.relative(a.substructure("B"), 0.02, output_gain=np.full(5, 0.01))}

    def run(a):
        u = models_of(a)
        return (U.propagate(a, outs, ins, u).std, U.propagate_forces(a, ins, u)[1],
                U.propagate_transmissibility(a, ["B/3:+X"], u, kind="motion", outputs=["A/0:+X"]).std,
                U.propagate_contributions(a, "A/0:+X", ins, np.ones((12, 2)), u).total_std)

    units = (scale, 1.0, 1.0, scale)     # Y_C and contributions scale, forces and transmissibilities do not
    for got, want, s in zip(run(asm), run(ref_asm), units):
        assert np.all(np.isfinite(got)) and np.max(want) > 0
        assert rel_err(got / s, want) < 1e-13
    # blocked forces: X has the inverse scale, the errors the FRF's
    rng = np.random.default_rng(1)
    H = rng.standard_normal((6, 5, 2)) + 1j * rng.standard_normal((6, 5, 2))
    u = H @ (rng.standard_normal((6, 2, 1)) + 0j) + 0.01 * rng.standard_normal((6, 5, 1))
    labels_o, labels_i = [f"r{k}:+Z" for k in range(5)], ["b0:+Z", "b1:+Z"]
    freq = np.arange(1, 7) * 10.0

    def forces(s):
        frf = fbsfast.FRF(freq, H * s, labels_o, labels_i, layout="pyfbs")
        return U.propagate_blocked_forces(frf, fbsfast.Operating(freq, u * s, labels_o),
                                          frf_uncertainty=U.FRFUncertainty.relative(frf, 0.01)).std

    assert rel_err(forces(scale), forces(1.0)) < 1e-12
    # Monte Carlo: the core accumulates each line's statistics in units of its scale (a power of two), so
    # the same draws give s times the statistics (the squared deviations under- or overflowed beyond 1e±154)
    mc0 = U.monte_carlo(ref_asm, outs, ins, models_of(ref_asm), n=64, seed=3)
    mc = U.monte_carlo(asm, outs, ins, models_of(asm), n=64, seed=3)
    for got, want in ((mc.mean, mc0.mean), (mc.std, mc0.std), (mc.magnitude_std, mc0.magnitude_std),
                      (mc.percentiles, mc0.percentiles)):
        assert np.all(np.isfinite(got)) and np.max(np.abs(want)) > 0
        assert np.max(np.abs(got / scale - want)) <= 1e-10 * np.max(np.abs(want))
