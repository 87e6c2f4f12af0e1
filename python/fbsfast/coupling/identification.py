"""Identification of connector stiffness and component damping from a
validation test (Ch. 7.5: "an optimisation procedure could help in the
identification of these parameters").

The trial couplings of Chapter 7 become one least-squares problem: find the
parameters ``θ`` (bushing stiffness per connection or direction, loss
factors, a stiffness scale of a ``K(ω)`` mount, the modal damping of a
component) that minimise the log-magnitude misfit between coupled and
validation FRFs over a band,

::

    r(θ) = w · (20 log10 |Y_C(θ)| − 20 log10 |Y_val|)     (every output, input, line)

with scipy's trust-region least squares, the analytic Jacobian of
:mod:`fbsfast.sensitivity` (``∂r/∂ln θ = 20/ln10 · Re(θ ∂Y_C/∂θ / Y_C)``),
bounds, a log-parameterisation (stiffnesses span decades) and multiple
starts. The confidence of each parameter comes from the Jacobian at the
optimum: ``cov = s² (JᵀJ)⁻¹`` with ``s²`` the residual variance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data.frf import FRF, line_tolerance
from ..data.options import SolveOptions
from ..plots import identification_figure
from .assembly import Assembly
from .correlation import target_function
from .sensitivity import DB, apply, checked_value, parameters, sensitivity, study_options, sweep, with_damping

__all__ = ["identify", "Identification"]


@dataclass
class Identification:
    """What :func:`identify` found.

    ``values`` (name → value), ``start`` (the given start), ``std`` (one
    standard deviation of each parameter, from the Jacobian), ``ci95``
    (name → (low, high)), ``cost`` (½‖r‖² at the optimum) and ``cost_start``,
    ``rms_db`` (the misfit's RMS in dB before and after), ``history`` (the
    cost at every evaluation of the best start), ``searched`` (variants
    coupled by the global search), ``starts`` (every local fit's start,
    values and cost), ``success``/``message`` from scipy, and the assembly
    with the identified values (``assembly``).
    """

    values: dict[str, float]
    start: dict[str, float]
    std: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    cost: float
    cost_start: float
    rms_db: tuple[float, float]
    history: list[float]
    searched: int
    starts: list[dict[str, Any]]
    success: bool
    message: str
    assembly: Assembly
    outputs: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    _before: Any = None
    _validation: Any = None

    def target_function(self, **options: Any) -> tuple[Any, Any]:
        """The FRF part of the Ch. 5.1.3 target function (eq. 5.10, via
        :func:`fbsfast.correlation.target_function`) at the start and at the
        identified values, on the fitted lines: ``(before, after)``.
        ``options`` go to that function (``modulus="db"``, weights, …)."""

        after = self.assembly.couple(self.outputs, self.inputs).data
        lines = _lines(self.assembly, self._validation)
        val = self._validation
        return tuple(target_function(H_ref=val.data, H_model=h, freq=val.freq, **options)
                     for h in (self._before, after[lines]))

    def plot(self, path: Any = None, *, output: str | None = None, input: str | None = None):
        """Before/after plot of one output/input (default the first), in dB
        re the FRF's unit (:mod:`fbsfast.plots`): the validation FRF on top,
        the start and identified couplings, and their error against the
        validation in dB, on the fitted lines. Written to ``path`` (PNG,
        atomically) if given; returns the matplotlib figure."""

        o = self.outputs.index(output) if output is not None else 0
        i = self.inputs.index(input) if input is not None else 0
        val = self._validation
        lines = _lines(self.assembly, val)
        after = self.assembly.couple([self.outputs[o]], [self.inputs[i]]).data[lines, 0, 0]
        return identification_figure(val.freq, val.data[:, o, i], self._before[:, o, i], after,
                                     quantity=val.quantity, output=self.outputs[o], input=self.inputs[i],
                                     values=self.values, path=path, close=path is not None)


def _lines(asm: Assembly, validation: FRF) -> np.ndarray:
    """Index of every validation line among the assembly's lines."""
    f, v = asm.freq, validation.freq
    idx = np.clip(np.searchsorted(f, v), 0, f.size - 1)
    lower = np.clip(idx - 1, 0, f.size - 1)
    idx = np.where(np.abs(f[lower] - v) < np.abs(f[idx] - v), lower, idx)
    bad = np.abs(f[idx] - v) > line_tolerance(f[idx], v, spacing_of=f)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"validation line {k} ({v[k]:.9g} Hz) is not a line of the assembly "
                         f"(nearest {f[idx[k]]:.9g} Hz): the validation FRFs must be on the assembly's lines")
    return idx


