"""LM-FBS coupling and decoupling (eqs. 4.1–4.6).

The dual (Lagrange-multiplier) assembly that pyFBS and SDynPy users write in
numpy::

    Y_C = Y - Y @ Bf.T @ np.linalg.pinv(Bu @ Y @ Bf.T) @ Bu @ Y

computed line by line in Rust, only for the requested rows and columns, from
the per-substructure admittances (the block diagonal is never formed), with
signed Boolean ``B`` applied as gathers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal, overload

import numpy as np

from .. import _core
from ..data._arrays import as_array, as_stack, readable
from ..data.info import SolveInfo
from ..data.options import SolveOptions, solve_options

__all__ = ["lm_fbs", "coupling_problem", "signed_boolean"]


@overload
def lm_fbs(Y: Any, Bu: Any, Bf: Any = None, *, return_info: Literal[False] = False,
           **options: Any) -> np.ndarray: ...


@overload
def lm_fbs(Y: Any, Bu: Any, Bf: Any = None, *, return_info: Literal[True],
           **options: Any) -> tuple[np.ndarray, SolveInfo]: ...



def lm_fbs(
    Y: Any,
    Bu: Any,
    Bf: Any = None,
    *,
    rows: Any = None,
    cols: Any = None,
    interface_flexibility: Any = None,
    method: str | None = None,
    rcond: Any = None,
    rtol: Any = None,
    atol: Any = None,
    rank: int | None = None,
    trunc: int | None = None,
    mode: str | None = None,
    cond_limit: float | None = None,
    return_info: bool = False,
    threads: int | None = None,
    options: SolveOptions | None = None,
) -> np.ndarray | tuple[np.ndarray, SolveInfo]:
    """Couple substructures by LM-FBS: ``Y − Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y``.

    For two substructures with a Boolean ``B`` this is eq. 4.1 of the
    thesis: ``Bu Y Bfᵀ + Γ = H_A[ca,ca] + H_B[cb,cb] + K⁻¹``, the interface
    matrix ``Cc`` of the kernel ``x Cc⁺ y`` (eq. 4.12). Decoupling a
    substructure is the same call with its admittance negated.

    Parameters
    ----------
    Y : (n_lines, n, n) array_like, or a sequence of them
        The uncoupled admittance (receptance). A sequence ``[Y_A, Y_B, …]``
        stands for ``blockdiag(Y_A, Y_B, …)``, which is never built; the DoFs
        are numbered in that order.
    Bu : (m, n) array_like or scipy.sparse matrix
        Signed Boolean compatibility matrix (``Bu u = 0``), or any real or
        complex operator. Rows with a few non-zeros are applied as gathers;
        a full ``B`` is applied with matrix products.
    Bf : (m, n), optional
        Equilibrium matrix; defaults to ``Bu``.
    rows, cols : sequence of int or bool mask, optional
        Output DoFs (rows) and input DoFs (columns) to compute; default all.
        Negative indices count from the end.
    interface_flexibility : array_like, optional
        ``Γ`` added to ``Bu Y Bfᵀ`` — the connectors' ``K⁻¹`` of eq. 4.1
        (rigid coupling if omitted): ``(n_lines, m, m)`` per line, or
        ``(n_lines, m)`` one value per constraint and line, ``(m,)`` or a
        scalar for every line, ``(1, m, m)`` one matrix for every line.
    method, rcond, rtol, atol, rank, trunc, mode, cond_limit, threads
        How ``(Bu Y Bfᵀ + Γ)`` is inverted on each line (truncated SVD
        pseudo-inverse, eqs. 4.13–4.25; LU; or LU where certified): see
        :class:`fbsfast.SolveOptions` for each option and its default.
    options : SolveOptions, optional
        The same as one object; the keyword arguments given replace its fields.
    return_info : bool
        Also return a :class:`SolveInfo` of the interface problem per line
        (rank, condition number, singular values, method used).

    Returns
    -------
    (n_lines, len(rows), len(cols)) complex ndarray, and the SolveInfo if
    ``return_info``.
    """
    opts = solve_options(options, method=method, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc,
                         mode=mode, cond_limit=cond_limit, threads=threads)
    problem, single_line = coupling_problem(Y, Bu, Bf, interface_flexibility=interface_flexibility)
    n, m = problem.n_dofs, problem.n_constraints
    every = list(range(n))
    rows_, cols_ = _selection(rows, n, "rows") or every, _selection(cols, n, "cols") or every
    out, raw = problem.couple(rows_, cols_, opts.check(m), bool(return_info))
    if single_line:
        out = out[0]
    if return_info:
        return out, SolveInfo.from_core(raw, m)
    return out


def coupling_problem(Y: Any, Bu: Any, Bf: Any = None, *,
                     interface_flexibility: Any = None) -> tuple[_core.CouplingProblem, bool]:
    """The core's :class:`~fbsfast._core.CouplingProblem` of arrays given as
    :func:`lm_fbs` takes them, and whether ``Y`` was a single line (2-D)."""
    blocks, names, single_line = _blocks(Y)
    n = sum(b.shape[1] for b in blocks)
    nf = blocks[0].shape[0]
    bu = _operator(Bu, "Bu", n)
    bf = None if Bf is None else _operator(Bf, "Bf", n)
    flex = _flexibility(interface_flexibility, nf, _rows(bu))
    return _core.CouplingProblem(blocks, names, bu, bf, flexibility=flex), single_line


def _rows(op: Any) -> int:
    return op.shape[0] if isinstance(op, np.ndarray) else op[3]


def _blocks(Y: Any) -> tuple[list[np.ndarray], list[str], bool]:
    if isinstance(Y, (list, tuple)):
        if len(Y) == 0:
            raise ValueError("Y is an empty list of substructures")
        items = [(y, f"Y[{i}]") for i, y in enumerate(Y)]
    else:
        items = [(Y, "Y")]
    blocks, names, single = [], [], []
    for y, name in items:
        arr, batch = as_stack(y, name)
        if arr.shape[1] != arr.shape[2]:
            raise ValueError(f"{name} must be square per line (n_lines, n, n), got shape {np.shape(y)}")
        if len(batch) > 1:
            raise ValueError(f"{name} must be (n_lines, n, n), got shape {np.shape(y)}")
        blocks.append(arr)
        names.append(name)
        single.append(len(batch) == 0)
    lines = {b.shape[0] for b in blocks}
    if len(lines) > 1:
        desc = ", ".join(f"{nm} has {b.shape[0]}" for nm, b in zip(names, blocks))
        raise ValueError(f"substructures have different numbers of frequency lines: {desc}")
    return blocks, names, all(single)


def _operator(B: Any, name: str, n: int):
    """A dense ``(m, n)`` complex array or CSR arrays ``(indptr, indices,
    data, m, n)``, as the core takes an operator."""
    if hasattr(B, "tocsr") and not isinstance(B, np.ndarray):  # scipy.sparse
        csr = B.tocsr()
        csr.sum_duplicates()
        data = np.asarray(csr.data)
        if data.dtype == np.bool_ or not np.issubdtype(data.dtype, np.number):
            raise ValueError(f"{name} must be numeric, got dtype {data.dtype}")
        data = data.astype(np.complex128)
        mm, nn = csr.shape
        return (csr.indptr.astype(np.int64), csr.indices.astype(np.int64), data, int(mm), int(nn))
    arr = as_array(B, name)
    if arr.ndim == 1:
        arr = arr[np.newaxis]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a matrix (m, {n}), got shape {arr.shape}")
    # its width, rows and values are checked by the core (coupling::Layout)
    return np.ascontiguousarray(arr)


def _flexibility(G: Any, nf: int, m: int) -> np.ndarray | None:
    """The interface flexibility as the core takes it: ``(nf, m)`` one
    value per constraint and line, or ``(nf, m, m)``."""
    if G is None:
        return None
    g = as_array(G, "interface_flexibility")
    shape = g.shape
    if g.ndim == 0:
        return np.broadcast_to(g, (nf, m))
    if g.ndim == 1:
        if shape != (m,):
            raise ValueError(f"interface_flexibility has shape {shape}, expected ({m},) for {m} constraints")
        return np.broadcast_to(g, (nf, m))
    if g.ndim == 2:
        if shape != (nf, m):
            raise ValueError(
                f"interface_flexibility has shape {shape}, expected ({nf}, {m}) (one value per line and "
                f"constraint) or ({nf}, {m}, {m})"
            )
        return readable(g)
    if g.ndim == 3:
        if shape == (1, m, m):
            g = np.broadcast_to(g, (nf, m, m))
        elif shape != (nf, m, m):
            raise ValueError(f"interface_flexibility has shape {shape}, expected ({nf}, {m}, {m}) or ({nf}, {m})")
        return readable(g)
    raise ValueError(f"interface_flexibility has shape {shape}, expected ({nf}, {m}, {m}) or ({nf}, {m})")


def _selection(sel: Any, n: int, name: str) -> list[int] | None:
    """Row/column selection as a list of DoF indices in ``0..n``."""
    if sel is None:
        return None
    if isinstance(sel, slice):
        return list(range(n))[sel] or _empty(name)
    arr = np.asarray(sel)
    if arr.ndim == 0:
        arr = arr[np.newaxis]
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of DoF indices, got shape {arr.shape}")
    if arr.size == 0:
        _empty(name)
    if arr.dtype == np.bool_:
        if arr.shape[0] != n:
            raise ValueError(f"{name} is a boolean mask of length {arr.shape[0]}, expected {n}")
        idx = np.flatnonzero(arr)
        if idx.size == 0:
            _empty(name)
        return idx.tolist()
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer DoF indices, got dtype {arr.dtype}")
    bad = (arr < -n) | (arr >= n)
    if bad.any():
        raise ValueError(f"{name} index {int(arr[bad][0])} is out of range for {n} DoFs")
    return np.where(arr < 0, arr + n, arr).astype(np.int64).tolist()


def _empty(name: str) -> list[int]:
    raise ValueError(f"{name} is empty")


def signed_boolean(pairs: Sequence[tuple[int, int | None]], n: int) -> np.ndarray:
    """The ``(m, n)`` signed Boolean matrix of DoF pairs ``(i, j)``: ``u_i − u_j = 0``.

    ``j = None`` (or a negative value) connects DoF ``i`` to the ground.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive number of DoFs, got {n!r}")
    B = np.zeros((len(pairs), n))
    for k, (i, j) in enumerate(pairs):
        for what, d in (("DoF", i), ("paired DoF", j)):
            if d is None or (what == "paired DoF" and d < 0):
                continue
            if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d < n:
                raise ValueError(f"pair {k}: {what} {d!r} is not one of the {n} DoFs (0 … {n - 1})")
        if j is not None and j >= 0 and j == i:
            raise ValueError(f"pair {k} joins DoF {i} to itself")
        B[k, i] = 1.0
        if j is not None and j >= 0:
            B[k, j] = -1.0
    return B
