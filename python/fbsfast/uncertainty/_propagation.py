"""First-order propagation of FRF errors (the method: the package
docstring) through LM-FBS (:func:`propagate`), to the interface forces and
transmissibilities, response PSDs, path contributions, virtual points and
blocked forces; and its results (:class:`Propagated`,
:class:`ForceUncertainty`, :class:`Spread`, :class:`ContributionSpread`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core, tpa
from ..coupling.assembly import Assembly
from ..coupling.paths import path_contributions
from ..coupling.sensitivity import study_options
from ..coupling.vpt import VPT
from ..data._arrays import readable
from ..data.frf import FRF
from ..data.operating import Operating
from ..data.options import SolveOptions
from ..linalg import kernel
from ._frf_uncertainty import (
    CHUNK_BYTES,
    FRFUncertainty,
    amax,
    checked_array,
    linear_variance,
    moments,
    pow2,
    unit_exponent,
)
from ._parts import SEP, Part, checked_uncertainty, query_names, query_parts


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Propagated:
    """A coupled FRF ``frf`` (the nominal one) and its first-order standard
    deviation ``std`` ``(n_lines, p, q)``: ``σ = √(E|δY_C|²)`` of the
    complex circular error."""

    frf: FRF
    std: np.ndarray
    #: ``E[δy δyᴴ]`` ``(n_lines, p·q, p·q)`` of the flattened outputs × inputs
    #: (index ``o·q + i``), complex Hermitian; ``None`` unless requested
    covariance: np.ndarray | None = None

    @property
    def variance(self) -> np.ndarray:
        return self.std**2

    def correlation(self) -> np.ndarray:
        """The correlation coefficients ``cov_ab / (σ_a σ_b)`` ``(n_lines, p·q, p·q)``
        (needs ``covariance=True``; 0 where a σ is 0)."""
        if self.covariance is None:
            raise ValueError("no covariance: propagate with covariance=True")
        s = self.std.reshape(self.std.shape[0], -1)
        d = s[:, :, None] * s[:, None, :]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(d > 0, self.covariance / np.where(d > 0, d, 1.0), 0.0)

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


def _c(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.complex128)


def _exponent(a: np.ndarray) -> int:
    """The exponent ``e`` of the power of two ``2^e`` nearest the largest ``|re|``, ``|im|`` of ``a`` (0 for 0)."""
    top = amax(a) if a.size else 0.0
    return int(np.frexp(top)[1]) if top > 0 and np.isfinite(top) else 0


def _overflow(what: str, k: int) -> ValueError:
    return ValueError(f"{what}: the propagated standard deviation overflows float64 at line {k} although the "
                      "inputs are finite (an uncertainty far beyond a first-order model, or a near-singular "
                      "interface): check the uncertainty's level and the FRFs' units")


def _std(acc: np.ndarray, e: int, what: str = "uncertainty") -> np.ndarray:
    """``2^e √acc``: the std of moments held in units of ``4^e`` (finite, else a ValueError)."""
    sd = np.ldexp(np.sqrt(np.maximum(acc, 0.0)), e)
    bad = ~np.isfinite(sd)
    if bad.any():
        raise _overflow(what, int(np.argwhere(bad)[0][0]))
    return sd


def _cov(acc: np.ndarray, e: int, what: str = "uncertainty") -> np.ndarray:
    """``4^e acc``: a covariance held in units of ``4^e`` (finite, else a ValueError)."""
    c = pow2(acc, 2 * e)
    bad = ~np.isfinite(c)
    if bad.any():
        raise ValueError(f"{what}: the covariance overflows float64 at line {int(np.argwhere(bad)[0][0])} "
                         "(its std does not: propagate without covariance=True)")
    return c


def _as_model(value: Any, name: str) -> FRFUncertainty:
    """An :class:`FRFUncertainty`, or a variance array made one (its errors named ``name``)."""
    if isinstance(value, FRFUncertainty):
        return value
    try:
        return FRFUncertainty(value)
    except ValueError as e:
        raise ValueError(f"{name}: {e}") from None


def _sandwich_variance(L2: np.ndarray, var: np.ndarray, R2: np.ndarray, threads: int) -> np.ndarray:
    """``|L|² var |R|²`` per line: two per-line products in Rust."""
    t = _core.predict(_c(var), _c(R2), False, threads)
    return _core.predict(_c(L2), t, False, threads).real


def _right_factor(part: Part, b: np.ndarray) -> np.ndarray:
    """``R[c, i] = E_i − B_cᵀ b`` ``(n_lines, c, q)``: one GEMM over the stacked lines (glue)."""
    nf, m, q = b.shape
    bt = b.transpose(0, 2, 1).reshape(nf * q, m) @ part.B_c      # (nf·q, c)
    return part.E_i[None] - bt.reshape(nf, q, -1).transpose(0, 2, 1)


# ------------------------------------------------------------------ linear propagation
def propagate(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str,
              uncertainty: Mapping[str, Any], *, covariance: bool = False, method: str | None = None,
              threads: int | None = None, options: SolveOptions | None = None, **solve: Any) -> Propagated:
    """First-order standard deviation (and, on request, covariance) of the
    coupled FRF from ``inputs`` to ``outputs`` (labels, as
    :meth:`Assembly.couple`).

    Parameters
    ----------
    asm : Assembly
    outputs, inputs : labels
    uncertainty : {substructure: FRFUncertainty or variance array}
        The uncertain substructures (the others are exact); each variance
        has its FRF's shape. Gain errors (:class:`FRFUncertainty`
        ``output_gain``/``input_gain``) are propagated with their
        correlation.
    covariance : bool
        Also return the per-line covariance ``E[δy δyᴴ]`` of the flattened
        outputs × inputs ``(n_lines, p·q, p·q)`` (complex Hermitian).
    method, threads, options, **solve
        Solve options as :func:`fbsfast.sensitivity.sensitivity`
        (``method="lu"`` by default): the interface matrix must be
        invertible — a truncated pseudo-inverse has no such derivative.

    Returns
    -------
    Propagated
        ``frf`` (the nominal coupling), ``std`` ``(n_lines, p, q)`` and
        ``covariance`` (or ``None``).
    """
    unc = checked_uncertainty(asm, uncertainty)
    out_names, in_names = query_names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    frf, acc, e = _coupled_moments(asm, out_names, in_names, unc, opts, bool(covariance))
    if not covariance:
        return Propagated(frf, _std(acc, e))
    return Propagated(frf, _diag_std(acc, frf.data.shape, e), _cov(acc, e))


def _coupled_moments(asm: Assembly, out_names: list[str], in_names: list[str], unc: dict[str, FRFUncertainty],
                     opts: SolveOptions, covariance: bool) -> tuple[FRF, np.ndarray, int]:
    """The nominal coupling and the moments of ``δY_C = L δY R`` in units
    of ``4^e`` (:func:`~._frf_uncertainty.unit_exponent`; ``L`` and ``R``
    are dimensionless): ``(frf, acc, e)``."""
    Yc, a, b = asm.adjoints(out_names, in_names, options=opts)       # one factorisation per line, blocks in place
    nf, p, m = a.shape
    q = b.shape[2]
    e = unit_exponent(unc.values())
    acc = np.zeros((nf, p * q, p * q), dtype=complex) if covariance else np.zeros((nf, p, q))
    for part in query_parts(asm, out_names, in_names, list(unc)):
        # L[o, r] = E_o − a B_r: one GEMM over the stacked lines (glue)
        L = part.E_o[None] - (a.reshape(nf * p, m) @ part.B_r).reshape(nf, p, -1)
        R = _right_factor(part, b)
        acc += moments(unc[part.name], part, L, R, covariance, e)
    frf = FRF.from_validated(asm.freq, Yc, tuple(out_names), tuple(in_names), asm.quantity)
    return frf, acc, e


def propagate_forces(asm: Assembly, inputs: Sequence[str] | str, uncertainty: Mapping[str, Any], *,
                     method: str | None = None, threads: int | None = None, options: SolveOptions | None = None,
                     **solve: Any) -> tuple[np.ndarray, np.ndarray]:
    """The interface forces per unit input ``λ = Z (B Y)[:, inputs]``
    ``(n_lines, m, q)`` (:meth:`Assembly.forces`, the interface force
    transmissibility) and their first-order standard deviation, from
    ``δλ = Z B δY R`` (gain errors included). Options as :func:`propagate`.
    Returns ``(λ, std)``."""
    unc = checked_uncertainty(asm, uncertainty)
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    lam, var, e = _force_moments(asm, in_names, unc, opts, False)
    return lam, _std(var, e)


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

    if not isinstance(responses, Operating) or responses.is_csd:
        raise ValueError("responses must be an fbsfast.Operating of spectra (kind='spectra'); a CSD's error "
                         "is not modelled here")
    if frf_uncertainty is None and response_variance is None:
        raise ValueError("give frf_uncertainty and/or response_variance: nothing is uncertain")
    if "validation" in regularisation:
        raise ValueError("validation channels are not part of the propagation; validate the forces separately")
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be a labelled fbsfast.FRF, got {type(frf).__name__}")
    # the arguments are checked before any work (finite, real, >= 0; shapes below)
    rv = None if response_variance is None else checked_array(response_variance, "response_variance",
                                                               where="(line, channel, case)")
    u = None
    if frf_uncertainty is not None:
        u = _as_model(frf_uncertainty, "frf_uncertainty")
        if u.has_gains:
            raise ValueError("frf_uncertainty has gain errors; blocked forces propagate the independent part only")
        if u.shape != frf.data.shape:
            raise ValueError(f"frf_uncertainty has shape {u.shape}; the FRF has {frf.data.shape}")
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
    # every factor enters scaled by its own power of two (X has the FRF's inverse scale, the variances the
    # square of the errors'): the terms are summed in units of 4^E, so no square under- or overflows
    fv = f.values
    nc = fv.shape[2]
    ex = _exponent(X)
    Xs = pow2(X, -ex)
    X2 = _c(np.abs(Xs) ** 2)
    terms = []                                                 # (variance in units of 4^e, e)
    if rv is not None:
        u_all = responses.sel(ind).data
        try:
            vu = np.broadcast_to(rv, u_all.shape)
        except ValueError:
            raise ValueError(f"response_variance has shape {rv.shape}; it must broadcast to the indicators' "
                             f"spectra {u_all.shape} (lines, channels, cases)") from None
        terms.append(_scaled_term(X2, vu, ex, th))
    if u is not None:
        op = {x: k for k, x in enumerate(frf.outputs)}
        ip = {x: k for k, x in enumerate(frf.inputs)}
        sH = u.std[:, [op[x] for x in ind]][:, :, [ip[x] for x in fl]]        # (nf, m, n) gather: glue
        eh, ef = _exponent(sH), _exponent(fv)
        vH = np.square(pow2(sH, -eh))
        terms.append((_sandwich_variance(X2, vH, np.abs(pow2(fv, -ef)) ** 2, th), ex + eh + ef))
        if method == "pinv":
            r = responses.sel(ind).data - _core.predict(readable(H.data), readable(fv), False, th)
            er = _exponent(r)
            G = _core.predict(_c(Xs), _c(np.conj(Xs).transpose(0, 2, 1)), False, th)   # (HᴴH)⁻¹ = X Xᴴ (/4^ex)
            t = _core.predict(_c(vH.transpose(0, 2, 1)), _c(np.abs(pow2(r, -er)) ** 2), False, th)
            terms.append((_core.predict(_c(np.abs(G) ** 2), t, False, th).real, 2 * ex + eh + er))
    # the common unit from the largest term actually present (an all-zero term must not set it)
    E = max((e + int(np.frexp(np.sqrt(t.max()))[1]) for t, e in terms if t.size and t.max() > 0), default=0)
    var = sum(np.ldexp(t, 2 * (e - E)) for t, e in terms)
    assert var.shape == (nf, nfo, nc)
    return ForceUncertainty(f, _std(var, E, "the blocked forces' uncertainty"))


def _scaled_term(X2: np.ndarray, vu: np.ndarray, ex: int, th: int) -> tuple[np.ndarray, int]:
    """``|X|² var u`` per line and case with ``|X/2^ex|²`` given: in units of ``4^e``."""
    eu = int(np.frexp(float(np.sqrt(vu.max())))[1]) if vu.size and vu.max() > 0 else 0
    return _core.predict(X2, _c(np.ldexp(vu, -2 * eu)), False, th).real, ex + eu


# ------------------------------------------------------------------ the rest of the chain
@dataclass(frozen=True)
class Spread:
    """A first-order propagated quantity: its nominal ``value``, ``std``
    ``σ = √(E|δ|²)`` of the same shape and, on request, ``covariance``.
    ``circular``: the error is complex circular (a linear image of the FRF
    errors: ``|value|`` has the std ``σ/√2``) or not (an auto-spectrum, a
    real quantity: ``σ``)."""

    value: np.ndarray
    std: np.ndarray
    covariance: np.ndarray | None = None
    circular: bool = True

    def band(self, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` magnitudes ``|value| ∓ k σ/√2`` (``∓ k σ`` for a
        non-circular error; lower clipped at 0)."""
        m = np.abs(self.value)
        d = k * self.std / (np.sqrt(2.0) if self.circular else 1.0)
        return np.maximum(m - d, 0.0), m + d


