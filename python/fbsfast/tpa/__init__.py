"""Component TPA: blocked forces from operating data, on-board validation,
and transfer to a new receiver (the hybrid procedure of Chapter 7).

A vibrating source (tyre + suspension + its bushings) is characterised by
the **blocked forces** ``f_bl`` at its interface with the receiver: the
forces it would exert on a rigid receiver. They are a property of the
source alone, so forces identified on one vehicle predict the noise of
another (a new body): ``u_target = Y_new[target, b] f_bl``.

Identification, one call each, every line in parallel in Rust
(:mod:`fbsfast_core::inverse`), from operating responses ``u``
(:class:`~fbsfast.data.operating.Operating`: spectra of several cases, or a CSD):

==========================  =========================================================
function                    per line
==========================  =========================================================
:func:`blocked_forces`      in situ: ``f_bl = Y_C[ind, b]⁺ u[ind]`` on the assembly
                            (indicators on the receiver, more than forces)
:func:`free_velocity`       ``f_bl = Y_S[b, b]⁻¹ u_free`` from the free source
:func:`interface_forces`    matrix inverse / classical TPA: the actual interface
                            forces ``g = Y_R[ind, b]⁺ u[ind]`` from the passive
                            receiver's FRFs
:func:`pseudo_forces`       equivalent forces at accessible source points
==========================  =========================================================

With a CSD ``S_uu`` the forces are ``S_ff = X S_uu Xᴴ`` and a prediction is
``S_tt = Y_t S_ff Y_tᴴ``. ``X`` is a regularised pseudo-inverse
(:class:`Regularisation`): numpy's ``pinv`` (default), truncated SVD or
Tikhonov, the parameter given or chosen per line (or per band) by
generalised cross-validation, the L-curve corner or the discrepancy
principle. The forces keep a per-line report (:class:`InversionInfo`).

:meth:`Forces.validate` compares the prediction at validation channels
(left out of the inversion) with their measurement: error per line and per
band in dB, and a consistency indicator. :meth:`Forces.predict` and
:meth:`Forces.contributions` transfer the forces through any FRF or
:class:`~fbsfast.Assembly` (the source on another receiver).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from ..data import weighting
from ..data._arrays import readable, resolve_threads
from ..data.frf import FRF
from ..data.operating import RESPONSE_OF, Operating
from ..plots import inversion_figure

__all__ = [
    "Regularisation",
    "regularisation",
    "KEYWORDS",
    "InversionInfo",
    "Forces",
    "Validation",
    "Contributions",
    "blocked_forces",
    "free_velocity",
    "interface_forces",
    "pseudo_forces",
    "identify_forces",
]

METHODS = ("pinv", "tsvd", "tikhonov")
CHOICES = ("gcv", "lcurve", "discrepancy", "fixed")
#: the Tikhonov grid of a band choice starts here (λ / σ_max)
BAND_GRID_MIN = 1e-10
#: the report's columns, in the Rust core's order
REPORT = ("parameter", "rank", "effective_rank", "residual", "norm", "criterion", "sigma_max", "sigma_min", "cond",
          "solver")
#: how a line was solved (the report's solver code)
SOLVERS = ("svd", "qr", "evd")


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
    """

    method: str = "pinv"
    choice: str | None = None
    rcond: float = 1e-15
    tau: float = 1.0
    bands: Any = None
    grid_min: float = 0.0
    grid_points: int = 200
    threads: int | None = None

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


def _parameter_values(value: Any, name: str) -> None:
    """``lam``/``rank``/``noise``: a number >= 0 or a sequence of them (the
    length is checked against the lines where the data is)."""
    a = value if isinstance(value, (list, tuple, np.ndarray)) else [value]
    ok = len(a) > 0 and all(not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating))
                            and np.isfinite(x) and x >= 0 for x in np.ravel(np.asarray(a, dtype=object)))
    if not ok:
        raise ValueError(f"{name} must be a number >= 0 or one per line, got {value!r}")
    if name == "rank" and not all(float(x) == round(float(x)) and x >= 1 for x in np.ravel(np.asarray(a, object))):
        raise ValueError("rank must be a positive integer (or one per line)")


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


