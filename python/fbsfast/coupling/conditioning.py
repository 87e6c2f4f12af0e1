"""Conditioning of FRFs before coupling (§4.2.2, eqs. 4.26–4.33).

The interface matrix ``Cc`` is ill-conditioned near the resonances of the
assembly, so noise and non-reciprocity in measured FRFs dominate the coupled
result there. ``symmetrise`` and ``smooth`` filter them with PCA, per band of
lines; ``reciprocity`` and ``cmif`` tell how much there is to filter. The
per-line work runs in Rust, parallel across lines.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..data._arrays import as_stack, resolve_threads
from ..data._deprecation import renamed_attributes
from ..linalg import svd

__all__ = [
    "symmetrise",
    "smooth",
    "reciprocity",
    "cmif",
    "bands_from_frequencies",
    "SmoothResult",
    "ReciprocityCheck",
    "line_bands",
]


def line_bands(bands: Any, n_lines: int) -> list[tuple[int, int]]:
    """Bands of lines as ``[(start, stop), …]`` from ``None`` (all lines),
    ``k`` (k equal bands) or ``[(start, stop), …]`` (checked)."""
    if bands is None:
        return [(0, n_lines)]
    if isinstance(bands, (int, np.integer)) and not isinstance(bands, bool):
        k = int(bands)
        if not 1 <= k <= n_lines:
            raise ValueError(f"bands={k}: the number of bands must be between 1 and the {n_lines} lines")
        edges = np.linspace(0, n_lines, k + 1).round().astype(int)
        return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
    arr = np.asarray(bands)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(
            "bands must be None, a number of bands, or a sequence of (start, stop) line-index pairs; "
            f"got {bands!r} (use bands_from_frequencies for bands in Hz)"
        )
    out = []
    for i, (a, b) in enumerate(arr.tolist()):
        if a < 0 or b > n_lines or a >= b:
            raise ValueError(f"band {i} ({a}, {b}) is out of range: need 0 <= start < stop <= {n_lines} lines")
        out.append((int(a), int(b)))
    return out


def bands_from_frequencies(freq: Any, edges: Sequence[float]) -> list[tuple[int, int]]:
    """Line-index bands ``[(start, stop), …]`` from band edges in Hz.

    ``edges = [f0, f1, …, fk]`` gives the bands ``[f0, f1), [f1, f2), …``
    (the last one closed); empty bands are an error.
    """
    f = np.asarray(freq, dtype=float)
    e = np.asarray(edges, dtype=float)
    if f.ndim != 1 or e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
        raise ValueError("freq must be 1-D and edges an increasing sequence of at least two frequencies")
    idx = np.searchsorted(f, e, side="left")
    idx[-1] = np.searchsorted(f, e[-1], side="right")
    out = []
    for i, (a, b) in enumerate(zip(idx[:-1], idx[1:])):
        if b <= a:
            raise ValueError(f"band {i} [{e[i]}, {e[i + 1]}) Hz holds no frequency line")
        out.append((int(a), int(b)))
    return out


def _pairs(pairs: Any, shape: tuple[int, int]) -> list[tuple[int, int, int, int]]:
    """Reciprocal pairs as ``(r1, c1, r2, c2)``."""
    rows, cols = shape
    if pairs is None:
        if rows != cols:
            raise ValueError(
                f"H is not square ({rows} outputs × {cols} inputs): the reciprocal pairs (i, j) ↔ (j, i) "
                "are only implied for a square FRF matrix; give pairs=[((r1, c1), (r2, c2)), …]"
            )
        i, j = np.triu_indices(rows, k=1)
        return [(int(a), int(b), int(b), int(a)) for a, b in zip(i, j)]
    arr = np.asarray(pairs)
    if arr.ndim == 2 and arr.shape[1] == 2 and arr.size:
        # (i, j): the entries (i, j) and (j, i)
        out = [(int(i), int(j), int(j), int(i)) for i, j in arr.tolist()]
    elif arr.ndim == 3 and arr.shape[1:] == (2, 2) and arr.size:
        out = [(int(a[0][0]), int(a[0][1]), int(a[1][0]), int(a[1][1])) for a in arr.tolist()]
    else:
        raise ValueError("pairs must be [(i, j), …] (entries (i, j) and (j, i)) or [((r1, c1), (r2, c2)), …]")
    if arr.dtype.kind not in "iu":
        raise ValueError(f"pairs must hold integer indices, got dtype {arr.dtype}")
    for k, (r1, c1, r2, c2) in enumerate(out):
        if min(r1, c1, r2, c2) < 0 or max(r1, r2) >= rows or max(c1, c2) >= cols:
            raise ValueError(f"pair {k} ({r1}, {c1}) ↔ ({r2}, {c2}) is outside the ({rows}, {cols}) FRF matrix")
    return out


def symmetrise(
    H: Any,
    *,
    pairs: Any = None,
    bands: Any = None,
    method: str = "pca",
    return_energy: bool = False,
    threads: int | None = None,
):
    """Make reciprocal FRF pairs equal, ``ĥ_ij = ĥ_ji`` (eqs. 4.30–4.33).

    For every pair and band, the ``2 × n_band`` matrix ``[h_ij; h_ji]`` is
    decomposed (PCA = SVD, eq. 4.31); the rank-1 approximation by its first
    principal component, averaged over its two rows, is the symmetric
    estimate (the phase of the principal direction cancels):
    ``ĥ = ((u₁₁ + u₂₁)/2) · (ū₁₁ h_ij + ū₂₁ h_ji)``. A reciprocal pair is
    returned unchanged.

    Parameters
    ----------
    H : (n_lines, n, n) array_like
        FRF matrix (or ``(n_lines, rows, cols)`` with ``pairs`` given).
    pairs : sequence, optional
        ``[(i, j), …]`` for the entries ``(i, j)`` and ``(j, i)``, or
        ``[((r1, c1), (r2, c2)), …]``; default: every ``i < j`` of a square H.
    bands : None, int or sequence of (start, stop)
        Line bands (see :func:`bands_from_frequencies`); default one band of
        all lines. Lines outside every band are returned unchanged.
    method : {"pca", "mean"}
        First principal component per band, or the mean ``(h_ij + h_ji)/2``.
    return_energy : bool
        Also return the discarded energy ``σ₂²/(σ₁²+σ₂²)`` per band and pair,
        ``(n_bands, n_pairs)``: how non-reciprocal each pair was.

    Returns
    -------
    The symmetrised ``(n_lines, rows, cols)`` array (and the energy).
    """
    arr, batch = as_stack(H, "H")
    if len(batch) != 1:
        raise ValueError(f"H must be (n_lines, rows, cols), got shape {np.shape(H)}")
    if method not in ("pca", "mean"):
        raise ValueError(f"method must be 'pca' or 'mean', got {method!r}")
    p = _pairs(pairs, arr.shape[1:])
    b = line_bands(bands, arr.shape[0])
    # no pair (a 1 x 1 matrix): the core copies, and checks the lines as always
    out, energy = _core.symmetrise(arr, p, b, method, resolve_threads(threads))
    return (out, energy) if return_energy else out


@dataclass(frozen=True)
class SmoothResult:
    """Smoothed FRFs and, per band, what the PCA saw.

    ``singular_values`` ``(n_bands, k)``: the principal components' singular
    values, non-increasing — the signal / noise split; ``kept`` ``(n_bands,)``
    the number of components kept; ``bands`` the line ranges.
    """

    H: np.ndarray
    singular_values: np.ndarray
    kept: np.ndarray
    bands: list[tuple[int, int]]

    @property
    def rejected_energy(self) -> np.ndarray:
        """Fraction of ``Σσ²`` rejected in every band."""
        s2 = self.singular_values**2
        k = np.arange(s2.shape[1])[None, :] >= self.kept[:, None]
        tot = s2.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(tot > 0, (s2 * k).sum(axis=1) / tot, 0.0)


def smooth(
    H: Any,
    n_components: int | None = None,
    *,
    energy: float | None = None,
    bands: Any = None,
    axis: str = "inputs",
    threads: int | None = None,
) -> SmoothResult:
    """PCA smoothing of FRFs over frequency bands (eqs. 4.26–4.29).

    In each band, the FRF vectors are the observations: for
    ``axis="inputs"`` one vector per input and line over all outputs, the
    thesis' ``{H_j(ω_k)}`` (eq. 4.26); for ``axis="outputs"`` one vector per
    output and line over all inputs. Their principal components are ranked
    by variance (eq. 4.27); the ``r`` largest are kept and every line is
    projected on them (eqs. 4.28–4.29); the rest is rejected as noise.

    Parameters
    ----------
    H : (n_lines, outputs, inputs) array_like
    n_components : int
        ``r``, the components kept per band (1 ≤ r ≤ the band's rank bound).
    energy : float, optional
        Instead of ``n_components``: keep the fewest components whose squared
        singular values reach this fraction of the band's total (0 < e ≤ 1).
    bands : None, int or sequence of (start, stop)
        Line bands; default one band of all lines. Lines outside every band
        are returned unchanged.
    axis : {"inputs", "outputs"}
        What each observation vector belongs to (see above).

    Returns
    -------
    SmoothResult(H, singular_values, kept, bands). With all components kept
    the input is returned (to rounding).
    """
    arr, batch = as_stack(H, "H")
    if len(batch) != 1:
        raise ValueError(f"H must be (n_lines, outputs, inputs), got shape {np.shape(H)}")
    if axis not in ("inputs", "outputs"):
        raise ValueError(f"axis must be 'inputs' or 'outputs', got {axis!r}")
    if (n_components is None) == (energy is None):
        raise ValueError("give exactly one of n_components and energy")
    if n_components is not None:
        if isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer)) or n_components < 1:
            raise ValueError(f"n_components must be a positive integer, got {n_components!r}")
        n_components = int(n_components)
    if energy is not None:
        energy = float(energy)
        if not 0.0 < energy <= 1.0:
            raise ValueError(f"energy must be in (0, 1], got {energy}")
    b = line_bands(bands, arr.shape[0])
    out, sv, kept = _core.smooth(arr, b, n_components, energy, axis, resolve_threads(threads))
    return SmoothResult(out, sv, kept, b)


@dataclass(frozen=True)
class ReciprocityCheck:
    """How reciprocal FRF pairs are, per band and pair ``(n_bands, n_pairs)``.

    - ``coherence``: pyFBS's coherence criterion over the band,
      ``Σ|a + b|² / (2 Σ(|a|² + |b|²))`` — 1 for equal FRFs, 0.5 for
      uncorrelated ones of equal level, 0 for opposite ones;
    - ``relative_difference``: ``‖a − b‖ / ‖(a + b)/2‖`` over the band;
    - ``discarded_energy``: ``σ₂²/(σ₁²+σ₂²)`` of the pair's PCA (eq. 4.31),
      what :func:`symmetrise` removes;
    - ``pairs``: the ``(r1, c1, r2, c2)`` entries; ``bands`` the line ranges.
    """

    coherence: np.ndarray
    relative_difference: np.ndarray
    discarded_energy: np.ndarray
    pairs: list[tuple[int, int, int, int]]
    bands: list[tuple[int, int]]

    def worst(self, n: int = 10) -> list[tuple[tuple[int, int, int, int], float]]:
        """The ``n`` least reciprocal pairs (lowest coherence over all bands)."""
        c = self.coherence.min(axis=0)
        order = np.argsort(c)[:n]
        return [(self.pairs[i], float(c[i])) for i in order]


def reciprocity(H: Any, *, pairs: Any = None, bands: Any = None, threads: int | None = None) -> ReciprocityCheck:
    """Reciprocity indicators of FRF pairs (see :class:`ReciprocityCheck`)."""
    arr, batch = as_stack(H, "H")
    if len(batch) != 1:
        raise ValueError(f"H must be (n_lines, rows, cols), got shape {np.shape(H)}")
    p = _pairs(pairs, arr.shape[1:])
    b = line_bands(bands, arr.shape[0])
    if not p:
        raise ValueError("no pair to assess (a 1 × 1 FRF matrix has no reciprocal pair)")
    aa, bb, ab = _core.pair_gram(arr, p, b, resolve_threads(threads))
    # every indicator is a ratio: work on the Gram sums divided by their trace
    # (their squares would overflow for FRFs beyond about 1e77)
    scale = np.where(aa + bb > 0, aa + bb, 1.0)
    aa, bb, ab = aa / scale, bb / scale, ab / scale
    tot = aa + bb
    sum_sq = tot + 2 * ab.real  # Σ|a + b|² / trace
    diff_sq = np.maximum(tot - 2 * ab.real, 0.0)  # Σ|a − b|² / trace
    root = np.sqrt((0.5 * (aa - bb)) ** 2 + np.abs(ab) ** 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = np.where(tot > 0, sum_sq / (2 * tot), 1.0)
        rel = np.where(sum_sq > 0, np.sqrt(diff_sq) / (0.5 * np.sqrt(sum_sq)), np.where(diff_sq > 0, np.inf, 0.0))
        energy = np.where(tot > 0, np.maximum(0.5 * tot - root, 0.0) / tot, 0.0)
    return ReciprocityCheck(coh, rel, energy, p, b)


def cmif(H: Any, *, threads: int | None = None) -> np.ndarray:
    """Complex mode indicator function: the singular values of the FRF matrix
    of every line, ``(n_lines, min(outputs, inputs))``, non-increasing."""

    arr, batch = as_stack(H, "H")
    if len(batch) != 1:
        raise ValueError(f"H must be (n_lines, outputs, inputs), got shape {np.shape(H)}")
    return svd(arr, compute_uv=False, threads=threads)


#: the old private name (used by earlier scripts)
_bands = line_bands

__getattr__ = renamed_attributes(__name__, {"Reciprocity": ("fbsfast.coupling.conditioning.ReciprocityCheck",
                                                            lambda: ReciprocityCheck)})
