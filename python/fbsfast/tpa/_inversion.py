"""The identification of forces from operating responses: the kernel
:func:`identify_forces` (``f = H⁺ u`` per line, weighted and regularised, in
one Rust call) and the four procedures on it, :func:`blocked_forces`,
:func:`free_velocity`, :func:`interface_forces` and :func:`pseudo_forces`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import _core
from ..data import dofs, weighting
from ..data._arrays import readable
from ..data._scaled import line_norms
from ..data.frf import FRF
from ..data.operating import RESPONSE_OF, Operating
from ._regularisation import Regularisation, band_index, regularisation
from ._results import Forces, InversionInfo


def _distinct(**lists: Any) -> None:
    """Each list of labels names each DoF once (a label and its reversed
    form are the same DoF): forces with a duplicated label could not be
    stored or read back as operating data."""
    for what, labels in lists.items():
        if labels is not None and not isinstance(labels, str):
            dofs.canonical(list(labels), f"{what} label")


def _per_line(value: Any, n_lines: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n_lines, float(a))
    if a.shape != (n_lines,):
        raise ValueError(f"{name} must be a number or one value per line ({n_lines}), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        k = int(np.flatnonzero(~np.isfinite(a) | (a < 0))[0])
        raise ValueError(f"{name} must be finite and >= 0 (line {k}: {a[k]!r})")
    return a


def _noise_target(noise: Any, relative_noise: Any, u: np.ndarray, csd: bool, tau: float,
                  w: np.ndarray | None = None) -> np.ndarray:
    """The discrepancy target ``τ ‖e‖`` per line from the noise level: the
    standard deviation of each response entry (``noise``: a number, per line
    ``(n_lines,)`` or per line and channel ``(n_lines, m)``; for a CSD the
    noise's auto-spectrum is ``noise²``), or relative to each entry (of the
    weighted responses ``u`` where weighted). With weights ``w`` ``(n_lines,
    m)`` the target is that of the weighted residual, ``τ ‖W^{1/2} e‖``."""
    nl, m = u.shape[0], u.shape[1]
    cases = 1 if csd else u.shape[2]
    with np.errstate(over="ignore", under="ignore"):
        if relative_noise is not None:
            r = float(relative_noise)   # a number >= 0: judged by Regularisation
            # ‖u‖ (a CSD: √tr S), in the data's units however large or small
            norm = line_norms(np.sqrt(np.maximum(np.einsum("kii->ki", u).real, 0.0))) if csd else line_norms(u)
            target, given = tau * r * norm, "tau * relative_noise * ||u||"
        else:
            a = np.asarray(noise, dtype=float)
            if a.ndim == 0 or a.shape == (nl,):
                a = np.broadcast_to(a.reshape(-1, 1) if a.ndim else a, (nl, m))
            if a.shape != (nl, m) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ValueError(f"noise must be >= 0: a number, (n_lines,) = ({nl},) or (n_lines, channels) = "
                                 f"({nl}, {m}), got shape {np.shape(noise)}")
            if w is not None:
                a = a * np.sqrt(w)
            target, given = tau * np.sqrt(cases) * line_norms(a), "tau * ||noise||"
    if not np.all(np.isfinite(target)):
        k = int(np.flatnonzero(~np.isfinite(target))[0])
        raise ValueError(f"the discrepancy target {given} is beyond the floating-point range on line {k}: "
                         f"lower tau, or give the noise level in the units of the responses")
    return target


def _weighted(h: np.ndarray, u: np.ndarray, csd: bool, w: np.ndarray | None, freq: np.ndarray, n_forces: int,
              method: str, indicators: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The weighted problem ``W^{1/2} H``, ``W^{1/2} u`` (CSD: ``W^{1/2} S
    W^{1/2}``) with each line's weights divided by their largest, and those
    normalised weights (None: uniform on every line, the unweighted problem
    itself — the given views, the same numbers). The scaling of the rows is
    elementwise numpy over the stack (copies of ``H`` and ``u``); the
    inversion stays one Rust call."""
    if w is None:
        return h, u, None
    top = w.max(axis=1)
    if np.any(top <= 0):
        k = int(np.flatnonzero(top <= 0)[0])
        raise ValueError(f"weights: line {k} ({freq[k]:g} Hz): every indicator has weight 0")
    if method == "pinv":
        kept = np.count_nonzero(w > 0, axis=1)
        if np.any(kept < n_forces):
            k = int(np.flatnonzero(kept < n_forces)[0])
            raise ValueError(f"weights: line {k} ({freq[k]:g} Hz): {int(kept[k])} indicators with weight > 0 for "
                             f"{n_forces} forces — under-determined there; regularise (method='tsvd' or "
                             f"'tikhonov') or keep more indicators (of {list(indicators)[:6]}…)")
    wn = w / top[:, None]
    if np.all(wn == 1.0):
        return h, u, None
    r = np.sqrt(wn)
    hw = h * r[:, :, None]
    # a CSD scaled by r_i r_j (a symmetric product: the weighted CSD stays exactly Hermitian)
    uw = u * (r[:, :, None] * r[:, None, :]) if csd else u * r[:, :, None]
    return hw, uw, wn


