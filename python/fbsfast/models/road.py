"""Random road excitation: ISO 8608 profiles, the front/rear time delay,
response PSD and RMS and their sensitivities (eqs. 22–26 of the
vehicle-sensitivity paper, "Sensitivity of Vehicle System Vibrations to
Subsystem Structural Variations").

A vehicle at speed ``v`` on a road of class A–H sees at each wheel the
profile's displacement PSD ``G_d(n) = G_d(n₀)(n/n₀)^{−w}`` (ISO 8608,
``n₀ = 0.1`` cycles/m, waviness ``w = 2``) as the temporal one-sided PSD
``G(f) = G_d(f/v)/v`` per Hz; velocity and acceleration multiply it by
``(2πf)²`` and ``(2πf)⁴``. The rear wheels see the front ones' input
delayed by ``τ = wheelbase / v``: with ``F_front = 1``, ``F_rear =
e^{−iωτ}`` (eq. 22) the response to one track (left or right) is
``H_track = H_front + e^{−iωτ} H_rear``. With the tracks' input CSD
``S_in`` (left/right, ``(n_lines, s, s)``):

- ``S_out = H S_in Hᴴ`` (eq. 23), ``σ = √(∫ S_out df)`` (eq. 24, the
  paper's ``(1/2π)∫ S dω``);
- ``∂S_out/∂p = 2 Re(∂H S_in Hᴴ)`` (eq. 25, for each output's auto-PSD),
  ``∂σ/∂p = (1/2σ) ∫ ∂S_out df`` (eq. 26).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data.bands import band_integral, band_rms

__all__ = ["ISO8608", "iso8608", "track_inputs", "track_frf", "RoadResponse", "road_response", "contact_mass",
           "INPUT_MASS_RTOL"]

#: ISO 8608 classes: geometric mean ``G_d(n₀)`` [m³] at ``n₀ = 0.1`` cycles/m
ISO8608 = {c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")}
N0 = 0.1


def iso8608(freq: Any, road_class: str | float = "C", speed: float = 20.0, *, quantity: str = "acceleration",
            waviness: float = 2.0) -> np.ndarray:
    """One-sided PSD per Hz of the road profile seen by one wheel at
    ``speed`` [m/s]: ``quantity`` ``"displacement"`` [m²/Hz],
    ``"velocity"`` [(m/s)²/Hz] or ``"acceleration"`` [(m/s²)²/Hz].
    ``road_class``: ``"A"`` … ``"H"`` or ``G_d(n₀)`` in m³."""
    f = np.asarray(freq, dtype=float)
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or f.min() <= 0:
        raise ValueError("freq must be a non-empty 1-D array of finite frequencies > 0 Hz (the PSD is "
                         "infinite at 0 Hz)")
    if isinstance(road_class, str):
        key = road_class.strip().upper()
        if key not in ISO8608:
            raise ValueError(f"road_class must be one of {', '.join(ISO8608)} or G_d(n0) in m^3, got {road_class!r}")
        gd0 = ISO8608[key]
    else:
        gd0 = float(road_class)
        if not np.isfinite(gd0) or gd0 <= 0:
            raise ValueError(f"road_class as G_d(n0) must be > 0 m^3, got {road_class!r}")
    if not np.isfinite(speed) or speed <= 0:
        raise ValueError(f"speed must be > 0 m/s, got {speed!r}")
    if not np.isfinite(waviness) or waviness <= 0:
        raise ValueError(f"waviness must be > 0, got {waviness!r}")
    k = {"displacement": 0, "velocity": 1, "acceleration": 2}.get(quantity)
    if k is None:
        raise ValueError(f"quantity must be 'displacement', 'velocity' or 'acceleration', got {quantity!r}")
    G = gd0 * (f / (speed * N0)) ** (-waviness) / speed
    return G * (2 * np.pi * f) ** (2 * k)


def track_inputs(psd: Any, n_tracks: int = 2, coherence: Any = 0.0) -> np.ndarray:
    """The tracks' input CSD ``(n_lines, s, s)``: each track's PSD ``psd``
    ``(n_lines,)`` on the diagonal, ``γ √(S_i S_j)`` between tracks (``γ``:
    a real coherence in [0, 1], scalar or per line; 0 — independent left and
    right tracks, 1 — the same profile)."""
    S = np.asarray(psd, dtype=float)
    if S.ndim != 1 or np.any(S < 0) or not np.all(np.isfinite(S)):
        raise ValueError("psd must be a 1-D array of finite values >= 0 (one per line)")
    g = np.broadcast_to(np.asarray(coherence, dtype=float), S.shape)
    if np.any((g < 0) | (g > 1)) or not np.all(np.isfinite(g)):
        raise ValueError("coherence must be between 0 and 1")
    if not isinstance(n_tracks, (int, np.integer)) or n_tracks < 1:
        raise ValueError(f"n_tracks must be an integer >= 1, got {n_tracks!r}")
    out = (g * S)[:, None, None] * np.ones((n_tracks, n_tracks))
    idx = np.arange(n_tracks)
    out[:, idx, idx] = S[:, None]
    return out.astype(complex)


def track_frf(H: np.ndarray, freq: np.ndarray, front: Sequence[int], rear: Sequence[int] | None,
              delay: float) -> np.ndarray:
    """``H_front + e^{−iωτ} H_rear`` per track (eq. 22): ``H`` ``(n_lines, p,
    q)``, ``front``/``rear`` column indices, one per track (``rear=None``: no
    rear axle); returns ``(n_lines, p, s)``."""
    Hf = H[:, :, list(front)]
    if rear is None:
        return Hf
    w = 2 * np.pi * np.asarray(freq, dtype=float)
    return Hf + np.exp(-1j * w * delay)[:, None, None] * H[:, :, list(rear)]


def _auto_psd(Ht: np.ndarray, S: np.ndarray) -> np.ndarray:
    """The diagonal of ``H S Hᴴ`` (eq. 23): each output's auto-PSD, ``(n_lines, p)``."""
    return np.einsum("kpi,kij,kpj->kp", Ht, S, Ht.conj()).real


