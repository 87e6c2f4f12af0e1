"""Compensation of truncated modes (§4.3.4, eqs. 4.44–4.55).

A modal synthesis with the kept modes only, ``H_k(ω)`` (eq. 4.45), misses
the contribution of the truncated higher modes, ``H_h(ω) = Φ_h (Λ_h² −
ω²)⁻¹ Φ_hᵀ`` (eq. 4.44) — the main error of hybrid coupling. It is
approximated from the "correct" FRF ``H_c`` known on a few lines (a direct
solve of the FE model, eq. 4.40, or a measurement):

- :func:`static` — ``R₀ = H_c(ω₁) − H_k(ω₁)`` at a near-zero line
  (eqs. 4.48–4.51), constant over frequency;
- :func:`dynamic` — ``R(ω) = A + B ω²`` from two lines ``ω_low``, ``ω_high``
  (eq. 4.53; rule of thumb: ``ω_low`` below the first flexible mode,
  ``ω_high`` at 75 % of the highest frequency of interest);
- :func:`polynomial` — ``R(ω) = Σ_j A_j ω^{2j}`` of order ``n`` from
  ``n + 1`` lines (eq. 4.55) or a least-squares fit over more lines.

Each returns the corrected FRF ``H_k + R`` (a :class:`Compensation` with
the coefficients) and works the same for measured FRFs: ``reference`` is any
FRF with the same labels on the lines it is evaluated at, or an
:class:`~fbsfast.MCKModel` (then solved directly on those lines only).
Residual attachment modes (§2.2.6) are built into the modal basis by
:meth:`fbsfast.MCKModel.modal` (``residual_dofs=``). All lines are
computed at once (numpy), no loop over lines.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data.frf import FRF
from .modal import MCKModel

__all__ = ["Compensation", "static", "dynamic", "polynomial", "rule_of_thumb_lines"]


@dataclass(frozen=True)
class Compensation:
    """The corrected FRF and the residual ``R(ω) = Σ_j A_j ω^{2j}``."""

    frf: FRF
    coefficients: np.ndarray  # (n + 1, outputs, inputs)
    lines_hz: np.ndarray      # where H_c was used

    def residual(self, freq: Any) -> np.ndarray:
        w2 = (2 * np.pi * np.asarray(freq, dtype=float)) ** 2
        powers = w2[:, None] ** np.arange(self.coefficients.shape[0])[None, :]
        return np.einsum("kj,jpq->kpq", powers, self.coefficients)


def _reference(reference: Any, modal: FRF, freq_hz: np.ndarray) -> np.ndarray:
    """``H_c`` at ``freq_hz`` for the labels of ``modal`` (its quantity)."""

    if isinstance(reference, MCKModel):
        return reference.frf(freq_hz, modal.outputs, modal.inputs, quantity=modal.quantity).data
    if not isinstance(reference, FRF):
        raise ValueError(f"reference must be an FRF or an MCKModel, got {type(reference).__name__}")
    if reference.quantity != modal.quantity:
        reference = reference.to(modal.quantity)
    ref = reference.sel(modal.outputs, modal.inputs)
    idx = np.searchsorted(ref.freq, freq_hz)
    ok = (idx < ref.freq.size) & np.isclose(ref.freq[np.minimum(idx, ref.freq.size - 1)], freq_hz, rtol=1e-9, atol=0)
    if not ok.all():
        raise ValueError(f"reference has no line at {freq_hz[~ok][0]:g} Hz "
                         f"(give an FRF on those lines, or an MCKModel)")
    return ref.data[idx]


def _modal_at(modal: FRF, freq_hz: np.ndarray, synth: Any) -> np.ndarray:
    """``H_k`` at ``freq_hz``: from the synthesis model if given, else from
    the lines of ``modal`` (which must contain them)."""
    if synth is not None:
        return synth.frf(freq_hz, modal.outputs, modal.inputs, quantity=modal.quantity).data
    idx = np.searchsorted(modal.freq, freq_hz)
    nearest = modal.freq[np.minimum(idx, modal.freq.size - 1)]
    ok = (idx < modal.freq.size) & np.isclose(nearest, freq_hz, rtol=1e-9, atol=0)
    if not ok.all():
        raise ValueError(f"the modal FRF has no line at {freq_hz[~ok][0]:g} Hz: pass model= to synthesise it there")
    return modal.data[idx]


def _fit(modal: FRF, reference: Any, freq_hz: Sequence[float], order: int, model: Any) -> Compensation:
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if f.ndim != 1 or not np.all(np.isfinite(f)) or np.any(f < 0):
        raise ValueError("compensation lines must be finite, non-negative frequencies in Hz")
    if np.unique(f).size != f.size:
        raise ValueError(f"compensation lines must be distinct, got {f.tolist()}")
    if f.size < order + 1:
        raise ValueError(f"a residual of order {order} needs at least {order + 1} lines, got {f.size}")
    if modal.quantity != "receptance":
        raise ValueError("compensate receptances (convert with .to('receptance') first and back after)")
    R = _reference(reference, modal, f) - _modal_at(modal, f, model)  # (n_ref, p, q)
    V = (2 * np.pi * f)[:, None] ** (2 * np.arange(order + 1))[None, :]  # Vandermonde in ω²
    # scale the columns: ω^{2j} spans many decades
    scale = np.max(np.abs(V), axis=0)
    scale[scale == 0] = 1.0
    p, q = R.shape[1:]
    coef, *_ = np.linalg.lstsq(V / scale, R.reshape(f.size, -1), rcond=None)
    coef = (coef / scale[:, None]).reshape(order + 1, p, q)
    comp = Compensation(modal, coef, f)
    corrected = FRF.from_validated(modal.freq, modal.data + comp.residual(modal.freq), modal.outputs, modal.inputs,
                         modal.quantity)
    return Compensation(corrected, coef, f)


def static(modal: FRF, reference: Any, f_low: float | None = None, *, model: Any = None) -> Compensation:
    """Static compensation (eqs. 4.50–4.51): ``H_k + (H_c(ω₁) − H_k(ω₁))``
    at the near-zero line ``f_low`` (default: the lowest line of ``modal``).
    ``model``: the synthesis model, to evaluate ``H_k`` at ``f_low`` when it
    is not one of ``modal``'s lines."""
    f1 = float(modal.freq[0]) if f_low is None else float(f_low)
    return _fit(modal, reference, [f1], 0, model)


