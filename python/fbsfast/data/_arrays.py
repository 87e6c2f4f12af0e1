"""Argument conversion shared by the public functions.

Every numerical argument becomes a frequency-first complex128 stack
``(n_lines, rows, cols)`` that the Rust core reads in place: complex128
input (C-contiguous or any other strides) is not copied; real, integer or
complex64 input is converted once. Bad input raises ``ValueError`` naming the
argument and its shape.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .. import _core

COMPLEX = np.dtype(np.complex128)


def as_array(a: Any, name: str) -> np.ndarray:
    """``a`` as a numeric numpy array (complex128 where it is not already)."""
    try:
        arr = np.asarray(a)
    except (ValueError, TypeError) as exc:  # ragged nested lists, etc.
        raise ValueError(f"{name} is not an array: {exc}") from None
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric (real or complex), got dtype {arr.dtype}")
    if arr.dtype != COMPLEX:
        arr = arr.astype(COMPLEX)
    return arr


def readable(arr: np.ndarray) -> np.ndarray:
    """A view the core can read: aligned, strides a multiple of the item
    (a copy only where they are not, e.g. a field of a structured array)."""
    if not arr.flags.aligned:
        return arr.copy(order="C")  # a fresh buffer is aligned (ascontiguousarray may return arr itself)
    if any(s % arr.itemsize for s in arr.strides):
        return np.ascontiguousarray(arr)
    return arr


def as_stack(a: Any, name: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """``a`` as a 3-D stack and the leading (batch) shape to restore.

    ``(rows, cols)`` is one line; ``(..., rows, cols)`` is flattened to
    ``(n_lines, rows, cols)`` (a view when numpy can make one).
    """
    arr = as_array(a, name)
    if arr.ndim < 2:
        raise ValueError(f"{name} must be a stack of matrices (n_lines, rows, cols), got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    batch = arr.shape[:-2]
    if arr.ndim == 2:
        arr = arr[np.newaxis]
    elif arr.ndim > 3:
        arr = arr.reshape((-1,) + arr.shape[-2:])
    return readable(arr), batch


def check_finite_small(arr: np.ndarray, name: str) -> None:
    """For small arguments (B, tolerances): no NaN or Inf."""
    bad = ~np.isfinite(arr)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name} is not finite at index {where}")


def resolve_threads(threads: int | None) -> int:
    """``threads``, else ``FBSFAST_NUM_THREADS``, else every available core."""
    if threads is None:
        env = os.environ.get("FBSFAST_NUM_THREADS", "").strip()
        if env:
            try:
                threads = int(env)
            except ValueError:
                raise ValueError(f"FBSFAST_NUM_THREADS must be a positive integer, got {env!r}") from None
            name = "FBSFAST_NUM_THREADS"
        else:
            return int(_core.available_threads())
    else:
        name = "threads"
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"{name} must be a positive integer, got {threads!r}")
    if threads > _core.MAX_THREADS:
        raise ValueError(f"{name} must be at most {_core.MAX_THREADS} (the worker threads of one call), "
                         f"got {threads!r}")
    return int(threads)


def scalar(value: Any, name: str) -> float:
    """A finite, non-negative float option."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real scalar, got {value!r}") from None
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def index_view(idx: np.ndarray) -> slice | np.ndarray:
    """A slice for an arithmetic progression (so that numpy returns a view)."""
    if idx.size == 0:
        return idx
    if idx.size == 1:
        return slice(int(idx[0]), int(idx[0]) + 1)
    step = int(idx[1] - idx[0])
    if step > 0 and np.all(np.diff(idx) == step):
        return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx
