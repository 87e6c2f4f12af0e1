"""Argument conversion shared by the public functions.

Every numerical argument becomes a frequency-first complex128 stack
``(n_lines, rows, cols)`` that the Rust core reads in place: complex128
input (C-contiguous or any other strides) is not copied; real, integer or
complex64 input is converted once. Bad input raises ``ValueError`` naming the
argument and its shape; so does an array whose result would not fit in
the memory left (:func:`check_fits`), before any of it is touched.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .. import _core

try:
    import resource
except ImportError:  # not on Windows: no address-space limit to read
    resource = None  # type: ignore[assignment]

COMPLEX = np.dtype(np.complex128)


#: below this many bytes an array is not weighed against the free memory (no file is read for it)
SMALL_BYTES = 1 << 26


def _kib(path: str, field: bytes) -> int | None:
    """A ``field: N kB`` line of a ``/proc`` file, in bytes (None where unreadable)."""
    try:
        with open(path, "rb") as fh:
            for line in fh:
                if line.startswith(field):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def available_memory() -> int | None:
    """Bytes this process may still allocate: the kernel's estimate
    (``MemAvailable`` in ``/proc/meminfo``, else the free physical pages),
    less what an address-space limit (``ulimit -v``) leaves; None where
    neither can be read."""
    avail = _kib("/proc/meminfo", b"MemAvailable:")
    if avail is None and hasattr(os, "sysconf"):
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError):
            avail = None
    soft = resource.getrlimit(resource.RLIMIT_AS)[0] if resource is not None else -1
    if soft >= 0 and soft != resource.RLIM_INFINITY:
        left = max(soft - (_kib("/proc/self/status", b"VmSize:") or 0), 0)
        avail = left if avail is None else min(avail, left)
    return avail


def _size(n: float) -> str:
    for unit, k in (("TiB", 40), ("GiB", 30), ("MiB", 20)):
        if n >= 1 << k:
            return f"{n / (1 << k):.3g} {unit}"
    return f"{n:.0f} B"


def check_fits(shape: tuple[int, ...], dtype: Any, name: str) -> None:
    """Refuse an array of ``shape`` and ``dtype`` that would not fit in the
    memory left (:func:`available_memory`), naming ``name``, the shape and
    the bytes: before a copy or a pass over it starts (a broadcast view of
    10¹² cases is 16 bytes until it is copied, converted or checked)."""
    n = math.prod(shape) * np.dtype(dtype).itemsize
    if n < SMALL_BYTES:
        return
    avail = available_memory()
    if avail is not None and n > avail:
        raise ValueError(f"{name} of shape {tuple(shape)} ({np.dtype(dtype)}) is {n:,} bytes ({_size(n)}), more "
                         f"than the memory available ({avail:,} bytes, {_size(avail)})")


def numeric(a: Any, name: str) -> np.ndarray:
    """``a`` as a numeric numpy array, not converted (a view where ``a`` is
    one): the shape can be checked before :func:`to_complex` copies."""
    try:
        arr = np.asarray(a)
    except (ValueError, TypeError) as exc:  # ragged nested lists, etc.
        raise ValueError(f"{name} is not an array: {exc}") from None
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric (real or complex), got dtype {arr.dtype}")
    return arr


def to_complex(arr: np.ndarray, name: str) -> np.ndarray:
    """A :func:`numeric` array as complex128: itself where it is, else one
    converted copy, refused first when it would not fit in memory."""
    if arr.dtype != COMPLEX:
        check_fits(arr.shape, COMPLEX, name)
        arr = arr.astype(COMPLEX)
    return arr


def as_array(a: Any, name: str) -> np.ndarray:
    """``a`` as a numeric numpy array (complex128 where it is not already)."""
    return to_complex(numeric(a, name), name)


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
