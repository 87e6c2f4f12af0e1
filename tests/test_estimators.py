"""H2, Hv, the partial coherences and the random error of H1 (issue 32, point 3).

- on MIMO systems synthesised by filtering random noise with known FRFs, H2
  and Hv converge to the exact FRF; with noise on the references H1 is
  biased low (by the factor ``G_xx/(G_xx + G_nn)``) and H2 (input noise
  only) and Hv (equal noise on both) are not;
- the partial coherences equal the conditioned spectra of explicit residual
  formulas (and the inverse of the augmented CSD) on a 3-reference case;
- the ±2σ band of :meth:`FRFUncertainty.from_spectra` covers 95 % of the H1
  errors over 200 independent records;
- bad input is a ``ValueError`` that names it.
"""

from __future__ import annotations

import numpy as np
import pytest

from fbsfast import weighting
from fbsfast.measure import (
    Spectra,
    WelchOptions,
    coherence_multiple,
    coherence_ordinary,
    coherence_partial,
    coherence_partial_references,
    h1,
    h2,
    hv,
    line_weights,
    spectra,
)
from fbsfast.uncertainty import FRFUncertainty, h1_variance

signal = pytest.importorskip("scipy.signal")

FS = 512.0
BAND = slice(5, 200)          # lines where every FRF of the systems below carries energy


def _filters():
    # the helpers of tests/test_spectral.py: a resonance at 60 Hz and a low-pass
    r, th = 0.97, 2 * np.pi * 60 / FS
    res = ([1.0, 0.0, -1.0], [1.0, -2 * r * np.cos(th), r * r])
    low = signal.butter(2, 100, fs=FS)
    return res, low


def _exact(ba, f):
    return signal.freqz(*ba, worN=f, fs=FS)[1] if ba is not None else np.zeros_like(f, dtype=complex)


def _square(n=200_000, input_noise=0.0, output_noise=0.0, seed=0):
    """Two references, two responses ``y = H x`` (H triangular: invertible off DC and Nyquist);
    the measured channels carry white noise of the given std."""
    rng = np.random.default_rng(seed)
    res, low = _filters()
    systems = [[res, low], [None, res]]
    x = rng.standard_normal((2, n))
    y = np.zeros((2, n))
    for i, row in enumerate(systems):
        for j, ba in enumerate(row):
            if ba is not None:
                y[i] += signal.lfilter(*ba, x[j])
    data = np.vstack([x + input_noise * rng.standard_normal(x.shape),
                      y + output_noise * rng.standard_normal(y.shape)])
    s = spectra(data, FS, [0, 1], [2, 3], nperseg=512, full_csd=True)
    exact = np.stack([[_exact(ba, s.frequencies) for ba in row] for row in systems]).transpose(2, 0, 1)
    return s, exact


def _err(H, exact):
    """The median error of the band per entry, relative to the entry's largest |H| (at least 1)."""
    return np.median(np.abs(H[BAND] - exact[BAND]), axis=0) / np.maximum(np.abs(exact[BAND]).max(axis=0), 1.0)


def test_h2_and_hv_converge_to_the_exact_frf():
    errors = []
    for n in (16 * 1024, 256 * 1024):
        s, exact = _square(n, output_noise=0.01, seed=1)
        inner = slice(1, -1)    # H is singular at DC and Nyquist (the resonance's zeros)
        H2 = h2(s.G_yx[inner], s.G_yy_full[inner])
        Hv = hv(s.G_xx, s.G_yx, s.G_yy_full)
        H1 = h1(s.G_yx, s.G_xx)
        e2 = _err(np.concatenate([H1[:1], H2, H1[-1:]]), exact)
        ev = _err(Hv, exact)
        errors.append((e2.max(), ev.max()))
    (e2a, eva), (e2b, evb) = errors
    # 16x the averages: the error falls by about 4
    assert e2b < 0.4 * e2a and evb < 0.4 * eva, errors
    assert e2b < 0.01 and evb < 0.01, errors


def _diag(H):
    return np.diagonal(H, axis1=1, axis2=2)


