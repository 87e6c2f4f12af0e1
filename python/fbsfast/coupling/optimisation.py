"""Connection-stiffness optimisation as Chapter 5 of the thesis does it.

The variables are connection properties (link stiffnesses of a
:class:`fbsfast.models.cms.ModalCoupling`, or connector parameters of an
:class:`fbsfast.Assembly`); the objective is the target function of eq. 5.7
(:func:`fbsfast.correlation.target_function`: frequency, MAC and FRF terms,
eqs. 5.8–5.10) with the mode pair table re-computed at every evaluation
(§5.1.2, :func:`fbsfast.correlation.mode_pairs`), because modes shift and
swap as the connections change. §5.1.4 minimises it with a self-adaptive
evolution strategy (LMS OPTIMUS); here a global optimiser of the same family,
:func:`scipy.optimize.differential_evolution`, explores the (log) range of
every variable, and a local Nelder–Mead search refines the best design
(the target is not smooth where the mode pairs change, so no gradients).

A generation is evaluated at once (``vectorized=True``): for a modal
coupling, one stacked eigen-solution of all its designs (a batched LAPACK
call) gives the coupled modes and, from them, the FRFs of every design in
one product; for an FBS assembly, one :meth:`~fbsfast.Assembly.sweep` (one
Rust call over designs × lines) gives the coupled FRFs (FRF terms only).

Which reading of eqs. 5.8–5.10 is used: the text says "the square root of
the sum of all the squared relative differences … divided by the number of
modes", i.e. ``(1/n)·√Σ`` (``scaling="thesis"``, the default, as
:func:`~fbsfast.correlation.target_function`); the root mean square
``√(Σ/n)`` (``scaling="rms"``) is on request. The first is the literal
text; the second does not shrink as modes or lines are added, which matters
only when comparing targets over different mode sets.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data.frf import FRF
from ..models.cms.modal_coupling import RIGID_RTOL, ModalCoupling
from ..models.modal import quantity_factor
from .assembly import Assembly
from .correlation import ModePairs, TargetFunction, target_function
from .sensitivity import parameter_value
from .sensitivity import parameters as parse

__all__ = ["ConnectionOptimisation", "optimise_connections"]


@dataclass
class ConnectionOptimisation:
    """The result: ``values`` found (``{name: value}``), ``start`` values,
    the target function at the start and at the optimum (with their mode
    pair tables, ``pairs_before`` / ``pairs_after``), the ``history`` of
    the best target per generation, the number of designs evaluated and the
    scipy results of the global and the local stage."""

    values: dict[str, float]
    start: dict[str, float]
    target_start: TargetFunction
    target_final: TargetFunction
    history: list[float] = field(default_factory=list)
    n_evaluations: int = 0
    global_result: Any = None
    local_result: Any = None

    @property
    def pairs_before(self) -> ModePairs | None:
        return self.target_start.pairs

    @property
    def pairs_after(self) -> ModePairs | None:
        return self.target_final.pairs

    def __str__(self) -> str:
        rows = [f"{n:<28s} {self.start[n]:>12.5g} -> {v:>12.5g}" for n, v in self.values.items()]
        return "\n".join([f"target {float(self.target_start):.5g} -> {float(self.target_final):.5g} "
                          f"({self.n_evaluations} designs, {len(self.history)} generations)"] + rows)


class _ModalBackend:
    """Designs of a :class:`~fbsfast.models.cms.ModalCoupling`: coupled modes by one
    stacked eigen-solution, FRFs by modal synthesis from them (with the
    modal damping ``diag(ΨᵀBΨ)``, ``diag(ΨᵀK_EΨ)``)."""

    def __init__(self, system, names, shape_dofs, outputs, inputs, freq, quantity, n_model_modes):
        self.system, self.names = system, list(names)
        self.shape_rows = None if shape_dofs is None else system.rows(shape_dofs) @ system.T
        self.frf_rows = None
        if outputs is not None:
            self.frf_rows = (system.rows(outputs) @ system.T, system.rows(inputs) @ system.T)
        self.freq, self.quantity = freq, quantity
        self.n_model_modes = n_model_modes

    def evaluate(self, designs: list[dict[str, float]]):

        systems = [self.system.with_values(v) for v in designs]
        M = np.stack([s.M for s in systems])
        K = np.stack([s.K for s in systems])
        L = np.linalg.cholesky(M)
        # L⁻¹ K L⁻ᵀ for every design, then one batched symmetric eigen-solution
        A = np.linalg.solve(L, np.linalg.solve(L, K).transpose(0, 2, 1)).transpose(0, 2, 1)
        lam, V = np.linalg.eigh(0.5 * (A + A.transpose(0, 2, 1)))
        Psi = np.linalg.solve(L.transpose(0, 2, 1), V)  # mass-normalised: ΨᵀMΨ = I
        lam = np.where(np.abs(lam) < RIGID_RTOL * np.abs(lam).max(axis=1, keepdims=True), 0.0, lam)
        modes, H = [], None
        elastic = [np.flatnonzero(lv > 0) for lv in lam]
        if self.shape_rows is not None:
            for s, el in enumerate(elastic):
                el = el[: self.n_model_modes]
                modes.append((np.sqrt(lam[s, el]) / (2 * np.pi), self.shape_rows @ Psi[s][:, el]))
        if self.frf_rows is not None:
            B = np.stack([s.B for s in systems])
            KE = np.stack([s.KE for s in systems])
            b = np.einsum("sir,sij,sjr->sr", Psi, B, Psi)
            ke = np.einsum("sir,sij,sjr->sr", Psi, KE, Psi)
            w = 2 * np.pi * self.freq
            wl = w[None, :, None]
            d = 1.0 / (lam[:, None, :] + 1j * ke[:, None, :] - wl**2 + 1j * wl * b[:, None, :])
            d = d * quantity_factor(w, self.quantity)[None, :, None]
            Lo = np.einsum("pn,snr->spr", self.frf_rows[0], Psi)
            Ri = np.einsum("qn,snr->sqr", self.frf_rows[1], Psi)
            H = np.einsum("spr,skr,sqr->skpq", Lo, d, Ri)
        return modes, H


class _AssemblyBackend:
    """Designs of an FBS :class:`~fbsfast.Assembly`: one ``sweep`` (one Rust
    call over designs × lines) gives their coupled FRFs."""

    def __init__(self, asm, outputs, inputs, sweep_options):
        self.asm, self.outputs, self.inputs = asm, outputs, inputs
        self.options = dict(sweep_options)

    def evaluate(self, designs):
        sw = self.asm.sweep(self.outputs, self.inputs, designs, **self.options)
        return [], sw.data


def optimise_connections(system: Any, parameters: Sequence[str], bounds: Mapping[str, tuple[float, float]], *,
                         reference_freq: Any = None, reference_shapes: Any = None,
                         shape_dofs: Sequence[str] | None = None, reference_frf: Any = None,
                         band: Any = None, w_freq: float = 1.0, w_mac: float = 1.0, w_frf: float = 1.0,
                         w_mod: float = 1.0, w_phase: float = 1.0, modulus: str = "db",
                         scaling: str = "thesis", pair_weights: dict | None = None, n_model_modes: int | None = None,
                         popsize: int = 15, maxiter: int = 60, tol: float = 1e-6, seed: int | None = 0,
                         local: bool = True, local_maxiter: int = 400, sweep_options: Mapping[str, Any] = (),
                         ) -> ConnectionOptimisation:
    """Minimise the target function of eq. 5.7 over connection parameters.

    Parameters
    ----------
    system : :class:`fbsfast.models.cms.ModalCoupling` (modes and FRFs) or
        :class:`fbsfast.Assembly` (FRF terms only; parameters as in
        :func:`fbsfast.sensitivity`).
    parameters : names to vary (``stiffness.<link>`` …); their current values
        in ``system`` are the start.
    bounds : ``{name: (low, high)}`` for every parameter, > 0: the search is
        in ``log10`` of each (§5.2 explores ``1e-1 … 1e9``).
    reference_freq, reference_shapes, shape_dofs : the reference (test)
        modes — Hz, shapes ``(n_dofs, n_modes)`` at the DoFs ``shape_dofs``
        of ``system`` (the node pair table applied).
    reference_frf : an :class:`~fbsfast.FRF` (its outputs/inputs label the
        DoFs of ``system``; its lines are used) for the ``ΔFRFs`` term.
    band, w_*, modulus, scaling, pair_weights : as
        :func:`~fbsfast.correlation.target_function` (``modulus="db"`` by
        default: the FRF magnitudes span decades).
    n_model_modes : model modes offered to the mode pair table (default
        twice the reference modes).
    popsize, maxiter, tol, seed : of :func:`scipy.optimize.differential_evolution`.
    local : refine the global optimum by Nelder–Mead (bounded).
    """
    import scipy.optimize as so


    names = [parameters] if isinstance(parameters, str) else list(parameters)
    if not names:
        raise ValueError("give at least one parameter to optimise")
    missing = [n for n in names if n not in bounds]
    if missing:
        raise ValueError(f"bounds are needed for every parameter; missing {missing}")
    lo = np.empty(len(names))
    hi = np.empty(len(names))
    for i, n in enumerate(names):
        a, b = (float(x) for x in bounds[n])
        if not (0 < a < b) or not np.isfinite(b):
            raise ValueError(f"bounds of {n!r} must be 0 < low < high, got {bounds[n]!r}")
        lo[i], hi[i] = np.log10(a), np.log10(b)
    modes_given = reference_freq is not None
    if modes_given and (reference_shapes is None or shape_dofs is None):
        raise ValueError("reference modes need reference_freq, reference_shapes and shape_dofs")
    if not modes_given and reference_frf is None:
        raise ValueError("give reference modes, a reference FRF, or both")
    ref_frf = reference_frf
    if ref_frf is not None and not isinstance(ref_frf, FRF):
        raise ValueError("reference_frf must be an fbsfast.FRF labelled with the system's DoFs")


    if isinstance(system, ModalCoupling):
        start = {n: system.value(n) for n in names}
        n_ref = 0 if not modes_given else np.asarray(reference_freq).size
        backend = _ModalBackend(system, names, shape_dofs if modes_given else None,
                                None if ref_frf is None else list(ref_frf.outputs),
                                None if ref_frf is None else list(ref_frf.inputs),
                                None if ref_frf is None else ref_frf.freq,
                                "receptance" if ref_frf is None else ref_frf.quantity,
                                n_model_modes or max(2 * n_ref, n_ref + 4))
    elif isinstance(system, Assembly):
        if modes_given:
            raise ValueError("an FBS Assembly gives FRFs only: leave out the reference modes, or optimise "
                             "a cms.ModalCoupling of the same components")

        start = {p.name: parameter_value(system, p) for p in parse(system, names)}
        if not np.allclose(system.freq, ref_frf.freq):
            raise ValueError("reference_frf must be on the assembly's lines")
        backend = _AssemblyBackend(system, list(ref_frf.outputs), list(ref_frf.inputs), sweep_options)
    else:
        raise ValueError(f"system must be a cms.ModalCoupling or an Assembly, got {type(system).__name__}")

    def targets(X: np.ndarray) -> list[TargetFunction]:
        designs = [dict(zip(names, 10.0 ** X[:, s])) for s in range(X.shape[1])]
        modes, H = backend.evaluate(designs)
        out = []
        for s in range(len(designs)):
            kw = {}
            if modes_given:
                f_m, phi_m = modes[s]
                kw.update(freq_ref=reference_freq, phi_ref=reference_shapes, freq_model=f_m, phi_model=phi_m,
                          pair_weights=pair_weights)
            if ref_frf is not None:
                kw.update(H_ref=ref_frf.data, H_model=H[s], freq=ref_frf.freq, band=band)
            out.append(target_function(**kw, w_freq=w_freq if modes_given else 0.0,
                                       w_mac=w_mac if modes_given else 0.0, w_frf=w_frf if ref_frf is not None else 0.0,
                                       w_mod=w_mod, w_phase=w_phase, modulus=modulus, scaling=scaling))
        return out

    count = [0]
    history: list[float] = []

    def objective(X):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[0] != len(names):
            X = X.T
        count[0] += X.shape[1]
        return np.array([t.value for t in targets(X)])

    x0 = np.log10(np.array([start[n] for n in names]))
    if np.any(x0 < lo) or np.any(x0 > hi):
        bad = [n for n, a, b, x in zip(names, lo, hi, x0) if not a <= x <= b]
        raise ValueError(f"the start value of {bad[0]!r} is outside its bounds")
    t_start = targets(x0[:, None])[0]
    count[0] += 1

    def callback(intermediate_result):
        history.append(float(intermediate_result.fun))

    res = so.differential_evolution(objective, list(zip(lo, hi)), vectorized=True, updating="deferred",
                                    popsize=popsize, maxiter=maxiter, tol=tol, seed=seed, polish=False,
                                    callback=callback, x0=x0)
    best = res.x
    loc = None
    if local:
        loc = so.minimize(lambda x: float(objective(x[:, None])[0]), best, method="Nelder-Mead",
                          bounds=list(zip(lo, hi)), options={"maxiter": local_maxiter, "xatol": 1e-7, "fatol": 1e-12})
        if loc.fun <= res.fun:
            best = loc.x
    t_final = targets(best[:, None])[0]
    values = {n: float(10.0 ** x) for n, x in zip(names, best)}
    return ConnectionOptimisation(values, start, t_start, t_final, history, count[0], res, loc)
