"""Labelled data and the options of a solve: the bottom layer of fbsfast,
above the compiled core and below everything else.

- :mod:`.frf` — :class:`FRF`, labelled frequency-first FRF stacks;
- :mod:`.operating` — :class:`Operating`, labelled operating spectra and CSDs;
- :mod:`.timedata` — :class:`TimeData`, labelled sampled time histories;
- :mod:`.dofs` — ``NODE:DIR`` DoF labels and their selection;
- :mod:`.options` — :class:`SolveOptions`, the one validated object every
  solve takes; :mod:`.info` — :class:`SolveInfo`, the per-line report;
- :mod:`.weighting` — :class:`~fbsfast.weighting.LineWeights`, per-line
  channel weights;
- :mod:`.bands` — band integrals and RMS of spectra.
"""

from . import dofs, weighting
from .bands import band_integral, band_rms
from .frf import FRF
from .info import SolveInfo
from .operating import Operating
from .options import OptionError, SolveOptions
from .timedata import TimeData

__all__ = ["FRF", "Operating", "TimeData", "SolveOptions", "OptionError", "SolveInfo", "band_rms", "band_integral",
           "dofs", "weighting"]