def test_input_noise_biases_h1_low_and_not_h2_or_hv():
    # noise of std 0.5 on the references only: G_nn/G_xx = 0.25, so H1 ≈ H/1.25
    s, exact = _square(input_noise=0.5, seed=2)
    inner = slice(1, -1)
    H1 = h1(s.G_yx, s.G_xx)
    H2 = h2(s.G_yx[inner], s.G_yy_full[inner])
    ratio1 = np.median(np.abs(_diag(H1[BAND])) / np.abs(_diag(exact[BAND])), axis=0)
    ratio2 = np.median(np.abs(_diag(H2[4:199])) / np.abs(_diag(exact[BAND])), axis=0)
    assert np.all(np.abs(ratio1 - 1 / 1.25) < 0.02), ratio1    # biased low by 20 %
    assert np.all(np.abs(ratio2 - 1) < 0.02), ratio2           # H2: unbiased
    # equal noise (std 0.3) on references and responses: Hv unbiased, H1 low by 1/(1 + 0.09)
    s, exact = _square(input_noise=0.3, output_noise=0.3, seed=3)
    H1 = h1(s.G_yx, s.G_xx)
    Hv = hv(s.G_xx, s.G_yx, s.G_yy_full)
    ratio1 = np.median(np.abs(_diag(H1[BAND])) / np.abs(_diag(exact[BAND])), axis=0)
    ratiov = np.median(np.abs(_diag(Hv[BAND])) / np.abs(_diag(exact[BAND])), axis=0)
    assert np.all(ratio1 < 1 / 1.09 + 0.02) and np.all(ratio1 > 1 / 1.09 - 0.02), ratio1
    assert np.all(np.abs(ratiov - 1) < 0.02), ratiov
    assert np.all(np.abs(ratiov - 1) < 0.3 * np.abs(ratio1 - 1)), (ratio1, ratiov)


def _three_references(seed=4):
    """Three correlated references, two responses with noise."""
    rng = np.random.default_rng(seed)
    res, low = _filters()
    n = 64 * 1024
    w = rng.standard_normal((3, n))
    x = np.stack([w[0], 0.6 * w[0] + w[1], signal.lfilter(*low, w[1]) + 0.8 * w[2]])
    y = np.stack([signal.lfilter(*res, x[0]) + signal.lfilter(*low, x[2]) + 0.3 * rng.standard_normal(n),
                  signal.lfilter(*low, x[1]) + 0.5 * rng.standard_normal(n)])
    return spectra(np.vstack([x, y]), FS, [0, 1, 2], [3, 4], nperseg=256)


def _conditioned(S, keep, given):
    """Residual spectra ``S_ab·c = S_ab − S_ac S_cb / S_cc`` (Bendat & Piersol, 4th ed., §7.3), one
    conditioning channel at a time."""
    S = S.copy()
    for c in given:
        S = S - S[:, :, c:c + 1] * S[:, c:c + 1, :] / S[:, c:c + 1, c:c + 1]
    return S[:, keep][:, :, keep]


