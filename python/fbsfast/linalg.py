"""Batched SVD, pseudo-inverse and the coupling kernel (eqs. 4.12–4.25),
and the MAC between sets of shapes (eqs. 5.2–5.3, 5.6).

Drop-in replacements for the numpy expressions FBS users write, on
frequency-first stacks ``(n_lines, rows, cols)``: every line runs in Rust
(faer), in parallel across lines (rayon), with the GIL released.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any, Literal, overload

import numpy as np

from . import _core
from .data._arrays import as_stack, resolve_threads
from .data._scaled import SAFE_SQUARE_SUMS
from .data.info import SolveInfo
from .data.options import NUMPY_RCOND, SolveOptions, solve_options

__all__ = ["svd", "pinv", "kernel", "SVDResult", "NUMPY_RCOND", "mac", "mode_shapes", "frac"]

SVDResult = namedtuple("SVDResult", ["U", "S", "Vh"])


def svd(a: Any, full_matrices: bool = False, compute_uv: bool = True, hermitian: bool = False, *,
        threads: int | None = None) -> SVDResult | np.ndarray:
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


@overload
def pinv(a: Any, rcond: Any = None, hermitian: bool = False, *, return_info: Literal[False] = False,
         **options: Any) -> np.ndarray: ...


@overload
def pinv(a: Any, rcond: Any = None, hermitian: bool = False, *, return_info: Literal[True],
         **options: Any) -> tuple[np.ndarray, SolveInfo]: ...



def pinv(
    a: Any,
    rcond: Any = None,
    hermitian: bool = False,
    *,
    rtol: Any = None,
    atol: Any = None,
    rank: int | None = None,
    trunc: int | None = None,
    mode: str | None = None,
    return_info: bool = False,
    threads: int | None = None,
    options: SolveOptions | None = None,
) -> np.ndarray | tuple[np.ndarray, SolveInfo]:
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
    options : SolveOptions, optional
        All of the above as one object (:mod:`fbsfast.data.options`); the keyword
        arguments given replace its fields. The pseudo-inverse is always the
        SVD one (``method`` is not used).

    Returns
    -------
    (..., N, M) complex ndarray, and the SolveInfo if ``return_info``.

    Notes
    -----
    The thresholds always apply, also with ``rank``/``trunc``: an exactly zero
    singular value is never inverted, so a zero line gives a zero
    pseudo-inverse and rank 0, never NaN. A line far from 1 is factored as
    ``2^e a`` (exact) whatever the factorisation, so ``pinv(s·a) = pinv(a)/s``
    to rounding from 1e-300 to 1e300; a pseudo-inverse beyond float64 is a
    ``ValueError``.
    """
    del hermitian
    opts = solve_options(options, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc, mode=mode,
                         threads=threads)
    if opts.method != "svd":
        opts = opts.replace(method="svd")
    arr, batch = as_stack(a, "a")
    size = min(arr.shape[-2:])
    out, raw = _core.pinv(arr, opts.check(size), bool(return_info))
    out = out.reshape(batch + out.shape[1:])
    if return_info:
        return out, SolveInfo.from_core(raw, size, batch)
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


@overload
def kernel(x: Any, C: Any, y: Any, rcond: Any = None, *, return_info: Literal[False] = False,
           **options: Any) -> np.ndarray: ...