@dataclass
class InversionInfo:
    """Per-line report of an inversion: what was chosen and how well posed.

    ``parameter`` (``λ`` for Tikhonov, the rank for TSVD/pinv), ``rank``
    (singular values kept, or with filter factor above ½), ``effective_rank``
    (``Σ φᵢ``), ``residual`` ``‖H f − u‖`` and ``norm`` ``‖f‖`` (Frobenius
    over cases; for a CSD the square roots of the traces), ``criterion``
    (GCV value, L-curve curvature or residual − target at the choice),
    ``sigma_max``/``sigma_min`` of ``H`` and ``cond`` (their ratio);
    ``solver`` per line: ``"svd"`` (a thin SVD), ``"qr"`` (``method="pinv"``
    on a line certified well-conditioned by a 1-norm estimate, which
    ``cond`` holds; no SVD, ``sigma_*`` NaN) or ``"evd"`` (Tikhonov / TSVD
    by the eigen-decomposition of ``HᴴH``, used where the chosen filter
    discards every singular value the squaring cannot resolve: its
    deviation from the SVD form is certified below 1e-8 relative;
    ``sigma_min``/``cond`` NaN where ``σ_min < 30 √ε σ_max``);
    ``method``, ``choice`` and ``bands`` (band index of every line, or None).
    """

    freq: np.ndarray
    parameter: np.ndarray
    rank: np.ndarray
    effective_rank: np.ndarray
    residual: np.ndarray
    norm: np.ndarray
    criterion: np.ndarray
    sigma_max: np.ndarray
    sigma_min: np.ndarray
    cond: np.ndarray
    solver: np.ndarray
    method: str
    choice: str
    bands: np.ndarray | None = None

    @classmethod
    def from_report(cls, freq: np.ndarray, rep: np.ndarray, reg: Regularisation, bands: np.ndarray | None,
                    choice: str | None = None) -> InversionInfo:
        cols = {name: rep[:, j].copy() for j, name in enumerate(REPORT)}
        cols["rank"] = cols["rank"].astype(np.int64)
        cols["solver"] = np.asarray(SOLVERS)[cols["solver"].astype(np.int64)]
        return cls(freq, **cols, method=reg.method, choice=choice or reg.resolved_choice, bands=bands)

    def plot(self, **kwargs: Any) -> Any:
        """Condition, chosen parameter and rank per line (matplotlib)."""

        return inversion_figure(self, **kwargs)


