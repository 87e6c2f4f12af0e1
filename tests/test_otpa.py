"""Operational TPA (:mod:`fbsfast.tpa.otpa`): the truncated transmissibility
against an independent numpy eigen-decomposition of the reference CSD, the
contributions summing to the synthesis, time data through the Welch front
end against the filters' exact FRFs, and on the road-noise generator: every
path referenced (force references, independent sources) against the exact
component-TPA contributions ``Y_C[t, b_j] f_j``, the acceleration
references of the generator's own run (synthesis exact, contributions per
reference not the physical split), cross-talk cancellation on held-out
cases, and a missing path against the closed-form error it makes; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from fbsfast import Operating, measure, tpa
from fbsfast.datasets import road_noise
from conftest import crandn, rel_err

EDGES = [20.0, 50.0, 100.0, 200.0, 400.0, 500.0]


def numpy_otpa(Grr, Gtr, rtol=None, k=None):
    """``T = G_tr U_k Λ_k⁻¹ U_kᴴ`` by numpy's eigh of the reference CSD,
    keeping ``√λ_i > rtol √λ_1`` or ``k`` components; and the counts kept."""
    lam, U = np.linalg.eigh(Grr)
    lam, U = lam[:, ::-1], U[:, :, ::-1]
    if k is None:
        keep = np.sqrt(np.maximum(lam, 0)) > rtol * np.sqrt(lam[:, :1])
    else:
        keep = np.arange(lam.shape[1])[None, :] < k
    keep = np.broadcast_to(keep, lam.shape)
    inv = np.where(keep, 1 / np.where(keep, lam, 1), 0)
    return (Gtr @ U) * inv[:, None, :] @ U.conj().transpose(0, 2, 1), keep.sum(axis=1)


@pytest.fixture
def mixed(rng):
    """Spectra of 5 references and 2 targets over 12 cases, driven by 4
    independent sources plus a weak fifth one (a cross-talk-like small
    principal component)."""
    nl, nc = 16, 12
    src = crandn(rng, (nl, 5, nc)) * np.array([1.0, 0.7, 0.4, 0.3, 1e-3])[None, :, None]
    ur = crandn(rng, (nl, 5, 5)) @ src
    ut = crandn(rng, (nl, 2, 5)) @ src
    freq = np.arange(1.0, nl + 1)
    labels = [f"r{j}:+Z" for j in range(5)] + ["mic1:S", "mic2:S"]
    return Operating.spectra(freq, np.concatenate([ur, ut], axis=1), labels, quantity="mixed"), labels[:5], labels[5:]


@pytest.mark.parametrize("rule", [dict(rtol=1e-2), dict(rtol=0.0), dict(n_components=2)])
def test_transmissibility_equals_the_truncated_numpy_formula(mixed, rule):
    op, refs, tgts = mixed
    r = tpa.otpa(op, refs, tgts, **rule)
    S = op.to_csd().data
    ri, ti = op.channel_index(refs), op.channel_index(tgts)
    T, kept = numpy_otpa(S[:, ri][:, :, ri], S[:, ti][:, :, ri], rule.get("rtol"), rule.get("n_components"))
    # every component kept (σ_5/σ_1 ≈ 1e-3): the CSD squares that condition, and numpy's eigh of it is
    # good to about 1e-16 · 1e8; the spectra's own pseudo-inverse is the sharper reference there
    csd_tol = 1e-5 if rule.get("rtol") == 0.0 else 1e-10
    assert rel_err(r.T, T) < csd_tol
    assert np.array_equal(r.n_components, kept)
    if rule.get("rtol") == 0.0:
        assert rel_err(r.T, op.sel(tgts).data @ np.linalg.pinv(op.sel(refs).data)) < 1e-10
    if rule.get("rtol") == 1e-2:
        assert np.all(r.n_components == 4)          # the 1e-3 source is cancelled, per line
    # the same from the CSD of references and targets
    rc = tpa.otpa(op.to_csd(), refs, tgts, **rule)
    assert np.array_equal(rc.n_components, kept)
    assert rel_err(rc.T, T) < 100 * csd_tol
    assert "components" in repr(r)


@pytest.mark.parametrize("scale", [1e-140, 2.0**-400, 1e140])
def test_transmissibility_is_scale_free(mixed, scale):
    """References and targets scaled apart (other units on each side): T scales by their ratio, the
    components kept do not change, in the spectra and the CSD form."""
    op, refs, tgts = mixed
    base = tpa.otpa(op, refs, tgts, rtol=1e-2)
    r, rc = (tpa.otpa(o, refs, tgts, rtol=1e-2) for o in (_scaled(op, refs, tgts, scale),
                                                          _scaled(op, refs, tgts, scale).to_csd()))
    for x, tol in ((r, 1e-12), (rc, 1e-8)):
        assert rel_err(x.T, base.T * 2.0 ** -3) < tol
        assert np.array_equal(x.n_components, base.n_components)
        assert rel_err(x.singular_values, base.singular_values * scale) < tol


def _scaled(op, refs, tgts, scale):
    d = op.data.copy()
    d[:, op.channel_index(refs)] *= scale
    d[:, op.channel_index(tgts)] *= 2.0 ** -3 * scale
    return Operating.spectra(op.freq, d, op.channels, quantity="mixed")


@pytest.mark.parametrize("scale, way", [(1e-300, "underflows"), (2.0**-1070, "underflows"), (1e300, "overflows")])
def test_powers_beyond_float64_are_refused_naming_the_channel(mixed, scale, way):
    """Before: NaN transmissibilities at 2^-1070, target powers of 0 or inf (and dB of them) at 1e∓300."""
    op, refs, tgts = mixed
    s = _scaled(op, refs, tgts, scale)
    with pytest.raises(ValueError, match=f"the power of channel 'mic1:S' {way} float64 at line 0"):
        tpa.otpa(s, refs, tgts)
    with pytest.raises(ValueError, match=f"the power of channel 'r0:\\+Z' {way} float64 at line 0"):
        s.to_csd()


def test_contributions_sum_to_the_synthesis(mixed):
    op, refs, tgts = mixed
    for data in (op, op.to_csd()):
        r = tpa.otpa(data, refs, tgts, rtol=1e-2)
        c = r.contributions()
        syn = r.synthesis()
        total = c.total()
        if r.kind == "csd":
            syn = np.einsum("kii->ki", syn).real
        assert rel_err(total, syn) < 1e-12
        assert c.forces == tuple(refs) and c.targets == tuple(tgts)
        assert len(c.ranking(tgts[0])) == len(refs)
    # all components kept and as many independent sources as references: the fit is exact
    full = tpa.otpa(op, refs, tgts, rtol=0.0)
    assert np.abs(full.error_db()).max() < 1e-6


def test_time_data_through_the_welch_front_end(rng):
    """References driven by 4 white sources, targets through FIR filters of
    the references: ``T`` from :func:`fbsfast.measure.spectra` equals the
    filters' FRFs (H1 of a noiseless record: leakage of the 8-tap filters
    in 1024-sample segments only)."""
    fs, n = 1024.0, 1024 * 96
    src = rng.standard_normal((4, n))
    x = rng.standard_normal((3, 4)) @ src
    taps = rng.standard_normal((2, 3, 8)) * np.exp(-np.arange(8) / 3.0)
    y = np.stack([sum(np.convolve(x[j], taps[i, j])[:n] for j in range(3)) for i in range(2)])
    sp = measure.spectra(np.vstack([x, y]), fs, references=[0, 1, 2], responses=[3, 4], nperseg=1024,
                         noverlap=512, full_csd=True)
    r = tpa.otpa(sp, rtol=0.0)
    H = np.fft.rfft(taps, n=1024, axis=2).transpose(2, 0, 1)
    band = slice(1, -1)
    assert r.references == ("ref0", "ref1", "ref2") and r.targets == ("resp0", "resp1")
    assert rel_err(r.T[band], H[band]) < 0.02
    assert np.abs(r.error_db()[band]).max() < 0.2


# ------------------------------------------------------------------ the road-noise generator


@pytest.fixture(scope="module")
def ds():
    return road_noise("S", seed=3)


@pytest.fixture(scope="module")
def run(ds):
    return ds.operating(n_cases=48, seed=1)


@pytest.fixture(scope="module")
def Yc(ds, run):
    """The coupled vehicle's FRFs from the blocked-force DoFs to the targets (the component-TPA paths)."""
    return ds.assembly().couple(run.targets, run.interface).data