def identify_forces(frf: FRF, responses: Operating, *, indicators: Sequence[str] | None = None,
                    forces: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                    kind: str = "blocked", method: str | None = None, choice: str | None = None,
                    lam: Any = None, rank: Any = None, rcond: Any = None, noise: Any = None,
                    relative_noise: Any = None, tau: Any = None, bands: Any = None,
                    grid_min: Any = None, grid_points: Any = None,
                    options: Regularisation | None = None, threads: int | None = None,
                    weights: Any = None) -> Forces:
    """``f = H⁺ u`` per line with ``H = frf[indicators, forces]`` (the one
    kernel behind :func:`blocked_forces`, :func:`free_velocity`,
    :func:`interface_forces` and :func:`pseudo_forces`; see those).

    With ``weights`` the inversion is the weighted least-squares fit
    ``min ‖W(ω)^{1/2}(H f − u)‖`` (with Tikhonov ``+ λ²‖f‖²``): the rows of
    ``H`` and ``u`` (a CSD on both sides) are scaled by ``√w`` before the
    kernel, so the regularisation choice (GCV, L-curve, discrepancy) acts on
    the weighted problem and :attr:`InversionInfo.residual` reports the
    weighted residual. Each line's weights are relative: divided by their
    largest, so the most trusted indicator keeps the data's scale (the
    meaning of ``λ`` and of the noise level). Weights uniform over the
    indicators of every line are the unweighted problem, solved as such
    (the same numbers).

    Parameters
    ----------
    frf : FRF
        Transfer paths from the forces (inputs) to at least the indicator
        (and validation) channels (outputs).
    responses : Operating
        Operating spectra or CSD at (at least) the indicator channels.
    indicators : labels, optional
        Channels inverted (default: every response channel that is an
        output of ``frf``, less ``validation``).
    forces : labels, optional
        Force DoFs (default: ``frf.inputs``).
    validation : labels, optional
        Channels left out of the inversion and predicted for
        :attr:`Forces.validation`.
    method, choice, rcond, tau, bands, grid_min, grid_points, options, threads
        The :class:`Regularisation` (keywords replace the fields of ``options``;
        every name of :data:`fbsfast.tpa.KEYWORDS` is one of them).
    lam, rank : number or (n_lines,), optional
        A fixed Tikhonov ``λ`` or TSVD rank (sets ``method`` and ``choice="fixed"``).
    noise, relative_noise
        The noise level of the responses for ``choice="discrepancy"``
        (with ``weights``: the target is the weighted noise ``τ ‖W^{1/2} e‖``).
    weights : optional
        Trust in each indicator on each line (see :mod:`fbsfast.weighting`):
        a :class:`~fbsfast.weighting.LineWeights` (its channels picked by
        label, its lines checked against the FRF's), an ``(n_lines,
        n_indicators)`` array in the order of the indicators, or constants
        (a number, ``(n_indicators,)``, a label mapping: unlisted weigh 1).
        A weight of 0 leaves the indicator out on that line.
    """
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__} (couple an Assembly first, or "
                         "call blocked_forces with it)")
    if not isinstance(responses, Operating):
        raise ValueError(f"responses must be an fbsfast.Operating, got {type(responses).__name__}")
    reg = regularisation(options, method=method, choice=choice, lam=lam, rank=rank, rcond=rcond, tau=tau,
                         bands=bands, noise=noise, relative_noise=relative_noise, grid_min=grid_min,
                         grid_points=grid_points, threads=threads)
    responses.same_lines(frf.freq, "responses vs frf")
    want = RESPONSE_OF[frf.quantity]
    if responses.quantity not in (want, "mixed"):
        raise ValueError(f"the responses are {responses.quantity} but the FRF is a {frf.quantity} "
                         f"(its responses are {want}): convert one with FRF.to(...)")
    val = list(validation or [])
    outs = set(frf.outputs)
    if indicators is None:
        ind = [c for c in responses.channels if c in outs and c not in set(val)]
    else:
        ind = list(indicators)
    if not ind:
        raise ValueError("no indicator channel: the responses' channels are not outputs of the FRF")
    overlap = sorted(set(ind) & set(val))
    if overlap:
        raise ValueError(f"validation channels must be left out of the inversion; {overlap[:4]} are indicators too")
    fl = list(frf.inputs) if forces is None else list(forces)
    _distinct(forces=fl, indicator=ind, validation=val)
    H = frf.sel(ind, fl)
    H.require(what="transfer paths of the inversion")
    m, n = len(ind), len(fl)
    if m < n and reg.method == "pinv":
        raise ValueError(f"{m} indicator channels for {n} forces: the inversion is under-determined; give more "
                         "indicators than forces, or regularise (method='tsvd' or 'tikhonov')")
    u = responses.sel(ind)
    # views where the selection allows (the core reads any strides): no copy of the responses
    h = readable(H.data)
    ud = readable(u.data)
    csd = u.is_csd
    nl = frf.n_lines
    w = weighting.for_channels(weights, list(H.outputs), freq=frf.freq, what="weights")
    h, ud, wn = _weighted(h, ud, csd, w, frf.freq, n, reg.method, H.outputs)
    given = None
    if reg.lam is not None:
        given = _per_line(reg.lam, nl, "lam")
    elif reg.rank is not None:
        given = _per_line(reg.rank, nl, "rank")
        if np.any(given != np.round(given)) or np.any(given < 1):
            raise ValueError("rank must be a positive integer (or one per line)")
        if np.any(given > min(m, n)):
            k = int(np.flatnonzero(given > min(m, n))[0])
            raise ValueError(f"rank must be at most min(indicators, forces) = {min(m, n)} (the singular values "
                             f"there are), got {given[k]:.0f} on line {k}")
    elif reg.resolved_choice == "discrepancy":
        given = _noise_target(reg.noise, reg.relative_noise, ud, csd, reg.tau, wn)
    band = None
    if reg.bands is not None and reg.resolved_choice != "fixed":
        band = band_index(frf.freq, reg.bands)
    # one core call: with bands the parameter of each band is chosen there from its lines' curves
    f, rep = _core.identify_forces(h, ud, csd, reg, given, band)
    info = InversionInfo.from_report(frf.freq, rep, reg, band)
    data = Operating.from_validated(frf.freq, f, tuple(fl), u.cases, u.kind, "force")
    out = Forces(data, kind, tuple(ind), info, None, responses.quantity)
    if val:
        out.validation = out.validate(frf, responses, val, threads=threads)
    return out


