"""Batched SVD, pseudo-inverse and the coupling kernel (eqs. 4.12–4.25).

Drop-in replacements for the numpy expressions FBS users write, on
frequency-first stacks ``(n_lines, rows, cols)``: every line runs in Rust
(faer), in parallel across lines (rayon), with the GIL released.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from . import _core
from ._arrays import as_stack, resolve_threads, scalar
from .info import SolveInfo

#: numpy's default relative cut-off of ``np.linalg.pinv``.
NUMPY_RCOND = 1e-15

SVDResult = namedtuple("SVDResult", ["U", "S", "Vh"])


def svd(a: Any, full_matrices: bool = False, compute_uv: bool = True, hermitian: bool = False, *, threads: int | None = None):
    """Thin SVD of every line, ``a = U @ diag(S) @ Vh`` (eq. 4.13).

    The same results as ``np.linalg.svd(a, full_matrices=False)``: singular
    values non-increasing and equal to LAPACK's to rounding; singular vectors
    equal up to a unit phase per singular triplet.

    Parameters
    ----------
    a : (..., M, N) array_like
        Stack of matrices; converted to complex128.
    full_matrices : bool
        Only the thin factors are computed: ``True`` is accepted for square
        matrices (where it is the same thing) and refused otherwise.
    compute_uv : bool
        Return ``(U, S, Vh)``; otherwise only ``S``.
    hermitian : bool
        Accepted for numpy compatibility; the general SVD is always used.
    threads : int, optional
        Worker threads (default: ``FBSFAST_NUM_THREADS`` or every core).

    Returns
    -------
    SVDResult(U, S, Vh) with U (..., M, K), S (..., K) float, Vh (..., K, N),
    ``K = min(M, N)``; or S alone.
    """
    arr, batch = as_stack(a, "a")
    m, n = arr.shape[-2:]
    if full_matrices and m != n:
        raise ValueError("full_matrices=True is not supported for non-square matrices; use full_matrices=False")
    del hermitian
    res = _core.svd(arr, bool(compute_uv), resolve_threads(threads))
    if not compute_uv:
        return res.reshape(batch + res.shape[-1:])
    u, s, vh = res
    return SVDResult(u.reshape(batch + u.shape[1:]), s.reshape(batch + s.shape[1:]), vh.reshape(batch + vh.shape[1:]))


def truncation_args(
    rcond: Any = None,
    rtol: Any = None,
    atol: Any = None,
    rank: Any = None,
    trunc: Any = None,
    mode: str = "remove",
    size: int | None = None,
) -> tuple[float, float, int | None, int | None]:
    """Map the numpy / scipy / pyFBS truncation options to the core's rule.

    Returns ``(rtol, atol, keep, remove)``: singular values are kept if they
    are strictly above ``atol + rtol * σ_max`` *and* within the count rule.
    """
    if rcond is not None and rtol is not None:
        raise ValueError("give rcond or rtol, not both (rcond is numpy's legacy name for rtol)")
    if rcond is not None:
        rtol = rcond
    if rtol is None:
        # numpy's default, unless an absolute threshold alone was asked for.
        rtol_v = 0.0 if atol is not None else NUMPY_RCOND
    else:
        rtol_v = scalar(rtol, "rtol")
    atol_v = 0.0 if atol is None else scalar(atol, "atol")
    if rank is not None and trunc is not None:
        raise ValueError("give rank or trunc, not both")
    keep = remove = None
    if mode not in ("remove", "keep"):
        raise ValueError(f"mode must be 'remove' or 'keep', got {mode!r}")
    if rank is not None:
        keep = _count(rank, "rank")
    elif trunc is not None:
        t = _count(trunc, "trunc")
        if mode == "keep":
            keep = t
        else:
            if size is not None and t > size:
                raise ValueError(f"trunc={t} removes more singular values than the {size} there are")
            remove = t
    return rtol_v, atol_v, keep, remove


def _count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def pinv(
    a: Any,
    rcond: Any = None,
    hermitian: bool = False,
    *,
    rtol: Any = None,
    atol: Any = None,
    rank: int | None = None,
    trunc: int | None = None,
    mode: str = "remove",
    return_info: bool = False,
    threads: int | None = None,
):
    """Truncated Moore–Penrose pseudo-inverse of every line (eq. 4.25).

    ``A⁺ = V_r Σ_r⁻¹ U_rᴴ`` with the ``r`` kept singular values. With no
    options this equals ``np.linalg.pinv(a)``: singular values ``<= 1e-15 ×``
    the line's largest are dropped.

    Parameters
    ----------
    a : (..., M, N) array_like
    rcond : float, optional
        numpy's legacy name for ``rtol``.
    hermitian : bool
        Accepted for numpy compatibility; the general SVD is always used.
    rtol, atol : float, optional
        Keep singular values strictly above ``atol + rtol · σ_max`` (scipy's
        rule). Defaults: ``rtol = 1e-15`` (numpy), or 0 when only ``atol``
        is given; ``atol = 0``.
    rank : int, optional
        Keep at most the ``rank`` largest singular values.
    trunc, mode : int, {"remove", "keep"}
        pyFBS ``tpinv``: ``"remove"`` drops the ``trunc`` smallest singular
        values, ``"keep"`` keeps the ``trunc`` largest.
    return_info : bool
        Also return a :class:`SolveInfo` (rank, condition number and singular
        values per line).
    threads : int, optional

    The thresholds always apply, also with ``rank``/``trunc``: an exactly zero
    singular value is never inverted, so a zero line gives a zero
    pseudo-inverse and rank 0, never NaN.

    Returns
    -------
    (..., N, M) complex ndarray, and the SolveInfo if ``return_info``.
    """
    del hermitian
    arr, batch = as_stack(a, "a")
    size = min(arr.shape[-2:])
    rt, at, keep, remove = truncation_args(rcond, rtol, atol, rank, trunc, mode, size)
    out, raw = _core.pinv(arr, rt, at, keep, remove, bool(return_info), resolve_threads(threads))
    out = out.reshape(batch + out.shape[1:])
    if return_info:
        return out, SolveInfo._from_core(raw, size, batch)
    return out


def _broadcast_lines(arrays: list[np.ndarray], names: list[str]) -> list[np.ndarray]:
    """Broadcast single-line stacks against the others (stride 0, no copy)."""
    n = {a.shape[0] for a in arrays}
    if len(n) == 1:
        return arrays
    n.discard(1)
    if len(n) != 1:
        desc = ", ".join(f"{nm} has {a.shape[0]}" for nm, a in zip(names, arrays))
        raise ValueError(f"different numbers of lines: {desc}")
    nf = n.pop()
    return [np.broadcast_to(a, (nf,) + a.shape[1:]) if a.shape[0] == 1 else a for a in arrays]


def kernel(
    x: Any,
    C: Any,
    y: Any,
    rcond: Any = None,
    *,
    rtol: Any = None,
    atol: Any = None,
    rank: int | None = None,
    trunc: int | None = None,
    mode: str = "remove",
    method: str = "svd",
    cond_limit: float = 1e8,
    return_info: bool = False,
    threads: int | None = None,
):
    """The coupling kernel ``v = x · C⁺ · y`` of every line (eq. 4.12, 4.25).

    Equals ``x @ np.linalg.pinv(C) @ y`` without forming ``pinv(C)``: with
    ``C = U Σ Vᴴ`` the factors are applied to the thinner side,
    ``x (V_r (Σ_r⁻¹ (U_rᴴ y)))`` or ``(((x V_r) Σ_r⁻¹) U_rᴴ) y``.

    Parameters
    ----------
    x : (n_lines, p, N) array_like
    C : (n_lines, M, N) array_like
    y : (n_lines, M, q) array_like
        A single line (2-D) is broadcast over the others' lines.
    rcond, rtol, atol, rank, trunc, mode
        Truncation, as in :func:`pinv`.
    method : {"svd", "lu", "auto"}
        ``"lu"`` solves with an LU factorisation (square ``C``; lines that
        are numerically singular — 1-norm condition estimate above about
        ``0.01/ε`` — fall back to the SVD; no truncation options); ``"auto"`` uses LU where the
        1-norm condition estimate is at most ``cond_limit`` and the
        truncation would keep every singular value, and the SVD elsewhere.
    cond_limit : float
        Condition limit of ``method="auto"``.
    return_info : bool
        Also return a :class:`SolveInfo`.
    threads : int, optional

    Returns
    -------
    (n_lines, p, q) complex ndarray, and the SolveInfo if ``return_info``.
    """
    xs, bx = as_stack(x, "x")
    cs, bc = as_stack(C, "C")
    ys, by = as_stack(y, "y")
    xs, cs, ys = _broadcast_lines([xs, cs, ys], ["x", "C", "y"])
    size = min(cs.shape[-2:])
    rt, at, keep, remove = truncation_args(rcond, rtol, atol, rank, trunc, mode, size)
    limit = _cond_limit(cond_limit)
    meth = _method(method, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc)
    out, raw = _core.kernel(xs, cs, ys, meth, rt, at, keep, remove, limit, bool(return_info), resolve_threads(threads))
    if not (bx or bc or by):
        out = out[0]
    if return_info:
        return out, SolveInfo._from_core(raw, size)
    return out


def _method(method: str, **truncation: Any) -> str:
    """Check ``method``; ``"lu"`` does not truncate, so truncation options
    given with it are an error rather than silently ignored."""
    if method not in ("svd", "lu", "auto"):
        raise ValueError(f"method must be 'svd', 'lu' or 'auto', got {method!r}")
    given = [k for k, v in truncation.items() if v is not None]
    if method == "lu" and given:
        raise ValueError(
            f"method='lu' solves without truncation, but {', '.join(given)} was given: "
            "use method='svd' (or 'auto') to truncate the pseudo-inverse"
        )
    return method


def _cond_limit(value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"cond_limit must be a number >= 1, got {value!r}") from None
    if not v >= 1.0:
        raise ValueError(f"cond_limit must be >= 1, got {value!r}")
    return v
