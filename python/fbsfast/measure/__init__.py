"""The measurement front end: from time histories to spectra, FRFs and coherence.

- :func:`spectra` — Welch-averaged ``G_xx``, ``G_yx``, ``G_yy`` (and the full
  response CSD) of a MIMO record in one pass, in Rust; scipy's windows,
  scaling and conjugation convention (``csd(u, v) = mean(conj(U) V)``);
- :func:`h1`, :func:`coherence_ordinary`, :func:`coherence_multiple` — the
  per-line estimators on those arrays.

A layer of its own, above :mod:`fbsfast.coupling` and below the workflows
(:mod:`fbsfast.tpa`, :mod:`fbsfast.hybrid`) that consume measured FRFs and
operating CSDs.
"""

from .estimators import EMPTY, SINGULAR_RCOND, coherence_multiple, coherence_ordinary, h1
from .options import WINDOWS, WelchOptions
from .spectral import Spectra, spectra

__all__ = ["spectra", "Spectra", "WelchOptions", "WINDOWS", "h1", "coherence_ordinary",
           "coherence_multiple", "SINGULAR_RCOND", "EMPTY"]
