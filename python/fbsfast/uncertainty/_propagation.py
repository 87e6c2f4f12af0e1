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
from ._frf_uncertainty import CHUNK_BYTES, FRFUncertainty, linear_variance, moments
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
    Yc, a, b = asm.adjoints(out_names, in_names, options=opts)       # one factorisation per line, blocks in place
    nf, p, m = a.shape
    q = b.shape[2]
    acc = np.zeros((nf, p * q, p * q), dtype=complex) if covariance else np.zeros((nf, p, q))
    for part in query_parts(asm, out_names, in_names, list(unc)):
        # L[o, r] = E_o − a B_r: one GEMM over the stacked lines (glue)
        L = part.E_o[None] - (a.reshape(nf * p, m) @ part.B_r).reshape(nf, p, -1)
        R = _right_factor(part, b)
        acc += moments(unc[part.name], part, L, R, covariance)
    frf = FRF.from_validated(asm.freq, Yc, tuple(out_names), tuple(in_names), asm.quantity)
    if not covariance:
        return Propagated(frf, np.sqrt(acc))
    var = np.maximum(np.einsum("nii->ni", acc).real, 0.0).reshape(nf, p, q)
    return Propagated(frf, np.sqrt(var), acc)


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
    lam, var = _force_moments(asm, in_names, unc, opts, False)
    return lam, np.sqrt(var)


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
        if u.has_gains:
            raise ValueError("frf_uncertainty has gain errors; blocked forces propagate the independent part only")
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


def _diag_std(cov: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return np.sqrt(np.maximum(np.einsum("nii->ni", cov).real, 0.0)).reshape(shape)


def _force_moments(asm: Assembly, in_names: list[str], unc: dict[str, FRFUncertainty], opts: SolveOptions,
                   cov: bool) -> tuple[np.ndarray, np.ndarray]:
    """``λ`` ``(n_lines, m, q)`` and the moments of ``δλ = Z B δY R``."""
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
    acc = np.zeros((nf, m * q, m * q), dtype=complex) if cov else np.zeros(b.shape)
    o = 0
    for part, w in zip(parts, widths):
        acc += moments(unc[part.name], part, ZB[:, :, o:o + w], _right_factor(part, b), cov)
        o += w
    return b, acc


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
        lam, acc = _force_moments(asm, in_names, unc, opts, covariance)
        frf = FRF.from_validated(asm.freq, lam, tuple(asm.pair_labels), tuple(in_names), "receptance")
        if not covariance:
            return Propagated(frf, np.sqrt(acc))
        return Propagated(frf, _diag_std(acc, lam.shape), acc)
    if outputs is None:
        raise ValueError("kind='motion' needs outputs (the responses per unit motion at the inputs)")
    _, out_names = asm.dof_indices(outputs, "output")
    _, as_outputs = asm.dof_indices(in_names, "output")      # the inputs' driving points are needed
    rows = list(dict.fromkeys(out_names + as_outputs))
    full = propagate(asm, rows, in_names, unc, covariance=True, options=opts)
    Y, Cy = full.frf.data, full.covariance
    nf, n, q = Y.shape
    io = [rows.index(x) for x in out_names]
    ii = [rows.index(x) for x in as_outputs]
    p = len(io)
    Yinv = np.linalg.inv(Y[:, ii, :])                          # (q, q) per line (numpy glue)
    T = Y[:, io, :] @ Yinv
    A = -(T @ np.eye(n)[ii])                                    # S_o − T S_i  (nf, p, n)
    A[:, np.arange(p), io] += 1.0
    J = np.einsum("nok,nli->noikl", A, Yinv).reshape(nf, p * q, n * q)
    cov = J @ Cy @ np.conj(J.transpose(0, 2, 1))
    frf = FRF.from_validated(asm.freq, T, tuple(out_names), tuple(in_names), asm.quantity)
    return Propagated(frf, _diag_std(cov, T.shape), cov if covariance else None)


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
    solve_kw = dict(method=method, threads=threads, options=options, **solve)
    if excitation == "force":
        P = propagate(asm, outputs, inputs, uncertainty, covariance=True, **solve_kw)
    else:
        P = propagate_transmissibility(asm, inputs, uncertainty, kind="motion", outputs=outputs, covariance=True,
                                       **solve_kw)
    H, C = P.frf.data, P.covariance
    nf, p, q = H.shape
    S_in = np.asarray(psd, dtype=complex)
    if S_in.shape == (nf, q):
        S_in = S_in[:, :, None] * np.eye(q)[None]
    if S_in.shape != (nf, q, q):
        raise ValueError(f"psd has shape {S_in.shape}, expected ({nf}, {q}, {q}) or ({nf}, {q})")
    Hh = np.conj(H.transpose(0, 2, 1))
    S = H @ S_in @ Hh
    M, N = S_in @ Hh, H @ S_in                                  # (q, p), (p, q)
    eye = np.eye(p)
    J1 = np.einsum("uw,niv->nuvwi", eye, M).reshape(nf, p * p, p * q)
    J2 = np.einsum("vw,nui->nuvwi", eye, N).reshape(nf, p * p, p * q)
    cov = J1 @ C @ np.conj(J1.transpose(0, 2, 1)) + J2 @ np.conj(C) @ np.conj(J2.transpose(0, 2, 1))
    return Spread(S, _diag_std(cov, S.shape), cov if covariance else None, circular=False)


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
    pc = path_contributions(asm, qual, in_names, spectrum, options=opts)
    lam, x, _d, _ = asm.forces(in_names, outputs=[qual], options=opts)
    nf, m, q = lam.shape
    f = np.asarray(spectrum, dtype=complex).reshape(nf, q)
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
            var[sl] += linear_variance(unc[part.name], part, G, sl)
    sd = np.sqrt(var)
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
    u = uncertainty if isinstance(uncertainty, FRFUncertainty) else FRFUncertainty(uncertainty)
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
    acc = moments(u, part, Lf, R, covariance)
    if not covariance:
        return Propagated(Yq, np.sqrt(acc))
    return Propagated(Yq, _diag_std(acc, Yq.data.shape), acc)
