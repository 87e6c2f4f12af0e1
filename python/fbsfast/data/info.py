"""Per-line reports of a pseudo-inverse, kernel or coupling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_METHODS = np.array(["svd", "lu", "qr"])


@dataclass(frozen=True)
class SolveInfo:
    """What happened on every frequency line.

    Attributes
    ----------
    rank : (n_lines,) int
        Singular values kept by the (truncated) pseudo-inverse; the full size
        on lines solved by LU.
    cond : (n_lines,) float
        Condition number of the interface matrix: ``σ_max / σ_min`` (2-norm)
        on SVD lines, the 1-norm estimate (Hager–Higham, as LAPACK's
        ``zgecon``) on LU lines; ``inf`` for a singular line.
    method : (n_lines,) str
        ``"svd"`` or ``"lu"``: how the line was solved (``method="auto"``
        and ``"lu"`` fall back to the SVD on singular lines). The core's
        ``"qr"`` (a certified full-rank rectangular line applied through its
        thin QR) does not appear here: asking for the info computes every
        singular value, so those lines take the SVD.
    singular_values : (n_lines, k) float or None
        All singular values per line, non-increasing; NaN rows on LU lines,
        where no SVD was computed.
    """

    rank: np.ndarray
    cond: np.ndarray
    method: np.ndarray
    singular_values: np.ndarray | None
    size: int

    @classmethod
    def from_core(cls, raw: tuple, size: int, batch: tuple[int, ...] = ()) -> SolveInfo:
        """From the core's ``(rank, cond, used, singular_values)`` arrays;
        ``batch`` restores the leading shape of a stacked input."""
        rank, cond, used, sv = raw
        shape = batch if batch else rank.shape
        if sv is not None:
            sv = sv.reshape(shape + sv.shape[-1:])
        return cls(
            rank=rank.reshape(shape),
            cond=cond.reshape(shape),
            method=_METHODS[used].reshape(shape),
            singular_values=sv,
            size=size,
        )

    @classmethod
    def concatenate(cls, infos: list[SolveInfo]) -> SolveInfo:
        """The info of consecutive chunks of lines, as one (the chunks of
        :meth:`fbsfast.Assembly.couple_chunks`)."""
        if not infos:
            raise ValueError("no SolveInfo to concatenate")
        sizes = {i.size for i in infos}
        if len(sizes) != 1:
            raise ValueError(f"SolveInfo of different interface sizes {sorted(sizes)} cannot be joined")
        sv = [i.singular_values for i in infos]
        return cls(
            rank=np.concatenate([i.rank for i in infos]),
            cond=np.concatenate([i.cond for i in infos]),
            method=np.concatenate([i.method for i in infos]),
            singular_values=None if any(v is None for v in sv) else np.concatenate(sv),
            size=sizes.pop(),
        )

    @property
    def truncated(self) -> np.ndarray:
        """Lines where the pseudo-inverse dropped at least one singular value."""
        return self.rank < self.size

    @property
    def kept_cond(self) -> np.ndarray | None:
        """Condition number of the kept part, ``σ_max / σ_r`` (SVD lines)."""
        if self.singular_values is None:
            return None
        sv = self.singular_values
        r = np.clip(self.rank, 1, sv.shape[-1]) - 1
        last = np.take_along_axis(sv, r[..., None], axis=-1)[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(self.rank > 0, sv[..., 0] / last, np.inf)
        return out

    def __repr__(self) -> str:
        n = self.rank.size
        n_trunc = int(np.count_nonzero(self.truncated))
        n_lu = int(np.count_nonzero(self.method == "lu"))
        n_qr = int(np.count_nonzero(self.method == "qr"))
        finite = self.cond[np.isfinite(self.cond)]
        worst = f"{finite.max():.3g}" if finite.size else "n/a"
        n_sing = int(np.count_nonzero(np.isinf(self.cond)))
        return (
            f"SolveInfo({n} lines, size {self.size}: {n_trunc} truncated, {n_lu} by LU, "
            + (f"{n_qr} by QR, " if n_qr else "")
            + f"{n_sing} singular, worst finite cond {worst})"
        )