@dataclass
class Forces:
    """Identified forces per line and what they came from.

    ``data`` is an :class:`~fbsfast.data.operating.Operating` (quantity
    ``"force"``) at the force DoFs ``labels``: spectra ``(n_lines, n_forces,
    n_cases)`` or a CSD ``(n_lines, n_forces, n_forces)``. ``kind`` is
    ``"blocked"``, ``"interface"`` or ``"pseudo"``; ``indicators`` the
    channels inverted; ``info`` the per-line :class:`InversionInfo`;
    ``validation`` the on-board :class:`Validation` when validation channels
    were given.
    """

    data: Operating
    kind: str
    indicators: tuple[str, ...]
    info: InversionInfo
    validation: Validation | None = None
    response_quantity: str = "displacement"

    @property
    def freq(self) -> np.ndarray:
        return self.data.freq

    @property
    def labels(self) -> tuple[str, ...]:
        return self.data.channels

    @property
    def values(self) -> np.ndarray:
        return self.data.data

    def __repr__(self) -> str:
        return (f"Forces({self.kind}, {self.data.n_lines} lines, {len(self.labels)} forces from "
                f"{len(self.indicators)} indicators, {self.info.method}/{self.info.choice})")

    def _paths(self, system: Any, targets: Sequence[str] | None, threads: int | None) -> FRF:
        """The transfer paths ``Y[targets, labels]`` from an FRF or an Assembly."""
        labels = list(self.labels)
        if hasattr(system, "couple"):
            if targets is None:
                raise ValueError("targets are needed to couple an Assembly")
            y = system.couple(list(targets), labels, threads=threads)
        elif isinstance(system, FRF):
            y = system.sel(list(targets) if targets is not None else None, labels)
        else:
            raise ValueError(f"the transfer paths must be an FRF or an Assembly, got {type(system).__name__}")
        self.data.same_lines(y.freq, "transfer paths vs forces")
        y.require(what="transfer paths of the prediction")
        return y

    def predict(self, system: Any, targets: Sequence[str] | None = None, *, threads: int | None = None) -> Operating:
        """Responses of these forces through ``system`` at ``targets``:
        ``Y[t, b] f`` per line (spectra), ``Y S_ff Yᴴ`` (CSD). ``system`` is
        an FRF (its outputs by default) or an :class:`~fbsfast.Assembly` (the
        source on a new receiver: coupled for ``targets`` from the force
        DoFs)."""
        y = self._paths(system, targets, threads)
        out = _core.predict(readable(y.data), readable(self.data.data), self.data.is_csd, resolve_threads(threads))
        q = RESPONSE_OF.get(y.quantity, "mixed")
        return Operating.from_validated(self.freq, out, tuple(y.outputs), self.data.cases, self.data.kind, q)

    def contributions(self, system: Any, targets: Sequence[str] | None = None, *,
                      groups: dict[str, str] | None = None, threads: int | None = None) -> Contributions:
        """Path contributions at ``targets`` per force DoF (and per group of
        DoFs, e.g. per connection: ``groups`` maps a force label to its
        group, default its node). Spectra: ``Y_tj f_j`` per case; CSD: the
        partial auto-spectra ``Re(Y_tj (S_ff Y_tᴴ)_j)``, which sum to the
        target's auto-spectrum."""
        y = self._paths(system, targets, threads)
        Y = y.data
        F = self.data.data
        if self.data.is_csd:
            SY = np.einsum("kjl,ktl->kjt", F, Y.conj())
            part = np.einsum("ktj,kjt->ktj", Y, SY).real
        else:
            part = Y[:, :, :, None] * F[:, None, :, :]
        lab = list(self.labels)
        grp = [(groups or {}).get(x, x.rsplit(":", 1)[0]) for x in lab]
        return Contributions(self.freq, part, tuple(y.outputs), tuple(lab), tuple(grp), self.data.is_csd)

    def validate(self, system: Any, measured: Operating, channels: Sequence[str] | None = None, *,
                 threads: int | None = None) -> Validation:
        """On-board validation: predict ``channels`` (left out of the
        inversion) through ``system`` and compare with ``measured``."""
        ch = list(channels) if channels is not None else list(measured.channels)
        pred = self.predict(system, ch, threads=threads)
        meas = measured.sel(ch)
        if meas.is_csd != pred.is_csd:
            meas = meas.to_csd()
            pred = pred.to_csd()
        return Validation.compare(pred, meas)


@dataclass
class Validation:
    """Predicted against measured responses at validation channels.

    ``error_db`` ``(n_lines, n_channels)``: ``10 log10(P_pred / P_meas)``
    of each channel's power (auto-spectrum, or mean ``|u|²`` over cases);
    ``relative_error`` per line: ``‖pred − meas‖ / ‖meas‖`` over channels
    and cases (CSD: Frobenius); ``consistency`` per line: the assurance
    criterion ``|⟨pred, meas⟩|² / (‖pred‖² ‖meas‖²)`` of the stacked
    validation data — 1 when the forces explain the measured responses in
    magnitude and phase, the number to trust the forces by.
    """

    predicted: Operating
    measured: Operating
    error_db: np.ndarray
    relative_error: np.ndarray
    consistency: np.ndarray

    @classmethod
    def compare(cls, pred: Operating, meas: Operating) -> Validation:
        pp, pm = pred.auto(), meas.auto()
        tiny = np.finfo(float).tiny
        err_db = 10 * np.log10(np.maximum(pp, tiny) / np.maximum(pm, tiny))
        a = pred.data.reshape(pred.n_lines, -1)
        b = meas.data.reshape(meas.n_lines, -1)
        nb = np.linalg.norm(b, axis=1)
        rel = np.linalg.norm(a - b, axis=1) / np.maximum(nb, tiny)
        inner = np.abs(np.einsum("ki,ki->k", a.conj(), b)) ** 2
        cons = inner / np.maximum(np.linalg.norm(a, axis=1) ** 2 * nb**2, tiny)
        return cls(pred, meas, err_db, rel, cons)

    @property
    def channels(self) -> tuple[str, ...]:
        return self.measured.channels

    @property
    def freq(self) -> np.ndarray:
        return self.measured.freq

    def band_error_db(self, bands: Any) -> tuple[np.ndarray, np.ndarray]:
        """The level error per band ``(n_bands, n_channels)`` in dB (band
        power predicted over measured) and the band centres; ``bands`` are
        edges in Hz."""
        edges = np.asarray(bands, dtype=float)
        idx = np.digitize(self.freq, edges) - 1
        nb = edges.size - 1
        pp, pm = self.predicted.auto(), self.measured.auto()
        out = np.full((nb, pp.shape[1]), np.nan)
        for_band = (idx >= 0) & (idx < nb)
        sp = np.zeros((nb, pp.shape[1]))
        sm = np.zeros((nb, pp.shape[1]))
        np.add.at(sp, idx[for_band], pp[for_band])
        np.add.at(sm, idx[for_band], pm[for_band])
        ok = sm > 0
        out[ok] = 10 * np.log10(np.maximum(sp[ok], np.finfo(float).tiny) / sm[ok])
        return out, 0.5 * (edges[:-1] + edges[1:])

    def summary(self) -> str:
        med = float(np.median(np.abs(self.error_db)))
        return (f"validation on {len(self.channels)} channels: median |level error| {med:.2f} dB, "
                f"median consistency {float(np.median(self.consistency)):.4f}, "
                f"median relative error {float(np.median(self.relative_error)):.3e}")