def _system_frf(system: Any, outputs: Sequence[str], inputs: Sequence[str], threads: int | None) -> FRF:
    if isinstance(system, FRF):
        return system
    if hasattr(system, "couple"):
        return system.couple(list(outputs), list(inputs), threads=threads)
    raise ValueError(f"the system must be an FRF or an Assembly, got {type(system).__name__}")


def _channels(responses: Operating, indicators: Any, validation: Any) -> tuple[list[str], list[str]]:
    val = list(validation or [])
    ind = list(indicators) if indicators is not None else [c for c in responses.channels if c not in set(val)]
    return ind, val


def blocked_forces(system: Any, responses: Operating, interface: Sequence[str] | None = None, *,
                   indicators: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                   vpt: Any = None, **regularisation: Any) -> Forces:
    """In-situ blocked forces: ``f_bl = Y_C[ind, b]⁺ u[ind]`` per line.

    ``system`` is the assembled FRF (outputs ⊇ indicators, inputs = the
    interface ``b``) or an :class:`~fbsfast.Assembly` (coupled here for the
    indicators and validation channels from ``interface``). Indicators
    belong on the receiver side (the relation holds there), more of them
    than forces. ``vpt`` (a :class:`~fbsfast.vpt.VPT` whose impacts are the
    interface DoFs) identifies the forces at its virtual points' DoFs
    instead: ``Y_C[ind, b] T_f``. Regularisation keywords (and
    ``weights``, per line and indicator) as in :func:`identify_forces`.
    """
    ind, val = _channels(responses, indicators, validation)
    _distinct(interface=interface, indicator=ind, validation=val)
    if interface is None:
        if not isinstance(system, FRF):
            raise ValueError("interface= (the blocked-force DoFs) is needed with an Assembly")
        interface = list(system.inputs)
    frf = _system_frf(system, ind + val, interface, regularisation.get("threads"))
    if vpt is not None:
        frf = vpt.transform_inputs(frf.sel(ind + val, list(interface)), threads=regularisation.get("threads"))
        interface = list(frf.inputs)
    return identify_forces(frf, responses, indicators=ind, forces=list(interface), validation=val, kind="blocked",
                           **regularisation)


