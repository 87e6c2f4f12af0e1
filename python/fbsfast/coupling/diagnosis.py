"""Diagnostics of a coupling problem before (or instead of) solving it.

The coupled FRFs depend on the inversion of the interface matrix
``Cc = Bu Y Bfᵀ + Γ`` (eq. 4.12): at the natural frequencies of the
substructures its rank tends to 1, at the poles of the assembly its
determinant has minima and it may become rank-deficient, and the solution
is then governed by small perturbations of the data (§4.1). These tools show
where that happens and what a truncation does there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from ..data._arrays import resolve_threads
from ..data.info import SolveInfo
from ..data.options import SolveOptions, solve_options
from .conditioning import ReciprocityCheck, cmif, reciprocity
from .lmfbs import coupling_problem

__all__ = ["InterfaceDiagnostics", "TruncationAdvice", "Diagnostics", "interface_diagnostics", "diagnostics",
           "kept_count"]


def kept_count(sv: np.ndarray, options: SolveOptions | None = None, **kw) -> np.ndarray:
    """How many of the singular values ``sv`` ``(..., k)`` (non-increasing
    per line) the truncation of ``options`` keeps: the core's own rule, the
    one :func:`fbsfast.pinv` applies."""
    opts = solve_options(options, **kw)
    s = np.ascontiguousarray(np.asarray(sv, dtype=float))
    flat = s.reshape(-1, s.shape[-1])
    return _core.kept_count(flat, opts.check(s.shape[-1])).reshape(s.shape[:-1])


@dataclass(frozen=True)
class TruncationAdvice:
    """Lines where the interface matrix is near rank-deficient, and what the
    chosen truncation does there (one entry per flagged line)."""

    lines: np.ndarray
    freq: np.ndarray | None
    ratio: np.ndarray  # σ_min / σ_max
    kept: np.ndarray
    size: int
    resonance: np.ndarray  # line is a local minimum of σ_min/σ_max
    threshold: float

    def __len__(self) -> int:
        return int(self.lines.size)

    def table(self, n: int = 20) -> str:
        """The ``n`` worst lines as a text table."""
        order = np.argsort(self.ratio)[:n]
        head = f"{'line':>6} {'freq Hz':>10} {'σmin/σmax':>11} {'kept':>6} {'dropped':>8} {'resonance':>9}"
        rows = [head, "-" * len(head)]
        for i in order:
            f = f"{self.freq[i]:10.2f}" if self.freq is not None else f"{'—':>10}"
            rows.append(
                f"{self.lines[i]:>6} {f} {self.ratio[i]:11.2e} {self.kept[i]:>6} "
                f"{self.size - self.kept[i]:>8} {'yes' if self.resonance[i] else '':>9}"
            )
        return "\n".join(rows)

    def __str__(self) -> str:
        if not len(self):
            return f"TruncationAdvice: no line with σmin/σmax below {self.threshold:g}"
        n_trunc = int(np.count_nonzero(self.kept < self.size))
        return (
            f"TruncationAdvice: {len(self)} lines with σmin/σmax below {self.threshold:g} "
            f"({int(self.resonance.sum())} at local minima, i.e. resonances of the assembly); "
            f"the chosen truncation drops singular values on {n_trunc} of them\n" + self.table()
        )


@dataclass(frozen=True)
class InterfaceDiagnostics:
    """Singular values of the interface matrix ``Bu Y Bfᵀ + Γ`` per line."""

    singular_values: np.ndarray
    freq: np.ndarray | None = None

    @classmethod
    def from_info(cls, info: SolveInfo, freq: Any = None) -> InterfaceDiagnostics:
        """From the ``SolveInfo`` of an SVD coupling (``return_info=True``)."""
        if info.singular_values is None or np.isnan(info.singular_values).any():
            raise ValueError("the SolveInfo holds no singular values on every line (use method='svd')")
        return cls(info.singular_values, None if freq is None else np.asarray(freq, dtype=float))

    @property
    def size(self) -> int:
        return int(self.singular_values.shape[-1])

    @property
    def cond(self) -> np.ndarray:
        """``σ_max / σ_min`` per line (``inf`` for a singular line)."""
        s = self.singular_values
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(s[:, -1] > 0, s[:, 0] / s[:, -1], np.inf)

    @property
    def ratio(self) -> np.ndarray:
        """``σ_min / σ_max`` per line (0 for a singular line)."""
        s = self.singular_values
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(s[:, 0] > 0, s[:, -1] / s[:, 0], 0.0)

    def effective_rank(self, rcond: Any = None, *, rtol: Any = None, atol: Any = None,
                       rank: int | None = None, trunc: int | None = None, mode: str | None = None,
                       options: SolveOptions | None = None) -> np.ndarray:
        """The rank the pseudo-inverse keeps per line with these options
        (same rules and defaults as :func:`fbsfast.pinv`)."""
        return kept_count(self.singular_values, options, rcond=rcond, rtol=rtol, atol=atol, rank=rank,
                          trunc=trunc, mode=mode)

    def resonances(self) -> np.ndarray:
        """Lines where ``σ_min/σ_max`` has a local minimum (the assembly's
        poles are minima of ``det Cc``, eq. 4.12 discussion)."""
        r = np.log(np.maximum(self.ratio, 1e-300))
        if r.size < 3:
            return np.zeros(0, dtype=int)
        interior = (r[1:-1] < r[:-2]) & (r[1:-1] <= r[2:])
        return np.flatnonzero(interior) + 1

    def advice(self, rcond: Any = None, *, threshold: float = 1e-6, rtol: Any = None, atol: Any = None,
               rank: int | None = None, trunc: int | None = None, mode: str | None = None,
               options: SolveOptions | None = None) -> TruncationAdvice:
        """Lines where ``σ_min/σ_max < threshold`` and the rank the given
        truncation keeps on each."""
        ratio = self.ratio
        lines = np.flatnonzero(ratio < threshold)
        kept = self.effective_rank(rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc, mode=mode,
                                   options=options)[lines]
        res = np.isin(lines, self.resonances())
        freq = None if self.freq is None else self.freq[lines]
        return TruncationAdvice(lines, freq, ratio[lines], kept, self.size, res, float(threshold))


def interface_diagnostics(Y: Any, Bu: Any, Bf: Any = None, *, interface_flexibility: Any = None,
                          freq: Any = None, threads: int | None = None) -> InterfaceDiagnostics:
    """Singular values of ``Cc = Bu Y Bfᵀ + Γ`` on every line, without
    coupling (arguments as :func:`fbsfast.lm_fbs`)."""
    problem, _ = coupling_problem(Y, Bu, Bf, interface_flexibility=interface_flexibility)
    sv = problem.interface_singular_values(resolve_threads(threads))
    f = None if freq is None else np.asarray(freq, dtype=float)
    if f is not None and f.shape != (sv.shape[0],):
        raise ValueError(f"freq has shape {f.shape}, expected ({sv.shape[0]},)")
    return InterfaceDiagnostics(sv, f)


@dataclass(frozen=True)
class Diagnostics:
    """One report of a coupling problem: the interface matrix per line, and
    per substructure the reciprocity of its FRF matrix and its CMIF."""

    interface: InterfaceDiagnostics
    reciprocity: list[ReciprocityCheck | None] = field(default_factory=list)
    cmif: list[np.ndarray] = field(default_factory=list)

    def __str__(self) -> str:
        c = self.interface.cond
        fin = c[np.isfinite(c)]
        lines = [
            f"interface: {self.interface.size} constraints, {c.size} lines, "
            f"cond median {np.median(fin):.3g}, max {fin.max() if fin.size else float('nan'):.3g}, "
            f"{int(np.count_nonzero(~np.isfinite(c)))} singular lines",
        ]
        for i, r in enumerate(self.reciprocity):
            if r is not None:
                (pair, worst), = r.worst(1)
                lines.append(
                    f"substructure {i}: reciprocity coherence min {worst:.4f} at pair {pair[:2]}↔{pair[2:]}, "
                    f"median {np.median(r.coherence):.4f}"
                )
        return "\n".join(lines)


def diagnostics(Y: Any, Bu: Any, Bf: Any = None, *, interface_flexibility: Any = None, freq: Any = None,
                bands: Any = None, threads: int | None = None) -> Diagnostics:
    """Interface singular values, reciprocity and CMIF of a coupling problem."""
    blocks = Y if isinstance(Y, (list, tuple)) else [Y]
    iface = interface_diagnostics(Y, Bu, Bf, interface_flexibility=interface_flexibility, freq=freq, threads=threads)
    recs: list[ReciprocityCheck | None] = []
    cms = []
    for y in blocks:
        arr = np.asarray(y)
        recs.append(reciprocity(arr, bands=bands, threads=threads) if arr.shape[-1] > 1 else None)
        cms.append(cmif(arr, threads=threads))
    return Diagnostics(iface, recs, cms)