def test_partial_coherences_equal_the_conditioned_spectra():
    s = _three_references()
    n_lines, n_resp, q = s.G_yx.shape
    gp = coherence_partial(s.G_yx, s.G_xx, s.G_yy)
    gr = coherence_partial_references(s.G_xx)
    assert gp.shape == (n_lines, n_resp, q) and gr.shape == (n_lines, q, q)
    for i in range(n_resp):
        # z = [x_0, x_1, x_2, y_i], S[a, b] = E[z_a conj(z_b)]
        S = np.zeros((n_lines, q + 1, q + 1), dtype=complex)
        S[:, :q, :q] = s.G_xx
        S[:, q, :q] = s.G_yx[:, i]
        S[:, :q, q] = s.G_yx[:, i].conj()
        S[:, q, q] = s.G_yy[:, i]
        P = np.linalg.inv(S)
        for j in range(q):
            rest = [k for k in range(q) if k != j]
            C = _conditioned(S, [j, q], rest)
            brute = np.abs(C[:, 0, 1]) ** 2 / (C[:, 0, 0].real * C[:, 1, 1].real)
            np.testing.assert_allclose(gp[:, i, j], brute, rtol=1e-8, atol=1e-12)
            inverse = np.abs(P[:, j, q]) ** 2 / (P[:, j, j].real * P[:, q, q].real)
            np.testing.assert_allclose(gp[:, i, j], inverse, rtol=1e-8, atol=1e-12)
    for j in range(q):
        for k in range(q):
            if j != k:
                rest = [m for m in range(q) if m not in (j, k)]
                C = _conditioned(s.G_xx, [j, k], rest)
                brute = np.abs(C[:, 0, 1]) ** 2 / (C[:, 0, 0].real * C[:, 1, 1].real)
                np.testing.assert_allclose(gr[:, j, k], brute, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(np.diagonal(gr, axis1=1, axis2=2), 1.0, rtol=1e-12)
    # x_0 and x_1 are correlated (0.6 w_0) with nothing else to explain it: high partial coherence
    assert np.median(gr[BAND, 0, 1]) > 0.2
    # one reference: the partial coherence is the ordinary one
    one = spectra(np.vstack([np.random.default_rng(5).standard_normal(8192)] * 2)
                  + 0.3 * np.random.default_rng(6).standard_normal((2, 8192)), FS, [0], [1], nperseg=256)
    np.testing.assert_allclose(coherence_partial(one.G_yx, one.G_xx, one.G_yy),
                               coherence_ordinary(one.G_yx, one.G_xx, one.G_yy), rtol=1e-10)


def _records(n_records=200, n_lines=32, n_d=64, seed=7):
    """Independent segments synthesised per line in the frequency domain: correlated references
    ``X``, responses ``Y = H X + N`` with a signal-to-noise ratio that varies over the lines. The
    records are stacked along the line axis (one Spectra of n_records · n_lines lines)."""
    rng = np.random.default_rng(seed)
    q, p = 2, 3
    cn = lambda *shape: (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2)  # noqa: E731
    H = cn(n_lines, p, q) * np.linspace(0.2, 3.0, n_lines)[:, None, None]
    mix = np.array([[1.0, 0.0], [0.7, 0.5]])
    X = np.einsum("jk,rlkd->rljd", mix, cn(n_records, n_lines, q, n_d))
    noise = np.linspace(0.1, 1.0, n_lines)[None, :, None, None]
    Y = np.einsum("lij,rljd->rlid", H, X) + noise * cn(n_records, n_lines, p, n_d)
    avg = lambda a, b: np.einsum("rlid,rljd->rlij", a, b.conj()).reshape(-1, a.shape[2], b.shape[2]) / n_d  # noqa: E731
    gyy = np.einsum("rlid,rlid->rli", Y, Y.conj()).real.reshape(-1, p) / n_d
    s = Spectra(frequencies=np.arange(n_records * n_lines, dtype=float), G_xx=avg(X, X), G_yx=avg(Y, X),
                G_yy=gyy, G_yy_full=None, n_averages=n_d, references=(0, 1), responses=(2, 3, 4),
                options=WelchOptions(noverlap=0))   # independent segments: n_eff = n_d
    return s, np.tile(H, (n_records, 1, 1))


def test_the_random_error_band_covers_95_percent():
    s, exact = _records()
    u = FRFUncertainty.from_spectra(s)
    H = h1(s.G_yx, s.G_xx)
    err = H - exact
    # a circular complex error: real and imaginary parts each of variance E|δH|²/2
    sigma = np.sqrt(u.variance / 2)
    covered = np.concatenate([(np.abs(err.real) <= 2 * sigma).ravel(), (np.abs(err.imag) <= 2 * sigma).ravel()])
    assert abs(covered.mean() - 0.9545) < 0.02, covered.mean()   # issue 32: 95 % ± 2 %
    # per entry, the variance is the least-squares G_nn,i [G_xx⁻¹]_jj / (n_d − q + 1)
    gnn = s.G_yy * (1 - coherence_multiple(s.G_yx, s.G_xx, s.G_yy, H=H))
    inv = np.diagonal(np.linalg.inv(s.G_xx), axis1=1, axis2=2).real
    np.testing.assert_allclose(u.variance, gnn[:, :, None] * inv[:, None, :] / (s.n_averages - 1), rtol=1e-8)


def test_from_spectra_is_the_coherence_rule_for_one_reference():
    rng = np.random.default_rng(8)
    res, _ = _filters()
    x = rng.standard_normal(32 * 1024)
    y = np.stack([signal.lfilter(*res, x), x]) + 0.2 * rng.standard_normal((2, x.size))
    s = spectra(np.vstack([x, y]), FS, [0], [1, 2], nperseg=256, noverlap=0)
    u = FRFUncertainty.from_spectra(s)
    H = h1(s.G_yx, s.G_xx)
    np.testing.assert_allclose(u.variance, h1_variance(H, coherence_ordinary(s.G_yx, s.G_xx, s.G_yy),
                                                        s.n_averages), rtol=1e-10)


def test_line_weights_of_a_measurement():
    s = _three_references()
    w = line_weights(s, ["11:+X", "12:+Y"], min_coherence=0.1)
    gm = coherence_multiple(s.G_yx, s.G_xx, s.G_yy)
    ref = weighting.from_coherence(gm, s.frequencies, ["11:+X", "12:+Y"], n_averages=s.degrees_of_freedom,
                                   min_coherence=0.1)
    np.testing.assert_array_equal(np.asarray(w), np.asarray(ref))
    assert w.labels == ref.labels
    # the degrees of freedom: the effective averages of the overlapped segments, less the references
    assert s.degrees_of_freedom == pytest.approx(s.effective_averages - 2)
    assert s.effective_averages < s.n_averages


def test_line_weights_are_the_inverse_relative_variance_with_overlap():
    """``w = 2 n γ²/(1 − γ²)`` is the inverse relative variance of ``|Ĥ₁|`` (Monte Carlo over records)
    also with 75 % overlap, where the segments are worth about half their number: with ``n_averages``
    in place of the effective averages the weights were twice too large."""
    rng = np.random.default_rng(11)
    res, _ = _filters()
    n_rec, n = 300, 64 * 40
    x = rng.standard_normal((n_rec, n))
    y = signal.lfilter(*res, x, axis=1) + 2.0 * rng.standard_normal((n_rec, n))
    H, w = [], []
    for r in range(n_rec):
        s = spectra(np.stack([x[r], y[r]]), FS, [0], [1], nperseg=64, noverlap=48)
        H.append(h1(s.G_yx, s.G_xx)[:, 0, 0])
        w.append(line_weights(s, ["1:+X"]).values[:, 0])
    H, w = np.array(H)[:, 2:-2], np.array(w)[:, 2:-2]
    assert s.effective_averages < 0.6 * s.n_averages
    measured = np.abs(H).var(axis=0) / np.abs(H).mean(axis=0) ** 2
    ratio = w.mean(axis=0) * measured
    # per line the Monte Carlo variance has a 8 % std (300 records): the mean over 29 lines is exact to 2 %
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.12), np.mean(ratio)