def identify(asm: Assembly, validation: FRF, start: Mapping[str, float], *,
             bounds: Mapping[str, tuple[float, float]] | None = None, band: tuple[float, float] | None = None,
             outputs: Sequence[str] | None = None, inputs: Sequence[str] | None = None,
             weights: Any = None, models: Mapping[str, Any] | None = None, log: bool = True,
             multi_start: int = 3, global_search: int = 1024, spread: float = 30.0, seed: int = 0,
             floor: float | None = None,
             max_nfev: int = 100, threads: int | None = None,
             options: SolveOptions | None = None, **solve: Any) -> Identification:
    """Fit connector (and damping) parameters to validation FRFs.

    Parameters
    ----------
    asm : Assembly
        The components and connections; the parameters' other values stay.
    validation : FRF
        Measured FRFs of the assembly, outputs/inputs labelled as the
        assembly's (``sub/NODE:DIR``), on the assembly's lines (all or some).
    start : {parameter: value}
        The parameters to fit (``stiffness.C``, ``stiffness.C.X``,
        ``loss_factor.C``, ``scale.C``, ``damping.S``; see
        :mod:`fbsfast.sensitivity`) and where to start.
    bounds : {parameter: (low, high)}, optional
        Default: stiffness and scale 1e-3 … 1e3 × start, loss factor
        0 … 1, damping 1e-4 … 0.5.
    band : (f_min, f_max), optional
        The lines of the misfit (default: all validation lines).
    outputs, inputs : optional subsets of the validation's labels.
    weights : ``(p, q)`` array, optional — a weight per FRF of the misfit.
    log : fit ``ln θ`` (default; parameters spanning decades).
    multi_start, global_search, spread, seed : the misfit of FRFs over many
        resonances has local minima (a stiff bushing behaves almost rigidly
        and its misfit flattens), so before the local fits ``global_search``
        quasi-random (Sobol) variants within ``spread``× of the start (and
        within the bounds; log-uniform) are coupled in one
        :func:`~fbsfast.sensitivity.sweep` call, and the ``multi_start`` best
        of them start local fits besides the given start; the best fit wins.
        ``multi_start=0`` fits from the given start only. Damping
        parameters are held at their start during the search.
    floor : magnitudes below this are clipped in the log (avoid −∞ on zeros).
    threads, options, **solve : how the couplings are solved, as
        :func:`fbsfast.sensitivity.sensitivity` (``method`` defaults to ``"lu"``;
        the interface matrix must be invertible for the analytic Jacobian).

    Returns
    -------
    Identification
    """
    from scipy.optimize import least_squares


    # checked before any work; the sweeps and sensitivities share them
    options = study_options(options, solve.pop("method", None), threads=threads, **solve).check(asm.n_pairs)
    if not isinstance(validation, FRF):
        raise ValueError(f"validation must be an fbsfast.FRF, got {type(validation).__name__}")
    if not start:
        raise ValueError("start names no parameter to identify")
    params = parameters(asm, list(start), models)
    names = [p.name for p in params]
    outs = list(validation.outputs) if outputs is None else list(outputs)
    ins = list(validation.inputs) if inputs is None else list(inputs)
    val = validation.sel(outs, ins) if (outputs is not None or inputs is not None) else validation
    asm.dof_indices(outs, "output")  # every validation label must be an assembly DoF
    asm.dof_indices(ins, "input")
    idx = _lines(asm, val)
    sel = np.ones(idx.size, bool) if band is None else (val.freq >= band[0]) & (val.freq <= band[1])
    if not sel.any():
        raise ValueError(f"band {band} holds none of the validation lines")
    lines = idx[sel]
    work = _restrict(asm, lines)
    wmodels = models
    target = val.data[sel]
    mag_val = np.abs(target)
    fl = floor if floor is not None else 1e-12 * max(float(mag_val.max()), 1e-300)
    lv = np.log(np.maximum(mag_val, fl))
    W = np.ones(target.shape[1:]) if weights is None else np.asarray(weights, dtype=float)
    if W.shape != target.shape[1:]:
        raise ValueError(f"weights must be ({target.shape[1]}, {target.shape[2]}) (outputs × inputs), got {W.shape}")

    x0 = np.array([checked_value(p, start[p.name]) for p in params])
    lo, hi = _bounds(params, x0, bounds)
    for n, v, a, b in zip(names, x0, lo, hi):
        if not a <= v <= b:
            raise ValueError(f"start of {n!r} ({v:g}) is outside its bounds ({a:g}, {b:g})")
    if log and np.any(lo <= 0):
        bad = names[int(np.flatnonzero(lo <= 0)[0])]
        raise ValueError(f"log=True needs positive bounds; {bad!r} has a lower bound <= 0 (give bounds or log=False)")

    to_x = (lambda t: np.log(t)) if log else (lambda t: t)
    to_t = (lambda x: np.exp(x)) if log else (lambda x: x)
    history: list[float] = []
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def evaluate(x: np.ndarray):
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            theta = to_t(x)
            trial = apply(work, dict(zip(names, theta)), models=wmodels, params=params)
            sen = sensitivity(trial, outs, ins, names, models=_models_at(wmodels, params, theta), log=log,
                              threads=threads, options=options)
            Y = sen.frf.data
            mag = np.maximum(np.abs(Y), fl)
            r = (np.sqrt(W) * DB * (np.log(mag) - lv)).ravel()
            with np.errstate(invalid="ignore", divide="ignore"):
                dl = np.real(sen.derivatives / np.where(Y == 0, np.inf, Y)[None])  # ∂ ln|Y| / ∂x
            J = (np.sqrt(W)[None] * DB * dl).reshape(len(names), -1).T
            cache.clear()
            cache[key] = (r, J)
            history.append(0.5 * float(r @ r))
        return cache[key]

    starts = [x0]
    searched = 0
    if multi_start:
        extra, searched = _global_starts(work, outs, ins, params, x0, lo, hi, lv, W, fl, int(multi_start),
                                         int(global_search), float(spread), seed, log, wmodels, threads, options)
        starts += extra
    runs = []
    for s0 in starts:
        history.clear()
        res = least_squares(lambda x: evaluate(x)[0], to_x(s0), jac=lambda x: evaluate(x)[1],
                            bounds=(to_x(lo), to_x(hi)), x_scale="jac", max_nfev=max_nfev, method="trf")
        runs.append((res, list(history), s0))
    best = min(runs, key=lambda t: t[0].cost)
    res, hist, s0 = best
    theta = to_t(res.x)
    r0, _ = evaluate(to_x(x0))  # the misfit at the given start
    n_res, n_par = res.fun.size, len(names)
    dof = max(n_res - n_par, 1)
    s2 = 2 * res.cost / dof
    try:
        cov_x = s2 * np.linalg.inv(res.jac.T @ res.jac)
        sx = np.sqrt(np.maximum(np.diag(cov_x), 0.0))
    except np.linalg.LinAlgError:
        sx = np.full(n_par, np.inf)
    if log:  # θ = e^x: σ_θ ≈ θ σ_x, and the interval is asymmetric in θ
        std = theta * sx
        ci = [(float(t * np.exp(-1.96 * s)), float(t * np.exp(1.96 * s))) for t, s in zip(theta, sx)]
    else:
        std = sx
        ci = [(float(t - 1.96 * s), float(t + 1.96 * s)) for t, s in zip(theta, sx)]
    final = apply(asm, dict(zip(names, theta)), models=models, params=params)
    before = apply(work, dict(zip(names, x0)), models=wmodels, params=params).couple(outs, ins,
                                                                                       threads=threads).data
    return Identification(
        values={n: float(t) for n, t in zip(names, theta)},
        start={n: float(v) for n, v in zip(names, x0)},
        std={n: float(v) for n, v in zip(names, std)},
        ci95=dict(zip(names, ci)),
        cost=float(res.cost), cost_start=0.5 * float(r0 @ r0),
        rms_db=(float(np.sqrt(np.mean(r0**2))), float(np.sqrt(np.mean(res.fun**2)))),
        history=hist,
        searched=searched,
        starts=[{"start": dict(zip(names, map(float, s))), "values": dict(zip(names, map(float, to_t(r.x)))),
                 "cost": float(r.cost), "nfev": int(r.nfev)} for r, _, s in runs],
        success=bool(res.success), message=str(res.message), assembly=final, outputs=outs, inputs=ins,
        _before=before, _validation=FRF.from_validated(val.freq[sel], target, tuple(outs), tuple(ins),
                                                       val.quantity),
    )


