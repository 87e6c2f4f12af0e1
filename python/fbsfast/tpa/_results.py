"""What an identification returns: the forces (:class:`Forces`, with their
prediction, path contributions and on-board validation), the per-line report
of the inversion (:class:`InversionInfo`), :class:`Validation` and
:class:`Contributions`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from ..data._arrays import readable, resolve_threads
from ..data.frf import FRF
from ..data.operating import RESPONSE_OF, Operating
from ..plots import inversion_figure
from ._regularisation import Regularisation

#: the report's columns, in the Rust core's order
REPORT = ("parameter", "rank", "effective_rank", "residual", "norm", "criterion", "sigma_max", "sigma_min", "cond",
          "solver")
#: how a line was solved (the report's solver code)
SOLVERS = ("svd", "qr", "evd")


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
    def from_report(cls, freq: np.ndarray, rep: Mapping[str, np.ndarray], reg: Regularisation,
                    bands: np.ndarray | None, choice: str | None = None) -> InversionInfo:
        """From the core's per-line report, a record of arrays named by :data:`REPORT`."""
        cols = {name: np.asarray(rep[name]) for name in REPORT}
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