def independent_forces(run, n_cases, seed):
    """Blocked forces of as many independent sources as paths: each DoF with
    the generator's blocked auto-spectrum and its own random phases."""
    df = run.freq[1] - run.freq[0]
    amp = np.sqrt(np.einsum("kii->ki", run.blocked_csd).real * df)
    g = np.random.default_rng(seed)
    return amp[:, :, None] * crandn(g, (run.freq.size, len(run.interface), n_cases)) / np.sqrt(2)


def band_power(x, freq):
    """Power per band of ``(n_lines, ..., n_cases)`` spectra: mean over cases, summed over the band's lines."""
    idx = np.digitize(freq, EDGES) - 1
    p = np.mean(np.abs(x) ** 2, axis=-1)
    return np.stack([p[idx == b].sum(axis=0) for b in range(len(EDGES) - 1)])


def noisy(a, level, g):
    return a * (1 + level * crandn(g, a.shape) / np.sqrt(2))


@pytest.mark.parametrize("noise", [0.0, 0.01])
def test_every_path_referenced_matches_component_tpa(run, Yc, noise):
    """Force references at every blocked-force DoF, independent sources:
    ``T`` is the FRF ``Y_C[t, b]`` and each reference's contribution is the
    exact component-TPA contribution ``Y_C[t, b_j] f_j``. Noiseless: to
    rounding; 1 % noise on every channel: within 1 dB per band for every
    path within 20 dB of the band's total (a path 40–70 dB down sits under
    the noise floor of the targets and is not resolved)."""
    f = independent_forces(run, 48, seed=5)
    ut = Yc @ f
    g = np.random.default_rng(7)
    data = np.concatenate([noisy(f, noise, g), noisy(ut, noise, g)], axis=1) if noise else np.concatenate([f, ut], 1)
    op = Operating.spectra(run.freq, data, run.interface + run.targets, quantity="mixed")
    r = tpa.otpa(op, run.interface, run.targets)
    assert np.all(r.n_components == len(run.interface))
    exact = Yc[:, :, :, None] * f[:, None, :, :]            # component TPA: (lines, targets, paths, cases)
    got = r.contributions().data
    pe, po = band_power(exact, run.freq), band_power(got, run.freq)
    err = 10 * np.log10(po / pe)
    if noise == 0:
        assert rel_err(r.T, Yc) < 1e-9
        assert np.abs(err).max() < 1e-8
    else:
        dominant = pe > 0.01 * band_power(ut, run.freq)[:, :, None]
        assert dominant.sum() > 40
        assert np.abs(err[dominant]).max() < 1.0, np.abs(err[dominant]).max()
        assert np.abs(r.band_error_db(EDGES)[0]).max() < 0.1