@dataclass
class Contributions:
    """Path contributions at the targets: ``data`` ``(n_lines, n_targets,
    n_forces, n_cases)`` complex (spectra) or ``(n_lines, n_targets,
    n_forces)`` partial auto-spectra (CSD)."""

    freq: np.ndarray
    data: np.ndarray
    targets: tuple[str, ...]
    forces: tuple[str, ...]
    groups: tuple[str, ...]
    csd: bool = False
    _group_names: list[str] = field(default_factory=list)

    def total(self) -> np.ndarray:
        """The target response: the sum of the paths (spectra ``(n_lines,
        n_targets, n_cases)``, CSD auto-spectra ``(n_lines, n_targets)``)."""
        return self.data.sum(axis=2)

    def _power(self, band: tuple[float, float] | None) -> np.ndarray:
        """Each path's power summed over the band's lines ``(n_targets, n_forces)``."""
        sel = np.ones(self.freq.size, dtype=bool) if band is None else (self.freq >= band[0]) & (
            self.freq <= band[1])
        if not sel.any():
            raise ValueError(f"no line in the band {band}")
        d = self.data[sel]
        return d.sum(axis=0) if self.csd else (np.abs(d) ** 2).mean(axis=3).sum(axis=0)

    def ranking(self, target: str | int = 0, *, by: str = "dof", band: tuple[float, float] | None = None,
                normalised: bool = True) -> list[tuple[str, float]]:
        """Paths ranked by their power at ``target`` over ``band`` (Hz), by
        force DoF (``by="dof"``) or by group (``by="group"``: connection)."""
        t = self.targets.index(target) if isinstance(target, str) else int(target)
        p = self._power(band)[t]
        if by == "dof":
            names, vals = list(self.forces), p
        elif by == "group":
            names = list(dict.fromkeys(self.groups))
            vals = np.array([p[[i for i, g in enumerate(self.groups) if g == n]].sum() for n in names])
        else:
            raise ValueError(f"by must be 'dof' or 'group', got {by!r}")
        total = float(np.sum(np.abs(vals))) if normalised else 1.0
        order = np.argsort(-np.abs(vals))
        return [(names[i], float(vals[i]) / (total if total > 0 else 1.0)) for i in order]


# ---------------------------------------------------------------------- identification


def _band_index(freq: np.ndarray, bands: Any) -> np.ndarray:
    if isinstance(bands, (int, np.integer)):
        return np.arange(freq.size) // int(bands)
    edges = np.asarray(bands, dtype=float)
    idx = np.clip(np.digitize(freq, edges) - 1, 0, edges.size - 2)
    return np.unique(idx, return_inverse=True)[1]