def free_velocity(source: FRF, free: Operating, interface: Sequence[str] | None = None,
                  **regularisation: Any) -> Forces:
    """Blocked forces from the free source: ``f_bl = Y_S[b, b]⁻¹ u_free``
    per line (``source``: the source's own FRF at its interface ``b``,
    free; ``free``: its operating responses there, unattached)."""
    b = list(source.inputs) if interface is None else list(interface)
    return identify_forces(source, free, indicators=b, forces=b, kind="blocked", **regularisation)


def interface_forces(receiver: FRF, responses: Operating, interface: Sequence[str] | None = None, *,
                     indicators: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                     **regularisation: Any) -> Forces:
    """Matrix inverse (classical TPA): the interface forces acting in
    operation, ``g = Y_R[ind, b]⁺ u[ind]`` from the passive receiver's FRFs
    (measured with the source removed). Path contributions follow from
    :meth:`Forces.contributions` on the same receiver."""
    ind, val = _channels(responses, indicators, validation)
    b = list(receiver.inputs) if interface is None else list(interface)
    return identify_forces(receiver, responses, indicators=ind, forces=b, validation=val, kind="interface",
                           **regularisation)


def pseudo_forces(system: Any, responses: Operating, points: Sequence[str], *,
                  indicators: Sequence[str] | None = None, validation: Sequence[str] | None = None,
                  **regularisation: Any) -> Forces:
    """Pseudo-forces: forces at accessible ``points`` of the source that
    reproduce the receiver's operating responses, ``f_ps = Y_C[ind, ps]⁺
    u[ind]`` (``system``: an FRF with inputs at the points, or an Assembly).
    They are equivalent for the receiver, not physical forces."""
    ind, val = _channels(responses, indicators, validation)
    _distinct(point=points, indicator=ind, validation=val)
    frf = _system_frf(system, ind + val, points, regularisation.get("threads"))
    return identify_forces(frf, responses, indicators=ind, forces=list(points), validation=val, kind="pseudo",
                           **regularisation)
