"""SEREP expansion of measured mode shapes (:func:`serep`, ``T = Φ Φ_m⁺``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..data import dofs
from ..linalg import kernel


def _matrix(a: Any, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if not np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_:
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"{name} must be a (n_dofs, n_modes) matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} is not finite")
    return arr


def _to_one(a: np.ndarray) -> tuple[np.ndarray, int]:
    """``a / 2^e`` with ``2^e`` about its largest ``|re|``, ``|im|`` (exact), and ``e``."""
    top = float(np.max(np.maximum(np.abs(a.real), np.abs(a.imag))))
    e = int(np.frexp(top)[1]) if top > 0 else 0
    return _scaled(a, -e), e


def _scaled(a: np.ndarray, e: int) -> np.ndarray:
    """``a · 2^e``, exact for any ``e`` (real or complex)."""
    if e == 0:
        return a
    if np.iscomplexobj(a):
        return np.ldexp(a.real, e) + 1j * np.ldexp(a.imag, e)
    return np.ldexp(np.asarray(a, dtype=float), e)


def serep(shapes_full: Any, measured_dofs: Any, measured_shapes: Any, *, dofs_full: Sequence[str] | None = None,
          return_transform: bool = False, threads: int | None = None) -> Any:
    """SEREP expansion of measured mode shapes to every DoF of a numerical model.

    ``T = Φ Φ_m⁺`` (``Φ`` the numerical shapes on all DoFs, ``Φ_m`` their rows
    at the measured DoFs) maps the measured shapes ``Φ_x`` onto the
    numerical model's mode space: ``Φ_expanded = T Φ_x`` (one call of the
    kernel ``Φ · Φ_m⁺ · Φ_x``). At the measured DoFs the result is ``Φ_x``
    projected on the span of ``Φ_m`` (``Φ_x`` itself where it lies in it).

    Parameters
    ----------
    shapes_full : (n_dofs, n_modes) array_like or ModalModel
        The numerical mode shapes (a ModalModel gives its shapes and DoF labels).
    measured_dofs : sequence of str or of int
        The measured DoFs: labels (of ``dofs_full`` or the model) or row indices.
    measured_shapes : (n_measured, n_shapes) array_like
        The measured shapes, one row per measured DoF, in that order.
    dofs_full : sequence of str, optional
        Labels of the rows of an array ``shapes_full``.
    return_transform : bool
        Also return ``T`` ``(n_dofs, n_measured)``.
    threads : int, optional

    Returns
    -------
    (n_dofs, n_shapes) ndarray (real when every input is real), and ``T``.

    Notes
    -----
    With fewer measured DoFs than modes (``Φ_m`` wide) the expansion is not
    unique and the pseudo-inverse gives the minimum-norm one; keep the
    numerical modes to those the measurement observes.
    """
    if hasattr(shapes_full, "shapes") and hasattr(shapes_full, "dofs"):
        labels = list(shapes_full.dofs)
        phi = _matrix(shapes_full.shapes, "shapes_full")
    else:
        phi = _matrix(shapes_full, "shapes_full")
        labels = None if dofs_full is None else list(dofs_full)
        if labels is not None and len(labels) != phi.shape[0]:
            raise ValueError(f"dofs_full has {len(labels)} labels for {phi.shape[0]} rows of shapes_full")
    x = _matrix(measured_shapes, "measured_shapes")
    md = [measured_dofs] if isinstance(measured_dofs, (str, int, np.integer)) else list(measured_dofs)
    if md and all(isinstance(v, str) for v in md):
        if labels is None:
            raise ValueError("measured_dofs are labels: give dofs_full= (the labels of the rows of shapes_full)")
        idx = dofs.index_of(labels, md, "measured DoF")
    elif all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in md):
        idx = np.asarray(md, dtype=np.intp)
        if idx.size and (idx.min() < 0 or idx.max() >= phi.shape[0]):
            raise ValueError(f"measured_dofs must be row indices in [0, {phi.shape[0]}), got {md}")
    else:
        raise ValueError("measured_dofs must be DoF labels or row indices")
    if len(set(idx.tolist())) != idx.size or idx.size == 0:
        raise ValueError("measured_dofs must be distinct and not empty")
    if x.shape[0] != idx.size:
        raise ValueError(f"measured_shapes has {x.shape[0]} rows for {idx.size} measured DoFs")
    real = not (np.iscomplexobj(phi) or np.iscomplexobj(x))
    # T = Φ Φ_m⁺ is invariant under scaling Φ and the expansion linear in Φ_x: each is brought to about 1
    # by a power of two (exact) first, so that Φ_m⁺ Φ_x neither under- nor overflows (Φ at 1e40, Φ_x at 1e-300)
    phi, _ = _to_one(phi)
    x, ex = _to_one(x)
    phi_m = phi[idx]
    out = _scaled(kernel(phi, phi_m, x, threads=threads), ex)
    if real:
        out = out.real.copy()
    if not return_transform:
        return out
    T = kernel(phi, phi_m, np.eye(idx.size), threads=threads)
    return out, (T.real.copy() if real else T)