def test_bad_input_is_named():
    s, _ = _square(n=8192)
    with pytest.raises(ValueError, match="as many responses as references"):
        h2(s.G_yx[:, :1], s.G_yy_full[:, :1, :1])
    with pytest.raises(ValueError, match="full response CSD"):
        h2(s.G_yx, None)
    rank1 = s.G_yx.copy()
    rank1[11] = np.outer([1.0, 2.0], [1.0, 1j])     # both responses see one combination of the references
    with pytest.raises(ValueError, match="G_xy is singular at line 11"):
        h2(rank1, s.G_yy_full)
    with pytest.raises(ValueError, match=r"G_yy_full has shape \(257, 3, 3\)"):
        h2(s.G_yx, s.G_yy_full[:, [0, 1, 1]][:, :, [0, 1, 1]])
    with pytest.raises(ValueError, match="G_xx has shape"):
        hv(s.G_xx[:, :1, :1], s.G_yx, s.G_yy_full)
    bad = s.G_yx.copy()
    bad[7, 1, 0] = np.nan
    with pytest.raises(ValueError, match="G_yx is not finite at line 7"):
        hv(s.G_xx, bad, s.G_yy)
    # a response independent of the references (exactly zero cross-spectra): Hv undetermined
    with pytest.raises(ValueError, match="Hv is undetermined at line 0 for response 0"):
        hv(s.G_xx, np.zeros_like(s.G_yx), s.G_yy)
    corr = s.G_xx.copy()
    corr[9] = np.outer([1.0, 2.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="G_xx is singular at line 9"):
        coherence_partial_references(corr)
    with pytest.raises(ValueError, match="G_xx is singular at line 9"):
        coherence_partial(s.G_yx, corr, s.G_yy)
    with pytest.raises(ValueError, match="spectra must be a fbsfast.measure.Spectra"):
        FRFUncertainty.from_spectra(s.G_yx)
    with pytest.raises(ValueError, match="labels must name the 2 responses"):
        line_weights(s, ["1:+X"])
    with pytest.raises(ValueError, match="spectra must be a fbsfast.measure.Spectra"):
        line_weights(None, ["1:+X", "2:+X"])
