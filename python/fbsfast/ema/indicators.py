"""Indicators of an experimental modal analysis: shapes, complexity, order, fit.

Shapes are columns, ``(..., n_dofs, n_modes)``, real or complex; leading
axes broadcast numpy-style (a 1-D array is one shape). FRFs are
frequency-first ``(n_lines, outputs, inputs)`` arrays or :class:`~fbsfast.FRF`.

- :func:`mac`, :func:`automac` — the Modal Assurance Criterion (Allemang &
  Brown 1982; the thesis' eqs. 5.2–5.3, 5.6)
  ``MAC_ij = |ψ_aiᴴ ψ_bj|² / ((ψ_aiᴴ ψ_ai)(ψ_bjᴴ ψ_bj))``, broadcast over
  leading axes: :func:`fbsfast.linalg.mac` itself, re-exported (one home);
- :func:`mpc` — modal phase collinearity (Pappa, Elliott & Schenk 1993, in
  the eigenvalue form of Reynders, Houbrechts & De Roeck 2012):
  with ``S_xx = ReψᵀReψ``, ``S_yy = ImψᵀImψ``, ``S_xy = ReψᵀImψ`` and
  ``λ₁, λ₂`` the eigenvalues of ``[[S_xx, S_xy], [S_xy, S_yy]]``,
  ``MPC = ((λ₁ − λ₂)/(λ₁ + λ₂))² = |ψᵀψ|² / (ψᴴψ)²`` — 1 for a real
  (monophase) mode, 0 for a circular one;
- :func:`mpd` — mean phase deviation (Reynders et al. 2012, eq. 9): the
  ``|ψ_j|``-weighted mean angle (degrees) between each component and the
  principal direction of the shape in the complex plane (the first right
  singular vector of ``[Reψ, Imψ]``);
- :func:`mcf` — modal complexity factor ``MCF = 1 − MPC``
  ``= 4(S_xxS_yy − S_xy²)/(S_xx + S_yy)²`` (0 real, 1 circular);
- :func:`cmif` — complex mode indicator function (Shih et al. 1988): the
  singular values of the FRF matrix per line (the project's batched SVD,
  :func:`fbsfast.coupling.conditioning.cmif`);
- :func:`mmif` — multivariate mode indicator function (Williams, Crowley &
  Vold 1985): per line, the eigenvalues ``μ`` of
  ``(H_RᵀH_R) f = μ (H_RᵀH_R + H_IᵀH_I) f`` of the receptance
  ``H = H_R + iH_I``, ascending; the smallest dips towards 0 at each normal
  mode (the response in quadrature with the force);
- :func:`frac`, :func:`frf_error` — per output × input channel over the
  lines: the frequency response assurance criterion
  ``FRAC = |Σ_k H_m* H_s|² / (Σ|H_m|² Σ|H_s|²)`` and the normalised error
  ``‖H_s − H_m‖₂ / ‖H_m‖₂`` of a synthesised FRF ``H_s`` against a measured ``H_m``.

None of them loops over lines or modes in Python.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..coupling.conditioning import cmif as _cmif_stack
from ..data._scaled import SAFE_SQUARE_SUMS, pow2_exponent, times_pow2
from ..data.frf import FRF
from ..linalg import frac as _frac
from ..linalg import mac, mode_shapes

__all__ = ["mac", "automac", "mpc", "mpd", "mcf", "cmif", "mmif", "frac", "frf_error"]


def _shapes(psi: Any, name: str) -> np.ndarray:
    """:func:`fbsfast.linalg.mode_shapes` (stacked), each shape scaled by its
    largest entry; a zero shape refused."""
    a = mode_shapes(psi, name, stacked=True)
    norm = np.max(np.abs(a), axis=-2)
    if np.any(norm == 0):
        idx = tuple(int(i) for i in np.argwhere(norm == 0)[0])
        raise ValueError(f"{name}: shape {idx} (leading axes, mode) is zero; the indicator is undefined")
    return a / norm[..., None, :]  # every indicator here is scale-invariant: keep |ψ|² in range


def automac(psi: Any) -> np.ndarray:
    """The AutoMAC ``mac(psi, psi)``: 1 on the diagonal, off-diagonal terms
    show shapes the DoFs cannot tell apart (spatial aliasing)."""
    return mac(psi)


def _moments(psi: Any, centred: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = _shapes(psi, "psi").astype(complex)
    if centred:
        a = a - a.mean(axis=-2, keepdims=True)
    x, y = a.real, a.imag
    return np.sum(x * x, axis=-2), np.sum(y * y, axis=-2), np.sum(x * y, axis=-2)


def mpc(psi: Any, *, centred: bool = False) -> np.ndarray:
    """Modal phase collinearity of each column, ``(..., n_modes)`` in [0, 1].

    ``centred=True`` subtracts the mean of the components first (the variant
    of some ERA codes); default: the shape as it is, invariant to its
    complex scaling."""
    sxx, syy, sxy = _moments(psi, centred)
    tot = sxx + syy
    with np.errstate(invalid="ignore", divide="ignore"):
        out = ((sxx - syy) ** 2 + 4 * sxy**2) / tot**2  # ((λ₁ − λ₂)/(λ₁ + λ₂))²
    return np.clip(np.where(tot > 0, out, 1.0), 0.0, 1.0)


def mcf(psi: Any) -> np.ndarray:
    """Modal complexity factor ``1 − MPC = 4(S_xxS_yy − S_xy²)/(S_xx + S_yy)²``,
    ``(..., n_modes)``: 0 for a real mode, 1 for a circular one."""
    sxx, syy, sxy = _moments(psi, False)
    return np.clip(4 * (sxx * syy - sxy**2) / (sxx + syy) ** 2, 0.0, 1.0)


def mpd(psi: Any) -> np.ndarray:
    """Mean phase deviation (degrees), ``(..., n_modes)``: 0 for a real mode, 45° for a circular one
    (Reynders et al. 2012: ``Σ_j |ψ_j| arccos(|Reψ_j V₂₂ − Imψ_j V₁₂| /
    (√(V₁₂² + V₂₂²) |ψ_j|)) / Σ_j |ψ_j|``, ``V`` the right singular vectors of
    ``[Reψ, Imψ]``)."""
    a = np.moveaxis(_shapes(psi, "psi").astype(complex), -1, -2)  # (..., m, n)
    X = np.stack([a.real, a.imag], axis=-1)  # (..., m, n, 2)
    _, _, vt = np.linalg.svd(X, full_matrices=False)
    v12, v22 = vt[..., 1, 0], vt[..., 1, 1]  # the second right singular vector: normal to the mean phase
    mod = np.abs(a)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.abs(a.real * v22[..., None] - a.imag * v12[..., None]) / (np.hypot(v12, v22)[..., None] * mod)
    dev = np.arccos(np.clip(np.where(mod > 0, c, 1.0), 0.0, 1.0))
    return np.degrees(np.sum(mod * dev, axis=-1) / np.sum(mod, axis=-1))


def _stack(H: Any, name: str, receptance: bool = False) -> np.ndarray:
    if isinstance(H, FRF):
        if receptance and H.quantity != "receptance":
            H = H.to("receptance")
        return H.data
    try:
        a = np.asarray(H)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} is not an array: {exc}") from None
    if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {a.dtype}")
    if a.ndim != 3 or a.size == 0:
        raise ValueError(f"{name} must be (n_lines, outputs, inputs), got shape {a.shape}")
    a = a.astype(complex, copy=False)
    bad = ~np.isfinite(a)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{name} is not finite at line {k}")
    return a


def cmif(H: Any, *, threads: int | None = None) -> np.ndarray:
    """Complex mode indicator function: the singular values of the FRF matrix
    of every line, ``(n_lines, min(outputs, inputs))``, non-increasing; the
    first peaks at every mode, the next ones at repeated or close modes."""
    return _cmif_stack(_stack(H, "H"), threads=threads)


def mmif(H: Any) -> np.ndarray:
    """Multivariate mode indicator function, ``(n_lines, n_inputs)``
    ascending (module docstring). ``H``: an :class:`~fbsfast.FRF` (converted
    to receptance) or a receptance array; needs ``outputs >= inputs`` with an
    FRF matrix of full column rank on every line."""
    a = _stack(H, "H", receptance=True)
    if a.shape[1] < a.shape[2]:
        raise ValueError(f"MMIF needs at least as many outputs as inputs, got {a.shape[1]} outputs and "
                         f"{a.shape[2]} inputs")
    hr, hi = a.real, a.imag
    A = np.einsum("kpi,kpj->kij", hr, hr)
    B = A + np.einsum("kpi,kpj->kij", hi, hi)
    d, V = np.linalg.eigh(B)
    bad = d[:, 0] <= 1e-13 * d[:, -1]
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"MMIF: the FRF matrix of line {k} does not have full column rank (Re HᵀRe H + "
                         "Im HᵀIm H is singular)")
    W = V / np.sqrt(d)[:, None, :]  # B^{-1/2} = V D^{-1/2} Vᵀ: the pencil made symmetric
    Ms = np.swapaxes(W, 1, 2) @ A @ W
    return np.clip(np.linalg.eigvalsh(0.5 * (Ms + np.swapaxes(Ms, 1, 2))), 0.0, 1.0)


def _pair(measured: Any, synthesised: Any) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(measured, FRF) and isinstance(synthesised, FRF):
        measured.same_lines(synthesised, "synthesised FRF")
        if synthesised.quantity != measured.quantity:
            synthesised = synthesised.to(measured.quantity)
        synthesised = synthesised.sel(measured.outputs, measured.inputs)
    m, s = _stack(measured, "measured"), _stack(synthesised, "synthesised")
    if m.shape != s.shape:
        raise ValueError(f"measured {m.shape} and synthesised {s.shape} FRFs differ in shape")
    return m, s


def frac(measured: Any, synthesised: Any) -> np.ndarray:
    """Frequency response assurance criterion per channel, ``(outputs, inputs)``
    in [0, 1]: 1 for proportional FRFs. Two :class:`~fbsfast.FRF` are matched
    by label (and quantity); arrays must have the same shape."""
    m, s = _pair(measured, synthesised)
    return _frac(m, s, axis=0)


def frf_error(measured: Any, synthesised: Any) -> np.ndarray:
    """Normalised reconstruction error per channel, ``‖H_s − H_m‖₂ / ‖H_m‖₂``
    over the lines, ``(outputs, inputs)``; a ``ValueError`` names a measured
    channel that is zero on every line."""
    m, s = _pair(measured, synthesised)
    ref = np.einsum("kpq,kpq->pq", m.conj(), m).real  # ‖H_m‖₂², one pass (no |H|² temporaries)
    if not np.all((ref >= SAFE_SQUARE_SUMS[0]) & (ref <= SAFE_SQUARE_SUMS[1])):
        # a channel beyond float64's squares (FRFs of 1e±200): both in units of the measured one's power of two
        e = pow2_exponent(m, 0)
        m, s = times_pow2(m, -e), times_pow2(s, -e)
        ref = np.einsum("kpq,kpq->pq", m.conj(), m).real
    if np.any(ref == 0):
        p, q = (int(x) for x in np.argwhere(ref == 0)[0])
        raise ValueError(f"measured channel (output {p}, input {q}) is zero on every line: no relative error")
    d = s - m
    return np.sqrt(np.einsum("kpq,kpq->pq", d.conj(), d).real / ref)