@dataclass(frozen=True)
class RoadResponse:
    """Response PSD ``(n_lines, p)`` and RMS ``(p,)`` at the outputs, and
    their derivatives per parameter (eqs. 23–26)."""

    freq: np.ndarray
    outputs: tuple[str, ...]
    psd: np.ndarray
    rms: np.ndarray
    dpsd: dict[str, np.ndarray]
    drms: dict[str, np.ndarray]
    values: dict[str, float]

    def ranking(self, output: str | int = 0, normalised: bool = True) -> list[tuple[str, float]]:
        """Parameters ranked by their effect on the RMS at ``output``:
        ``|p ∂σ/∂p| / σ`` (the relative change of σ per relative change of
        ``p``; ``normalised=False``: ``|∂σ/∂p|``)."""
        j = self.outputs.index(output) if isinstance(output, str) else int(output)
        s = self.rms[j]
        rows = []
        for name, d in self.drms.items():
            v = abs(d[j] * self.values[name] / s) if normalised else abs(d[j])
            rows.append((name, float(v)))
        return sorted(rows, key=lambda t: -t[1])


#: how closely a given ``input_mass`` must equal the model's mass on a contact DoF (relative)
INPUT_MASS_RTOL = 1e-9


def contact_mass(system: Any, contacts: Sequence[str], input_mass: float | None = None) -> float:
    """The large mass that imposes the road motion at the ``contacts``
    (``"component/NODE:DIR"``): read from the model where ``system`` has
    components with matrices (a :class:`~fbsfast.models.cms.ModalCoupling`),
    the same on every contact; ``input_mass`` given: checked against it
    (within :data:`INPUT_MASS_RTOL`), or the mass to use where the model
    does not expose its masses. ``ValueError`` naming the DoF otherwise."""

    if input_mass is not None:
        try:
            given = float(input_mass)
        except (TypeError, ValueError):
            raise ValueError(f"input_mass must be a mass > 0 kg, got {input_mass!r}") from None
        if not (np.isfinite(given) and given > 0):
            raise ValueError(f"input_mass must be a mass > 0 kg, got {input_mass!r}")
    components = getattr(system, "components", None)
    if not isinstance(components, Mapping):
        if input_mass is None:
            raise ValueError(f"input_mass: {type(system).__name__} does not expose the masses of its contact DoFs; "
                             f"pass input_mass= (the large mass on {contacts[0]!r} in the model)")
        return given
    masses = {}
    for lab in contacts:
        owner, _, node = lab.partition("/")
        comp = components.get(owner)
        if comp is None or not node:
            raise ValueError(f"tracks: contact DoF {lab!r} names no component (components: {', '.join(components)})")
        i = int(comp.model.index([node], f"contact DoF of {owner!r}")[0][0])
        M = comp.model.M
        masses[lab] = float(np.real(M[i, i]))
    first = contacts[0]
    ref = given if input_mass is not None else masses[first]
    for lab, m in masses.items():
        if not abs(m - ref) <= INPUT_MASS_RTOL * abs(ref):
            what = (f"input_mass={given:g} kg" if input_mass is not None else f"the mass on {first!r}, {ref:g} kg,")
            raise ValueError(f"{what} is not the mass on the contact DoF {lab!r} in the model ({m:g} kg): the "
                             f"road's acceleration is imposed by that mass, so the results would be rescaled by "
                             f"{ref / m:.3g}" + ("; drop input_mass= to read it from the model"
                                                 if input_mass is not None else ""))
    return ref


