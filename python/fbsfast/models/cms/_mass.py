"""The mass matrix of a modal problem ``K φ = ω² M φ`` must be positive
definite (a mass on every DoF): ``eigh`` factors it (Cholesky) and LAPACK's
"the leading minor of order k of B is not positive definite" names neither
the matrix nor the DoF. :func:`check_mass` does, before the eigensolver."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["check_mass"]


def check_mass(M: Any, labels: Sequence[str], what: str, hint: str = "", index: Sequence[int] | None = None) -> None:
    """Refuse ``M`` (dense or sparse, real symmetric, rows labelled
    ``labels``; ``index``: their rows in the model's full ``M`` when ``M``
    is a block of it) that is not positive definite: a ValueError starting with
    ``what`` and naming the first DoF without a positive mass on the
    diagonal, else (dense) the first leading block that is not positive
    definite (Cholesky's ``info``). A sparse ``M`` is checked on its
    diagonal only (no dense factor of a large model)."""
    import scipy.linalg as sla
    import scipy.sparse as sp

    d = np.real(np.asarray(M.diagonal()))
    bad = np.flatnonzero(~(d > 0))              # a zero, negative or NaN mass on the diagonal
    if bad.size:
        k = int(bad[0])
        row = k if index is None else int(index[k])
        raise ValueError(f"{what} is not positive definite: DoF {labels[k]!r} has M[{row}, {row}] = {d[k]:g} "
                         f"({bad.size} DoF(s) without a positive mass{hint})")
    if sp.issparse(M):
        return
    A = np.asarray(M)
    _, info = sla.lapack.dpotrf(A.real if np.iscomplexobj(A) else A, lower=True, clean=False)
    if info > 0:                                 # the leading minor of order info is not positive definite
        k = int(info) - 1
        raise ValueError(f"{what} is not positive definite: its leading {info} × {info} block (the DoFs up to "
                         f"{labels[k]!r}) has an eigenvalue <= 0 (off-diagonal masses larger than the diagonal "
                         f"allows)")