def test_acceleration_references_synthesise_but_do_not_split_like_the_paths(run, Yc):
    """The generator's own run: two patch loads drive every path, the body
    accelerations (here displacements) at the mounts are the references.
    Two principal components on every line; the targets are synthesised to
    rounding — but ``T`` is unique only on the two-dimensional span of the
    data: another exact ``T`` (plus any null-space term) gives the same
    synthesis and other contributions, so the per-reference split is not
    component TPA's per-path one (it differs by several dB)."""
    refs = run.indicators[:len(run.interface)]       # the body-side interface DoFs
    r = tpa.otpa(run.responses_exact, refs, run.targets)
    assert np.all(r.n_components == 2)
    be, _ = r.band_error_db(EDGES)
    assert np.abs(be).max() < 1e-8
    exact = band_power(Yc[:, :, :, None] * run.blocked_forces[:, None], run.freq)
    otpa_paths = band_power(r.contributions().data, run.freq)
    assert np.abs(10 * np.log10(otpa_paths / exact)).max() > 3.0
    # a T of the same data: add a term that annihilates the references' span
    Ur = run.responses_exact.sel(refs).data
    U = np.linalg.svd(Ur)[0]
    null = U[:, :, 2:] @ U[:, :, 2:].conj().transpose(0, 2, 1)
    T2 = r.T + crandn(np.random.default_rng(1), r.T.shape) @ null * np.abs(r.T).mean()
    assert rel_err(T2 @ Ur, r.T @ Ur) < 1e-9
    assert rel_err(T2, r.T) > 0.1