@overload
def kernel(x: Any, C: Any, y: Any, rcond: Any = None, *, return_info: Literal[True],
           **options: Any) -> tuple[np.ndarray, SolveInfo]: ...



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
    mode: str | None = None,
    method: str | None = None,
    cond_limit: float | None = None,
    return_info: bool = False,
    threads: int | None = None,
    options: SolveOptions | None = None,
) -> np.ndarray | tuple[np.ndarray, SolveInfo]:
    """The coupling kernel ``v = x · C⁺ · y`` of every line (eq. 4.12, 4.25).

    Equals ``x @ np.linalg.pinv(C) @ y`` without forming ``pinv(C)``: with
    ``C = U Σ Vᴴ`` the factors are applied to the thinner side,
    ``x (V_r (Σ_r⁻¹ (U_rᴴ y)))`` or ``(((x V_r) Σ_r⁻¹) U_rᴴ) y``. A line of
    ``x``, ``C`` or ``y`` far from 1 (outside 1e-100 … 1e100) is brought to
    about 1 by a power of two (exact) and the result scaled once, so
    ``kernel(a·x, b·C, c·y) = (a c / b) kernel(x, C, y)`` to rounding (with a
    relative truncation) for data from 1e-300 to 1e300; a result beyond
    float64 is a ``ValueError``.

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
    options : SolveOptions, optional
        All of the above as one object; the keyword arguments given replace
        its fields.

    Returns
    -------
    (n_lines, p, q) complex ndarray, and the SolveInfo if ``return_info``.
    """
    opts = solve_options(options, method=method, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc,
                         mode=mode, cond_limit=cond_limit, threads=threads)
    xs, bx = as_stack(x, "x")
    cs, bc = as_stack(C, "C")
    ys, by = as_stack(y, "y")
    xs, cs, ys = _broadcast_lines([xs, cs, ys], ["x", "C", "y"])
    size = min(cs.shape[-2:])
    out, raw = _core.kernel(xs, cs, ys, opts.check(size), bool(return_info))
    if not (bx or bc or by):
        out = out[0]
    if return_info:
        return out, SolveInfo.from_core(raw, size)
    return out


def mode_shapes(phi: Any, name: str, stacked: bool = False) -> np.ndarray:
    """Mode shapes as a ``(n_dofs, n_modes)`` float or complex array (with
    ``stacked``: ``(..., n_dofs, n_modes)``, leading axes kept)."""
    try:
        a = np.asarray(phi)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{name} is not an array: {exc}") from None
    if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be numeric (real or complex), got dtype {a.dtype}")
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 and not (stacked and a.ndim > 2):
        raise ValueError(f"{name} must be shapes as columns (n_dofs, n_modes)"
                         f"{' with leading axes' if stacked else ''} or one 1-D shape, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape})")
    a = a.astype(complex if np.iscomplexobj(a) else float, copy=False)
    bad = ~np.isfinite(a)
    if bad.any():
        *lead, d, m = (int(i) for i in np.argwhere(bad)[0])
        where = f" of set {tuple(lead)}" if lead else ""
        raise ValueError(f"{name} is not finite (dof {d} of shape {m}{where})")
    return a


