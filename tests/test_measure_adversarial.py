"""Reproducers found by testing the measurement front end as an adversary:
each failed (a silent inf/NaN, a crash) before its fix."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
import scipy.signal as ss

from fbsfast import TimeData, measure
from fbsfast.datasets import hammer_test
from fbsfast.uncertainty import FRFUncertainty

FS = 100.0


def _record(seed=0, n=4096):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    return np.stack([x, ss.lfilter([1.0, 0.5], [1.0, -0.3], x) + 0.1 * rng.standard_normal(n)])


@pytest.mark.parametrize("scale, what", [(1e200, "overflows"), (1e-200, "underflows"), (1e-160, "underflows")])
def test_spectra_out_of_float64_range_are_refused_naming_the_channel(scale, what):
    x = _record()
    x[1] *= scale                        # the response in absurd units: |Y|² leaves float64
    with pytest.raises(ValueError, match=f"response channel 1 {what} float64.*other units"):
        measure.spectra(x, FS, [0], [1], nperseg=256)
    td = TimeData(x, ["1:+X", "2:+X"], FS)
    with pytest.raises(ValueError, match=f"response channel '2:\\+X' {what} float64"):
        measure.spectra(td, references=["1:+X"], responses=["2:+X"], nperseg=256)
    # just inside the range the estimate is the scaled one, exactly scipy's
    ok = 1e120 if scale > 1 else 1e-120
    x[1] = _record()[1] * ok
    s = measure.spectra(x, FS, [0], [1], nperseg=256)
    np.testing.assert_allclose(s.G_yy[:, 0], ss.welch(x[1], FS, nperseg=256)[1], rtol=1e-10)


def test_a_zero_channel_is_left_to_the_estimators_and_a_constant_one_detrended_is_zero():
    x = _record()
    x[1] = 3.0                            # constant: detrended to 0, its spectra are 0 (not an underflow)
    s = measure.spectra(x, FS, [0], [1], nperseg=256)
    assert np.all(s.G_yy == 0)
    x[1] = 0.0
    s = measure.spectra(x, FS, [0], [1], nperseg=256)
    assert np.all(s.G_yy == 0)


def test_one_sample_segments_and_zero_windows():
    x = _record()
    s = measure.spectra(x, FS, [0], [1], nperseg=1, detrend=None)
    f, ref = ss.csd(x[1], x[0], FS, nperseg=1, detrend=False)     # scipy's window of one sample is [1]
    np.testing.assert_allclose(s.G_yx[:, 0, 0], ref, rtol=1e-12)
    with pytest.raises(ValueError, match="window is zero at every sample"):
        measure.spectra(x, FS, [0], [1], nperseg=8, window=np.zeros(8))


@pytest.mark.parametrize("window", [measure.ForceWindow(width=0.3, taper=0.1), measure.ExponentialWindow(tau=0.5),
                                    measure.ExponentialWindow(end=0.05)])
def test_effective_averages_of_force_and_exponential_windows(window):
    """They crashed (``np.asarray(ForceWindow)``): the rule reads the window's own samples."""
    opts = measure.WelchOptions(window=window, nperseg=256, noverlap=192)
    w = measure.get_window(window, 256, FS)
    K, S = 20, 64
    rho2 = [(np.dot(w[: 256 - j * S], w[j * S:]) / np.dot(w, w)) ** 2 for j in range(1, 4)]
    expected = K / (1 + 2 * sum((1 - j / K) * r for j, r in zip(range(1, 4), rho2)))
    assert measure.effective_averages(opts, K, FS) == pytest.approx(expected, rel=1e-12)
    s = measure.spectra(_record(n=256 + 19 * 64), FS, [0], [1], options=opts)
    assert s.n_averages == K and s.fs == FS
    assert s.effective_averages == pytest.approx(expected, rel=1e-12)
    assert FRFUncertainty.from_spectra(s).variance.shape == s.G_yx.shape
    if getattr(window, "tau", None) is not None:
        with pytest.raises(ValueError, match="needs the sampling rate fs"):
            measure.effective_averages(opts, K)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_impact_at_extreme_scales():
    """The hit coherence squared the raw spectra (overflow warnings at 1e200, zeros at 1e-200): it is a
    ratio, now formed in units of each channel's power of two; out of range the spectra are refused."""
    test = hammer_test(n_hits=5, double_hits=[2])
    td = test.time
    q = ["force"] + ["acceleration"] * (td.n_channels - 1)
    base = measure.impact(td, record_length=test.record_length)
    scaled = measure.impact(TimeData(np.asarray(td.data) * 1e100, td.channels, td.fs, quantities=q),
                            record_length=test.record_length)
    c0 = np.array([h.coherence for h in base.hits])
    c1 = np.array([h.coherence for h in scaled.hits])
    assert [h.reason for h in scaled.hits] == [h.reason for h in base.hits]
    np.testing.assert_allclose(c1[np.isfinite(c0)], c0[np.isfinite(c0)], rtol=1e-12)
    np.testing.assert_allclose(scaled.h1.data, base.h1.data, rtol=1e-10)
    for scale, way in ((1e-200, "underflows"), (1e200, "overflows")):
        with pytest.raises(ValueError, match=f"channel 0 {way} float64"):
            measure.impact(TimeData(np.asarray(td.data) * scale, td.channels, td.fs, quantities=q),
                           record_length=test.record_length)


