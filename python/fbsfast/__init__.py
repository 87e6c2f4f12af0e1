"""fbsfast — fast FRF based substructuring.

A Rust core (faer for the linear algebra, rayon across spectral lines) behind
a numpy API: batched SVD and truncated pseudo-inverse, the coupling kernel
``x · Cc⁺ · y`` (eq. 4.12) and LM-FBS coupling / decoupling
``Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y`` (eqs. 4.1–4.6), on frequency-first stacks
``(n_lines, rows, cols)`` of complex FRFs. Python never loops over lines.
"""

from ._core import NonFiniteError, __version__
from .assembly import Assembly, Connection, PathContributions, band_rms, couple, decouple
from .conditioning import Reciprocity, SmoothResult, bands_from_frequencies, cmif, reciprocity, smooth, symmetrise
from .connectors import Bushing, Connector, Mount, Rigid, Spring, mount_stiffness
from .coupling import lm_fbs, signed_boolean
from .diagnostics import Diagnostics, InterfaceDiagnostics, TruncationAdvice, diagnostics, interface_diagnostics
from .frf import FRF
from .damping import Damping, ModalViscous, Rayleigh, Structural
from .modal import ComplexModalModel, MCKModel, ModalModel
from . import residual  # noqa: E402  (truncated-mode compensation)
from . import reciprocal  # noqa: E402  (transmissibility and vibro-acoustic reciprocity)
from . import io  # noqa: E402  (fbsfast.io: UFF 58, HDF5, npz)
from . import correlation  # noqa: E402  (Ch. 5: MAC, mode pair table, target function)
from . import sensitivity  # noqa: E402  (connector sweeps and analytic sensitivities)
from .identification import Identification, identify  # noqa: E402
from . import vpt  # noqa: E402  (virtual points: rotations from translational sensors)
from .vpt import VPT, Channels, VirtualPoint  # noqa: E402
from .info import SolveInfo
from .linalg import SVDResult, kernel, pinv, svd

__all__ = [
    "__version__",
    "NonFiniteError",
    "FRF",
    "Assembly",
    "Connection",
    "PathContributions",
    "couple",
    "decouple",
    "band_rms",
    "Connector",
    "Rigid",
    "Spring",
    "Bushing",
    "Mount",
    "mount_stiffness",
    "ModalModel",
    "ComplexModalModel",
    "MCKModel",
    "Damping",
    "ModalViscous",
    "Rayleigh",
    "Structural",
    "residual",
    "reciprocal",
    "vpt",
    "correlation",
    "sensitivity",
    "identify",
    "Identification",
    "VPT",
    "VirtualPoint",
    "Channels",
    "svd",
    "pinv",
    "kernel",
    "lm_fbs",
    "signed_boolean",
    "SolveInfo",
    "SVDResult",
    "symmetrise",
    "smooth",
    "reciprocity",
    "cmif",
    "bands_from_frequencies",
    "SmoothResult",
    "Reciprocity",
    "diagnostics",
    "interface_diagnostics",
    "Diagnostics",
    "InterfaceDiagnostics",
    "TruncationAdvice",
]