def _snap(modal: FRF, f_hz: np.ndarray) -> np.ndarray:
    """The lines of ``modal`` nearest to ``f_hz``."""
    idx = np.abs(modal.freq[None, :] - np.asarray(f_hz, dtype=float)[:, None]).argmin(axis=1)
    return modal.freq[idx]


def rule_of_thumb_lines(modal: FRF, first_flexible_hz: float | None = None) -> tuple[float, float]:
    """``(f_low, f_high)`` of eq. 4.53, on lines of ``modal``: below the first
    flexible mode (the line nearest half of it, or the lowest line if it is
    not given) and the line nearest 75 % of the highest frequency."""
    f = modal.freq
    low = f[0] if first_flexible_hz is None else min(0.5 * first_flexible_hz, f[-1])
    lo, hi = _snap(modal, np.array([low, 0.75 * f[-1]]))
    return float(lo), float(hi)


def dynamic(modal: FRF, reference: Any, f_low: float | None = None, f_high: float | None = None, *,
            first_flexible_hz: float | None = None, model: Any = None) -> Compensation:
    """Dynamic compensation (eq. 4.53): ``R(ω) = A + B ω²`` through the two
    lines ``f_low`` and ``f_high`` (default: :func:`rule_of_thumb_lines`)."""
    lo, hi = rule_of_thumb_lines(modal, first_flexible_hz)
    return _fit(modal, reference, [lo if f_low is None else f_low, hi if f_high is None else f_high], 1, model)


def polynomial(modal: FRF, reference: Any, order: int, lines_hz: Sequence[float] | None = None, *,
               model: Any = None) -> Compensation:
    """Polynomial compensation (eqs. 4.54–4.55): ``R(ω) = Σ_{j≤n} A_j ω^{2j}``
    from ``n + 1`` lines (solved exactly) or more (least squares). Default
    lines: ``n + 1`` spread from the lowest line to 75 % of the highest."""
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"order must be a non-negative integer, got {order!r}")
    if lines_hz is None:
        lo, hi = rule_of_thumb_lines(modal)
        lines_hz = np.unique(_snap(modal, np.linspace(lo, hi, order + 1)))
    return _fit(modal, reference, lines_hz, int(order), model)
