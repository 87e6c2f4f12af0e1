"""The options of time-domain synthesis: one typed object each.

:class:`ImpulseOptions` says how an FRF becomes an impulse response (the
causality and leakage handling, see :mod:`._impulse`); :class:`SynthesisOptions`
how the block convolution runs (its FFT length, threads and precision) and crosses
into the Rust core as one value, as :class:`~fbsfast.SolveOptions` and
:class:`~fbsfast.measure.WelchOptions` do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data._arrays import resolve_threads

__all__ = ["ImpulseOptions", "SynthesisOptions", "METHODS", "GRIDS", "DTYPES", "FLOAT32_RTOL"]

#: how an FRF becomes an impulse response
METHODS = ("window", "minimum_phase", "none")
#: what is done with an FRF whose lines are not the grid rfftfreq(n_fft, 1/fs)
GRIDS = ("exact", "interpolate")
#: the precisions the convolution computes and writes in
DTYPES = (np.dtype(np.float64), np.dtype(np.float32))
#: the bound of a float32 synthesis' error against float64, relative to each signal's peak
FLOAT32_RTOL = 2e-6


def _int_or_none(value: Any, name: str, low: int) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be None or an integer >= {low}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ImpulseOptions:
    """FRF → impulse response.

    ``method``: ``"window"`` (default) — ``h = irfft(H, n_fft)`` and a
    half-cosine taper over its last ``taper`` fraction of ``length`` samples;
    ``"minimum_phase"`` — the minimum-phase response of ``|H|`` (real
    cepstrum), then the same taper; ``"none"`` — ``irfft`` kept whole
    (``length`` must be None: the periodic response, exact on the grid).
    ``length``: samples of the impulse response (default ``n_fft``).
    ``grid``: ``"exact"`` refuses an FRF whose lines are not
    ``rfftfreq(n_fft, 1/fs)`` of the forces' ``fs``; ``"interpolate"``
    puts it there (see :func:`fbsfast.auralisation.impulse_responses`)."""

    method: str = "window"
    taper: float = 0.1
    length: int | None = None
    grid: str = "exact"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.grid not in GRIDS:
            raise ValueError(f"grid must be one of {', '.join(GRIDS)}, got {self.grid!r}")
        try:
            taper = float(self.taper)
        except (TypeError, ValueError):
            raise ValueError(f"taper must be a fraction in [0, 1], got {self.taper!r}") from None
        if not 0.0 <= taper <= 1.0:
            raise ValueError(f"taper must be a fraction in [0, 1], got {self.taper!r}")
        object.__setattr__(self, "taper", taper)
        object.__setattr__(self, "length", _int_or_none(self.length, "length", 1))
        if self.method == "none" and self.length is not None:
            raise ValueError("method='none' keeps the whole periodic impulse response: length must be None")


@dataclass(frozen=True)
class SynthesisOptions:
    """The block convolution: ``fft_len`` (None: of the powers of two 2 L and
    4 L, the one with the least FFT work per sample, ``N log₂N / (N − L + 1)``;
    the filter spectra take ``8 N`` bytes per path),
    ``chunk_samples`` (samples fed to the core per call when streaming;
    None: about 2 s at 48 kHz, 2¹⁷), ``threads`` (default: all cores,
    ``FBSFAST_NUM_THREADS`` if set) and ``dtype``: ``np.float64`` (default)
    or ``np.float32``, the precision of the FFTs, the overlap-add and the
    outputs. float32 halves the outputs' memory and runs the FFTs on twice
    the SIMD lanes; the filter spectra are still computed in float64 and
    rounded once, and the paths stay within ``FLOAT32_RTOL`` (2e-6) of the
    float64 synthesis relative to each path's peak (at most 3.8e-7 on the
    96 paths of benchmark case 21, FFT length 32768; 2.1e-7 as a relative
    RMS against numpy's float64 paths), the order of a 24-bit WAV's step
    (2⁻²³ = 1.2e-7 of full scale): listening and float32 or 24-bit WAVs
    need no more."""

    fft_len: int | None = None
    chunk_samples: int | None = None
    threads: int | None = None
    dtype: Any = np.float64

    def __post_init__(self) -> None:
        try:
            dtype = np.dtype(self.dtype)
        except TypeError:
            dtype = np.dtype(object)  # not a dtype: refused below (None would compare equal to float64)
        if dtype not in DTYPES:
            raise ValueError(f"dtype must be np.float64 or np.float32, got {self.dtype!r}")
        object.__setattr__(self, "dtype", dtype)
        object.__setattr__(self, "fft_len", _int_or_none(self.fft_len, "fft_len", 2))
        object.__setattr__(self, "chunk_samples", _int_or_none(self.chunk_samples, "chunk_samples", 1))
        resolve_threads(self.threads)  # refused now, not in the core

    @property
    def resolved_threads(self) -> int:
        return resolve_threads(self.threads)

    @property
    def resolved_chunk(self) -> int:
        return self.chunk_samples or (1 << 17)