def _band_parameters(curves: np.ndarray, rep: np.ndarray, band: np.ndarray, reg: Regularisation, m: int,
                     target: np.ndarray | None) -> np.ndarray:
    """One parameter per band from the per-line curves ``(n_lines, 3, n_grid)``
    (ρ², η², Σφ on the common grid), spread back to the lines: ``λ =
    t σ_max`` (Tikhonov) or a rank (TSVD)."""
    rho2, eta2, dof = curves[:, 0], curves[:, 1], curves[:, 2]
    nb = int(band.max()) + 1
    choice = reg.resolved_choice

    def band_sum(a: np.ndarray) -> np.ndarray:
        out = np.zeros((nb,) + a.shape[1:])
        np.add.at(out, band, a)
        return out

    if choice == "gcv":
        with np.errstate(divide="ignore", invalid="ignore"):
            t = m - dof
            g = np.where(t > 1e-12 * m, rho2 / t**2, np.inf)
        j = np.argmin(band_sum(g), axis=1)
    elif choice == "discrepancy":
        ok = band_sum(rho2) <= band_sum(target[:, None] ** 2)
        if reg.method == "tikhonov":  # the largest λ within the target
            j = np.where(ok.any(axis=1), ok.shape[1] - 1 - np.argmax(ok[:, ::-1], axis=1), 0)
        else:  # the smallest rank within it
            j = np.where(ok.any(axis=1), np.argmax(ok, axis=1), ok.shape[1] - 1)
    elif choice == "lcurve":
        x = 0.5 * np.log(np.maximum(band_sum(rho2), np.finfo(float).tiny))
        y = 0.5 * np.log(np.maximum(band_sum(eta2), np.finfo(float).tiny))
        j = np.array([_menger_corner(x[b], y[b], reg.method == "tikhonov") for b in range(nb)])
    else:
        raise ValueError(f"choice {choice!r} cannot be made per band")
    jl = j[band]
    if reg.method == "tikhonov":
        grid = np.geomspace(reg.grid_min or BAND_GRID_MIN, 1.0, curves.shape[2])
        return grid[jl] * rep[:, 6]
    return (jl + 1).astype(float)


def _menger_corner(x: np.ndarray, y: np.ndarray, tikhonov: bool) -> int:
    """The point of largest Menger curvature of a discrete L-curve (the
    corner bends towards the origin)."""
    p0, p1, p2 = np.s_[:-2], np.s_[1:-1], np.s_[2:]
    cross = (x[p1] - x[p0]) * (y[p2] - y[p1]) - (y[p1] - y[p0]) * (x[p2] - x[p1])
    d = (np.hypot(x[p1] - x[p0], y[p1] - y[p0]) * np.hypot(x[p2] - x[p1], y[p2] - y[p1])
         * np.hypot(x[p2] - x[p0], y[p2] - y[p0]))
    with np.errstate(divide="ignore", invalid="ignore"):
        # TSVD: ρ falls as the rank grows (clockwise corner); Tikhonov: ρ grows with λ
        k = np.where(d > 0, (2.0 if tikhonov else -2.0) * cross / d, -np.inf)
    if not np.isfinite(k).any():
        return int(x.size - 1)
    return int(np.argmax(k)) + 1


def _per_line(value: Any, n_lines: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n_lines, float(a))
    if a.shape != (n_lines,):
        raise ValueError(f"{name} must be a number or one value per line ({n_lines}), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        k = int(np.flatnonzero(~np.isfinite(a) | (a < 0))[0])
        raise ValueError(f"{name} must be finite and >= 0 (line {k}: {a[k]!r})")
    return a


def _noise_target(noise: Any, relative_noise: Any, u: np.ndarray, csd: bool, tau: float,
                  w: np.ndarray | None = None) -> np.ndarray:
    """The discrepancy target ``τ ‖e‖`` per line from the noise level: the
    standard deviation of each response entry (``noise``: a number, per line
    ``(n_lines,)`` or per line and channel ``(n_lines, m)``; for a CSD the
    noise's auto-spectrum is ``noise²``), or relative to each entry (of the
    weighted responses ``u`` where weighted). With weights ``w`` ``(n_lines,
    m)`` the target is that of the weighted residual, ``τ ‖W^{1/2} e‖``."""
    nl, m = u.shape[0], u.shape[1]
    cases = 1 if csd else u.shape[2]
    if relative_noise is not None:
        r = float(relative_noise)
        if not np.isfinite(r) or r < 0:
            raise ValueError(f"relative_noise must be >= 0, got {relative_noise!r}")
        power = np.einsum("kii->k", u).real if csd else np.sum(np.abs(u) ** 2, axis=(1, 2))
        return tau * r * np.sqrt(power)
    a = np.asarray(noise, dtype=float)
    if a.ndim == 0 or a.shape == (nl,):
        a = np.broadcast_to(a.reshape(-1, 1) if a.ndim else a, (nl, m))
    if a.shape != (nl, m) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"noise must be >= 0: a number, (n_lines,) = ({nl},) or (n_lines, channels) = ({nl}, {m}), "
                         f"got shape {np.shape(noise)}")
    if w is not None:
        a = a * np.sqrt(w)
    return tau * np.sqrt(cases * np.sum(a**2, axis=1))


