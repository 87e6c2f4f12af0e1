"""Welch options: one typed object for the spectral estimation.

:class:`WelchOptions` is validated once, when it is made, and crosses into
the Rust core as one value (as :class:`~fbsfast.SolveOptions` does for the
per-line solves). The names and defaults are ``scipy.signal.csd``'s:

==============  ==============  =======================================================
option          default         meaning
==============  ==============  =======================================================
``window``      ``"hann"``      ``"boxcar"`` (``"rectangular"``), ``"hann"``,
                                ``"hamming"``, ``"blackmanharris"`` (4-term),
                                ``"flattop"``, or ``nperseg`` values; the periodic
                                form (``scipy.signal.get_window(..., fftbins=True)``)
``nperseg``     ``256``         samples per segment (``nperseg // 2 + 1`` lines)
``noverlap``    ``nperseg//2``  samples shared by consecutive segments
``detrend``     ``"constant"``  removed from each segment before the window:
                                ``"constant"`` (the mean), ``"linear"``, ``None``
``scaling``     ``"density"``   ``"density"`` (units²/Hz, ``1/(fs Σw²)``) or
                                ``"spectrum"`` (units², ``1/(Σw)²``)
``full_csd``    ``False``       also the full response CSD ``G_yy[i, k]``
``threads``     all cores       worker threads (``FBSFAST_NUM_THREADS`` if set)
==============  ==============  =======================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data._arrays import resolve_threads
from ..data.options import OptionError

__all__ = ["WelchOptions", "WINDOWS"]

#: scipy's names of the windows the core builds (and their aliases) -> the core's name.
WINDOWS = {
    "boxcar": "boxcar", "box": "boxcar", "ones": "boxcar", "rect": "boxcar", "rectangular": "boxcar",
    "hann": "hann", "han": "hann",
    "hamming": "hamming", "hamm": "hamming", "ham": "hamming",
    "blackmanharris": "blackmanharris", "blackharr": "blackmanharris", "bkh": "blackmanharris",
    "flattop": "flattop", "flat": "flattop", "flt": "flattop",
}
DETRENDS = ("constant", "linear", None)
SCALINGS = ("density", "spectrum")


def _count(value: Any, name: str, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise OptionError(name, f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class WelchOptions:
    """How time histories are cut, windowed and averaged; see the module
    docstring for the table. Every field is checked here: a bad value raises
    :class:`~fbsfast.OptionError` (a ``ValueError``) naming it. ``nperseg``
    against the record length is checked when the data are known."""

    window: Any = "hann"
    nperseg: int = 256
    noverlap: int | None = None
    detrend: str | None = "constant"
    scaling: str = "density"
    full_csd: bool = False
    threads: int | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "nperseg", _count(self.nperseg, "nperseg", 1))
        if self.noverlap is not None:
            set_(self, "noverlap", _count(self.noverlap, "noverlap", 0))
            if self.noverlap >= self.nperseg:
                raise OptionError("noverlap", f"noverlap = {self.noverlap} must be less than nperseg = "
                                              f"{self.nperseg}")
        if isinstance(self.window, str):
            name = WINDOWS.get(self.window.lower())
            if name is None:
                raise OptionError("window", f"unknown window {self.window!r}; use one of 'boxcar', 'hann', "
                                            "'hamming', 'blackmanharris', 'flattop' or an array of nperseg values")
            set_(self, "window", name)
        else:
            try:
                w = np.array(self.window, dtype=np.float64)
            except (TypeError, ValueError):
                raise OptionError("window", f"window must be a name or nperseg real values, got "
                                            f"{self.window!r}") from None
            if w.shape != (self.nperseg,):
                raise OptionError("window", f"window has shape {w.shape} but nperseg is {self.nperseg}")
            if not np.isfinite(w).all():
                raise OptionError("window", f"window is not finite at sample {int(np.argmin(np.isfinite(w)))}")
            w.setflags(write=False)
            set_(self, "window", w)
        if self.detrend not in DETRENDS:
            raise OptionError("detrend", f"detrend must be 'constant', 'linear' or None, got {self.detrend!r}")
        if self.scaling not in SCALINGS:
            raise OptionError("scaling", f"scaling must be 'density' or 'spectrum', got {self.scaling!r}")
        if not isinstance(self.full_csd, (bool, np.bool_)):
            raise OptionError("full_csd", f"full_csd must be True or False, got {self.full_csd!r}")
        set_(self, "full_csd", bool(self.full_csd))
        if self.threads is not None:
            try:
                set_(self, "threads", resolve_threads(self.threads))
            except ValueError as e:
                raise OptionError("threads", str(e)) from None

    # ---------------------------------------------------------------- resolved values (read by the core)
    @property
    def resolved_noverlap(self) -> int:
        """``noverlap``, or half a segment (scipy's default)."""
        return self.nperseg // 2 if self.noverlap is None else self.noverlap

    @property
    def resolved_threads(self) -> int:
        return resolve_threads(self.threads)