def test_principal_components_cancel_noise_on_held_out_cases(ds):
    """2 % noise on every channel: fit on 24 cases, predict the 24 others.
    Keeping the two principal components (the two sources) predicts the
    held-out targets better than the full inverse, which fits the noise."""
    noisy_run = ds.operating(n_cases=48, seed=1, noise=0.02)
    refs = noisy_run.indicators[:len(noisy_run.interface)]
    cases = noisy_run.responses.cases
    fit = noisy_run.responses.sel(cases=cases[:24])
    test_u = noisy_run.responses.sel(refs, cases[24:]).data
    truth = noisy_run.responses_exact.sel(noisy_run.targets, cases[24:]).data

    def held_out(**rule):
        T = tpa.otpa(fit, refs, noisy_run.targets, **rule).T
        return np.median(np.linalg.norm(T @ test_u - truth, axis=(1, 2)) / np.linalg.norm(truth, axis=(1, 2)))

    full, pca = held_out(rtol=0.0), held_out(n_components=2)
    assert pca < 0.75 * full, (pca, full)


def test_a_missing_path_is_attributed_to_the_correlated_references(run, Yc):
    """Partially coherent sources (the generator's two patch loads plus 30 %
    independent per DoF), force references without the first connection's
    three DoFs. The transmissibility of the kept references is
    ``Y_rem + Y_miss G_mr G_rr⁻¹`` (the coherent part of the missing path
    attributed to them) and the synthesis loses ``Y_miss`` times the missing
    forces' part not coherent with the kept ones (their conditioned
    spectra): both against these closed forms, and the error in dB per band."""
    f = run.blocked_forces + 0.3 * independent_forces(run, run.n_cases, seed=11)
    ut = Yc @ f
    op = Operating.spectra(run.freq, np.concatenate([f, ut], 1), run.interface + run.targets, quantity="mixed")
    miss = [0, 1, 2]
    keep = [j for j in range(len(run.interface)) if j not in miss]
    refs = [run.interface[j] for j in keep]
    r = tpa.otpa(op, refs, run.targets, rtol=0.0)
    G = f @ f.conj().transpose(0, 2, 1) / f.shape[2]
    A = G[:, miss][:, :, keep] @ np.linalg.inv(G[:, keep][:, :, keep])       # G_mr G_rr⁻¹
    assert rel_err(r.T, Yc[:, :, keep] + Yc[:, :, miss] @ A) < 1e-8
    lost = Yc[:, :, miss] @ (f[:, miss] - A @ f[:, keep])
    assert rel_err(ut - r.synthesis(), lost) < 1e-7
    err, _ = r.band_error_db(EDGES)
    predicted = 10 * np.log10(band_power(ut - lost, run.freq) / band_power(ut, run.freq))
    assert np.allclose(err, predicted, atol=1e-6)
    assert err.min() < -0.5                 # the synthesis misses energy where the path matters
    # the kept references carry more than their exact share: the missing path's coherent part
    exact_kept = band_power(Yc[:, :, keep, None] * f[:, None, keep], run.freq).sum(axis=2)
    otpa_kept = band_power(r.contributions().data, run.freq).sum(axis=2)
    assert np.any(otpa_kept > 1.2 * exact_kept)
    # every path referenced: no error
    complete = tpa.otpa(op, run.interface, run.targets, rtol=0.0)
    assert np.abs(complete.band_error_db(EDGES)[0]).max() < 1e-8


