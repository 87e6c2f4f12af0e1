"""How each line's pseudo-inverse is regularised: the options
(:class:`Regularisation`, with the fixed parameter or the noise level it
needs) and the one judge of an identification's keywords
(:func:`regularisation`). The choice itself — per line or per band — is made
in the core (``fbsfast_core::regularisation``), in one call."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data._arrays import resolve_threads

METHODS = ("pinv", "tsvd", "tikhonov")
CHOICES = ("gcv", "lcurve", "discrepancy", "fixed")


@dataclass(frozen=True)
class Regularisation:
    """How each line's pseudo-inverse is regularised; validated once.

    Parameters
    ----------
    method : {"pinv", "tsvd", "tikhonov"}
        ``"pinv"``: numpy's ``pinv`` (singular values above ``rcond·σ_max``);
        ``"tsvd"``: keep the ``r`` largest singular values; ``"tikhonov"``:
        minimise ``‖H f − u‖² + λ²‖f‖²`` (filter factors ``σ²/(σ² + λ²)``).
    choice : {"gcv", "lcurve", "discrepancy", "fixed"}, optional
        How ``r`` or ``λ`` is found per line: generalised cross-validation
        (default), the L-curve corner, the discrepancy principle (needs the
        noise level), or given (``"fixed"``, implied by a given parameter).
    rcond : float
        ``method="pinv"``'s relative cut-off (numpy's default 1e-15).
    tau : float
        Discrepancy safety factor: the residual may reach ``τ ‖noise‖``.
    bands : int or sequence of float, optional
        Choose one parameter per band instead of per line: an int is lines
        per band, a sequence the band edges in Hz. The band's criterion is
        the sum of its lines' (GCV) or of their curves (L-curve,
        discrepancy); ``λ`` is shared relative to each line's ``σ_max``.
    grid_min, grid_points : float, int
        The Tikhonov search: ``grid_points`` values of ``λ`` log-spaced up
        to ``σ_max``, from ``grid_min·σ_max`` (0: four decades below the
        line's smallest singular value; bands: 1e-10).
    threads : int, optional
        Worker threads (default all cores, ``FBSFAST_NUM_THREADS``).
    lam, rank : number or sequence (one per line), optional
        The fixed Tikhonov ``λ`` or TSVD rank of ``choice="fixed"``.
    noise, relative_noise : optional
        The noise level of the responses for ``choice="discrepancy"``: the
        standard deviation of each entry (a number, per line, or per line and
        channel), or a fraction of each entry.
    """

    method: str = "pinv"
    choice: str | None = None
    rcond: float = 1e-15
    tau: float = 1.0
    bands: Any = None
    grid_min: float = 0.0
    grid_points: int = 200
    threads: int | None = None
    lam: Any = None
    rank: Any = None
    noise: Any = None
    relative_noise: Any = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.choice is not None and self.choice not in CHOICES:
            raise ValueError(f"choice must be one of {CHOICES} or None, got {self.choice!r}")
        if self.method == "pinv" and self.choice not in (None, "fixed"):
            raise ValueError(f"method='pinv' has no parameter to choose (choice={self.choice!r}): use "
                             "method='tsvd' or 'tikhonov'")
        for name in ("rcond", "tau", "grid_min"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) \
                    or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.grid_min >= 1:
            raise ValueError(f"grid_min must be < 1 (a fraction of sigma_max), got {self.grid_min!r}")
        if isinstance(self.grid_points, bool) or not isinstance(self.grid_points, (int, np.integer)) \
                or self.grid_points < 2:
            raise ValueError(f"grid_points must be an integer >= 2, got {self.grid_points!r}")
        if self.bands is not None:
            b = self.bands
            if isinstance(b, (int, np.integer)) and not isinstance(b, bool):
                if b < 1:
                    raise ValueError(f"bands as lines per band must be >= 1, got {b!r}")
            else:
                e = np.asarray(b, dtype=float)
                if e.ndim != 1 or e.size < 2 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0):
                    raise ValueError("bands must be lines per band (int) or increasing band edges in Hz")
                object.__setattr__(self, "bands", tuple(float(x) for x in e))
            if self.method == "pinv":
                raise ValueError("bands choose a parameter per band: use method='tsvd' or 'tikhonov'")
        resolve_threads(self.threads)
        for name in ("lam", "rank", "noise"):
            v = getattr(self, name)
            if v is not None:
                _parameter_values(v, name)
                if isinstance(v, (list, tuple, np.ndarray)):   # held as a tuple: the options stay hashable
                    a = np.asarray(v, dtype=float)
                    held = float(a) if a.ndim == 0 else tuple(map(tuple, a.tolist())) if a.ndim > 1 \
                        else tuple(a.tolist())
                    object.__setattr__(self, name, held)
        if self.relative_noise is not None and not _number(self.relative_noise):
            raise ValueError(f"relative_noise must be one number >= 0 (a fraction of each response entry; per line "
                             f"or channel, give noise= instead), got {self.relative_noise!r}")
        if isinstance(self.relative_noise, np.ndarray):   # a 0-d array, held as a number (hashable)
            object.__setattr__(self, "relative_noise", float(self.relative_noise))

    @property
    def resolved_choice(self) -> str:
        """The choice in effect (``"fixed"`` for ``pinv``)."""
        if self.method == "pinv":
            return "fixed"
        return self.choice or "gcv"

    @property
    def resolved_threads(self) -> int:
        return resolve_threads(self.threads)


def _regularisation(options: Regularisation | None, method: str | None, choice: str | None, rcond: Any,
                    bands: Any, tau: Any, threads: int | None, fixed: bool) -> Regularisation:
    base = options if options is not None else Regularisation()
    kw: dict[str, Any] = {}
    if method is not None:
        kw["method"] = method
    if choice is not None:
        kw["choice"] = choice
    elif fixed:
        kw["choice"] = "fixed"
    for name, v in (("rcond", rcond), ("bands", bands), ("tau", tau), ("threads", threads)):
        if v is not None:
            kw[name] = v
    return Regularisation(**{**base.__dict__, **kw})


#: the keywords of :func:`regularisation` (and of every identification function, and of a job's ``[tpa]`` table)
KEYWORDS = ("method", "choice", "lam", "rank", "rcond", "tau", "bands", "noise", "relative_noise", "grid_min",
            "grid_points")


def _number(x: Any) -> bool:
    """A real, finite number >= 0 (not a bool, a string or a complex)."""
    if isinstance(x, np.ndarray) and x.ndim == 0:
        x = x[()]
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        return False
    try:
        return math.isfinite(float(x)) and x >= 0
    except OverflowError:   # an int beyond every float
        return False


def _parameter_values(value: Any, name: str) -> None:
    """``lam``/``rank``/``noise``: a real number >= 0 or a sequence of them
    (the length is checked against the lines where the data is)."""
    try:
        flat = list(np.ravel(np.asarray(value, dtype=object)))
    except (ValueError, TypeError):   # ragged nesting
        flat = []
    if not flat or not all(_number(x) for x in flat):
        raise ValueError(f"{name} must be a number >= 0 or one per line (real and finite), got {value!r}")
    if name == "rank" and not all(float(x) == round(float(x)) and x >= 1 for x in flat):
        raise ValueError(f"rank must be a positive integer (or one per line), got {value!r}")


def regularisation(options: Regularisation | None = None, *, method: str | None = None, choice: str | None = None,
                   lam: Any = None, rank: Any = None, rcond: Any = None, tau: Any = None, bands: Any = None,
                   noise: Any = None, relative_noise: Any = None, grid_min: Any = None, grid_points: Any = None,
                   threads: int | None = None) -> Regularisation:
    """The :class:`Regularisation` that the keywords of an identification
    (:func:`identify_forces`) ask for, every rule among them checked — the
    one place that judges them, for the API and for job files.

    ``lam`` implies ``method="tikhonov"`` and ``rank`` ``method="tsvd"``
    (``choice="fixed"``; not both, and not with another method);
    ``choice="fixed"`` needs one of them; ``noise`` or ``relative_noise``
    (one, not both) go with ``choice="discrepancy"`` only. Keywords left
    None keep the fields of ``options``. Raises ``ValueError`` naming the
    keyword.
    """
    if options is not None and not isinstance(options, Regularisation):
        raise ValueError(f"options must be an fbsfast.tpa.Regularisation, got {type(options).__name__}")
    if lam is not None and rank is not None:
        raise ValueError("give lam (Tikhonov) or rank (TSVD), not both")
    if lam is not None:
        _parameter_values(lam, "lam")
        method = method or "tikhonov"
        if method != "tikhonov":
            raise ValueError(f"lam is Tikhonov's parameter; method={method!r}")
    if rank is not None:
        _parameter_values(rank, "rank")
        method = method or "tsvd"
        if method != "tsvd":
            raise ValueError(f"rank is the TSVD's parameter; method={method!r}")
    reg = _regularisation(options, method, choice, rcond, bands, tau, threads,
                          fixed=lam is not None or rank is not None)
    if grid_min is not None or grid_points is not None:
        kw = {k: v for k, v in (("grid_min", grid_min), ("grid_points", grid_points)) if v is not None}
        reg = Regularisation(**{**reg.__dict__, **kw})
    kept = {k: v for k, v in (("lam", lam), ("rank", rank), ("noise", noise), ("relative_noise", relative_noise))
            if v is not None}
    if kept:
        reg = Regularisation(**{**reg.__dict__, "lam": None, "rank": None, "noise": None, "relative_noise": None,
                                **kept})
    lam = reg.lam if lam is None else lam
    rank = reg.rank if rank is None else rank
    noise = reg.noise if noise is None else noise
    relative_noise = reg.relative_noise if relative_noise is None else relative_noise
    if reg.resolved_choice == "fixed" and reg.method != "pinv" and lam is None and rank is None:
        raise ValueError(f"choice='fixed' needs {'lam' if reg.method == 'tikhonov' else 'rank'}=")
    if reg.resolved_choice == "discrepancy":
        if (noise is None) == (relative_noise is None):
            raise ValueError("choice='discrepancy' needs the noise level: give noise= (absolute standard deviation "
                             "of the responses) or relative_noise= (a fraction of each entry), not both")
        if noise is not None:
            _parameter_values(noise, "noise")
    elif noise is not None or relative_noise is not None:
        raise ValueError("noise/relative_noise are for choice='discrepancy'")
    return reg


# ---------------------------------------------------------------------- one parameter per band


def band_index(freq: np.ndarray, bands: Any) -> np.ndarray:
    """The band of each line (``0..n_bands``): ``bands`` lines per band, or
    the band edges in Hz (lines outside go to the nearest band)."""
    if isinstance(bands, (int, np.integer)):
        return np.arange(freq.size) // int(bands)
    edges = np.asarray(bands, dtype=float)
    idx = np.clip(np.digitize(freq, edges) - 1, 0, edges.size - 2)
    return np.unique(idx, return_inverse=True)[1]
