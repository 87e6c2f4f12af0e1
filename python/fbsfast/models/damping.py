"""Damping models for modal FRF synthesis (eqs. 4.41–4.43).

A damping model turns the natural frequencies ``ω_r`` of real modes and the
lines ``ω`` into the modal receptances ``d_r(ω)`` that the synthesis kernel
sums (:mod:`fbsfast.models.modal`):

- :class:`ModalViscous` — ``1 / (ω_r² − ω² + 2iζ_r ω_r ω)`` (eq. 4.41): one
  ratio, one per mode, a function of the mode's frequency, or a
  frequency-dependent ``ζ_r(ω)`` per line. ``ζ_r ≥ 1`` is allowed: the same
  expression is the exact receptance of a critically damped or overdamped
  mode (two real poles), which is how unwanted modes — tyre modes in the
  road-noise models — are damped out rather than deleted;
- :class:`Rayleigh` — proportional viscous damping ``C = αM + βK``, i.e.
  ``ζ_r = α/(2ω_r) + βω_r/2``;
- :class:`Structural` — hysteretic damping ``K(1 + iη)``:
  ``1 / (ω_r²(1 + iη_r) − ω²)``.

General (non-proportional) viscous damping has no real modes: it is
handled by complex modes (:meth:`fbsfast.MCKModel.complex_modes`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def _per_mode(value: Any, omega_r: np.ndarray, n_lines: int, name: str) -> np.ndarray:
    """``value`` as ``(r,)`` or ``(n_lines, r)`` (frequency-dependent)."""
    r = omega_r.size
    if callable(value):
        v = np.asarray(value(omega_r / (2 * np.pi)), dtype=float)
        if v.shape == ():
            v = np.full(r, float(v))
        if v.shape != (r,):
            raise ValueError(f"{name}(f_r) must return one value per mode ({r}), got shape {v.shape}")
    else:
        v = np.asarray(value, dtype=float)
        if v.ndim == 0:
            v = np.full(r, float(v))
        elif v.shape not in ((r,), (n_lines, r)):
            raise ValueError(f"{name} has shape {v.shape}, expected a scalar, ({r},) per mode or "
                             f"({n_lines}, {r}) per line and mode")
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{name} must be finite and >= 0")
    return v


def _select_per_mode(value: Any, keep: np.ndarray, n_modes: int) -> Any:
    """The modes ``keep`` of a per-mode value (scalars and callables of the
    modal frequency apply to any set of modes and are kept as they are)."""
    if callable(value):
        return value
    v = np.asarray(value)
    if v.ndim == 0:
        return value
    if v.shape[-1] != n_modes:
        raise ValueError(f"the damping has {v.shape[-1]} values per line but the model has {n_modes} modes")
    return v[..., keep]


class Damping:
    """Base class: ``modal_receptance(omega_r, omega) -> (n_lines, r)``."""

    def modal_receptance(self, omega_r: np.ndarray, omega: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def select(self, keep: np.ndarray, n_modes: int) -> Damping:
        """The damping of the modes ``keep`` (indices into the ``n_modes``
        modes): what :meth:`fbsfast.ModalModel.truncate` uses. A model
        without per-mode values (Rayleigh, a scalar ratio) is returned as it is."""
        return self


@dataclass(frozen=True)
class ModalViscous(Damping):
    """Modal viscous damping ratios ``ζ_r`` (eq. 4.41).

    ``zeta``: a scalar (2.5 % is ``0.025``), one per mode, a callable of the
    modal frequency in Hz returning one per mode, or an ``(n_lines, r)``
    array for a frequency-dependent ``ζ_r(ω)``.
    """

    zeta: Any = 0.025

    def ratios(self, omega_r: np.ndarray, n_lines: int) -> np.ndarray:
        return _per_mode(self.zeta, omega_r, n_lines, "zeta")

    def select(self, keep, n_modes):
        return ModalViscous(_select_per_mode(self.zeta, np.asarray(keep), n_modes))

    def modal_receptance(self, omega_r, omega):
        z = self.ratios(omega_r, omega.size)
        w = omega[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):  # an undamped resonance: caught by the caller
            return 1.0 / (omega_r**2 - w**2 + 2j * z * omega_r * w)


@dataclass(frozen=True)
class Rayleigh(Damping):
    """Proportional viscous damping ``C = αM + βK``: ``ζ_r = α/(2ω_r) + βω_r/2``."""

    alpha: float = 0.0
    beta: float = 0.0

    def modal_receptance(self, omega_r, omega):
        if not (np.isfinite(self.alpha) and np.isfinite(self.beta)) or self.alpha < 0 or self.beta < 0:
            raise ValueError("Rayleigh alpha and beta must be finite and >= 0")
        # φᵀCφ = α + βω_r² = 2ζ_r ω_r, exact also for rigid-body modes (ω_r = 0)
        w = omega[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 / (omega_r**2 - w**2 + 1j * w * (self.alpha + self.beta * omega_r**2))


@dataclass(frozen=True)
class Structural(Damping):
    """Hysteretic (structural) damping, loss factor ``η``: ``K(1 + iη)``,
    ``d_r = 1 / (ω_r²(1 + iη_r) − ω²)``. ``eta`` takes the forms of
    :class:`ModalViscous`'s ``zeta``."""

    eta: Any = 0.05

    def modal_receptance(self, omega_r, omega):
        e = _per_mode(self.eta, omega_r, omega.size, "eta")
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 / (omega_r**2 * (1 + 1j * e) - omega[:, None] ** 2)

    def select(self, keep, n_modes):
        return Structural(_select_per_mode(self.eta, np.asarray(keep), n_modes))


class Combined(Damping):
    """Modal viscous ratios and a structural loss factor together:
    ``d_r = 1 / (ω_r²(1 + iη_r) − ω² + 2iζ_r ω_r ω)`` (what
    :meth:`fbsfast.MCKModel.modal` gives a model with both ``C`` and ``eta``)."""

    def __init__(self, viscous: ModalViscous, structural: Structural):
        self.viscous, self.structural = viscous, structural

    def modal_receptance(self, omega_r, omega):
        z = self.viscous.ratios(omega_r, omega.size)
        eta = _per_mode(self.structural.eta, omega_r, omega.size, "eta")
        w = omega[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 / (omega_r**2 * (1 + 1j * eta) - w**2 + 2j * z * omega_r * w)

    def select(self, keep, n_modes):
        return Combined(self.viscous.select(keep, n_modes), self.structural.select(keep, n_modes))

    def __repr__(self) -> str:
        return f"Combined({self.viscous}, {self.structural})"


def as_damping(damping: Any) -> Damping:
    """A :class:`Damping` from a model, a number (modal ``ζ``), or None (undamped)."""
    if damping is None:
        return ModalViscous(0.0)
    if isinstance(damping, Damping):
        return damping
    if isinstance(damping, (int, float, np.ndarray, list, tuple)) or callable(damping):
        return ModalViscous(damping)
    raise ValueError(f"damping must be a Damping model or a modal damping ratio, got {damping!r}")

