"""Reciprocity helpers (§4.3.1.1, eqs. 4.34–4.39): ``fbsfast.reciprocal``.

A linear structure has a symmetric FRF matrix (Maxwell–Betti), which gives
two ways round measurements that cannot be made directly:

- **fixed-interface force transmissibility from free displacement
  transmissibility** (eqs. 4.35–4.37). With the DoFs ``j`` fixed, a force at
  ``i`` produces the reaction ``F_j = −H_jj⁻¹ H_ji F_i``; with ``j`` free and
  driven, ``x_i = H_ij H_jj⁻¹ x_j``. For a reciprocal structure the first
  is minus the transpose of the second — so the blocked (fixed) interface
  forces follow from a free-free test where the interface is excited;
- **vibro-acoustic reciprocity** (eqs. 4.38–4.39): the pressure at a
  microphone per force at a structural DoF equals minus the structural
  velocity there per volume velocity of an acoustic source at the
  microphone, ``p_j / F_i = −v_i / Q_j`` (equivalently ``−a_i / Q̇_j``,
  with the volume acceleration ``Q̇``) — the road-noise validation set of
  Chapter 7 (tyre patch force → cabin microphone) is measured this way, with
  a volume source in the cabin. Two forms:

  - *free* (the free-structure counterpart of eq. 4.39,
    :func:`vibroacoustic_from_volume_source`):
    ``p_j / F_i |_{Q=0} = −v_i / Q_j |_{F=0}``, whichever way the DoF
    points: reversing it reverses both ``F_i`` and ``v_i``;
  - *blocked* (eq. 4.39 as §7.4 uses it, :func:`vibroacoustic_blocked`):
    the force at a **blocked** structural DoF per volume velocity,
    ``F_i / Q_j |_{x_i=0} = −p_j / v_i |_{Q_j=0}`` — the force cells under a
    tyre standing on the ground, with the source in the cabin, give the
    interior pressure per imposed tyre-patch motion;

- **acoustic reciprocity** (eq. 4.38): ``p_i / Q_j = p_j / Q_i``
  (:func:`acoustic_reciprocal`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from ..data import dofs
from ..data.frf import FRF, RATIO
from ..linalg import kernel

__all__ = [
    "displacement_transmissibility",
    "blocked_force_transmissibility",
    "fixed_force_from_free_transmissibility",
    "vibroacoustic_from_volume_source",
    "vibroacoustic_blocked",
    "acoustic_reciprocal",
]


def displacement_transmissibility(H: FRF, responses: Sequence[str], driven: Sequence[str]) -> FRF:
    """``T_x = H[i, j] H[j, j]⁺``: the motion at ``responses`` (i) per unit
    motion imposed at ``driven`` (j), the other DoFs free (eq. 4.36); quantity
    ``"ratio"`` (a motion per motion: ``.to()`` refuses it)."""
    Hij = H.sel(responses, driven)
    Hjj = H.sel(driven, driven)
    q = len(Hjj.inputs)
    T = kernel(Hij.data, Hjj.data, np.eye(q, dtype=complex))
    return FRF.from_validated(H.freq, T, Hij.outputs, Hjj.inputs, RATIO)  # motion per motion


def blocked_force_transmissibility(H: FRF, fixed: Sequence[str], loaded: Sequence[str]) -> FRF:
    """``T_F = −H[j, j]⁺ H[j, i]``: the reaction forces at the ``fixed`` DoFs
    (j) per unit force at ``loaded`` (i) (eq. 4.35); quantity ``"ratio"`` (a
    force per force: ``.to()`` refuses it)."""
    Hjj = H.sel(fixed, fixed)
    Hji = H.sel(fixed, loaded)
    q = len(Hjj.outputs)
    T = -kernel(np.eye(q, dtype=complex), Hjj.data, Hji.data)
    return FRF.from_validated(H.freq, T, Hjj.outputs, Hji.inputs, RATIO)  # force per force


def fixed_force_from_free_transmissibility(T_x: FRF) -> FRF:
    """The fixed-interface force transmissibility from the free displacement
    transmissibility of a reciprocal structure (eq. 4.37): ``T_F = −T_xᵀ``,
    outputs the (fixed) driven DoFs, inputs the (loaded) response DoFs;
    quantity ``"ratio"``."""
    return FRF.from_validated(T_x.freq, -T_x.data.transpose(0, 2, 1), T_x.inputs, T_x.outputs, RATIO)


def _kinds(H: FRF, outputs: str) -> None:
    """Acoustic sources (scalar labels) as inputs, structural DoFs as outputs."""
    for lab in H.inputs:
        if not dofs.parse(lab).is_scalar:
            raise ValueError(f"the inputs must be the acoustic sources (scalar labels NODE:S), got {lab!r}")
    for lab in H.outputs:
        if dofs.parse(lab).is_scalar:
            raise ValueError(f"the outputs must be {outputs}, got the scalar {lab!r}")


def vibroacoustic_from_volume_source(H_motion: FRF, source: str = "volume_velocity",
                                     quantity: str = "receptance", normal: str | None = None) -> FRF:
    """Pressure-per-force FRFs from a reciprocal measurement with an acoustic
    volume source (eqs. 4.38–4.39, free form).

    ``H_motion``: structural motion at DoFs ``i`` (outputs, any quantity)
    per source strength at microphones ``j`` (inputs, scalar labels
    ``NODE:S``), with ``source`` the strength's kind, ``"volume_velocity"``
    ``Q`` [m³/s] or ``"volume_acceleration"`` ``Q̇`` [m³/s²]. Returns
    ``p_j / F_i`` with the microphones as outputs and the structural DoFs as
    inputs, by

    ``p_j / F_i |_{Q=0} = −v_i / Q_j |_{F=0} = −a_i / Q̇_j |_{F=0}``.

    The sign: with the fluid's pressure ``p = κ (V − aᵀx)`` (``V`` the
    source's volume, ``a`` the areas along the DoFs) and the force ``a p`` it
    exerts on the structure, the coupled system ``(Z + κ a aᵀ) x = F + κ a V``
    gives ``p/F = −κ aᵀ G`` and ``x/V = κ G a`` (``G`` symmetric): minus, for
    either orientation of the DoFs (reversing a DoF reverses ``F_i``, ``x_i``
    and ``a_i``). The FRF is a pressure per force whatever the motion quantity
    was; ``quantity`` only names what the package calls it (the pressure
    outputs are scalars, so conversions leave them unchanged).

    ``normal`` is retired: it chose the sign from the DoFs' orientation to
    the fluid, and its default ``"into_fluid"`` gave ``+v/Q``, the opposite
    sign (a factor −1 on every FRF). ``"out_of_fluid"`` warns and gives the
    (same) right answer; ``"into_fluid"`` is refused.
    """
    if normal is not None:
        why = ("vibroacoustic_from_volume_source: normal= is retired — reciprocity gives p/F = −v/Q for "
               "either orientation of the structural DoFs (reversing a DoF reverses both F and v), so the "
               "sign no longer depends on it")
        if normal == "out_of_fluid":
            warnings.warn(why + "; drop the argument (the result is unchanged)", DeprecationWarning, stacklevel=2)
        elif normal == "into_fluid":
            raise ValueError(why + "; normal='into_fluid' gave +v/Q, the wrong sign: drop the argument")
        else:
            raise ValueError(why + f"; got normal={normal!r}: drop the argument")
    if source not in ("volume_velocity", "volume_acceleration"):
        raise ValueError(f"source must be 'volume_velocity' or 'volume_acceleration', got {source!r}")
    _kinds(H_motion, "structural motions")
    # velocity per volume velocity = acceleration per volume acceleration
    target = "mobility" if source == "volume_velocity" else "accelerance"
    per_source = H_motion.to(target).data
    return FRF.from_validated(H_motion.freq, -per_source.transpose(0, 2, 1), H_motion.inputs,
                              H_motion.outputs, quantity)


MOTIONS = {"displacement": -1, "velocity": 0, "acceleration": 1}


def vibroacoustic_blocked(F_per_source: FRF, source: str = "volume_velocity", motion: str = "displacement",
                          force: str = "reaction") -> FRF:
    """The pressure per imposed structural motion from blocked forces
    measured with a volume source (eq. 4.39, blocked form, §7.4).

    ``F_per_source``: forces at blocked structural DoFs ``i`` (outputs) per
    source strength at the acoustic points ``j`` (inputs, scalar labels
    ``NODE:S``); ``source`` ``"volume_velocity"`` ``Q`` or
    ``"volume_acceleration"`` ``Q̇``. With the structure held at ``i``
    (``x_i = 0``) and the fluid free, reciprocity of the coupled system gives

    ``F_i / Q_j |_{x_i=0} = −p_j / v_i |_{Q_j=0}``

    for the **reaction** force the structure exerts on the support (what a
    force cell under it reads; ``force="applied"``: the force applied to the
    structure to hold it, ``F_i / Q_j = +p_j / v_i``). The identity is the
    symmetry of the coupled system's impedance condensed on ``{x_i, V_j}``,
    so it holds whatever the DoF's orientation to the fluid. Returns ``p_j`` per imposed ``motion`` (``"displacement"``
    ``x_i``, ``"velocity"`` or ``"acceleration"``) at ``i``: outputs the
    acoustic points, inputs the structural DoFs — the vibro-acoustic FRFs
    of a motion-driven road model (the tyre-patch displacement → cabin
    pressure of §7.4). The data are pressures per motion (not a motion per
    force): the FRF's ``quantity`` is ``"ratio"``, which ``.to()`` refuses.
    """
    if source not in ("volume_velocity", "volume_acceleration"):
        raise ValueError(f"source must be 'volume_velocity' or 'volume_acceleration', got {source!r}")
    if motion not in MOTIONS:
        raise ValueError(f"motion must be one of {sorted(MOTIONS)}, got {motion!r}")
    if force not in ("reaction", "applied"):
        raise ValueError(f"force must be 'reaction' or 'applied', got {force!r}")
    _kinds(F_per_source, "the blocked structural DoFs")
    w = 2 * np.pi * F_per_source.freq
    F = F_per_source.data
    if source == "volume_acceleration":  # F/Q = iω · F/Q̇
        F = F * (1j * w)[:, None, None]
    sign = -1.0 if force == "reaction" else 1.0
    p_per_v = sign * F  # p_j / v_i = F_applied / Q_j = −F_reaction / Q_j
    k = MOTIONS[motion]  # p/x = iω · p/v ; p/a = p/v / (iω)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = p_per_v * ((1j * w) ** (-k))[:, None, None]
    if not np.all(np.isfinite(p)):
        raise ValueError(f"pressure per {motion} is undefined at 0 Hz (a line at 0 Hz with motion={motion!r})")
    return FRF.from_validated(F_per_source.freq, np.ascontiguousarray(p.transpose(0, 2, 1)), F_per_source.inputs,
                              F_per_source.outputs, RATIO)


def acoustic_reciprocal(P_per_Q: FRF) -> FRF:
    """Acoustic reciprocity (eq. 4.38): ``p_i / Q_j = p_j / Q_i`` — the
    pressures at the sources' points per unit volume velocity at the
    microphones (outputs and inputs swapped, both scalar labels)."""
    for lab in list(P_per_Q.outputs) + list(P_per_Q.inputs):
        if not dofs.parse(lab).is_scalar:
            raise ValueError(f"acoustic reciprocity relates pressures and volume sources (scalar labels NODE:S), "
                             f"got {lab!r}")
    return FRF.from_validated(P_per_Q.freq, np.ascontiguousarray(P_per_Q.data.transpose(0, 2, 1)),
                              P_per_Q.inputs, P_per_Q.outputs, P_per_Q.quantity)
