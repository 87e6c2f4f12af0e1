"""Craig–Bampton reduction of a discrete model (Craig & Bampton 1968; cited in §2.7.1, with the
constraint modes of §2.2.3 and the normal modes of §2.2.1).

The DoFs are split into the boundary ``b`` (the interface DoFs, kept as
physical coordinates) and the interior ``i``. The interior motion is the
static response to the boundary motion (constraint modes
``Ψ = −K_ii⁻¹ K_ib``) plus the lowest fixed-interface modes ``Φ_i``
(``K_ii φ = ω² M_ii φ``, mass-normalised):

``x = T [x_b; η]``,  ``T = [[I, 0], [Ψ, Φ_i]]`` (rows in the model's DoF order),

and the reduced matrices are ``TᵀMT``, ``TᵀKT``, ``TᵀCT``. The reduced
model's FRFs at the boundary converge to the full model's as fixed-interface
modes are added, and are exact at 0 Hz (statically complete); those FRFs
couple in :class:`~fbsfast.Assembly` like any other.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ...data.frf import FRF
from ..modal import MCKModel, check_symmetric, frequency_lines, projected_receptance, quantity_factor
from ._mass import check_mass

__all__ = ["CraigBampton", "craig_bampton"]


class CraigBampton:
    """A Craig–Bampton reduced model: the basis ``T`` (``(n, b + m)``), the
    reduced ``M``, ``K`` (complex with the model's ``eta``), ``C``, the
    boundary labels and the fixed-interface natural frequencies ``freq_hz``."""

    def __init__(self, model: MCKModel, boundary: list[str], T: np.ndarray, freq_hz: np.ndarray):
        self.model = model
        self.boundary = boundary
        self.T = T
        self.freq_hz = freq_hz
        M = np.asarray(model.M @ T) if hasattr(model.M, "toarray") else np.asarray(model.M) @ T
        K = np.asarray(model.K @ T) if hasattr(model.K, "toarray") else np.asarray(model.K) @ T
        sym = lambda a: 0.5 * (a + a.T)  # noqa: E731
        self.M = sym(T.T @ M)
        self.K = sym(T.T @ K)
        self.C = None if model.C is None else sym(T.T @ np.asarray(model.C @ T))
        self.eta = float(model.eta or 0.0)

    @property
    def n_modes(self) -> int:
        """The number of fixed-interface modes kept."""
        return self.freq_hz.size

    @property
    def dofs(self) -> list[str]:
        """Reduced coordinates: the boundary DoFs, then ``cb{r}:S`` for the modal ones."""
        return list(self.boundary) + [f"cb{r}:S" for r in range(self.n_modes)]

    def mck(self) -> MCKModel:
        """The reduced model as an :class:`~fbsfast.MCKModel` over :attr:`dofs`."""
        return MCKModel(self.M, self.K, C=self.C, eta=self.eta or None, dofs=self.dofs)

    def frf(self, freq: Any, outputs: Sequence[str] | None = None, inputs: Sequence[str] | None = None,
            quantity: str = "receptance", threads: int | None = None) -> FRF:
        """FRFs of the reduced model at physical DoFs (default: the boundary),
        interior DoFs recovered through ``T``: ``T_o (K_r − ω²M_r + iωC_r)⁻¹ T_iᵀ``."""
        f = frequency_lines(freq)
        oi, outs = self.model.index(self.boundary if outputs is None else outputs, "output")
        ii, ins = self.model.index(self.boundary if inputs is None else inputs, "input")
        K = self.K * (1 + 1j * self.eta) if self.eta else self.K
        H = projected_receptance(self.M, K, self.C, f, self.T[oi], self.T[ii].T, threads,
                                 "the reduced dynamic stiffness")
        if quantity != "receptance":
            H *= quantity_factor(2 * np.pi * f, quantity)[:, None, None]
        return FRF.from_validated(f, H, outs, ins, quantity)

    def __repr__(self) -> str:
        top = f" up to {self.freq_hz.max():.4g} Hz" if self.n_modes else ""
        return f"CraigBampton({len(self.boundary)} boundary DoFs, {self.n_modes} fixed-interface modes{top})"


def craig_bampton(model: MCKModel, boundary: Sequence[str], n_modes: int | None = None,
                  f_max: float | None = None) -> CraigBampton:
    """Reduce ``model`` on the ``boundary`` DoFs with the ``n_modes``
    lowest fixed-interface modes, or those up to ``f_max`` Hz (default:
    none — a Guyan/static condensation)."""
    import scipy.linalg as sla
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    if not isinstance(model, MCKModel):
        raise ValueError(f"model must be an MCKModel, got {type(model).__name__}")
    boundary = [boundary] if isinstance(boundary, str) else list(boundary)
    b, labels = model.index(boundary, "boundary DoF")
    if len(set(b.tolist())) != b.size:
        raise ValueError("duplicated boundary DoFs")
    n = model.n
    i = np.setdiff1d(np.arange(n), b)
    if i.size == 0:
        raise ValueError("every DoF is a boundary DoF: nothing to reduce")
    if n_modes is not None and (isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer))
                                or not 0 <= n_modes <= i.size):
        raise ValueError(f"n_modes must be an integer between 0 and {i.size} (interior DoFs), got {n_modes!r}")
    if f_max is not None and (not np.isfinite(f_max) or f_max <= 0):
        raise ValueError(f"f_max must be a frequency > 0 Hz, got {f_max!r}")

    check_symmetric(model.M, "M")
    check_symmetric(model.K, "K")
    sparse = sp.issparse(model.K) and n > 400
    Kc = sp.csc_matrix(model.K) if sparse else np.asarray(model.K.toarray() if sp.issparse(model.K) else model.K,
                                                             dtype=float)
    Mc = sp.csc_matrix(model.M) if sparse else np.asarray(model.M.toarray() if sp.issparse(model.M) else model.M,
                                                             dtype=float)
    Kii, Kib = Kc[i][:, i], Kc[i][:, b]
    Mii = Mc[i][:, i]
    if n_modes != 0 and (n_modes is not None or f_max is not None):     # the fixed-interface modes need M_ii > 0
        check_mass(Mii, [model.dofs[j] for j in i], "M on the interior DoFs (M_ii, of the fixed-interface modes)",
                   "; give each interior DoF a mass, or make the massless ones boundary DoFs", index=i)
    # constraint modes Ψ = −K_ii⁻¹ K_ib (K_ii must be non-singular: the boundary holds every rigid motion)
    if sparse:
        lu = spla.splu(sp.csc_matrix(Kii))
        psi = -lu.solve(np.asarray(Kib.toarray()))
        if not np.all(np.isfinite(psi)):
            raise ValueError("K_ii is singular: the boundary DoFs do not hold the interior (a mechanism)")
    else:
        try:
            cho = sla.cho_factor(Kii)
        except np.linalg.LinAlgError:
            raise ValueError("K_ii is singular or not positive definite: the boundary DoFs do not hold the "
                             "interior (a mechanism)") from None
        psi = -sla.cho_solve(cho, Kib)
    # fixed-interface modes
    want = n_modes if n_modes is not None else (None if f_max is not None else 0)
    if want == 0:
        lam, phi = np.zeros(0), np.zeros((i.size, 0))
    elif not sparse:
        lam, phi = sla.eigh(Kii, Mii) if want is None else sla.eigh(Kii, Mii, subset_by_index=[0, want - 1])
    else:
        k = want if want is not None else min(i.size - 2, 40)
        while True:
            lam, phi = spla.eigsh(sp.csc_matrix(Kii), k=k, M=sp.csc_matrix(Mii), sigma=0.0, which="LM")
            order = np.argsort(lam)
            lam, phi = lam[order], phi[:, order]
            if want is not None or np.sqrt(max(lam.max(), 0)) / (2 * np.pi) > f_max or k >= i.size - 2:
                break
            k = min(i.size - 2, 2 * k)
    if f_max is not None:
        keep = np.sqrt(np.maximum(lam, 0)) / (2 * np.pi) <= f_max
        lam, phi = lam[keep], phi[:, keep]
        if n_modes is not None:
            lam, phi = lam[:n_modes], phi[:, :n_modes]
    nb, m = b.size, lam.size
    T = np.zeros((n, nb + m))
    T[b, np.arange(nb)] = 1.0
    T[np.ix_(i, np.arange(nb))] = psi
    T[np.ix_(i, nb + np.arange(m))] = phi
    return CraigBampton(model, list(labels), T, np.sqrt(np.maximum(lam, 0)) / (2 * np.pi))
