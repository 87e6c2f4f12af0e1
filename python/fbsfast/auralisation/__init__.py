"""Back to time and sound: time-domain synthesis of responses and path
contributions, random signals from a CSD, levels and listening (issue 34).

- :func:`synthesize` / :class:`Synthesiser` / :func:`stream`: force time
  histories (blocked, interface or pseudo-forces) through transfer FRFs —
  each path's signal ``y_tj = h_tj * f_j`` and the total as their sum, by
  overlap-add block convolution in the Rust core, streaming block by block
  (:mod:`._synthesis`);
- :func:`impulse_responses`: FRF → impulse response with the causality and
  leakage handling stated (frequency-domain grid, half-window taper,
  minimum phase) and the error it leaves (:mod:`._impulse`);
- :func:`random_signals`: stationary random signals whose CSD is a given
  operating CSD (per-line factorisation, random phases, overlap-add with a
  power-complementary window; :mod:`._random`);
- levels (:mod:`._levels`): SPL re 20 µPa, A-weighting (IEC 61672-1),
  third-octave bands (IEC 61260-1, base 10), overall levels, loudness
  (ISO 532-1 through the optional ``mosqito``);
- :func:`write_wavs`: WAV files of the total and of every path on one
  common scale, the scaling in each file's metadata (:mod:`._wav`).
"""

from ._impulse import ImpulseResponses, fft_grid, impulse_responses
from ._levels import (
    P_REF,
    SignalLevels,
    ThirdOctaves,
    a_weighting,
    band_levels,
    level,
    loudness,
    overall_level,
    signal_levels,
    spectrum_of,
    third_octaves,
)
from ._options import FLOAT32_RTOL, ImpulseOptions, SynthesisOptions
from ._random import csd_factor, random_signals
from ._synthesis import PathSignals, Synthesiser, stream, synthesize
from ._wav import common_full_scale, write_wavs

__all__ = [
    "ImpulseOptions",
    "SynthesisOptions",
    "FLOAT32_RTOL",
    "ImpulseResponses",
    "impulse_responses",
    "fft_grid",
    "PathSignals",
    "Synthesiser",
    "synthesize",
    "stream",
    "random_signals",
    "csd_factor",
    "P_REF",
    "a_weighting",
    "ThirdOctaves",
    "third_octaves",
    "level",
    "band_levels",
    "overall_level",
    "spectrum_of",
    "SignalLevels",
    "signal_levels",
    "loudness",
    "write_wavs",
    "common_full_scale",
]
