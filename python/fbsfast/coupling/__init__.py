"""Coupling: assemblies of labelled substructures and what is asked of them,
the LM-FBS kernel on arrays, and the studies built on one coupled model.

- :mod:`.lmfbs` — ``lm_fbs`` and ``signed_boolean``: LM-FBS coupling and
  decoupling on arrays, ``Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y`` (eqs. 4.1–4.6);
- :mod:`.assembly` — :class:`Assembly`: substructures, connections, the
  cached coupling problem, coupling and decoupling;
- :mod:`.paths` — transfer path analysis of the coupled model: interface
  forces, transmissibility, path contributions, operating responses
  (eqs. 4.7–4.11);
- :mod:`.sensitivity` — connector variant sweeps and analytic sensitivities
  (``fbsfast.sensitivity``); :mod:`.identification` — connector and damping
  parameters from a validation test (``fbsfast.identify``);
  :mod:`.optimisation` — connection-stiffness optimisation;
- :mod:`.conditioning` — symmetrisation, smoothing, reciprocity, CMIF
  (eqs. 4.26–4.39); :mod:`.diagnosis` — the interface problem's singular
  values and truncation advice;
- :mod:`.vpt` — the virtual point transformation (van der Seijs et al., COMPDYN 2013; it gives the 6 × 6
  point FRFs §4.4 asks for);
- :mod:`.identities` — transmissibility and vibro-acoustic reciprocity
  identities; :mod:`.correlation` — MAC, mode pairs, target functions (Ch. 5).
"""

from . import (
    conditioning,
    correlation,
    diagnosis,
    identification,
    identities,
    lmfbs,
    optimisation,
    paths,
    sensitivity,
    vpt,
)
from .assembly import SEP, Assembly, Connection, couple, decouple
from .lmfbs import coupling_problem, lm_fbs, signed_boolean
from .paths import PathContributions, band_rms

__all__ = ["Assembly", "Connection", "PathContributions", "couple", "decouple", "band_rms", "SEP", "lm_fbs",
           "signed_boolean", "coupling_problem",
           "conditioning", "correlation", "diagnosis", "identification", "identities", "lmfbs", "optimisation", "paths",
           "sensitivity", "vpt"]