def _global_starts(work, outs, ins, params, x0, lo, hi, lv, W, fl, n_best, n_samples, spread, seed, log,
                   models, threads, options):
    """The ``n_best`` lowest-misfit variants of a quasi-random search, all
    coupled by :func:`~fbsfast.sensitivity.sweep` (64 variants per call)."""
    import warnings

    from scipy.stats import qmc


    free = [i for i, p in enumerate(params) if p.kind != "damping"]
    if not free or n_samples <= 0 or n_best <= 0:
        return [], 0
    a = np.maximum(lo[free], x0[free] / spread)
    b = np.minimum(hi[free], x0[free] * spread)
    if log:
        a, b = np.log(a), np.log(b)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Sobol balance wants powers of 2; any count works
        u = qmc.Sobol(len(free), scramble=True, seed=seed).random(n_samples)
    X = a + u * (b - a)
    T = np.exp(X) if log else X
    held = {params[i].name: float(x0[i]) for i in range(len(params)) if i not in free}
    base = apply(work, held, models=models) if held else work
    names = [params[i].name for i in free]
    cost = np.empty(len(T))
    for s in range(0, len(T), 64):
        variants = [dict(zip(names, t)) for t in T[s:s + 64]]
        Y = sweep(base, outs, ins, variants, threads=threads, options=options).data
        r = np.sqrt(W)[None, None] * DB * (np.log(np.maximum(np.abs(Y), fl)) - lv[None])
        cost[s:s + 64] = 0.5 * np.sum(r**2, axis=(1, 2, 3))
    out = []
    for k in np.argsort(cost)[:n_best]:
        x = x0.copy()
        x[free] = T[k]
        out.append(x)
    return out, len(T)


