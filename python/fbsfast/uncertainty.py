"""Uncertainty of coupled results: first-order propagation of FRF variances
and a Monte Carlo cross-check (confidence bands).

**The model.** A measured FRF ``H`` carries a random error ``δH`` per line
and entry, zero-mean, complex circular (``E δH² = 0``) and independent
between entries and lines, with variance ``var = E|δH|²``
(:class:`FRFUncertainty`). For an H1 estimate from ``n_d`` averages with
coherence ``γ²`` Bendat & Piersol (*Random Data*, 4th ed., 2010, §9.2.4,
Table 9.6) give the normalised random error of the magnitude
``ε[|Ĥ|] ≈ √(1 − γ²) / (|γ| √(2 n_d))`` and of the phase the same in
radians, so ``var|Ĥ| ≈ (1 − γ²) / (2 n_d γ²) |H|²`` and, the magnitude and
the phase error (``|H| δφ``) being the two components of a circular error,

``E|δH|² = (1 − γ²) / (n_d γ²) |H|²`` (:meth:`FRFUncertainty.from_coherence`).

The real part, the imaginary part and — to first order — the magnitude of a
circular error each have the standard deviation ``σ/√2`` where
``σ = √(E|δH|²)``: :attr:`Propagated.std` is ``σ``, :meth:`Propagated.band`
is ``|Y| ± k σ/√2``.

**Linear propagation through LM-FBS** (eqs. 4.1–4.6). With
``Y_C = Y − Y Bᵀ Z B Y`` and ``Z = (B Y Bᵀ + Γ)⁻¹`` (Γ: the connectors,
certain), the first-order change is ``δY_C = L δY R`` with
``L = I − Y Bᵀ Z B`` and ``R = I − Bᵀ Z B Y``. Per line only the rows of
``L`` at the requested outputs and the columns of ``R`` at the requested
inputs are needed: ``L[o, :] = E_o − a B`` and ``R[:, i] = E_i − Bᵀ b``
with the adjoint products ``a = (Y Bᵀ)[o, :] Z`` and ``b = Z (B Y)[:, i]``
that :mod:`fbsfast.sensitivity` uses — one factorisation per line
(``fbsfast._core.adjoints``). For independent entries

``var Y_C[o, i] = Σ_S Σ_kl |L_ok|² var_S(k, l) |R_li|²``

over the uncertain substructures ``S`` and their entries ``(k, l)`` at the
outputs/inputs and interface DoFs: two per-line products in Rust
(``_core.predict``). The interface forces per unit input ``λ = b`` change
by ``δλ = Z B δY R`` (:func:`propagate_forces`). A negated (decoupled)
substructure enters as ``−H``: the same variance. The linearisation holds
where ``σ`` is small against the distance of ``B Y Bᵀ + Γ`` from
singularity (lightly damped coupled resonances): :func:`monte_carlo` shows
where it does not.

**Blocked forces** (:func:`propagate_blocked_forces`, :mod:`fbsfast.tpa`):
``f = X u`` with ``X`` the regularised pseudo-inverse of ``H`` at its chosen
parameter; ``δf = X (δu − δH f) + G δHᴴ r`` with the residual
``r = u − H f`` and ``G = (HᴴH)⁻¹ = X Xᴴ`` (the last term for
``method="pinv"`` only; it vanishes for consistent data), so per line and
case ``var f_k = Σ_j |X_kj|² (var u_j + Σ_l var H_jl |f_l|²) +
Σ_l |G_kl|² Σ_j var H_jl |r_j|²`` (``δH`` and ``conj δH`` are uncorrelated
for a circular error).

**Monte Carlo** (:func:`monte_carlo`): ``n`` complex Gaussian perturbations
of the uncertain FRFs' needed entries, in one Rust call
(``fbsfast-core``'s ``montecarlo``): each perturbation enters the blocks of
the interface problem ``[[D, x], [y, Cc]]`` through the signed Boolean maps
of its substructure, each (sample, line) is factored like a coupling line,
and mean, standard deviation and percentiles of ``|Y_C|`` are computed per
line in the core; each (sample, line) draws from its own seeded stream.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _core, dofs
from ._arrays import readable
from .assembly import Assembly
from .assembly.sensitivity import study_options
from .frf import FRF
from .linalg import kernel
from .operating import Operating
from .options import SolveOptions

__all__ = ["FRFUncertainty", "Propagated", "MonteCarlo", "ForceUncertainty", "propagate", "propagate_forces",
           "propagate_blocked_forces", "monte_carlo", "h1_variance"]

SEP = "/"


def h1_variance(frf: Any, coherence: Any, n_averages: int) -> np.ndarray:
    """``E|δH|² = (1 − γ²) / (n_d γ²) |H|²`` of an H1 estimate (Bendat &
    Piersol, *Random Data*, 4th ed., 2010, Table 9.6: ``var|Ĥ| ≈ (1 − γ²) /
    (2 n_d γ²) |H|²``, the phase error of the same size).

    Parameters
    ----------
    frf : FRF or (n_lines, n_out, n_in) array_like
    coherence : array_like
        Ordinary (or multiple) coherence ``γ²`` in (0, 1], broadcastable to
        the FRF's shape (e.g. ``(n_lines, n_out, 1)`` per output channel).
    n_averages : int
        The number of averages ``n_d`` (≥ 1).
    """
    H = frf.data if isinstance(frf, FRF) else np.asarray(frf)
    if isinstance(n_averages, bool) or not isinstance(n_averages, (int, np.integer)) or n_averages < 1:
        raise ValueError(f"n_averages must be a positive integer, got {n_averages!r}")
    g = np.asarray(coherence, dtype=float)
    try:
        g = np.broadcast_to(g, H.shape)
    except ValueError:
        raise ValueError(f"coherence has shape {g.shape}; it must broadcast to the FRF's {H.shape}") from None
    bad = ~np.isfinite(g) | (g <= 0) | (g > 1)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"coherence must be in (0, 1]; it is {g[idx]!r} at (line, output, input) {idx}")
    return (1.0 - g) / (n_averages * g) * np.abs(H) ** 2


@dataclass(frozen=True)
class FRFUncertainty:
    """The random error of a measured FRF: ``variance`` ``E|δH|²``
    ``(n_lines, n_out, n_in)`` per line and entry (real, ≥ 0), of a complex
    circular error independent between entries and lines.

    Build it from a variance, from a standard deviation
    (:meth:`from_std`), from the coherence of an H1 estimate
    (:meth:`from_coherence`) or as a relative level (:meth:`relative`).
    """

    variance: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.variance)
        if np.iscomplexobj(v):
            if np.any(v.imag != 0):
                raise ValueError("variance must be real (E|δH|²), got complex values")
            v = v.real
        try:
            v = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"variance must be a numeric array, got {type(self.variance).__name__}") from None
        if v.ndim != 3:
            raise ValueError(f"variance must have shape (n_lines, n_outputs, n_inputs), got {v.shape}")
        nan = np.isnan(v)
        if nan.any():
            idx = tuple(int(i) for i in np.argwhere(nan)[0])
            raise ValueError(f"variance is NaN at (line, output, input) {idx}")
        if np.any(np.isinf(v)):
            idx = tuple(int(i) for i in np.argwhere(np.isinf(v))[0])
            raise ValueError(f"variance is infinite at (line, output, input) {idx}")
        if np.any(v < 0):
            idx = tuple(int(i) for i in np.argwhere(v < 0)[0])
            raise ValueError(f"variance is negative ({v[idx]:g}) at (line, output, input) {idx}")
        v.setflags(write=False)
        object.__setattr__(self, "variance", v)

    @classmethod
    def from_std(cls, std: Any) -> FRFUncertainty:
        """From the standard deviation ``σ = √(E|δH|²)`` (≥ 0)."""
        s = np.asarray(std, dtype=float)
        if np.any(s < 0):
            idx = tuple(int(i) for i in np.argwhere(s < 0)[0])
            raise ValueError(f"std is negative at (line, output, input) {idx}")
        return cls(s**2)

    @classmethod
    def from_coherence(cls, frf: Any, coherence: Any, n_averages: int) -> FRFUncertainty:
        """Of an H1 estimate: ``E|δH|² = (1 − γ²)/(n_d γ²) |H|²`` (see :func:`h1_variance`)."""
        return cls(h1_variance(frf, coherence, n_averages))

    @classmethod
    def relative(cls, frf: Any, level: float) -> FRFUncertainty:
        """A relative error of standard deviation ``level · |H|``."""
        H = frf.data if isinstance(frf, FRF) else np.asarray(frf)
        if not (np.isfinite(level) and level >= 0):
            raise ValueError(f"level must be a finite relative standard deviation >= 0, got {level!r}")
        return cls((float(level) * np.abs(H)) ** 2)

    @property
    def std(self) -> np.ndarray:
        """``σ = √(E|δH|²)`` per line and entry."""
        return np.sqrt(self.variance)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.variance.shape  # type: ignore[return-value]


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Propagated:
    """A coupled FRF ``frf`` (the nominal one) and its first-order standard
    deviation ``std`` ``(n_lines, p, q)``: ``σ = √(E|δY_C|²)`` of the
    complex circular error."""

    frf: FRF
    std: np.ndarray

    @property
    def variance(self) -> np.ndarray:
        return self.std**2

    @property
    def magnitude_std(self) -> np.ndarray:
        """The standard deviation of ``|Y_C|`` to first order, ``σ/√2``."""
        return self.std / np.sqrt(2.0)

    def band(self, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` magnitudes ``|Y_C| ∓ k σ/√2`` (the lower one
        clipped at 0): about 95 % of the lines' true magnitudes inside for
        ``k = 2`` where the linearisation holds."""
        m = np.abs(self.frf.data)
        d = k * self.magnitude_std
        return np.maximum(m - d, 0.0), m + d


