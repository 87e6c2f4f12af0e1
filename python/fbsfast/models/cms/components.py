"""Components of a modal coupling: normal modes computed with fictitious
masses loading the interface (the vehicle-sensitivity paper, eqs. 2–6, 11, 27).

With masses ``M_F`` added at the interface DoFs while the component's modes
are computed, the modes carry the near-interface deformation that the
neighbours impose in the assembly; they then serve, unchanged, as
generalised coordinates of the coupled system (the fictitious masses are
removed again in the coupled mass matrix, eq. 8). Free-interface modes are
the case ``M_F = 0`` (slow convergence); a large ``M_F`` approaches the
fixed-interface case.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ...data import dofs
from ..damping import Combined, ModalViscous, Structural
from ..modal import MCKModel, ModalModel
from ._mass import check_mass

__all__ = ["Component"]


def _dense(a: Any) -> np.ndarray:
    return a.toarray() if hasattr(a, "toarray") else np.asarray(a)


def fictitious_mass_matrix(value: Any, labels: Sequence[str]) -> np.ndarray:
    """``M_F`` (b × b) at the interface DoFs ``labels``: one mass for all,
    one per DoF, a table by direction (``{"X": 250.0, "RX": 0.0}`` — masses
    on translations, moments of inertia on rotations, as Table 2 of the
    paper gives them) or a full symmetric ``(b, b)`` matrix."""
    b = len(labels)
    arr = None if isinstance(value, dict) else np.asarray(value)
    if arr is not None and arr.ndim == 2:
        if arr.shape != (b, b):
            raise ValueError(f"fictitious_mass has shape {arr.shape}, expected ({b}, {b}) for {b} interface DoFs")
        MF = np.asarray(arr, dtype=float)
        if not np.allclose(MF, MF.T, rtol=1e-12, atol=0):
            raise ValueError("fictitious_mass must be a symmetric matrix")
    else:
        v = dofs.per_dof(value, labels, "fictitious_mass")
        if np.any(v.imag != 0):
            raise ValueError("fictitious_mass must be real")
        MF = np.diag(v.real)
    if not np.all(np.isfinite(MF)):
        raise ValueError("fictitious_mass must be finite")
    if b and np.linalg.eigvalsh(MF).min() < -1e-12 * max(np.abs(MF).max(), 1.0):
        raise ValueError("fictitious_mass must be positive semi-definite (masses >= 0)")
    return MF


class Component:
    """One component of a modal coupling: an :class:`~fbsfast.MCKModel`,
    its interface DoFs, the fictitious masses there, and the normal modes
    computed with them (mass-normalised: ``φᵀ(M + M_F)φ = I``,
    ``φᵀKφ = Ω``).

    Parameters
    ----------
    name : the component's name; its DoFs are addressed ``"name/NODE:DIR"``.
    model : the component's M, K (and C, ``eta``) — dense or sparse.
    interface : labels of the interface DoFs (where links attach).
    fictitious_mass : ``M_F`` — see :func:`fictitious_mass_matrix`
        (default 0: free-interface modes).
    n_modes, f_max : keep the ``n_modes`` lowest modes, or all up to
        ``f_max`` Hz (with the fictitious masses on); default all.
    damping : modal viscous ratios ``ζ_r`` (eq. 11, ``B = 2ζΩ^{1/2}``: a
        scalar or one per kept mode). Default: ``B = φᵀCφ`` (eq. 4, the full
        modal damping matrix of the model's ``C``) and ``K_E = ηΩ`` for the
        model's structural ``eta`` (eq. 2–3).
    """

    def __init__(self, name: str, model: MCKModel, interface: Sequence[str], fictitious_mass: Any = 0.0, *,
                 n_modes: int | None = None, f_max: float | None = None, damping: Any = None):
        if not isinstance(name, str) or not name or "/" in name:
            raise ValueError(f"component name {name!r} must be a non-empty string without '/'")
        if not isinstance(model, MCKModel):
            raise ValueError(f"component {name!r}: model must be an MCKModel, got {type(model).__name__}")
        self.name = name
        self.model = model
        interface = [interface] if isinstance(interface, str) else list(interface)
        self.interface_index, labels = model.index(interface, f"interface DoF of {name!r}")
        self.interface = list(labels)
        if len(set(self.interface)) != len(self.interface):
            raise ValueError(f"component {name!r}: duplicated interface DoFs")
        self.fictitious_mass = fictitious_mass_matrix(fictitious_mass, self.interface)
        self.modes = self._modes(n_modes, f_max)
        self.phi = self.modes.shapes
        self.omega = 2 * np.pi * self.modes.freq_hz
        self.phi_i = self.phi[self.interface_index]
        r = self.omega.size
        if damping is not None:
            z = np.asarray(damping, dtype=float)
            z = np.full(r, float(z)) if z.ndim == 0 else z
            if z.shape != (r,) or not np.all(np.isfinite(z)) or np.any(z < 0):
                raise ValueError(f"component {name!r}: damping must be a ratio >= 0 or one per kept mode ({r})")
            self.zeta: np.ndarray | None = z
            self.B = np.diag(2 * z * self.omega)  # eq. 11 with M_A = I
        else:
            self.zeta = None
            C = model.C
            self.B = np.zeros((r, r)) if C is None else self.phi.T @ np.asarray(C @ self.phi)  # eq. 4
        self.eta = float(model.eta or 0.0)
        self.KE = np.diag(self.eta * self.omega**2)  # eq. 2–3: φᵀ(ηK)φ = ηΩ

    # ------------------------------------------------------------ modes
    def _modes(self, n_modes: int | None, f_max: float | None) -> ModalModel:
        import scipy.sparse as sp

        m = self.model
        E = np.zeros((m.n, len(self.interface)))
        E[self.interface_index, np.arange(len(self.interface))] = 1.0
        MF = E @ self.fictitious_mass @ E.T
        Mtot = (sp.csc_matrix(m.M) + sp.csc_matrix(MF)) if sp.issparse(m.M) else np.asarray(m.M, float) + MF
        check_mass(Mtot, m.dofs, self._what_mass(bool(np.any(MF))),
                   "; give each a mass, a fictitious mass if it is an interface DoF, or condense it out first")
        loaded = MCKModel(Mtot, m.K, dofs=m.dofs)
        if f_max is not None and (not np.isfinite(f_max) or f_max <= 0):
            raise ValueError(f"component {self.name!r}: f_max must be a frequency > 0 Hz, got {f_max!r}")
        if f_max is None:
            return self._modal(loaded, n_modes, bool(np.any(MF)))
        k = min(m.n, n_modes or max(20, min(m.n, 60)))
        while True:
            mm = self._modal(loaded, k, bool(np.any(MF)))
            if mm.freq_hz.max() > f_max or k == m.n or (n_modes is not None and k >= n_modes):
                break
            k = min(m.n, 2 * k)
        keep = np.flatnonzero(mm.freq_hz <= f_max)
        if n_modes is not None:
            keep = keep[:n_modes]
        if keep.size == 0:
            raise ValueError(f"component {self.name!r}: no mode below f_max = {f_max:g} Hz")
        return mm.truncate(n_modes=keep.size)

    def _what_mass(self, loaded: bool) -> str:
        return f"component {self.name!r}: the mass matrix M" + (" + M_F (the fictitious masses on)" if loaded else "")

    def _modal(self, loaded: MCKModel, k: int | None, with_mf: bool) -> ModalModel:
        try:
            return loaded.modal(k, damping=0.0)
        except np.linalg.LinAlgError as e:       # a sparse M not positive definite (check_mass read its diagonal)
            raise ValueError(f"{self._what_mass(with_mf)} is not positive definite ({e})") from None

    @property
    def n_modes(self) -> int:
        return self.omega.size

    @property
    def freq_hz(self) -> np.ndarray:
        """Natural frequencies (Hz) with the fictitious masses on."""
        return self.omega / (2 * np.pi)

    def generalised_mass(self) -> np.ndarray:
        """``I − φ_Iᵀ M_F φ_I``: the component's own mass in its modal
        coordinates, the fictitious masses removed (eq. 8's diagonal block,
        without the links)."""
        return np.eye(self.n_modes) - self.phi_i.T @ self.fictitious_mass @ self.phi_i

    def free_modes(self) -> ModalModel:
        """The component's free-interface modes recovered from the
        fictitious-mass modes (eq. 27): ``(I − φ_IᵀM_Fφ_I) ξ̈ + Ω ξ = 0`` —
        the paper's "cleaning" check; frequencies converge to the
        unloaded component's from above as modes are added."""
        import scipy.linalg as sla

        try:
            lam, v = sla.eigh(np.diag(self.omega**2), self.generalised_mass())
            lam = np.where(np.abs(lam) < 1e-9 * max(np.abs(lam).max(), 1.0), 0.0, lam)
            definite = not np.any(lam < 0)
        except np.linalg.LinAlgError:       # the Cholesky of the mass failed: a DoF whose only mass is M_F
            definite = False
        if not definite:
            raise ValueError(f"component {self.name!r}: I − φ_IᵀM_Fφ_I (M in the modal coordinates) is not positive "
                             f"definite: a DoF without a mass of its own has no free-interface modes")
        return ModalModel(np.sqrt(lam) / (2 * np.pi), self.phi @ v, self.model.dofs, damping=0.0)

    def modal_model(self) -> ModalModel:
        """The kept modes (with the fictitious masses on) as a ModalModel
        with this component's damping (diagonal part of ``B``)."""
        w = self.omega
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(w > 0, np.diag(self.B) / (2 * np.where(w > 0, w, 1.0)), 0.0)
        damping = ModalViscous(z) if not self.eta else Combined(ModalViscous(z), Structural(self.eta))
        return ModalModel(self.freq_hz, self.phi, self.model.dofs, damping)

    def __repr__(self) -> str:
        return (f"Component({self.name!r}, {self.model.n} DoFs, {self.n_modes} modes up to "
                f"{self.freq_hz.max():.4g} Hz, {len(self.interface)} interface DoFs)")