def _models_at(models, params, theta):
    """The modal models with the trial damping (their derivative is taken there)."""
    if not models:
        return models
    out = dict(models)
    for p, t in zip(params, theta):
        if p.kind == "damping":
            out[p.target] = with_damping(models[p.target], t)
    return out


def _bounds(params, x0, bounds):
    lo, hi = np.empty(x0.size), np.empty(x0.size)
    for i, (p, v) in enumerate(zip(params, x0)):
        if bounds and p.name in bounds:
            a, b = (float(x) for x in bounds[p.name])
            if not a < b:
                raise ValueError(f"bounds of {p.name!r} must be (low, high) with low < high, got {bounds[p.name]}")
        elif p.kind in ("stiffness", "scale"):
            a, b = v * 1e-3, v * 1e3
        elif p.kind == "loss_factor":
            a, b = 1e-6, 1.0
        elif p.kind in ("damper", "mass"):
            a, b = (v * 1e-3, v * 1e3) if v > 0 else (0.0, 1.0)
        else:
            a, b = 1e-4, 0.5
        lo[i], hi[i] = a, b
    if bounds:
        extra = [k for k in bounds if k not in {p.name for p in params}]
        if extra:
            raise ValueError(f"bounds given for {extra[0]!r}, which is not a parameter being identified")
    return lo, hi


def _restrict(asm: Assembly, lines: Any) -> Assembly:
    """The assembly on a subset of its lines (FRFs and connectors); a run of
    consecutive lines is a slice, so the FRFs are views, not copies."""
    if lines.size and np.all(np.diff(lines) == 1):
        lines = slice(int(lines[0]), int(lines[-1]) + 1)
    return asm.replace(substructures={n: asm.substructure(n).lines(lines) for n in asm.substructures},
                       connectors={c.name: c.connector.restrict(lines) for c in asm.connections})