@dataclass(frozen=True)
class MonteCarlo:
    """Monte Carlo statistics of a coupled FRF over ``n`` samples: complex
    ``mean`` and ``std`` (``√(mean |Y − mean|²)``), ``magnitude_std`` (of
    ``|Y|``) and ``percentiles`` of ``|Y|`` ``(len(q), n_lines, p, q)`` at
    the levels ``q`` (percent); ``samples`` ``(n, n_lines, p, q)`` when kept;
    ``frf`` the nominal coupling."""

    frf: FRF
    mean: np.ndarray
    std: np.ndarray
    magnitude_std: np.ndarray
    percentiles: np.ndarray
    q: tuple[float, ...]
    n: int
    seconds: float
    samples: np.ndarray | None = None

    def percentile(self, level: float) -> np.ndarray:
        """The percentile ``level`` (one of :attr:`q`) of ``|Y|`` per line."""
        if level not in self.q:
            raise ValueError(f"percentile {level!r} was not computed; levels: {self.q}")
        return self.percentiles[self.q.index(level)]


@dataclass(frozen=True)
class ForceUncertainty:
    """Identified forces (:class:`~fbsfast.tpa.Forces`) and the first-order
    standard deviation ``std`` ``(n_lines, n_forces, n_cases)`` of each
    spectrum (``σ = √(E|δf|²)``)."""

    forces: Any
    std: np.ndarray

    def band(self, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` magnitudes ``|f| ∓ k σ/√2`` (lower clipped at 0)."""
        m = np.abs(self.forces.values)
        d = k * self.std / np.sqrt(2.0)
        return np.maximum(m - d, 0.0), m + d


# ------------------------------------------------------------------ the index sets
@dataclass
class _Part:
    """One substructure's part in a query: the FRF rows (outputs ∪
    interface) and columns (inputs ∪ interface) it reads, with their
    positions in its FRF, and the maps to the query and the constraints."""

    name: str
    rows: list[str]
    cols: list[str]
    row_pos: list[int]
    col_pos: list[int]
    E_o: np.ndarray   # (p, r): the requested outputs among the rows
    E_i: np.ndarray   # (c, q): the requested inputs among the columns
    B_r: np.ndarray   # (m, r): the signed Boolean on the rows
    B_c: np.ndarray   # (m, c): on the columns


def _checked(asm: Assembly, uncertainty: Any) -> dict[str, FRFUncertainty]:
    if not isinstance(uncertainty, Mapping) or not uncertainty:
        raise ValueError("uncertainty must be a non-empty dict {substructure: FRFUncertainty}, "
                         f"got {type(uncertainty).__name__}")
    out = {}
    for name, u in uncertainty.items():
        if name not in asm.substructures:
            raise ValueError(f"uncertainty: unknown substructure {name!r}{dofs.closest(str(name), asm.substructures)}")
        if not isinstance(u, FRFUncertainty):
            try:
                u = FRFUncertainty(u)
            except ValueError as e:
                raise ValueError(f"uncertainty of {name!r}: {e}") from None
        shape = asm.substructure(name).data.shape
        if u.shape != shape:
            raise ValueError(f"uncertainty of {name!r} has shape {u.shape}; its FRF has {shape} "
                             "(lines, outputs, inputs)")
        out[name] = u
    return out


def _parts(asm: Assembly, out_names: Sequence[str], in_names: Sequence[str], which: Sequence[str]) -> list[_Part]:
    m = asm.n_pairs
    parts = []
    for name in which:
        frf = asm.substructure(name)
        iface = asm.interface_dofs(name)
        outs = [x.partition(SEP)[2] for x in out_names if x.partition(SEP)[0] == name]
        ins = [x.partition(SEP)[2] for x in in_names if x.partition(SEP)[0] == name]
        rows = list(dict.fromkeys(outs + iface))
        cols = list(dict.fromkeys(ins + iface))
        op = {x: k for k, x in enumerate(frf.outputs)}
        ip = {x: k for k, x in enumerate(frf.inputs)}
        ri = {x: k for k, x in enumerate(rows)}
        ci = {x: k for k, x in enumerate(cols)}
        E_o = np.zeros((len(out_names), len(rows)))
        for o, x in enumerate(out_names):
            sub, _, lab = x.partition(SEP)
            if sub == name:
                E_o[o, ri[lab]] = 1.0
        E_i = np.zeros((len(cols), len(in_names)))
        for i, x in enumerate(in_names):
            sub, _, lab = x.partition(SEP)
            if sub == name:
                E_i[ci[lab], i] = 1.0
        B_r = np.zeros((m, len(rows)))
        B_c = np.zeros((m, len(cols)))
        j = 0
        for c in asm.connections:
            for k in range(len(c.a_dofs)):
                for sub, lab, w in ((c.a, c.a_dofs[k], 1.0), (c.b, None if c.b is None else c.b_dofs[k], -1.0)):
                    if sub == name:
                        B_r[j, ri[lab]] += w
                        B_c[j, ci[lab]] += w
                j += 1
        parts.append(_Part(name, rows, cols, [op[x] for x in rows], [ip[x] for x in cols], E_o, E_i, B_r, B_c))
    return parts


def _gathered(u: FRFUncertainty, part: _Part) -> np.ndarray:
    """The variances of a part's entries ``(n_lines, r, c)`` (numpy gather: glue)."""
    return u.variance[:, part.row_pos][:, :, part.col_pos]


def _c(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.complex128)


def _sandwich_variance(L2: np.ndarray, var: np.ndarray, R2: np.ndarray, threads: int) -> np.ndarray:
    """``|L|² var |R|²`` per line: two per-line products in Rust."""
    t = _core.predict(_c(var), _c(R2), False, threads)
    return _core.predict(_c(L2), t, False, threads).real


def _right_factor(part: _Part, b: np.ndarray) -> np.ndarray:
    """``R[c, i] = E_i − B_cᵀ b`` ``(n_lines, c, q)``: one GEMM over the stacked lines (glue)."""
    nf, m, q = b.shape
    bt = b.transpose(0, 2, 1).reshape(nf * q, m) @ part.B_c      # (nf·q, c)
    return part.E_i[None] - bt.reshape(nf, q, -1).transpose(0, 2, 1)


def _names(asm: Assembly, outputs, inputs) -> tuple[list[str], list[str]]:
    _, out_names = asm.dof_indices(outputs, "output")
    _, in_names = asm.dof_indices(inputs, "input")
    return out_names, in_names


# ------------------------------------------------------------------ linear propagation
def propagate(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str,
              uncertainty: Mapping[str, Any], *, method: str | None = None, threads: int | None = None,
              options: SolveOptions | None = None, **solve: Any) -> Propagated:
    """First-order standard deviation of the coupled FRF from ``inputs`` to
    ``outputs`` (labels, as :meth:`Assembly.couple`).

    Parameters
    ----------
    asm : Assembly
    outputs, inputs : labels
    uncertainty : {substructure: FRFUncertainty or variance array}
        The uncertain substructures (the others are exact); each variance
        has its FRF's shape.
    method, threads, options, **solve
        Solve options as :func:`fbsfast.sensitivity.sensitivity`
        (``method="lu"`` by default): the interface matrix must be
        invertible — a truncated pseudo-inverse has no such derivative.

    Returns
    -------
    Propagated
        ``frf`` (the nominal coupling) and ``std`` ``(n_lines, p, q)``.
    """
    unc = _checked(asm, uncertainty)
    out_names, in_names = _names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    th = opts.resolved_threads
    C, X, Yy, D = asm.blocks(out_names, in_names, threads=th)
    Yc, a, b = _core.adjoints(C, X, Yy, D, opts)              # one factorisation per line
    nf, p, m = a.shape
    var = np.zeros(Yc.shape)
    for part in _parts(asm, out_names, in_names, list(unc)):
        # L[o, r] = E_o − a B_r: one GEMM over the stacked lines (glue)
        L = part.E_o[None] - (a.reshape(nf * p, m) @ part.B_r).reshape(nf, p, -1)
        R = _right_factor(part, b)
        var += _sandwich_variance(np.abs(L) ** 2, _gathered(unc[part.name], part), np.abs(R) ** 2, th)
    frf = FRF.from_validated(asm.freq, Yc, tuple(out_names), tuple(in_names), asm.quantity)
    return Propagated(frf, np.sqrt(var))


def propagate_forces(asm: Assembly, inputs: Sequence[str] | str, uncertainty: Mapping[str, Any], *,
                     method: str | None = None, threads: int | None = None, options: SolveOptions | None = None,
                     **solve: Any) -> tuple[np.ndarray, np.ndarray]:
    """The interface forces per unit input ``λ = Z (B Y)[:, inputs]``
    ``(n_lines, m, q)`` (:meth:`Assembly.forces`, the interface force
    transmissibility) and their first-order standard deviation, from
    ``δλ = Z B δY R``. Options as :func:`propagate`. Returns ``(λ, std)``."""
    unc = _checked(asm, uncertainty)
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    th = opts.resolved_threads
    m = asm.n_pairs
    sub0 = in_names[0].partition(SEP)[0]   # any output will do for the blocks: λ needs none
    out0 = [f"{sub0}{SEP}{asm.substructure(sub0).outputs[0]}"]
    C, X, Yy, D = asm.blocks(out0, in_names, threads=th)
    _Yc, _a, b = _core.adjoints(C, X, Yy, D, opts)
    parts = _parts(asm, [], in_names, list(unc))
    # Z B_r for every part in one kernel call: I · C⁻¹ · [B_r …] (Rust)
    widths = [p.B_r.shape[1] for p in parts]
    ZB = kernel(np.eye(m, dtype=complex), C, np.concatenate([p.B_r for p in parts], axis=1).astype(complex),
                options=opts)
    var = np.zeros(b.shape)
    o = 0
    for part, w in zip(parts, widths):
        R = _right_factor(part, b)
        var += _sandwich_variance(np.abs(ZB[:, :, o:o + w]) ** 2, _gathered(unc[part.name], part), np.abs(R) ** 2,
                                  th)
        o += w
    return b, np.sqrt(var)


def propagate_blocked_forces(frf: FRF, responses: Operating, *, frf_uncertainty: Any = None,
                             response_variance: Any = None, indicators: Sequence[str] | None = None,
                             forces: Sequence[str] | None = None, threads: int | None = None,
                             **regularisation: Any) -> ForceUncertainty:
    """Blocked (or interface) forces ``f = X u`` (:func:`fbsfast.tpa.identify_forces`)
    and their first-order standard deviation.

    Parameters
    ----------
    frf : FRF
        The transfer paths (outputs ⊇ indicators, inputs = forces).
    responses : Operating
        Operating spectra (a CSD is refused: its error model is another).
    frf_uncertainty : FRFUncertainty or variance array, optional
        Of ``frf`` (its shape).
    response_variance : array_like, optional
        ``E|δu|²`` of the responses, broadcastable to their spectra
        ``(n_lines, n_channels, n_cases)``.
    indicators, forces, threads, **regularisation
        As :func:`fbsfast.tpa.identify_forces`. ``X`` is the regularised
        inverse at the parameter chosen per line, held fixed.

    Returns
    -------
    ForceUncertainty
    """
    from . import tpa

    if not isinstance(responses, Operating) or responses.is_csd:
        raise ValueError("responses must be an fbsfast.Operating of spectra (kind='spectra'); a CSD's error "
                         "is not modelled here")
    if frf_uncertainty is None and response_variance is None:
        raise ValueError("give frf_uncertainty and/or response_variance: nothing is uncertain")
    if "validation" in regularisation:
        raise ValueError("validation channels are not part of the propagation; validate the forces separately")
    f = tpa.identify_forces(frf, responses, indicators=indicators, forces=forces, threads=threads, **regularisation)
    ind, fl = list(f.indicators), list(f.labels)
    H = frf.sel(ind, fl)
    nf, mi, nfo = H.data.shape
    th = int(threads) if threads is not None else _core.available_threads()
    # X at the chosen parameter: the (now linear) inversion of unit responses, in Rust
    fixed = dict(regularisation)
    method = f.info.method
    for k in ("choice", "lam", "rank", "noise", "relative_noise", "tau", "bands"):
        fixed.pop(k, None)
    if method == "tikhonov":
        fixed.update(method="tikhonov", lam=f.info.parameter)
    elif method == "tsvd":
        fixed.update(method="tsvd", rank=f.info.parameter)
    unit = Operating.from_validated(frf.freq, np.broadcast_to(np.eye(mi, dtype=complex), (nf, mi, mi)).copy(),
                                    tuple(ind), tuple(f"e{j}" for j in range(mi)), "spectra", responses.quantity)
    X = tpa.identify_forces(H, unit, indicators=ind, forces=fl, threads=threads, **fixed).values  # (nf, n, m)
    X2 = _c(np.abs(X) ** 2)
    fv = f.values
    nc = fv.shape[2]
    var = np.zeros(fv.shape)
    if response_variance is not None:
        u_all = responses.sel(ind).data
        try:
            vu = np.broadcast_to(np.asarray(response_variance, dtype=float), u_all.shape)
        except ValueError:
            raise ValueError(f"response_variance has shape {np.shape(response_variance)}; it must broadcast to "
                             f"the indicators' spectra {u_all.shape} (lines, channels, cases)") from None
        if np.any(np.isnan(vu)) or np.any(vu < 0):
            idx = tuple(int(i) for i in np.argwhere(np.isnan(vu) | (vu < 0))[0])
            raise ValueError(f"response_variance is negative or NaN at (line, channel, case) {idx}")
        var += _core.predict(X2, _c(vu), False, th).real
    if frf_uncertainty is not None:
        u = frf_uncertainty if isinstance(frf_uncertainty, FRFUncertainty) else FRFUncertainty(frf_uncertainty)
        if u.shape != frf.data.shape:
            raise ValueError(f"frf_uncertainty has shape {u.shape}; the FRF has {frf.data.shape}")
        op = {x: k for k, x in enumerate(frf.outputs)}
        ip = {x: k for k, x in enumerate(frf.inputs)}
        vH = u.variance[:, [op[x] for x in ind]][:, :, [ip[x] for x in fl]]      # (nf, m, n) gather: glue
        var += _sandwich_variance(X2, vH, np.abs(fv) ** 2, th)
        if method == "pinv":
            r = responses.sel(ind).data - _core.predict(readable(H.data), readable(fv), False, th)
            G = _core.predict(_c(X), _c(np.conj(X).transpose(0, 2, 1)), False, th)   # (HᴴH)⁻¹ = X Xᴴ
            t = _core.predict(_c(vH.transpose(0, 2, 1)), _c(np.abs(r) ** 2), False, th)
            var += _core.predict(_c(np.abs(G) ** 2), t, False, th).real
    assert var.shape == (nf, nfo, nc)
    return ForceUncertainty(f, np.sqrt(var))


# ------------------------------------------------------------------ Monte Carlo
def _maps(part: _Part, p: int, q: int, sign: float) -> tuple[np.ndarray, ...]:
    """The part's rows and columns as CSR maps into ``G = [[D, x], [y, Cc]]``
    (rows: the ``p`` outputs then the constraints; columns: the ``q`` inputs
    then the constraints); the sign of a decoupled part on the rows."""
    rows = np.concatenate([part.E_o, part.B_r], axis=0) * sign     # (p + m, r)
    cols = np.concatenate([part.E_i.T, part.B_c], axis=0)          # (q + m, c)

    def csr(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = a.T                                                     # one row per entry of the block
        nz = t != 0
        ptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int64)
        to = np.nonzero(nz)[1].astype(np.int64)
        return ptr, to, np.ascontiguousarray(t[nz], dtype=float)

    return (*csr(rows), *csr(cols))


def monte_carlo(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str,
                uncertainty: Mapping[str, Any], n: int = 1000, seed: int | None = 0, *,
                q: Sequence[float] = (2.5, 50.0, 97.5), common_random_numbers: bool = False,
                keep_samples: bool = False, method: str | None = None, threads: int | None = None,
                options: SolveOptions | None = None, **solve: Any) -> MonteCarlo:
    """Monte Carlo statistics of the coupled FRF under the FRF errors of
    ``uncertainty`` (as :func:`propagate`), in one Rust call.

    Each sample perturbs every needed entry of each uncertain substructure
    (its rows at the outputs and interface, columns at the inputs and
    interface) by an independent complex circular Gaussian of variance
    ``E|δH|²``: the perturbation enters the blocks of the interface problem
    through the same signed Boolean maps as the FRF itself, and each
    (sample, line) is solved like a coupling line. A task is one line with
    all its samples, so mean, standard deviations and percentiles are
    computed in the core without holding the samples (``n × n_lines × p ×
    q``) unless ``keep_samples``.

    Parameters
    ----------
    n : int
        Samples (≥ 2).
    seed : int or None
        The random streams: sample ``s`` of line ``k`` has its own stream
        keyed by ``(seed, s, k)`` — the results do not depend on
        ``threads``. None draws a fresh seed.
    q : percent levels of the percentiles of ``|Y|``.
    common_random_numbers : bool
        One random pattern per sample for every line (keyed by ``(seed,
        s)``), scaled by each line's σ: each line's statistics are still
        exact, but the lines' Monte Carlo errors are correlated (smooth
        bands across frequency).
    keep_samples : keep the samples ``(n, n_lines, p, q)`` in the result.
    method, threads, options, **solve
        Solve options (``method="lu"`` by default).
    """
    import time

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2 (samples), got {n!r}")
    levels = tuple(float(x) for x in q)
    if any(not 0 <= x <= 100 for x in levels):
        raise ValueError(f"percentile levels q must be in [0, 100], got {levels}")
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0])
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64) or None, got {seed!r}")
    t0 = time.perf_counter()
    unc = _checked(asm, uncertainty)
    out_names, in_names = _names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    nominal = asm.couple(out_names, in_names, options=opts)
    C, X, Yy, D = asm.blocks(out_names, in_names, threads=opts.resolved_threads)
    p, qn = D.shape[1:]
    parts = []
    for part in _parts(asm, out_names, in_names, list(unc)):
        if not part.rows or not part.cols:
            continue
        sign = -1.0 if asm.is_negated(part.name) else 1.0
        std = np.ascontiguousarray(np.sqrt(_gathered(unc[part.name], part)))
        parts.append((*_maps(part, p, qn, sign), std, None, None, None))
    mean, std, mstd, pct, samples = _core.monte_carlo(C, X, Yy, D, parts, int(n), int(seed),
                                                      bool(common_random_numbers), list(levels),
                                                      bool(keep_samples), opts)
    return MonteCarlo(nominal, mean, std, mstd, pct, levels, int(n), time.perf_counter() - t0, samples)
