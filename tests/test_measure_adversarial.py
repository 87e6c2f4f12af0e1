"""Reproducers found by testing the measurement front end as an adversary:
each failed (a silent inf/NaN, a crash) before its fix."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from fbsfast import TimeData, measure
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