def _hv_reference(gxx, gyx, gyy, line, i):
    """Hv of one line and response from the eigenvector of the augmented CSD in 300-digit arithmetic."""
    mpmath.mp.dps = 300
    q = gxx.shape[1]
    M = mpmath.matrix(q + 1, q + 1)
    for a in range(q):
        for b in range(q):
            M[a, b] = mpmath.mpc(gxx[line, a, b])
        M[q, a] = mpmath.mpc(gyx[line, i, a])
        M[a, q] = mpmath.mpc(np.conj(gyx[line, i, a]))
    M[q, q] = mpmath.mpf(float(gyy[line, i]))
    E, V = mpmath.eighe(M)
    k = min(range(q + 1), key=lambda t: E[t])
    return np.array([complex(-mpmath.conj(V[j, k] / V[q, k])) for j in range(q)])


@pytest.mark.parametrize("sx, sy", [(1.0, 1.0), (1e2, 1e-6), (1e-4, 1e4), (1.0, 1e8), (1e-30, 1e30), (1e60, 1e-60)])
def test_hv_in_units_far_apart_equals_the_300_digit_eigenvector(sx, sy):
    """A force of 100 N against a displacement of 1e-6 m: the eigenvector of the augmented CSD (entries
    1e16 apart) gave Hv 113 % off, or 'undetermined'; the secular-equation form is exact to rounding."""
    rng = np.random.default_rng(0)
    n = 64 * 256
    x = rng.standard_normal((2, n))
    y = np.stack([ss.lfilter([1, 0.5], [1, -0.3], x[0]) + 0.3 * ss.lfilter([1], [1, -0.5], x[1]),
                  x[1] - 0.2 * x[0]]) + 0.1 * rng.standard_normal((2, n))
    d = np.vstack([sx * (x + 0.1 * rng.standard_normal((2, n))), sy * y])
    s = measure.spectra(d, FS, [0, 1], [2, 3], nperseg=256, full_csd=True)
    H = measure.hv(s.G_xx, s.G_yx, s.G_yy_full)
    assert np.all(np.isfinite(H))
    for line in (3, 40, 90, 128):
        for i in (0, 1):
            ref = _hv_reference(s.G_xx, s.G_yx, s.G_yy, line, i)
            assert np.abs(H[line, i] - ref).max() < 1e-13 * np.abs(ref).max(), (line, i)
    if sx == sy == 1.0:      # the total least squares sits between H1 and H2, not on H1
        h1 = measure.h1(s.G_yx, s.G_xx)
        assert np.abs(H - h1).max() > 1e-3 * np.abs(h1).max()


def test_coherences_of_spectra_far_from_one():
    """|G_yx|² and G_xx G_yy overflowed for data of 1e100 (NaN coherence), and the partial coherence's
    |H|² underflowed for units 1e240 apart (0 instead of the coherence)."""
    x = _record(n=64 * 256)
    x = np.vstack([x[:1], x[:1] + 0.5 * np.random.default_rng(3).standard_normal((1, x.shape[1])), x[1:]])
    s0 = measure.spectra(x, FS, [0, 1], [2], nperseg=256)
    ref_o = measure.coherence_ordinary(s0.G_yx, s0.G_xx, s0.G_yy)
    ref_p = measure.coherence_partial(s0.G_yx, s0.G_xx, s0.G_yy)
    for sx, sy in ((1e100, 1e100), (1e-100, 1e-100), (1e120, 1e-120)):
        d = x.copy()
        d[:2] *= sx
        d[2:] *= sy
        s = measure.spectra(d, FS, [0, 1], [2], nperseg=256)
        np.testing.assert_allclose(measure.coherence_ordinary(s.G_yx, s.G_xx, s.G_yy), ref_o, rtol=1e-12)
        np.testing.assert_allclose(measure.coherence_partial(s.G_yx, s.G_xx, s.G_yy), ref_p, rtol=1e-9)