def test_missing_acceleration_references_go_unnoticed_in_the_synthesis(run):
    """The pitfall of OTPA: with two sources behind every path, the body
    references of the other connections still span the data, so leaving a
    connection's references out changes nothing in the synthesis — only the
    contributions, which move to the correlated references."""
    refs = run.indicators[:len(run.interface)]
    r = tpa.otpa(run.responses_exact, refs[3:], run.targets)
    assert np.abs(r.band_error_db(EDGES)[0]).max() < 1e-6


# ------------------------------------------------------------------ bad input


def test_bad_input_is_a_clear_error(mixed):
    op, refs, tgts = mixed
    with pytest.raises(ValueError, match="undetermined"):
        tpa.otpa(op.sel(cases=op.cases[:4]), refs, tgts)
    with pytest.raises(ValueError, match="'nope:S' is not in the operating data"):
        tpa.otpa(op, refs, ["nope:S"])
    with pytest.raises(ValueError, match="both a reference and a target"):
        tpa.otpa(op, refs, [refs[0]])
    with pytest.raises(ValueError, match="twice"):
        tpa.otpa(op, refs + refs[:1], tgts)
    with pytest.raises(ValueError, match="rtol or n_components"):
        tpa.otpa(op, refs, tgts, rtol=0.1, n_components=2)
    with pytest.raises(ValueError, match="n_components must be an integer from 1 to the 5"):
        tpa.otpa(op, refs, tgts, n_components=6)
    with pytest.raises(ValueError, match=r"rtol must be a number in \[0, 1\)"):
        tpa.otpa(op, refs, tgts, rtol=-1.0)
    # the targets separately, on other lines or other cases
    shifted = Operating.spectra(op.freq + 0.5, op.sel(tgts).data, tgts, quantity="mixed")
    with pytest.raises(ValueError, match="target_data vs data"):
        tpa.otpa(op.sel(refs), refs, tgts, target_data=shifted)
    other = Operating.spectra(op.freq, op.sel(tgts).data, tgts, [f"run{j}" for j in range(op.n_cases)])
    with pytest.raises(ValueError, match="cases"):
        tpa.otpa(op.sel(refs), refs, tgts, target_data=other)
    ok = tpa.otpa(op.sel(refs), refs, tgts, target_data=op.sel(tgts), rtol=1e-2)
    assert rel_err(ok.T, tpa.otpa(op, refs, tgts, rtol=1e-2).T) < 1e-14
    with pytest.raises(ValueError, match="bands"):
        ok.band_error_db([5.2, 5.8])
    with pytest.raises(ValueError, match="must be an fbsfast.Operating"):
        tpa.otpa(np.zeros((3, 3, 3)), refs, tgts)


def test_a_csd_that_is_not_positive_semi_definite_is_refused(mixed):
    op, refs, tgts = mixed
    S = op.to_csd().data.copy()
    # Hermitian with a positive diagonal, yet indefinite on line 3: a cross term larger than the autos allow
    S[3, 0, 1] = S[3, 1, 0] = 10 * np.sqrt(S[3, 0, 0].real * S[3, 1, 1].real)
    bad = Operating.csd(op.freq, S, op.channels, quantity="mixed")
    with pytest.raises(ValueError, match=r"not positive semi-definite at line 3 \(4 Hz\)"):
        tpa.otpa(bad, refs, tgts)


def test_otpa_figure_headless(mixed, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    op, refs, tgts = mixed
    r = tpa.otpa(op, refs, tgts, rtol=1e-2)
    fig = r.plot(target=tgts[1], path=tmp_path / "otpa.png", close=True)
    assert (tmp_path / "otpa.png").stat().st_size > 0
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels[1] == "components kept" and tgts[1] in labels[2]
