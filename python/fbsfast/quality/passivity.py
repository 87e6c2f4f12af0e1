"""Passivity of driving-point FRFs and of an FRF (mobility) matrix per line.

A passive structure absorbs the power it is fed. With forces ``f`` and the
velocities ``v = Y f`` they cause (``Y`` the mobility on a set of
collocated DoFs, ``e^{iωt}`` convention) the mean power put in is
``P = ½ Re(vᴴ f) = ½ fᴴ Y_h f`` with the Hermitian part ``Y_h = (Y + Yᴴ)/2``;
``P ≥ 0`` for every ``f`` is ``Y_h ⪰ 0`` on every line, the positive-real
condition of a passive one-port / n-port (Anderson & Vongpanitlerd,
*Network Analysis and Synthesis*, 1973, §2.7; for FRFs e.g. Ewins, *Modal
Testing*, 2000, §4.3: the real part of a driving-point mobility is never
negative). For an ``M, C, K`` model ``Y = iω Z⁻¹``, ``Z = K − ω²M + iωC``
(eq. 4.40), and ``Y_h = ω² Z⁻¹ C Z⁻ᴴ ⪰ 0`` (hysteretic damping ``iηK``
adds ``ω Z⁻¹ ηK Z⁻ᴴ``). A receptance is turned into the mobility by one
factor ``iω``, an accelerance by ``1/(iω)`` (:meth:`fbsfast.FRF.to`).

A reversed driving-point sensor, a channel delayed against its force (an
anti-aliasing filter not compensated), a mass-loaded or mislabelled channel
break it: :func:`passivity` reports per line the smallest eigenvalue of
``Y_h`` (absolute and relative to ``‖Y‖``), the lines where it is negative
beyond rounding, the DoF that dominates the offending eigenvector, and per
driving point ``Re Y_ii`` with the lines where it is negative.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data.frf import FRF, RATIO
from ..plots import passivity_figure

__all__ = ["passivity", "PassivityReport", "PASSIVITY_RTOL"]

#: negative eigenvalues of ``Y_h`` smaller than this share of ``‖Y‖`` are rounding, not a fault
PASSIVITY_RTOL = 1e-8


@dataclass
class PassivityReport:
    """Per line and DoF: is the mobility's Hermitian part positive semi-definite?

    ``min_eigenvalue`` ``(n_lines,)`` of ``Y_h`` [m/s/N]; ``relative``
    ``(n_lines,)`` that over ``‖Y‖₂`` of the line; ``passive`` ``(n_lines,)``
    ``relative >= -rtol``; ``worst_dof`` ``(n_lines,)`` the DoF with the
    largest share of the most negative eigenvector (where not passive; ``""``
    elsewhere); ``driving_point`` ``(n_lines, n_dofs)`` ``Re Y_ii``;
    ``dof_passive`` ``(n_lines, n_dofs)`` ``Re Y_ii >= -rtol ‖Y‖``;
    ``verdict`` per DoF, ``"passive"`` or ``"non-passive"``: a DoF is
    non-passive when its driving point is negative on some line or it leads
    the offending eigenvector of some line.
    """

    freq: np.ndarray
    dofs: tuple[str, ...]
    min_eigenvalue: np.ndarray
    relative: np.ndarray
    passive: np.ndarray
    worst_dof: np.ndarray
    driving_point: np.ndarray
    dof_passive: np.ndarray
    rtol: float

    @property
    def offending_lines(self) -> np.ndarray:
        """Indices of the lines where ``Y_h`` has a negative eigenvalue beyond rounding."""
        return np.flatnonzero(~self.passive)

    @property
    def verdict(self) -> dict[str, str]:
        led = set(self.worst_dof[~self.passive].tolist())
        bad = ~self.dof_passive.all(axis=0)
        return {d: "non-passive" if (bad[j] or d in led) else "passive" for j, d in enumerate(self.dofs)}

    @property
    def ok(self) -> bool:
        return bool(self.passive.all() and self.dof_passive.all())

    def summary(self) -> str:
        n = self.offending_lines.size
        if n == 0 and self.dof_passive.all():
            return f"passive on all {self.freq.size} lines ({len(self.dofs)} DoFs)"
        k = int(np.argmin(self.relative))
        bad = [d for d, v in self.verdict.items() if v != "passive"]
        return (f"not passive on {n} of {self.freq.size} lines (worst {self.freq[k]:g} Hz: λ_min/‖Y‖ = "
                f"{self.relative[k]:.3e}, led by {self.worst_dof[k] or bad[0]!r}); non-passive DoFs {bad}")

    def plot(self, **kwargs: Any) -> Any:
        """λ_min per line and the driving points' real parts (:func:`fbsfast.plots.passivity_figure`)."""
        return passivity_figure(self, **kwargs)


def passivity(frf: FRF, dofs: Sequence[str] | None = None, *, rtol: float = PASSIVITY_RTOL) -> PassivityReport:
    """Passivity of the FRF matrix on collocated ``dofs`` (module docstring).

    Parameters
    ----------
    frf : FRF
        Receptance, mobility or accelerance; converted to mobility.
    dofs : sequence of str, optional
        DoFs that are both outputs and inputs (default: every such DoF, in the
        order of the inputs); one DoF checks one driving point.
    rtol : float
        A negative eigenvalue (or driving point) counts when below ``-rtol ‖Y‖₂``.

    Raises
    ------
    ValueError
        Not an FRF, a ``"ratio"`` quantity, no collocated DoF, a DoF that is
        not both an output and an input, an accelerance with a 0 Hz line, a
        NaN or infinite entry (named with its line).
    """
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__}")
    if frf.quantity == RATIO:
        raise ValueError("frf is a ratio (a transmissibility): passivity needs motion per force")
    if not (isinstance(rtol, (int, float, np.floating)) and np.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol must be a finite number >= 0, got {rtol!r}")
    outs = set(frf.outputs)
    if dofs is None:
        d = [x for x in frf.inputs if x in outs]
        if not d:
            raise ValueError(f"frf has no DoF that is both an output and an input (outputs {list(frf.outputs)[:4]}, "
                             f"inputs {list(frf.inputs)[:4]}): passivity needs driving points")
    else:
        d = [str(x) for x in dofs]
        if not d:
            raise ValueError("dofs is empty: name at least one DoF that is both an output and an input")
        for x in d:
            if x not in outs or x not in set(frf.inputs):
                raise ValueError(f"DoF {x!r} is not both an output and an input of frf: no driving point")
    frf.require_finite(d, d)
    if frf.quantity == "accelerance" and frf.freq[0] == 0:
        raise ValueError("an accelerance has no mobility at 0 Hz (division by iω): drop the 0 Hz line")
    Y = frf.sel(d, d).to("mobility").data
    Yh = 0.5 * (Y + Y.conj().transpose(0, 2, 1))
    lam, vec = np.linalg.eigh(Yh)                        # batched over the lines
    norm = np.linalg.norm(Y, ord=2, axis=(1, 2))
    scale = np.where(norm > 0, norm, 1.0)
    rel = lam[:, 0] / scale
    passive = rel >= -rtol
    lead = np.argmax(np.abs(vec[:, :, 0]), axis=1)
    worst = np.where(passive, "", np.asarray(d, dtype=object)[lead]).astype(str)
    dp = np.einsum("kii->ki", Y).real
    return PassivityReport(frf.freq, tuple(d), lam[:, 0], rel, passive, worst, dp, dp >= -rtol * scale[:, None],
                           float(rtol))