def road_response(system: Any, freq: Any, outputs: Sequence[str], tracks: Mapping[str, tuple[str, str | None]],
                  road_psd: Any, *, delay: float = 0.0, input_mass: float | None = None,
                  parameters: Sequence[str] = (),
                  quantity: str = "accelerance", band: tuple[float, float] | None = None,
                  threads: int | None = None) -> RoadResponse:
    """PSD and RMS of ``outputs`` on a random road, and their sensitivities.

    ``system``: a :class:`fbsfast.models.cms.ModalCoupling` (or anything with its
    ``sensitivity(freq, outputs, inputs, parameters, quantity)``);
    ``tracks``: ``{"left": (front_dof, rear_dof), …}`` — the wheels'
    contact DoFs, where a large mass imposes the road motion (the force
    ``input_mass · a`` gives the acceleration ``a``: eq. 22 with the paper's
    ``10⁶`` t masses). ``input_mass`` is read from the model (the mass on
    each contact DoF of a :class:`~fbsfast.models.cms.ModalCoupling`'s
    components; they must be equal); given, it must equal the model's, or a
    ``ValueError`` names the DoF — a different value would rescale every
    result silently. A ``system`` that does not expose its masses needs
    ``input_mass``. ``road_psd``: the tracks' input CSD
    ``(n_lines, s, s)`` (:func:`track_inputs`) or one PSD ``(n_lines,)``
    for independent tracks; ``quantity`` of the response per unit input
    acceleration (``"accelerance"``: the output acceleration). ``band``:
    the RMS band (default all lines)."""

    f = np.asarray(freq, dtype=float)
    names = list(tracks)
    if not names:
        raise ValueError("tracks must name at least one track: {'left': (front, rear)}")
    front = [tracks[t][0] for t in names]
    rears = [tracks[t][1] for t in names]
    has_rear = [r is not None for r in rears]
    if any(has_rear) and not all(has_rear):
        raise ValueError("either every track has a rear wheel or none")
    inputs = front + ([r for r in rears] if all(has_rear) else [])
    S = np.asarray(road_psd)
    if S.ndim == 1:
        S = track_inputs(S, len(names))
    if S.shape != (f.size, len(names), len(names)):
        raise ValueError(f"road_psd has shape {np.shape(road_psd)}, expected ({f.size},) or "
                         f"({f.size}, {len(names)}, {len(names)}) for {len(names)} tracks")
    mass = contact_mass(system, inputs, input_mass)
    H, dH = system.sensitivity(f, outputs, inputs, list(parameters), quantity, threads=threads)
    # per unit acceleration at the contact: the response to the enforcing force input_mass · a
    to_acc = mass
    s = len(names)
    rear_idx = list(range(s, 2 * s)) if all(has_rear) else None
    Ht = track_frf(H.data * to_acc, f, range(s), rear_idx, delay)
    psd = _auto_psd(Ht, S)
    rms = band_rms(f, psd, band)
    dpsd, drms = {}, {}
    for name, d in dH.items():
        dHt = track_frf(d * to_acc, f, range(s), rear_idx, delay)
        dS = 2 * np.einsum("kpi,kij,kpj->kp", dHt, S, Ht.conj()).real  # eq. 25
        dpsd[name] = dS
        drms[name] = band_integral(f, dS, band) / (2 * rms)  # eq. 26
    values = {name: system.value(name) for name in parameters}
    return RoadResponse(f, tuple(H.outputs), psd, rms, dpsd, drms, values)