def mac(phi_a: Any, phi_b: Any = None) -> np.ndarray:
    """Modal Assurance Criterion matrix between two sets of shapes.

    ``MAC[i, j] = |φa_iᴴ φb_j|² / ((φa_iᴴ φa_i)(φb_jᴴ φb_j))`` — the MAC
    matrices of §5.1.2–5.1.3 (eqs. 5.2–5.3, 5.6, 5.9; Allemang & Brown 1982).

    Parameters
    ----------
    phi_a, phi_b : array_like
        Shapes as columns ``(n_dofs, n_modes)``, real or complex (a 1-D array
        is one shape), on the same DoFs (the node pair table of §5.1.1 applied
        beforehand); stacks ``(..., n_dofs, n_modes)`` broadcast over their
        leading axes (shapes per operating point, per model order).
        ``phi_b=None`` gives the AutoMAC of ``phi_a`` (eq. 5.6).

    Returns
    -------
    (..., n_modes_a, n_modes_b) float array in [0, 1]; 2-D for 1-D/2-D
    input. Invariant to a complex scaling of any shape.

    Raises
    ------
    ValueError
        on different numbers of DoFs, leading axes that do not broadcast, a
        zero shape, non-finite values.
    """
    a = mode_shapes(phi_a, "phi_a", stacked=True)
    b = a if phi_b is None else mode_shapes(phi_b, "phi_b", stacked=True)
    if a.shape[-2] != b.shape[-2]:
        raise ValueError(f"phi_a has {a.shape[-2]} DoFs but phi_b has {b.shape[-2]} (shapes are columns)")
    try:
        np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    except ValueError:
        raise ValueError(f"the leading axes of phi_a {a.shape[:-2]} and phi_b {b.shape[:-2]} "
                         "do not broadcast") from None
    # scale each shape by its largest entry first: MAC is scale-invariant, and
    # this keeps |φ|² from under/overflowing for tiny or huge shapes
    sa = np.max(np.abs(a), axis=-2, keepdims=True)
    sb = np.max(np.abs(b), axis=-2, keepdims=True)
    for sc, name in ((sa, "phi_a"), (sb, "phi_b")):
        zero = np.argwhere(sc == 0)
        if zero.size:
            *lead, _, m = (int(i) for i in zero[0])
            where = f" of set {tuple(lead)}" if lead else ""
            raise ValueError(f"{name}: shape {m}{where} is zero (the MAC is undefined)")
    a = a / sa
    b = b / sb
    na = np.sum(a.real**2 + a.imag**2, axis=-2) if np.iscomplexobj(a) else np.sum(a * a, axis=-2)
    nb = np.sum(b.real**2 + b.imag**2, axis=-2) if np.iscomplexobj(b) else np.sum(b * b, axis=-2)
    cross = np.matmul(np.swapaxes(a.conj(), -1, -2), b)
    m = (cross.real ** 2 + cross.imag ** 2) / (na[..., :, None] * nb[..., None, :])
    return np.clip(m, 0.0, 1.0)


def _axis_sum(a: np.ndarray, b: np.ndarray, axis: int) -> np.ndarray:
    """``Σ conj(a) b`` along ``axis``: one einsum pass, no product temporaries."""
    letters = "abcdefghijklmnopqrstuvwxyz"[:a.ndim]
    out = letters.replace(letters[axis], "")
    return np.einsum(f"{letters},{letters}->{out}", np.conj(a) if np.iscomplexobj(a) else a, b)


def frac(x: Any, y: Any, axis: int = 0) -> np.ndarray:
    """Frequency response assurance criterion of two FRFs along ``axis`` (the
    lines): ``|Σ x̄ y|² / (Σ|x|² Σ|y|²)`` in [0, 1] (Heylen, Lammens & Sas,
    *Modal Analysis Theory and Testing*, 1997), entry by entry over the other
    axes; 1 for proportional FRFs, 1 for two zero ones, 0 where only one is
    zero. Invariant under scaling ``x`` and ``y`` apart: where a channel's
    ``Σ|x|²`` is outside ``[2⁻⁴⁰⁰, 2⁴⁰⁰]`` each is divided by a power of two
    near its own largest part first, so no square under- or overflows (the
    sums of values in range are formed as they are: one pass, no copies).
    Blind to a sign or a complex factor."""
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape:
        raise ValueError(f"frac: x has shape {x.shape} but y has {y.shape}")
    if not -x.ndim <= axis < x.ndim:
        raise ValueError(f"frac: axis {axis} is out of range for arrays of {x.ndim} dimensions")
    axis %= x.ndim

    def sums(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _axis_sum(a, b, axis), _axis_sum(a, a, axis).real, _axis_sum(b, b, axis).real

    cross, nx, ny = sums(x, y)
    lo, hi = SAFE_SQUARE_SUMS
    if not (np.all((nx >= lo) & (nx <= hi)) and np.all((ny >= lo) & (ny <= hi))):
        def unit(z: np.ndarray) -> np.ndarray:
            m = np.maximum(np.abs(z.real), np.abs(z.imag)).max(axis=axis, keepdims=True)
            return z * np.ldexp(1.0, -np.frexp(m)[1])  # a power of two: exact

        cross, nx, ny = sums(unit(x), unit(y))
    num = cross.real**2 + cross.imag**2
    den = nx * ny
    out = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.where((nx == 0) & (ny == 0), 1.0, 0.0))
    return np.clip(out, 0.0, 1.0)
