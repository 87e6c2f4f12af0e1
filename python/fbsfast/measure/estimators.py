"""FRF estimators and coherences from averaged spectra, per line.

With references ``x`` (inputs), responses ``y`` and the spectra of
:func:`fbsfast.measure.spectra` (``G_xx = E[x xᴴ]``, ``G_yx = E[y xᴴ]``):

- H1, the least-squares FRF with noise on the responses only:
  ``H1 = G_yx G_xx⁻¹`` on every line (Bendat & Piersol, *Random Data*,
  eq. 7.34 for the MIMO form); solved through :func:`fbsfast.kernel`'s
  per-line SVD, a line whose ``G_xx`` is numerically singular (correlated
  references, a reference without energy there, fewer averages than
  references) is an error that names it;
- the ordinary coherence ``γ²_ij = |G_yx,ij|² / (G_xx,jj G_yy,i)``
  (``scipy.signal.coherence(x_j, y_i)``);
- the multiple coherence of each response on all references,
  ``γ²_{y_i:x} = (G_yx G_xx⁻¹ G_xy)_ii / G_yy,i`` (eq. 7.35), which is the
  ordinary coherence for one reference.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..data._arrays import scalar
from ..linalg import kernel

__all__ = ["h1", "coherence_ordinary", "coherence_multiple", "SINGULAR_RCOND", "EMPTY"]

#: ``G_xx`` of a line counts as singular when σ_min ≤ SINGULAR_RCOND · σ_max.
SINGULAR_RCOND = 1e-12

#: an auto-spectrum at most EMPTY times its largest value over the lines holds no energy: 200 dB
#: below, beyond any acquisition's dynamic range (24 bits: 144 dB), but far above the rounding
#: (about 1e-32) left where a detrend removed everything
EMPTY = 1e-20

# the usual cause of an empty line 0
_DC = ("; line 0 is DC, which a detrended rectangular-window segment does not hold: leave it out "
       "(G_yx[1:], G_xx[1:], G_yy[1:])")


def _lines(value: Any, name: str, ndim: int, dtype: Any = np.complex128) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D (n_lines first), got shape {arr.shape}")
    if np.iscomplexobj(arr) and dtype is np.float64:
        if np.any(arr.imag != 0):
            raise ValueError(f"{name} must be real (auto-spectra)")
        arr = arr.real
    arr = arr.astype(dtype, copy=False)
    finite = np.isfinite(arr)
    if not finite.all():
        at = np.unravel_index(int(np.argmin(finite.ravel())), arr.shape)
        raise ValueError(f"{name} is not finite at line {at[0]} (index {tuple(int(i) for i in at)})")
    return arr


def _autos(G_xx: Any, n_lines: int, n_ref: int) -> np.ndarray:
    """The reference auto-spectra ``(n_lines, n_ref)`` from ``G_xx`` (3-D) or its diagonal (2-D)."""
    arr = np.asarray(G_xx)
    if arr.ndim == 3:
        arr = _lines(arr, "G_xx", 3)
        arr = np.diagonal(arr, axis1=1, axis2=2).real
    else:
        arr = _lines(arr, "G_xx", 2, np.float64)
    if arr.shape != (n_lines, n_ref):
        raise ValueError(f"G_xx has {arr.shape[1:]} references on {arr.shape[0]} lines but G_yx has "
                         f"{n_ref} on {n_lines}")
    return arr


def _check_positive(g: np.ndarray, name: str, what: str) -> None:
    """Every auto-spectrum above :data:`EMPTY` times its largest value over the lines."""
    bad = ~(g > EMPTY * g.max(axis=0, initial=0.0))
    if bad.any():
        line, k = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: the auto-spectrum of {what} {k} is {g[line, k]} at line {line} "
                         f"(no energy there: the coherence is undefined){_DC if line == 0 else ''}")


def h1(G_yx: Any, G_xx: Any, *, n_averages: int | None = None, rcond: float = SINGULAR_RCOND,
       threads: int | None = None) -> np.ndarray:
    """The H1 estimate ``H = G_yx G_xx⁻¹`` of every line.

    Parameters
    ----------
    G_yx : (n_lines, n_resp, n_ref) complex
    G_xx : (n_lines, n_ref, n_ref) complex, Hermitian
    n_averages : int, optional
        The segments averaged; fewer than ``n_ref`` leaves H1 undetermined
        (``G_xx`` has rank at most ``n_averages``) and is an error.
    rcond : float
        A line is singular where ``σ_min(G_xx) ≤ rcond · σ_max(G_xx)``.

    Returns
    -------
    (n_lines, n_resp, n_ref) complex ndarray.

    Raises
    ------
    ValueError
        Shapes that do not fit, NaN/Inf, too few averages, a reference
        auto-spectrum without energy (at most :data:`EMPTY` times its
        largest), or the first line where ``G_xx`` is singular (named, with
        its condition).
    """
    gyx = _lines(G_yx, "G_yx", 3)
    gxx = _lines(G_xx, "G_xx", 3)
    n_lines, _, n_ref = gyx.shape
    if gxx.shape != (n_lines, n_ref, n_ref):
        raise ValueError(f"G_xx has shape {gxx.shape} but G_yx {gyx.shape} needs ({n_lines}, {n_ref}, {n_ref})")
    if n_averages is not None and n_averages < n_ref:
        raise ValueError(f"n_averages = {n_averages} is fewer than the {n_ref} references: G_xx has rank at "
                         "most n_averages on every line and H1 is undetermined; use a longer record or "
                         "shorter segments")
    rcond = scalar(rcond, "rcond")
    # a reference without energy on a line (the DC of detrended data) leaves a G_xx of rounding
    # errors there, which the relative test below cannot tell from a well-conditioned one
    _check_positive(np.diagonal(gxx, axis1=1, axis2=2).real, "G_xx", "reference")
    H, info = kernel(gyx, gxx, np.eye(n_ref, dtype=np.complex128), method="svd", rtol=rcond,
                     return_info=True, threads=threads)
    singular = np.flatnonzero(info.rank < n_ref)
    if singular.size:
        line = int(singular[0])
        raise ValueError(f"G_xx is singular at line {line} (condition {info.cond[line]:.3g}, above 1/rcond = "
                         f"{1 / rcond:.3g}; {singular.size} such lines): the references are correlated there "
                         f"or one has no energy; H1 is undetermined{_DC if line == 0 else ''}")
    return H


def coherence_ordinary(G_yx: Any, G_xx: Any, G_yy: Any) -> np.ndarray:
    """The ordinary coherence ``|G_yx,ij|² / (G_xx,jj G_yy,i)``, ``(n_lines, n_resp, n_ref)``.

    ``G_xx`` is the full ``(n_lines, n_ref, n_ref)`` CSD or its diagonal
    ``(n_lines, n_ref)``; ``G_yy`` the response auto-spectra ``(n_lines, n_resp)``.
    Equals ``scipy.signal.coherence(x_j, y_i)`` at the same settings. A line
    where an auto-spectrum holds no energy (at most :data:`EMPTY` times its
    largest: the DC of detrended rectangular segments) is an error, not 0/0.
    """
    gyx = _lines(G_yx, "G_yx", 3)
    n_lines, n_resp, n_ref = gyx.shape
    gxx = _autos(G_xx, n_lines, n_ref)
    gyy = _lines(G_yy, "G_yy", 2, np.float64)
    if gyy.shape != (n_lines, n_resp):
        raise ValueError(f"G_yy has shape {gyy.shape} but G_yx needs ({n_lines}, {n_resp})")
    _check_positive(gxx, "G_xx", "reference")
    _check_positive(gyy, "G_yy", "response")
    return np.abs(gyx) ** 2 / (gyy[:, :, None] * gxx[:, None, :])


def coherence_multiple(G_yx: Any, G_xx: Any, G_yy: Any, *, H: Any = None, n_averages: int | None = None,
                       rcond: float = SINGULAR_RCOND, threads: int | None = None) -> np.ndarray:
    """The multiple coherence of each response on all references, ``(n_lines, n_resp)``:
    ``γ²_{y:x} = diag(G_yx G_xx⁻¹ G_xy) / G_yy`` per line.

    ``H`` is the H1 estimate if already computed (else :func:`h1` with
    ``n_averages``, ``rcond``, ``threads``); ``diag(H G_xy)_i = Σ_j H_ij
    conj(G_yx,ij)`` is read from it without a second solve.
    """
    gyx = _lines(G_yx, "G_yx", 3)
    n_lines, n_resp, _ = gyx.shape
    gyy = _lines(G_yy, "G_yy", 2, np.float64)
    if gyy.shape != (n_lines, n_resp):
        raise ValueError(f"G_yy has shape {gyy.shape} but G_yx needs ({n_lines}, {n_resp})")
    _check_positive(gyy, "G_yy", "response")
    if H is None:
        H = h1(gyx, G_xx, n_averages=n_averages, rcond=rcond, threads=threads)
    else:
        H = _lines(H, "H", 3)
        if H.shape != gyx.shape:
            raise ValueError(f"H has shape {H.shape} but G_yx has {gyx.shape}")
    return np.einsum("lij,lij->li", H, gyx.conj()).real / gyy