@dataclass(frozen=True)
class ContributionSpread:
    """Path contributions (:class:`fbsfast.coupling.PathContributions`) and the
    first-order std of each: ``total_std``, ``direct_std`` ``(n_lines,)``,
    ``by_pair_std`` ``(n_lines, n_pairs)``, ``by_connection_std``
    ``(n_lines, n_connections)`` (complex circular errors: a band is
    ``|c| ± k σ/√2``)."""

    contributions: Any
    total_std: np.ndarray
    direct_std: np.ndarray
    by_pair_std: np.ndarray
    by_connection_std: np.ndarray


def _diag_std(cov: np.ndarray, shape: tuple[int, ...], e: int = 0) -> np.ndarray:
    """The std of a covariance's diagonal held in units of ``4^e``."""
    return _std(np.einsum("nii->ni", cov).real, e).reshape(shape)


def _force_moments(asm: Assembly, in_names: list[str], unc: dict[str, FRFUncertainty], opts: SolveOptions,
                   cov: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """``λ`` ``(n_lines, m, q)`` and the moments of ``δλ = Z B δY R`` in
    units of ``4^e``: ``(λ, acc, e)`` (``Z B`` has the FRFs' inverse scale:
    it enters scaled by its own power of two)."""
    th = opts.resolved_threads
    m = asm.n_pairs
    sub0 = in_names[0].partition(SEP)[0]   # any output will do for the blocks: λ needs none
    out0 = [f"{sub0}{SEP}{asm.substructure(sub0).outputs[0]}"]
    _Yc, _a, b = asm.adjoints(out0, in_names, options=opts)       # b = Cc⁻¹ y, the blocks read in place
    C = asm.blocks(out0, in_names, threads=th)[0]                 # Cc itself, for Z B_r below
    parts = query_parts(asm, [], in_names, list(unc))
    # Z B_r for every part in one kernel call: I · C⁻¹ · [B_r …] (Rust)
    widths = [p.B_r.shape[1] for p in parts]
    ZB = kernel(np.eye(m, dtype=complex), C, np.concatenate([p.B_r for p in parts], axis=1).astype(complex),
                options=opts)
    nf, _, q = b.shape
    eu, ez = unit_exponent(unc.values()), _exponent(ZB)
    ZB = pow2(ZB, -ez)
    acc = np.zeros((nf, m * q, m * q), dtype=complex) if cov else np.zeros(b.shape)
    o = 0
    for part, w in zip(parts, widths):
        acc += moments(unc[part.name], part, ZB[:, :, o:o + w], _right_factor(part, b), cov, eu)
        o += w
    return b, acc, eu + ez


def propagate_transmissibility(asm: Assembly, inputs: Sequence[str] | str, uncertainty: Mapping[str, Any], *,
                               kind: str = "force", outputs: Sequence[str] | str | None = None,
                               covariance: bool = False, method: str | None = None, threads: int | None = None,
                               options: SolveOptions | None = None, **solve: Any) -> Propagated:
    """First-order std (and covariance) of a transmissibility of
    :mod:`fbsfast.coupling.paths`.

    ``kind="force"``: the interface force transmissibility
    (:func:`fbsfast.coupling.paths.transmissibility`, outputs the pairs), ``δλ = Z B δY R``.
    ``kind="motion"``: :func:`fbsfast.coupling.paths.motion_transmissibility`
    ``T = Y_C[o, i] Y_C[i, i]⁻¹`` of ``outputs`` per unit motion at the
    ``inputs``; the rows share the FRF errors, so ``δT = (δY_C[o, i] −
    T δY_C[i, i]) Y_C[i, i]⁻¹`` is taken through the joint covariance of
    ``δY_C`` on the rows ``o ∪ i`` (:func:`propagate` with
    ``covariance=True``): ``cov T = J cov(Y_C) Jᴴ``,
    ``J = (S_o − T S_i) ⊗ Y_C[i, i]⁻ᵀ`` per line (``Y_C[i, i]`` must be
    invertible). Options as :func:`propagate`.
    """
    unc = checked_uncertainty(asm, uncertainty)
    if kind not in ("force", "motion"):
        raise ValueError(f"kind must be 'force' or 'motion', got {kind!r}")
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    if kind == "force":
        if outputs is not None:
            raise ValueError("the interface force transmissibility has the pairs as outputs: give no outputs "
                             "(or kind='motion')")
        lam, acc, e = _force_moments(asm, in_names, unc, opts, covariance)
        frf = FRF.from_validated(asm.freq, lam, tuple(asm.pair_labels), tuple(in_names), "receptance")
        if not covariance:
            return Propagated(frf, _std(acc, e))
        return Propagated(frf, _diag_std(acc, lam.shape, e), _cov(acc, e))
    if outputs is None:
        raise ValueError("kind='motion' needs outputs (the responses per unit motion at the inputs)")
    _, out_names = asm.dof_indices(outputs, "output")
    frf, cov, e = _motion_moments(asm, out_names, in_names, unc, opts)
    return Propagated(frf, _diag_std(cov, frf.data.shape, e), _cov(cov, e) if covariance else None)


def _motion_moments(asm: Assembly, out_names: list[str], in_names: list[str], unc: dict[str, FRFUncertainty],
                    opts: SolveOptions) -> tuple[FRF, np.ndarray, int]:
    """The motion transmissibility and its covariance in units of ``4^e``: ``(frf, cov, e)``."""
    _, as_outputs = asm.dof_indices(in_names, "output")      # the inputs' driving points are needed
    rows = list(dict.fromkeys(out_names + as_outputs))
    full, Cy, e = _coupled_moments(asm, rows, in_names, unc, opts, True)       # Cy in units of 4^e
    Y = full.data
    nf, n, q = Y.shape
    io = [rows.index(x) for x in out_names]
    ii = [rows.index(x) for x in as_outputs]
    p = len(io)
    Yinv = np.linalg.inv(Y[:, ii, :])                          # (q, q) per line (numpy glue)
    T = Y[:, io, :] @ Yinv
    A = -(T @ np.eye(n)[ii])                                    # S_o − T S_i  (nf, p, n)
    A[:, np.arange(p), io] += 1.0
    J = np.einsum("nok,nli->noikl", A, Yinv).reshape(nf, p * q, n * q)
    ej = _exponent(J)                                           # J has the FRFs' inverse scale
    J = pow2(J, -ej)
    cov = J @ Cy @ np.conj(J.transpose(0, 2, 1))
    return FRF.from_validated(asm.freq, T, tuple(out_names), tuple(in_names), asm.quantity), cov, e + ej


def propagate_response_psd(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str, psd: Any,
                           uncertainty: Mapping[str, Any], *, excitation: str = "force", covariance: bool = False,
                           method: str | None = None, threads: int | None = None,
                           options: SolveOptions | None = None, **solve: Any) -> Spread:
    """First-order std of the response PSD matrices ``S = H S_in Hᴴ``
    (:func:`fbsfast.coupling.paths.response_psd`; ``H = Y_C``, or the motion
    transmissibility for ``excitation="motion"``), the input PSD ``psd``
    ``(n_lines, q, q)`` or ``(n_lines, q)`` held exact.

    ``δS = δH S_in Hᴴ + H S_in δHᴴ`` is linear in ``δH`` and its conjugate;
    with ``z = vec δH`` circular (``E z zᵀ = 0``) ``cov S = J₁ C J₁ᴴ +
    J₂ C̄ J₂ᴴ`` from the covariance ``C`` of ``H``. Returns a
    :class:`Spread` ``(n_lines, p, p)`` (``circular=False``: an auto-PSD's
    error is real; ``covariance`` ``(n_lines, p², p²)`` on request).
    """
    if excitation not in ("force", "motion"):
        raise ValueError(f"excitation must be 'force' or 'motion', got {excitation!r}")
    unc = checked_uncertainty(asm, uncertainty)
    out_names, in_names = query_names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    S_in = checked_array(psd, "psd", complex_ok=True, nonnegative=False)
    if excitation == "force":
        P, C, e = _coupled_moments(asm, out_names, in_names, unc, opts, True)    # C in units of 4^e
    else:
        P, C, e = _motion_moments(asm, out_names, in_names, unc, opts)
    H = P.data
    nf, p, q = H.shape
    if S_in.shape == (nf, q):
        S_in = S_in[:, :, None] * np.eye(q)[None]
    if S_in.shape != (nf, q, q):
        raise ValueError(f"psd has shape {S_in.shape}, expected ({nf}, {q}, {q}) or ({nf}, {q})")
    Hh = np.conj(H.transpose(0, 2, 1))
    S = H @ S_in @ Hh
    M, N = S_in @ Hh, H @ S_in                                  # (q, p), (p, q)
    eye = np.eye(p)
    ej = max(_exponent(M), _exponent(N))                        # J₁, J₂ have the scale of S_in H
    M, N = pow2(M, -ej), pow2(N, -ej)
    J1 = np.einsum("uw,niv->nuvwi", eye, M).reshape(nf, p * p, p * q)
    J2 = np.einsum("vw,nui->nuvwi", eye, N).reshape(nf, p * p, p * q)
    cov = J1 @ C @ np.conj(J1.transpose(0, 2, 1)) + J2 @ np.conj(C) @ np.conj(J2.transpose(0, 2, 1))
    e += ej
    return Spread(S, _diag_std(cov, S.shape, e), _cov(cov, e) if covariance else None, circular=False)


def propagate_contributions(asm: Assembly, output: str, inputs: Sequence[str] | str, spectrum: Any,
                            uncertainty: Mapping[str, Any], *, method: str | None = None,
                            threads: int | None = None, options: SolveOptions | None = None,
                            **solve: Any) -> ContributionSpread:
    """Path contributions to ``output`` (:func:`fbsfast.coupling.paths.path_contributions`)
    for the input spectra ``spectrum`` ``(n_lines, q)`` (exact) and the
    first-order std of each contribution, of each connection's sum, of the
    direct part and of the total.

    The contribution of pair ``k`` is ``c_k = −x_k (λ f)_k`` with
    ``x = (Y Bᵀ)[o, :]`` (uncoupled) and ``λ = Z B Y R``-derived interface
    forces, so ``δc_k = −(δY[o, :] B_kᵀ (λ f)_k + x_k (Z B)_k δY R f)``:
    a linear form ``Σ_jl G_kjl δY_jl`` per substructure whose variance is
    ``Σ_jl |G_kjl|² var_jl`` (plus the gains); a connection's or the
    total's ``G`` is the sum of its pairs' (the direct part ``Y[o, i] f``
    added to the total), so their std carries the pairs' correlation.
    Cost per line ``∝ n_pairs · rows · columns`` (numpy, in line chunks).
    """

    unc = checked_uncertainty(asm, uncertainty)
    qual = asm.dof_indices([output], "output")[1][0]
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    th = opts.resolved_threads
    f = checked_array(spectrum, "spectrum", complex_ok=True, nonnegative=False).astype(complex, copy=False)
    nf, q = asm.freq.size, len(in_names)
    if f.size != nf * q:
        raise ValueError(f"spectrum has shape {f.shape}; it must be (n_lines, n_inputs) = ({nf}, {q})")
    pc = path_contributions(asm, qual, in_names, spectrum, options=opts)
    lam, x, _d, _ = asm.forces(in_names, outputs=[qual], options=opts)
    nf, m, q = lam.shape
    # the coefficients G have the spectrum's scale: formed with 2^-es f, the moments in units of 4^(eu+es)
    es, eu = _exponent(f), unit_exponent(unc.values())
    f = pow2(f.reshape(nf, q), -es)
    lf = np.einsum("nkq,nq->nk", lam, f)
    C = asm.blocks([qual], in_names, threads=th)[0]
    sizes = [len(c.a_dofs) for c in asm.connections]
    W = np.zeros((len(sizes), m))                              # pairs -> connections
    for j, (a, s) in enumerate(zip(np.cumsum([0] + sizes[:-1]), sizes)):
        W[j, a:a + s] = 1.0
    nq = m + len(sizes) + 2                                    # pairs, connections, direct, total
    var = np.zeros((nf, nq))
    for part in query_parts(asm, [qual], in_names, list(unc)):
        r, c = len(part.rows), len(part.cols)
        ZB = kernel(np.eye(m, dtype=complex), C, part.B_r.astype(complex), options=opts)    # (nf, m, r) (Rust)
        Rf = np.einsum("ncq,nq->nc", _right_factor(part, lam), f)
        eo, ef = part.E_o[0], np.einsum("cq,nq->nc", part.E_i, f)
        step = max(1, min(nf, CHUNK_BYTES * 4 // max(16 * nq * r * c, 1)))
        for a0 in range(0, nf, step):
            sl = slice(a0, min(nf, a0 + step))
            G = np.empty((sl.stop - a0, nq, r, c), dtype=complex)
            Gp = G[:, :m]
            Gp[...] = -(eo[None, None, :, None] * (part.B_c[None] * lf[sl, :, None])[:, :, None, :])
            Gp -= (x[sl, 0, :, None] * ZB[sl])[:, :, :, None] * Rf[sl, None, None, :]
            G[:, m:m + len(sizes)] = np.einsum("jk,nkrc->njrc", W, Gp)
            G[:, -2] = eo[None, :, None] * ef[sl, None, :]
            G[:, -1] = Gp.sum(axis=1) + G[:, -2]
            var[sl] += linear_variance(unc[part.name], part, G, sl, eu)
    sd = _std(var, eu + es)
    return ContributionSpread(pc, sd[:, -1], sd[:, -2], sd[:, :m], sd[:, m:m + len(sizes)])


def propagate_vpt(vpt: Any, frf: FRF, uncertainty: Any, *, covariance: bool = False) -> Propagated:
    """First-order std (and covariance) of a virtual point transformation
    ``Y_q = T_u Y T_fᵀ`` (:meth:`fbsfast.VPT.transform`) of a measured
    ``frf`` with the error model ``uncertainty`` (its shape), the
    transformations held fixed: ``var Y_q = |A_u|² var |A_f|²ᵀ`` per line
    for independent errors (:meth:`fbsfast.VPT.operators`: ``T_u``, ``T_f``
    and the passed-through channels; per line with per-line weights), the
    gain errors as in :func:`propagate`."""

    if not isinstance(vpt, VPT):
        raise ValueError(f"vpt must be an fbsfast.VPT, got {type(vpt).__name__}")
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be a labelled fbsfast.FRF, got {type(frf).__name__}")
    u = _as_model(uncertainty, "uncertainty")
    if u.shape != frf.data.shape:
        raise ValueError(f"uncertainty has shape {u.shape}; the FRF has {frf.data.shape} (lines, outputs, inputs)")
    Yq = vpt.transform(frf)                                    # checks the labels and the lines
    op = {x: k for k, x in enumerate(frf.outputs)}
    ip = {x: k for k, x in enumerate(frf.inputs)}
    rows = [op[x] for x in vpt.channels.labels]
    cols = [ip[x] for x in vpt.impacts.labels]
    Au, Af = vpt.operators()
    nf = frf.data.shape[0]
    Lf = np.broadcast_to(Au, (nf,) + Au.shape[-2:])
    R = np.broadcast_to(np.swapaxes(Af, -1, -2), (nf, Af.shape[-1], Af.shape[-2]))
    empty = np.zeros((0, 0))
    part = Part("vpt", list(vpt.channels.labels), list(vpt.impacts.labels), rows, cols, empty, empty, empty, empty)
    e = unit_exponent([u])
    acc = moments(u, part, Lf, R, covariance, e)
    if not covariance:
        return Propagated(Yq, _std(acc, e))
    return Propagated(Yq, _diag_std(acc, Yq.data.shape, e), _cov(acc, e))
