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
  ordinary coherence for one reference;
- H2, with noise on the references only, for square systems:
  ``H2 = G_yy G_xy⁻¹`` (Bendat & Piersol, 4th ed., §9.3, the MIMO form of
  the single-input ``H2 = G_yy / G_xy``), ``G_xy = G_yxᴴ`` per line;
- Hv, total least squares with noise on both: per line and response the
  eigenvector of the smallest eigenvalue of the augmented CSD
  ``[[G_xx, G_xy_i], [G_y_ix, G_y_iy_i]]`` (the eigenvalue formulation of
  §9.3's total-least-squares estimate);
- the partial coherences (§7.3): of each response with each
  reference conditioned on the other references, and of each reference
  pair conditioned on the other references, both from the inverse ``P`` of
  the (augmented) CSD, ``γ²_{ab·rest} = |P_ab|² / (P_aa P_bb)``.

Convention everywhere: ``G_yx[l, i, j] = scipy.signal.csd(x_j, y_i)[l] =
E[y_i conj(x_j)]`` and ``G_xx[l, j, k] = csd(x_k, x_j)[l] = E[x_j conj(x_k)]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..data._arrays import scalar
from ..data.weighting import LineWeights, from_coherence
from ..linalg import kernel
from .spectral import Spectra

__all__ = ["h1", "h2", "hv", "coherence_ordinary", "coherence_multiple", "coherence_partial",
           "coherence_partial_references", "line_weights", "SINGULAR_RCOND", "EMPTY"]

#: ``G_xx`` of a line counts as singular when σ_min ≤ SINGULAR_RCOND · σ_max.
SINGULAR_RCOND = 1e-12

#: an auto-spectrum at most EMPTY times its largest value over the lines holds no energy: 200 dB
#: below, beyond any acquisition's dynamic range (24 bits: 144 dB), but far above the rounding
#: (about 1e-32) left where a detrend removed everything
EMPTY = 1e-20

#: bytes of a chunk of lines of an FRF-sized temporary (cache-sized; no temporary of the FRF's size)
_CHUNK_BYTES = 2_000_000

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
    return _times_inverse(gyx, gxx, rcond, threads, "G_xx",
                          "the references are correlated there or one has no energy; H1 is undetermined")


def _times_inverse(a: np.ndarray, c: np.ndarray, rcond: float, threads: int | None, name: str,
                   why: str) -> np.ndarray:
    """``a · c⁻¹`` per line through the per-line SVD of ``c`` (square, ``n × n``),
    refusing the first line where ``c`` is singular at ``rcond`` (one rule for
    H1 and H2)."""
    n = c.shape[-1]
    H, info = kernel(a, c, np.eye(n, dtype=np.complex128), method="svd", rtol=rcond,
                     return_info=True, threads=threads)
    singular = np.flatnonzero(info.rank < n)
    if singular.size:
        line = int(singular[0])
        raise ValueError(f"{name} is singular at line {line} (condition {info.cond[line]:.3g}, above 1/rcond = "
                         f"{1 / rcond:.3g}; {singular.size} such lines): {why}{_DC if line == 0 else ''}")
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
    # as (|G_yx| / √G_yy / √G_xx)²: no square or product of spectra under- or overflows (spectra of 1e±200)
    return np.square(np.abs(gyx) / np.sqrt(gyy)[:, :, None] / np.sqrt(gxx)[:, None, :])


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
    # Re(H conj(G)) summed from the real and imaginary views: no conjugated copy of G_yx
    hg = np.einsum("lij,lij->li", H.real, gyx.real)
    hg += np.einsum("lij,lij->li", H.imag, gyx.imag)
    hg /= gyy
    return hg


def _hermitian(value: Any, name: str, n_lines: int, n: int) -> np.ndarray:
    arr = _lines(value, name, 3)
    if arr.shape != (n_lines, n, n):
        raise ValueError(f"{name} has shape {arr.shape} but G_yx needs ({n_lines}, {n}, {n})")
    return arr


def h2(G_yx: Any, G_yy_full: Any, *, rcond: float = SINGULAR_RCOND, threads: int | None = None) -> np.ndarray:
    """The H2 estimate ``H = G_yy G_xy⁻¹`` of every line, for square systems.

    With ``y = H x`` (noise on the references only): ``G_yy = H G_xx Hᴴ`` and
    ``G_xy = G_xx Hᴴ`` give ``G_yy G_xy⁻¹ = H`` (Bendat & Piersol, 4th ed.,
    §9.3, the MIMO form of ``H2 = G_yy / G_xy``); ``G_xy = G_yxᴴ`` per line, with
    ``G_yx[l, i, j] = csd(x_j, y_i)[l]``.

    Parameters
    ----------
    G_yx : (n_lines, n_resp, n_ref) complex, ``n_resp == n_ref``
    G_yy_full : (n_lines, n_resp, n_resp) complex — the full response CSD
        (``spectra(..., full_csd=True).G_yy_full``).
    rcond : float
        A line is singular where ``σ_min(G_xy) ≤ rcond · σ_max(G_xy)``.

    Raises
    ------
    ValueError
        A non-square system, shapes that do not fit, NaN/Inf, or the first
        line where ``G_xy`` is singular (named, with its condition).
    """
    gyx = _lines(G_yx, "G_yx", 3)
    n_lines, n_resp, n_ref = gyx.shape
    if n_resp != n_ref:
        raise ValueError(f"H2 needs as many responses as references (G_xy square), got {n_resp} responses "
                         f"and {n_ref} references; use h1 or hv")
    if G_yy_full is None:
        raise ValueError("H2 needs the full response CSD: spectra(..., full_csd=True).G_yy_full")
    gyy = _hermitian(G_yy_full, "G_yy_full", n_lines, n_resp)
    rcond = scalar(rcond, "rcond")
    gxy = gyx.conj().transpose(0, 2, 1)
    return _times_inverse(gyy, gxy, rcond, threads, "G_xy",
                          "the responses do not see every reference there; H2 is undetermined")


def hv(G_xx: Any, G_yx: Any, G_yy_full: Any) -> np.ndarray:
    """The Hv (total least squares) estimate of every line and response.

    For response ``i`` on line ``l`` the error ``e = y_i − h x`` is minimised
    over both channels' noise: with ``z = [x; y_i]`` and ``w = [−hᴴ; 1]``,
    ``E|wᴴ z|² = wᴴ M w`` for the augmented CSD ``M = E[z zᴴ] =
    [[G_xx, G_xy_i], [G_y_ix, G_y_iy_i]]``; its minimum over ``w`` is the
    eigenvector ``v`` of ``M``'s smallest eigenvalue, hence
    ``h = −conj(v_x / v_y)`` (Bendat & Piersol, 4th ed., §9.3, total least
    squares; unbiased for equal noise spectra on references and response, in
    their units).

    Computed without the eigenvector: from ``M v = λ v``, ``v_x = −(G_xx −
    λ)⁻¹ G_xy_i v_y``, so ``h = conj((G_xx − λ)⁻¹ G_xy_i)`` -- H1 with ``G_xx``
    shifted by the smallest eigenvalue ``λ`` of ``M``, which lies in ``[0,
    λ₁)`` (``λ₁`` the smallest of ``G_xx``) and solves the secular equation
    of ``M`` in ``G_xx``'s eigenbasis ``G_xx = Q Λ Qᴴ``, ``β = Qᴴ G_xy_i``:

    ``1 − λ/G_yy,i − Σ_k w_k / (1 − λ/λ_k) = 0``,  ``w_k = |β_k|² / (G_yy,i λ_k)``

    (``Σ w_k = γ²`` the multiple coherence, so the left side is ``1 − γ²`` at
    ``λ = 0``, decreasing to −∞ at ``λ₁``). It is solved by bisection on
    ``δ = 1 − λ/λ₁`` in geometric steps (relative precision in ``δ``, which
    sets ``λ₁ − λ``). Every term is a ratio of spectra: the estimate holds
    when references and responses are in units far apart (a force of 100 N
    and a displacement of 1e-6 m), where the eigenvector of ``M`` (entries
    1e16 apart) loses every digit.

    Parameters
    ----------
    G_xx : (n_lines, n_ref, n_ref) complex
    G_yx : (n_lines, n_resp, n_ref) complex, ``G_yx[l, i, j] = csd(x_j, y_i)[l]``
    G_yy_full : (n_lines, n_resp, n_resp) complex, or its diagonal
        ``(n_lines, n_resp)`` (only the response auto-spectra are read).

    Raises
    ------
    ValueError
        Shapes that do not fit, NaN/Inf, an auto-spectrum without energy, or
        the first line and response where the eigenvector has no response
        component (the response is independent of the references there: Hv
        undetermined).
    """
    gyx = _lines(G_yx, "G_yx", 3)
    n_lines, n_resp, n_ref = gyx.shape
    gxx = _hermitian(G_xx, "G_xx", n_lines, n_ref)
    arr = np.asarray(G_yy_full)
    if arr.ndim == 3:
        gyy = np.diagonal(_hermitian(arr, "G_yy_full", n_lines, n_resp), axis1=1, axis2=2).real
    else:
        gyy = _lines(arr, "G_yy_full", 2, np.float64)
        if gyy.shape != (n_lines, n_resp):
            raise ValueError(f"G_yy_full has shape {gyy.shape} but G_yx needs ({n_lines}, {n_resp})")
    _check_positive(np.diagonal(gxx, axis1=1, axis2=2).real, "G_xx", "reference")
    _check_positive(gyy, "G_yy", "response")
    # G_xx = Q Λ Qᴴ per line, in units of its largest entry (the eigenvectors and λ_k/λ₁ do not change)
    scale = np.abs(gxx).max(axis=(1, 2))
    lam, Q = np.linalg.eigh(gxx / scale[:, None, None])
    singular = ~(lam[:, 0] > SINGULAR_RCOND * lam[:, -1])
    if singular.any():
        line = int(np.flatnonzero(singular)[0])
        raise ValueError(f"G_xx is singular at line {line} (smallest eigenvalue {lam[line, 0]:.3g} of the largest "
                         f"{lam[line, -1]:.3g}): Hv, like H1, needs references that are not correlated there"
                         f"{_DC if line == 0 else ''}")
    lam *= scale[:, None]
    beta = np.einsum("ljk,lrj->lrk", Q.conj(), gyx.conj())           # β = Qᴴ G_xy_i  (n_lines, n_resp, q)
    # w_k = |β_k|² / (G_yy λ_k) in [0, 1], and ρ = λ₁ / G_yy: ratios of spectra, formed without squares
    w = np.square(np.abs(beta) / np.sqrt(gyy)[:, :, None] / np.sqrt(lam)[:, None, :])
    rho = lam[:, None, :1] / gyy[:, :, None]                         # (n_lines, n_resp, 1)
    r = lam[:, None, :1] / lam[:, None, :]                           # λ₁/λ_k in (0, 1], r_1 = 1

    def secular(delta: np.ndarray) -> np.ndarray:                    # δ = 1 − λ/λ₁, increasing in δ
        nu = 1.0 - delta
        gaps = (1.0 - r) + delta * r                                 # 1 − ν r_k, exact for k = 1 (= δ)
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 - (nu * rho)[..., 0] - np.sum(w / gaps, axis=-1)

    lo = np.full((n_lines, n_resp), 2.0**-1000)                      # secular(lo) < 0 unless w_1 = 0
    hi = np.ones((n_lines, n_resp))                                  # secular(1) = 1 − γ² >= 0
    bad = ~(secular(lo[..., None]) < 0)
    noise_free = ~(secular(hi[..., None]) > 0)                       # γ² = 1: λ = 0, Hv = H1
    if (bad & ~noise_free).any():
        line, i = (int(k) for k in np.argwhere(bad & ~noise_free)[0])
        raise ValueError(f"Hv is undetermined at line {line} for response {i}: the smallest eigenvector of "
                         "the augmented CSD has no response component (the response is independent of the "
                         "references there)")
    for _ in range(64):                                              # geometric bisection: log δ halves
        mid = np.sqrt(lo * hi)
        neg = secular(mid[..., None]) < 0
        lo = np.where(neg, mid, lo)
        hi = np.where(neg, hi, mid)
    delta = np.where(noise_free, 1.0, np.sqrt(lo * hi))[..., None]
    # h = conj(Q diag(1/(λ_k − λ)) β),  λ_k − λ = λ_k (1 − ν r_k)
    coef = beta / (lam[:, None, :] * ((1.0 - r) + delta * r))
    return np.einsum("ljk,lrk->lrj", Q, coef).conj()


def coherence_partial(G_yx: Any, G_xx: Any, G_yy: Any, *, H: Any = None, n_averages: int | None = None,
                      rcond: float = SINGULAR_RCOND, threads: int | None = None) -> np.ndarray:
    """The partial coherence of each response with each reference, conditioned
    on the other references, ``(n_lines, n_resp, n_ref)``.

    From the inverse ``P`` of the augmented CSD ``[[G_xx, G_xy_i],
    [G_y_ix, G_y_iy_i]]``: ``γ²_{y_i x_j·rest} = |P_yj|² / (P_yy P_jj)``
    (Bendat & Piersol, 4th ed., §7.3). Through the Schur complement of
    ``G_xx`` (no ``(q+1)²`` inverse per response): ``P_yy = 1/G_nn,i``,
    ``P_jy = −conj(H_ij)/G_nn,i``, ``P_jj = [G_xx⁻¹]_jj + |H_ij|²/G_nn,i``
    with the residual ``G_nn,i = G_yy,i (1 − γ²_{y_i:x})``, so
    ``γ² = |H_ij|² / (G_nn,i [G_xx⁻¹]_jj + |H_ij|²)``. One reference: the
    ordinary coherence. Where the residual and ``H_ij`` are both 0 (no
    noise) it is 1.

    ``H`` is the H1 estimate if already computed (else :func:`h1` with
    ``n_averages``, ``rcond``, ``threads``, which names a singular line).
    """
    gyx = _lines(G_yx, "G_yx", 3)
    n_lines, n_resp, n_ref = gyx.shape
    gxx = _hermitian(G_xx, "G_xx", n_lines, n_ref)
    if H is None:
        H = h1(gyx, gxx, n_averages=n_averages, rcond=rcond, threads=threads)
    gm = coherence_multiple(gyx, gxx, G_yy, H=H)
    gyy = _lines(G_yy, "G_yy", 2, np.float64)
    nn = np.subtract(1.0, gm, out=gm)                    # G_nn = G_yy (1 − γ²), in place of γ²
    nn *= gyy
    np.maximum(nn, 0.0, out=nn)                          # rounding can leave it a hair below 0
    inv_jj = np.diagonal(np.linalg.inv(gxx), axis1=1, axis2=2).real
    H = np.asarray(H)
    g = np.empty((n_lines, n_resp, n_ref))
    # in cache-sized chunks of lines: no temporary of H's size, only the result
    step = max(1, min(n_lines, _CHUNK_BYTES // max(16 * n_resp * n_ref, 1)))
    for a in range(0, n_lines, step):
        sl = slice(a, min(n_lines, a + step))
        # γ² = 1 / (1 + q²), q = √G_nn √[G_xx⁻¹]_jj / |H_ij|: no square of H or product of spectra under- or
        # overflows when references and responses are in units far apart (H of 1e-240)
        habs = np.abs(H[sl])
        top = np.sqrt(nn[sl])[:, :, None] * np.sqrt(inv_jj[sl])[:, None, :]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            q = top / habs
            g[sl] = np.where(habs > 0, 1.0 / (1.0 + q * q), np.where(top > 0, 0.0, 1.0))
    return g


def coherence_partial_references(G_xx: Any) -> np.ndarray:
    """The partial coherence of each reference pair conditioned on the other
    references, ``(n_lines, n_ref, n_ref)``: ``γ²_{jk·rest} = |P_jk|² /
    (P_jj P_kk)`` with ``P = G_xx⁻¹`` per line (Bendat & Piersol, 4th ed.,
    §7.3); 1 on the diagonal. Near 1 off the diagonal: two references that
    the others do not explain apart (H1 ill-conditioned there).

    Raises
    ------
    ValueError
        Shapes, NaN/Inf, a reference without energy, or the first line where
        ``G_xx`` is singular (no inverse).
    """
    gxx = _lines(G_xx, "G_xx", 3)
    n_lines, n_ref, m = gxx.shape
    if m != n_ref:
        raise ValueError(f"G_xx must be (n_lines, n_ref, n_ref), got shape {gxx.shape}")
    _check_positive(np.diagonal(gxx, axis1=1, axis2=2).real, "G_xx", "reference")
    cond = np.linalg.cond(gxx)
    singular = np.flatnonzero(~(cond < 1.0 / SINGULAR_RCOND))
    if singular.size:
        line = int(singular[0])
        raise ValueError(f"G_xx is singular at line {line} (condition {cond[line]:.3g}): the partial coherence "
                         f"of the references is undefined there{_DC if line == 0 else ''}")
    P = np.linalg.inv(gxx)
    d = np.diagonal(P, axis1=1, axis2=2).real
    return np.abs(P) ** 2 / (d[:, :, None] * d[:, None, :])


def line_weights(spectra: Spectra, labels: Any, *, min_coherence: float = 0.0, **options: Any) -> LineWeights:
    """The channel weights of a measurement, one per response and line:
    :func:`fbsfast.weighting.from_coherence` of the multiple coherence of each
    response on all references, with the degrees of freedom of the estimate
    (``w = 2 n γ²/(1 − γ²)``, ``n = n_eff − n_ref + 1``: the effective averages
    of the overlapped segments, :attr:`Spectra.degrees_of_freedom`), the
    inverse relative variance of ``|Ĥ₁|`` (Bendat & Piersol, 4th ed., §9.3).

    Parameters
    ----------
    spectra : Spectra
        Of :func:`fbsfast.measure.spectra`.
    labels : sequence of str
        One ``NODE:DIR`` label per response, in the order of ``spectra.responses``.
    min_coherence, **options
        As :func:`~fbsfast.weighting.from_coherence` (``max_coherence``).
    """
    if not isinstance(spectra, Spectra):
        raise ValueError(f"spectra must be a fbsfast.measure.Spectra, got {type(spectra).__name__}")
    if isinstance(labels, str) or len(labels) != len(spectra.responses):
        raise ValueError(f"labels must name the {len(spectra.responses)} responses (one label each), got "
                         f"{labels!r}")
    gm = coherence_multiple(spectra.G_yx, spectra.G_xx, spectra.G_yy, n_averages=spectra.n_averages)
    return from_coherence(np.clip(gm, 0.0, 1.0), spectra.frequencies, labels, n_averages=spectra.degrees_of_freedom,
                          min_coherence=min_coherence, **options)