def _weighted(h: np.ndarray, u: np.ndarray, csd: bool, w: np.ndarray | None, freq: np.ndarray, n_forces: int,
              method: str, indicators: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The weighted problem ``W^{1/2} H``, ``W^{1/2} u`` (CSD: ``W^{1/2} S
    W^{1/2}``) with each line's weights divided by their largest, and those
    normalised weights (None: uniform on every line, the unweighted problem
    itself — the given views, the same numbers). The scaling of the rows is
    elementwise numpy over the stack (copies of ``H`` and ``u``); the
    inversion stays one Rust call."""
    if w is None:
        return h, u, None
    top = w.max(axis=1)
    if np.any(top <= 0):
        k = int(np.flatnonzero(top <= 0)[0])
        raise ValueError(f"weights: line {k} ({freq[k]:g} Hz): every indicator has weight 0")
    if method == "pinv":
        kept = np.count_nonzero(w > 0, axis=1)
        if np.any(kept < n_forces):
            k = int(np.flatnonzero(kept < n_forces)[0])
            raise ValueError(f"weights: line {k} ({freq[k]:g} Hz): {int(kept[k])} indicators with weight > 0 for "
                             f"{n_forces} forces — under-determined there; regularise (method='tsvd' or "
                             f"'tikhonov') or keep more indicators (of {list(indicators)[:6]}…)")
    wn = w / top[:, None]
    if np.all(wn == 1.0):
        return h, u, None
    r = np.sqrt(wn)
    hw = h * r[:, :, None]
    # a CSD scaled by r_i r_j (a symmetric product: the weighted CSD stays exactly Hermitian)
    uw = u * (r[:, :, None] * r[:, None, :]) if csd else u * r[:, :, None]
    return hw, uw, wn


def identify_forces(frf: FRF, responses: Operating, *, indicators: Sequence[str] | None = None,
                    forces: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                    kind: str = "blocked", method: str | None = None, choice: str | None = None,
                    lam: Any = None, rank: Any = None, rcond: Any = None, noise: Any = None,
                    relative_noise: Any = None, tau: Any = None, bands: Any = None,
                    options: Regularisation | None = None, threads: int | None = None,
                    weights: Any = None) -> Forces:
    """``f = H⁺ u`` per line with ``H = frf[indicators, forces]`` (the one
    kernel behind :func:`blocked_forces`, :func:`free_velocity`,
    :func:`interface_forces` and :func:`pseudo_forces`; see those).

    With ``weights`` the inversion is the weighted least-squares fit
    ``min ‖W(ω)^{1/2}(H f − u)‖`` (with Tikhonov ``+ λ²‖f‖²``): the rows of
    ``H`` and ``u`` (a CSD on both sides) are scaled by ``√w`` before the
    kernel, so the regularisation choice (GCV, L-curve, discrepancy) acts on
    the weighted problem and :attr:`InversionInfo.residual` reports the
    weighted residual. Each line's weights are relative: divided by their
    largest, so the most trusted indicator keeps the data's scale (the
    meaning of ``λ`` and of the noise level). Weights uniform over the
    indicators of every line are the unweighted problem, solved as such
    (the same numbers).

    Parameters
    ----------
    frf : FRF
        Transfer paths from the forces (inputs) to at least the indicator
        (and validation) channels (outputs).
    responses : Operating
        Operating spectra or CSD at (at least) the indicator channels.
    indicators : labels, optional
        Channels inverted (default: every response channel that is an
        output of ``frf``, less ``validation``).
    forces : labels, optional
        Force DoFs (default: ``frf.inputs``).
    validation : labels, optional
        Channels left out of the inversion and predicted for
        :attr:`Forces.validation`.
    method, choice, rcond, tau, bands, options, threads
        The :class:`Regularisation` (keywords replace the fields of ``options``).
    lam, rank : number or (n_lines,), optional
        A fixed Tikhonov ``λ`` or TSVD rank (sets ``method`` and ``choice="fixed"``).
    noise, relative_noise
        The noise level of the responses for ``choice="discrepancy"``
        (with ``weights``: the target is the weighted noise ``τ ‖W^{1/2} e‖``).
    weights : optional
        Trust in each indicator on each line (see :mod:`fbsfast.weighting`):
        a :class:`~fbsfast.weighting.LineWeights` (its channels picked by
        label, its lines checked against the FRF's), an ``(n_lines,
        n_indicators)`` array in the order of the indicators, or constants
        (a number, ``(n_indicators,)``, a label mapping: unlisted weigh 1).
        A weight of 0 leaves the indicator out on that line.
    """
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__} (couple an Assembly first, or "
                         "call blocked_forces with it)")
    if not isinstance(responses, Operating):
        raise ValueError(f"responses must be an fbsfast.Operating, got {type(responses).__name__}")
    reg = regularisation(options, method=method, choice=choice, lam=lam, rank=rank, rcond=rcond, tau=tau,
                         bands=bands, noise=noise, relative_noise=relative_noise, threads=threads)
    responses.same_lines(frf.freq, "responses vs frf")
    want = RESPONSE_OF[frf.quantity]
    if responses.quantity not in (want, "mixed"):
        raise ValueError(f"the responses are {responses.quantity} but the FRF is a {frf.quantity} "
                         f"(its responses are {want}): convert one with FRF.to(...)")
    val = list(validation or [])
    outs = set(frf.outputs)
    if indicators is None:
        ind = [c for c in responses.channels if c in outs and c not in set(val)]
    else:
        ind = list(indicators)
    if not ind:
        raise ValueError("no indicator channel: the responses' channels are not outputs of the FRF")
    overlap = sorted(set(ind) & set(val))
    if overlap:
        raise ValueError(f"validation channels must be left out of the inversion; {overlap[:4]} are indicators too")
    fl = list(frf.inputs) if forces is None else list(forces)
    H = frf.sel(ind, fl)
    H.require(what="transfer paths of the inversion")
    m, n = len(ind), len(fl)
    if m < n and reg.method == "pinv":
        raise ValueError(f"{m} indicator channels for {n} forces: the inversion is under-determined; give more "
                         "indicators than forces, or regularise (method='tsvd' or 'tikhonov')")
    u = responses.sel(ind)
    # views where the selection allows (the core reads any strides): no copy of the responses
    h = readable(H.data)
    ud = readable(u.data)
    csd = u.is_csd
    nl = frf.n_lines
    w = weighting.for_channels(weights, list(H.outputs), freq=frf.freq, what="weights")
    h, ud, wn = _weighted(h, ud, csd, w, frf.freq, n, reg.method, H.outputs)
    given = None
    if lam is not None:
        given = _per_line(lam, nl, "lam")
    elif rank is not None:
        given = _per_line(rank, nl, "rank")
        if np.any(given != np.round(given)) or np.any(given < 1):
            raise ValueError("rank must be a positive integer (or one per line)")
    elif reg.resolved_choice == "discrepancy":
        given = _noise_target(noise, relative_noise, ud, csd, reg.tau, wn)
    band = None
    if reg.bands is not None and reg.resolved_choice != "fixed":
        band = _band_index(frf.freq, reg.bands)
        k = min(m, n)
        n_grid = reg.grid_points if reg.method == "tikhonov" else k
        grid_reg = Regularisation(**{**reg.__dict__, "grid_min": reg.grid_min or BAND_GRID_MIN})
        _f, rep0, curves = _core.identify_forces(h, ud, csd, grid_reg, given, False, n_grid)
        given_b = _band_parameters(curves, rep0, band, grid_reg, m, given)
        fixed = Regularisation(**{**reg.__dict__, "choice": "fixed", "bands": None})
        f, rep, _c = _core.identify_forces(h, ud, csd, fixed, given_b, True, 0)
        info = InversionInfo.from_report(frf.freq, rep, reg, band)
    else:
        f, rep, _c = _core.identify_forces(h, ud, csd, reg, given, True, 0)
        info = InversionInfo.from_report(frf.freq, rep, reg, None)
    data = Operating.from_validated(frf.freq, f, tuple(fl), u.cases, u.kind, "force")
    out = Forces(data, kind, tuple(ind), info, None, responses.quantity)
    if val:
        out.validation = out.validate(frf, responses, val, threads=threads)
    return out


def _system_frf(system: Any, outputs: Sequence[str], inputs: Sequence[str], threads: int | None) -> FRF:
    if isinstance(system, FRF):
        return system
    if hasattr(system, "couple"):
        return system.couple(list(outputs), list(inputs), threads=threads)
    raise ValueError(f"the system must be an FRF or an Assembly, got {type(system).__name__}")


def _channels(responses: Operating, indicators: Any, validation: Any) -> tuple[list[str], list[str]]:
    val = list(validation or [])
    ind = list(indicators) if indicators is not None else [c for c in responses.channels if c not in set(val)]
    return ind, val


def blocked_forces(system: Any, responses: Operating, interface: Sequence[str] | None = None, *,
                   indicators: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                   vpt: Any = None, **regularisation: Any) -> Forces:
    """In-situ blocked forces: ``f_bl = Y_C[ind, b]⁺ u[ind]`` per line.

    ``system`` is the assembled FRF (outputs ⊇ indicators, inputs = the
    interface ``b``) or an :class:`~fbsfast.Assembly` (coupled here for the
    indicators and validation channels from ``interface``). Indicators
    belong on the receiver side (the relation holds there), more of them
    than forces. ``vpt`` (a :class:`~fbsfast.vpt.VPT` whose impacts are the
    interface DoFs) identifies the forces at its virtual points' DoFs
    instead: ``Y_C[ind, b] T_f``. Regularisation keywords (and
    ``weights``, per line and indicator) as in :func:`identify_forces`.
    """
    ind, val = _channels(responses, indicators, validation)
    if interface is None:
        if not isinstance(system, FRF):
            raise ValueError("interface= (the blocked-force DoFs) is needed with an Assembly")
        interface = list(system.inputs)
    frf = _system_frf(system, ind + val, interface, regularisation.get("threads"))
    if vpt is not None:
        frf = vpt.transform_inputs(frf.sel(ind + val, list(interface)), threads=regularisation.get("threads"))
        interface = list(frf.inputs)
    return identify_forces(frf, responses, indicators=ind, forces=list(interface), validation=val, kind="blocked",
                           **regularisation)


def free_velocity(source: FRF, free: Operating, interface: Sequence[str] | None = None,
                  **regularisation: Any) -> Forces:
    """Blocked forces from the free source: ``f_bl = Y_S[b, b]⁻¹ u_free``
    per line (``source``: the source's own FRF at its interface ``b``,
    free; ``free``: its operating responses there, unattached)."""
    b = list(source.inputs) if interface is None else list(interface)
    return identify_forces(source, free, indicators=b, forces=b, kind="blocked", **regularisation)


def interface_forces(receiver: FRF, responses: Operating, interface: Sequence[str] | None = None, *,
                     indicators: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                     **regularisation: Any) -> Forces:
    """Matrix inverse (classical TPA): the interface forces acting in
    operation, ``g = Y_R[ind, b]⁺ u[ind]`` from the passive receiver's FRFs
    (measured with the source removed). Path contributions follow from
    :meth:`Forces.contributions` on the same receiver."""
    ind, val = _channels(responses, indicators, validation)
    b = list(receiver.inputs) if interface is None else list(interface)
    return identify_forces(receiver, responses, indicators=ind, forces=b, validation=val, kind="interface",
                           **regularisation)


def pseudo_forces(system: Any, responses: Operating, points: Sequence[str], *,
                  indicators: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                  **regularisation: Any) -> Forces:
    """Pseudo-forces: forces at accessible ``points`` of the source that
    reproduce the receiver's operating responses, ``f_ps = Y_C[ind, ps]⁺
    u[ind]`` (``system``: an FRF with inputs at the points, or an Assembly).
    They are equivalent for the receiver, not physical forces."""
    ind, val = _channels(responses, indicators, validation)
    frf = _system_frf(system, ind + val, points, regularisation.get("threads"))
    return identify_forces(frf, responses, indicators=ind, forces=list(points), validation=val, kind="pseudo",
                           **regularisation)
