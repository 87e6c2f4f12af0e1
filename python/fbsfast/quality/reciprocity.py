"""Reciprocity of a measured FRF matrix, pair by pair (eqs. 4.34–4.37).

Maxwell–Betti reciprocity of a linear structure: the response at ``i`` to a
force at ``j`` equals the response at ``j`` to the same force at ``i``,
``H_ij = H_ji`` (thesis §4.3.1.1, eq. 4.34; force/force and vibro-acoustic
forms 4.37–4.39 once read as motion/force). A measured matrix on collocated
DoFs holds each pair twice; per pair, over the lines of a band:

- ``frac``: the frequency response assurance criterion ``|Σ H̄_ij H_ji|² /
  (Σ|H_ij|² Σ|H_ji|²)`` (Heylen, Lammens & Sas, *Modal Analysis Theory and
  Testing*, 1997, §A.7; Allemang, Sound & Vibration 37, 2003) — the shapes
  agree (1), blind to a common factor;
- ``correlation``: its signed form ``Re Σ H̄_ij H_ji / √(Σ|H_ij|² Σ|H_ji|²)``
  — −1 for a pair of opposite sign (a reversed sensor or hammer direction);
- ``level_db``: ``10 log10(Σ|H_ij|² / Σ|H_ji|²)`` — a calibration or
  sensitivity error, or a mass-loading sensor;
- per line ``line_level_db`` ``20 log10(|H_ij| / |H_ji|)``.

A pair is ``"reciprocal"`` when ``frac >= min_frac``, ``correlation > 0``
and ``|level_db| <= max_level_db``; else ``"opposite sign"``, ``"level
mismatch"`` or ``"not reciprocal"`` (the shapes differ: a mislabelled
channel, non-linearity, a moved sensor).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data.frf import FRF
from ..plots import reciprocity_figure

__all__ = ["reciprocity_check", "ReciprocityReport", "VERDICTS"]

VERDICTS = ("reciprocal", "opposite sign", "level mismatch", "not reciprocal")


@dataclass
class ReciprocityReport:
    """Per pair ``(a, b)`` (``H[a, b]`` against ``H[b, a]``) and band:
    ``frac``, ``correlation``, ``level_db`` ``(n_bands, n_pairs)``,
    ``line_level_db`` ``(n_lines, n_pairs)``, ``verdict`` ``(n_bands,
    n_pairs)`` (module docstring); ``bands`` the band edges [Hz] (one band of
    every line by default)."""

    freq: np.ndarray
    pairs: tuple[tuple[str, str], ...]
    bands: np.ndarray
    frac: np.ndarray
    correlation: np.ndarray
    level_db: np.ndarray
    line_level_db: np.ndarray
    verdict: np.ndarray
    min_frac: float
    max_level_db: float

    def failed(self) -> list[tuple[tuple[str, str], str]]:
        """The pairs not reciprocal in some band, with their verdict in the worst band (lowest FRAC)."""
        out = []
        for p in range(len(self.pairs)):
            bad = self.verdict[:, p] != "reciprocal"
            if bad.any():
                b = int(np.argmin(np.where(bad, self.frac[:, p], np.inf)))
                out.append((self.pairs[p], str(self.verdict[b, p])))
        return out

    def summary(self) -> str:
        f = self.failed()
        return (f"{len(self.pairs) - len(f)} of {len(self.pairs)} pairs reciprocal"
                + (f"; failed: {', '.join(f'{a}/{b} ({v})' for (a, b), v in f[:6])}" if f else ""))

    def plot(self, **kwargs: Any) -> Any:
        """FRAC and level difference per pair (:func:`fbsfast.plots.reciprocity_figure`)."""
        return reciprocity_figure(self, **kwargs)


def _pairs(frf: FRF, pairs: Any) -> list[tuple[str, str]]:
    both = [x for x in frf.inputs if x in set(frf.outputs)]
    if pairs is None:
        out = [(a, b) for i, a in enumerate(both) for b in both[i + 1:]]
        if not out:
            raise ValueError(f"frf has fewer than two DoFs that are both outputs and inputs ({both}): no "
                             f"reciprocal pair")
        return out
    out = []
    for p in pairs:
        if isinstance(p, str) or len(p) != 2:
            raise ValueError(f"pairs must be (a, b) label pairs, got {p!r}")
        a, b = str(p[0]), str(p[1])
        for x in (a, b):
            if x not in set(frf.outputs) or x not in set(frf.inputs):
                raise ValueError(f"pair ({a!r}, {b!r}): {x!r} is not both an output and an input of frf")
        if a == b:
            raise ValueError(f"pair ({a!r}, {b!r}) is a driving point, not a reciprocal pair")
        out.append((a, b))
    if not out:
        raise ValueError("pairs is empty")
    return out


def _band_index(freq: np.ndarray, bands: Any) -> tuple[np.ndarray, np.ndarray]:
    if bands is None:
        return np.array([freq[0], freq[-1]]), np.zeros(freq.size, dtype=np.intp)
    edges = np.asarray(bands, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
        raise ValueError(f"bands must be at least two increasing finite band edges in Hz, got {bands!r}")
    idx = np.digitize(freq, edges) - 1          # each band [lo, hi), as fbsfast.tpa.Validation reads them
    idx[idx >= edges.size - 1] = -1
    counts = np.bincount(idx[idx >= 0], minlength=edges.size - 1)
    if np.any(counts == 0):
        b = int(np.flatnonzero(counts == 0)[0])
        raise ValueError(f"bands: no line in the band {edges[b]:g}–{edges[b + 1]:g} Hz")
    return edges, idx


def band_sums(x: np.ndarray, idx: np.ndarray, n_bands: int) -> np.ndarray:
    """``Σ`` of ``x`` ``(n_lines, …)`` over the lines of each band ``(n_bands, …)`` (lines outside: ``idx = -1``)."""
    out = np.zeros((n_bands,) + x.shape[1:], dtype=x.dtype)
    inside = idx >= 0
    np.add.at(out, idx[inside], x[inside])
    return out


def reciprocity_check(frf: FRF, pairs: Sequence[tuple[str, str]] | None = None, *, bands: Any = None,
                      min_frac: float = 0.95, max_level_db: float = 1.0) -> ReciprocityReport:
    """Reciprocity of every pair of collocated DoFs of ``frf`` (module docstring).

    Parameters
    ----------
    frf : FRF
    pairs : sequence of (a, b), optional
        Label pairs, each ``a`` and ``b`` both outputs and inputs (default
        every pair of such DoFs).
    bands : band edges in Hz, optional
        The indicators per band, each ``[lo, hi)`` (default one band over
        every line).
    min_frac, max_level_db : float
        The verdict's limits.
    """
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__}")
    if not (0 <= min_frac <= 1) or not (np.isfinite(max_level_db) and max_level_db >= 0):
        raise ValueError(f"min_frac must be in [0, 1] and max_level_db >= 0, got {min_frac!r}, {max_level_db!r}")
    p = _pairs(frf, pairs)
    used = sorted({x for pair in p for x in pair})
    frf.require_finite(used, used)
    oi = {x: i for i, x in enumerate(frf.outputs)}
    ii = {x: i for i, x in enumerate(frf.inputs)}
    a = frf.data[:, [oi[x] for x, _ in p], [ii[y] for _, y in p]]     # H_ab  (n_lines, n_pairs)
    b = frf.data[:, [oi[y] for _, y in p], [ii[x] for x, _ in p]]     # H_ba
    edges, idx = _band_index(frf.freq, bands)
    nb = edges.size - 1
    # each FRF divided by its own largest entry first: the squares neither under- nor overflow
    sa = np.max(np.abs(a), axis=0)
    sb = np.max(np.abs(b), axis=0)
    an = a / np.where(sa > 0, sa, 1.0)
    bn = b / np.where(sb > 0, sb, 1.0)
    aa = band_sums(np.abs(an) ** 2, idx, nb)
    bb = band_sums(np.abs(bn) ** 2, idx, nb)
    ab = band_sums(an.conj() * bn, idx, nb)
    den = np.sqrt(aa * bb)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(den > 0, np.abs(ab) ** 2 / np.where(den > 0, den, 1.0) ** 2, 1.0)
        corr = np.where(den > 0, ab.real / np.where(den > 0, den, 1.0), 1.0)
        level = 10 * np.log10(np.where(bb > 0, aa, 1.0) / np.where(bb > 0, bb, 1.0)) + 20 * np.log10(
            np.where(sb > 0, sa, 1.0) / np.where(sb > 0, sb, 1.0))
        line_level = 20 * np.log10(np.abs(a) / np.abs(b))
    shape_ok = frac >= min_frac
    level_ok = np.abs(level) <= max_level_db
    verdict = np.where(shape_ok & (corr > 0) & level_ok, VERDICTS[0],
                       np.where(shape_ok & (corr <= 0), VERDICTS[1],
                                np.where(shape_ok, VERDICTS[2], VERDICTS[3])))
    return ReciprocityReport(frf.freq, tuple(p), edges, frac, corr, level, line_level, verdict.astype(object),
                             float(min_frac), float(max_level_db))
