"""Assemblies of labelled substructures and what is asked of them.

- :mod:`.core` — :class:`Assembly`: substructures, connections, the cached
  coupling problem, coupling and decoupling (eqs. 4.1–4.6);
- :mod:`.paths` — transfer path analysis of the coupled model: interface
  forces, transmissibility, path contributions, operating responses;
- :mod:`.sensitivity` — connector variant sweeps and analytic sensitivities
  (``fbsfast.sensitivity``);
- :mod:`.identification` — identification of connector and damping
  parameters from a validation test (``fbsfast.identify``).
"""

from .core import SEP, Assembly, Connection, couple, decouple
from .paths import PathContributions, band_rms

__all__ = ["Assembly", "Connection", "PathContributions", "couple", "decouple", "band_rms", "SEP"]
