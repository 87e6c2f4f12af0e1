"""The effective number of averages of a Welch estimate (one rule, for every window and overlap).

Consecutive segments that overlap share samples, so their windowed spectra
are correlated and ``K`` overlapped averages are worth fewer independent
ones. For a stationary Gaussian signal with a spectrum smooth over the
window's bandwidth, the spectra of segments ``j`` steps apart (step
``S = nperseg − noverlap``) correlate in magnitude squared by

    ρ²(j) = (Σ_n w[n] w[n + jS])² / (Σ_n w[n]²)²,

and the variance of the average of ``K`` of them is that of
``n_eff`` independent ones (Welch, IEEE Trans. Audio Electroacoust. 15, 1967,
eq. 21; Bendat & Piersol, *Random Data*, 4th ed., §11.5.2):

    n_eff = K / (1 + 2 Σ_{j=1}^{K−1} (1 − j/K) ρ²(j)).

Without overlap ``ρ(j) = 0`` and ``n_eff = K``; Hann at 50 % overlap has
``ρ²(1) ≈ 1/36`` (``n_eff ≈ 0.947 K`` for large ``K``), Hann at 75 % about
``0.52 K`` and a rectangular window at 50 % ``K/1.5``. The same factor
applies to the random error of a cross-spectrum, hence of H1 (its error is
the residual noise's cross-spectrum with the references).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .options import ExponentialWindow, WelchOptions, get_window

__all__ = ["effective_averages", "window_values"]


def window_values(options: WelchOptions, fs: float | None = None) -> np.ndarray:
    """The ``nperseg`` window samples the core uses: scipy's periodic window of
    that name (``get_window(name, nperseg, fftbins=True)``), the given values,
    or a force or exponential window (:func:`fbsfast.measure.get_window`; an
    exponential window with ``tau`` in seconds needs ``fs``, Hz)."""
    if isinstance(options.window, np.ndarray):
        return np.asarray(options.window, dtype=np.float64)
    if isinstance(options.window, ExponentialWindow) and options.window.tau is not None and fs is None:
        raise ValueError("window: an exponential window with tau in seconds needs the sampling rate fs")
    return get_window(options.window, options.nperseg, 1.0 if fs is None else fs)


def effective_averages(options: WelchOptions, n_averages: Any, fs: float | None = None) -> float:
    """``n_eff`` of ``n_averages`` segments cut and windowed by ``options``
    (the module docstring's rule); ``n_averages`` without overlap. ``fs`` (Hz)
    only for an exponential window with ``tau`` in seconds."""
    if isinstance(n_averages, bool) or not isinstance(n_averages, (int, np.integer)) or n_averages < 1:
        raise ValueError(f"n_averages must be an integer >= 1, got {n_averages!r}")
    if not isinstance(options, WelchOptions):
        raise ValueError(f"options must be a fbsfast.measure.WelchOptions, got {type(options).__name__}")
    K = int(n_averages)
    step = options.nperseg - options.resolved_noverlap
    w = window_values(options, fs)
    energy = float(np.dot(w, w))
    if energy == 0.0:
        raise ValueError("the window is zero everywhere: no average holds any signal")
    # only shifts that still overlap the window correlate (j S < nperseg), and only K − 1 of them exist
    js = np.arange(1, min(K, -(-options.nperseg // step)))
    rho2 = np.array([np.dot(w[: w.size - j * step], w[j * step:]) ** 2 for j in js]) / energy**2
    return K / (1.0 + 2.0 * float(np.sum((1.0 - js / K) * rho2)))
