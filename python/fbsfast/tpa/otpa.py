"""Operational TPA (OTPA): transmissibilities from operating data alone.

No FRF is measured: reference indicators ``r`` (accelerations near the
mounts, or forces) and targets ``t`` (microphones) are recorded together in
many operating cases (runs, speeds, blocks), and per line the
transmissibility is the least-squares fit ``u_t = T u_r`` over the cases
(de Klerk & Ossipov, "Operational transfer path analysis: theory, guidelines
and tire noise application", MSSP 24, 2010; van der Seijs, de Klerk, Rixen,
MSSP 68–69, 2016, §6 "transmissibility-based TPA")::

    T = G_tr G_rr⁻¹,        G_rr = E[u_r u_rᴴ],  G_tr = E[u_t u_rᴴ]

**Cross-talk cancellation.** The references see the same sources through
several paths, so ``G_rr`` is nearly singular and its inverse amplifies
noise. Its principal components ``G_rr = U Λ Uᴴ`` (eigenvalues ``λ_i =
σ_i²``, ``σ_i`` the principal-component amplitudes; for spectra over cases
``U_r = U Σ Vᴴ`` and ``λ = σ²/n_cases``) are truncated to the ``k`` largest
— ``σ_i > rtol · σ_1`` or a fixed ``n_components`` — and ``T = G_tr U_k
Λ_k⁻¹ U_kᴴ``; for spectra this is ``T = U_t V_k Σ_k⁻¹ U_kᴴ`` (the same
number, ``G_tr G_rr⁺`` truncated). ``k`` is reported per line.

**Path contributions.** Each reference's share of each target, ``c_tj =
T_tj u_rj`` per case (CSD: the partial auto-spectrum ``Re(T_tj (G_rr
Tᴴ)_jt)``); they sum to the synthesised target ``T u_r`` (``T G_rr Tᴴ``)
to rounding. They are per *reference channel*, not per physical path: the
least-squares ``T`` is unique only on the span of the operating data, so
when fewer independent sources act than references, the split between
correlated references is not that of the physical paths (component TPA's
``Y[t, b_j] f_j``) — only the synthesis is. With force references excited
independently (as many independent sources as references) ``T`` is the FRF
``Y[t, r]`` itself and the contributions are the component-TPA ones.

**A missing path.** Leaving a path's reference out, ``T`` of the others
becomes ``T_rem = Y_rem + Y_miss G_{m,rem} G_{rem,rem}⁻¹``: the part of the
missing path coherent with the kept references is attributed to them, and
the rest, ``Y_miss (u_m − G_{m,rem} G_{rem,rem}⁻¹ u_rem)`` (the missing
reference's conditioned spectrum, Bendat & Piersol, *Random Data*, §7.3),
is lost from the synthesis: the synthesis error grows by its power,
:meth:`OTPA.error_db`. Data from fewer cases than references cannot
determine ``T`` (refused); a CSD that is not positive semi-definite is
refused with its line and eigenvalue.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import linalg
from ..data._scaled import pow2_exponent, times_pow2
from ..data.frf import check_same_lines
from ..data.operating import Operating
from ..measure import Spectra
from ..plots import otpa_figure
from ._results import Contributions

__all__ = ["otpa", "OTPA", "DEFAULT_RTOL", "PSD_RTOL"]

#: default relative threshold on the principal-component amplitudes: drops the numerically null ones
#: (a CSD squares the amplitudes: its rounding sits near 1e-8 of σ_1)
#: (set it to the noise level, 0.01–0.1, or give ``n_components``, for cross-talk cancellation)
DEFAULT_RTOL = 1e-6
#: the most negative eigenvalue a CSD may have, relative to its largest (rounding of averaging)
PSD_RTOL = 1e-8


@dataclass
class OTPA:
    """Operational transmissibilities and what they came from (see :func:`otpa`).

    ``T`` ``(n_lines, n_targets, n_references)``; ``n_components``
    ``(n_lines,)`` principal components kept per line; ``singular_values``
    ``(n_lines, n_references)`` the principal-component amplitudes ``σ_i =
    √λ_i`` of ``G_rr``, non-increasing; ``reference_data`` the references
    (spectra over cases, or their CSD ``G_rr``); ``target_data`` the
    measured targets (spectra, or the CSD rows ``G_tr`` with the target
    auto-spectra ``target_auto``); ``kind`` ``"spectra"`` or ``"csd"``.
    """

    freq: np.ndarray
    references: tuple[str, ...]
    targets: tuple[str, ...]
    T: np.ndarray
    n_components: np.ndarray
    singular_values: np.ndarray
    rtol: float | None
    fixed: int | None
    kind: str
    reference_data: np.ndarray
    target_data: np.ndarray
    target_auto: np.ndarray

    @property
    def n_lines(self) -> int:
        return int(self.freq.size)

    def __repr__(self) -> str:
        rule = f"n_components={self.fixed}" if self.fixed is not None else f"rtol={self.rtol:g}"
        return (f"OTPA({self.n_lines} lines, {len(self.references)} references -> {len(self.targets)} targets, "
                f"{self.kind}, {rule}: {int(self.n_components.min())}–{int(self.n_components.max())} components)")

    def synthesis(self) -> np.ndarray:
        """The synthesised targets: ``T u_r`` ``(n_lines, n_targets, n_cases)``
        (spectra) or the target CSD ``T G_rr Tᴴ`` ``(n_lines, n_targets,
        n_targets)``."""
        if self.kind == "spectra":
            return self.T @ self.reference_data
        return self.T @ self.reference_data @ self.T.conj().transpose(0, 2, 1)

    def synthesis_auto(self) -> np.ndarray:
        """The synthesised targets' power per line ``(n_lines, n_targets)``
        (spectra: mean ``|·|²`` over the cases)."""
        s = self.synthesis()
        if self.kind == "spectra":
            return np.mean(np.abs(s) ** 2, axis=2)
        return np.einsum("kii->ki", s).real.copy()

    def contributions(self, *, groups: dict[str, str] | None = None) -> Contributions:
        """Each reference's contribution to each target (a
        :class:`~fbsfast.tpa.Contributions` with the references as its
        paths): ``T_tj u_rj`` per case, or the partial auto-spectra
        ``Re(T_tj (G_rr Tᴴ)_jt)`` of a CSD; they sum to :meth:`synthesis`
        (its diagonal for a CSD). ``groups`` maps a reference to its group
        (default its node)."""
        T = self.T
        if self.kind == "spectra":
            part = T[:, :, :, None] * self.reference_data[:, None, :, :]
        else:
            GT = self.reference_data @ T.conj().transpose(0, 2, 1)     # (n_lines, n_ref, n_targets)
            part = (T * GT.transpose(0, 2, 1)).real
        lab = list(self.references)
        grp = [(groups or {}).get(x, x.rsplit(":", 1)[0]) for x in lab]
        return Contributions(self.freq, part, self.targets, tuple(lab), tuple(grp), self.kind == "csd")

    def error_db(self) -> np.ndarray:
        """The synthesis error per line and target ``(n_lines, n_targets)``:
        ``10 log10(P_synth / P_measured)`` dB."""
        tiny = np.finfo(float).tiny
        return 10 * np.log10(np.maximum(self.synthesis_auto(), tiny) / np.maximum(self.target_auto, tiny))

    def band_error_db(self, bands: Any) -> tuple[np.ndarray, np.ndarray]:
        """The synthesis error per band ``(n_bands, n_targets)`` in dB (band
        power synthesised over measured) and the band centres; ``bands``
        are edges in Hz, each band ``[lo, hi)`` holding at least one line."""
        edges = _edges(bands, self.freq)
        idx = np.digitize(self.freq, edges) - 1
        inside = (idx >= 0) & (idx < edges.size - 1)
        nb = edges.size - 1
        ps = np.zeros((nb, len(self.targets)))
        pm = np.zeros_like(ps)
        np.add.at(ps, idx[inside], self.synthesis_auto()[inside])
        np.add.at(pm, idx[inside], self.target_auto[inside])
        tiny = np.finfo(float).tiny
        return 10 * np.log10(np.maximum(ps, tiny) / np.maximum(pm, tiny)), 0.5 * (edges[:-1] + edges[1:])

    def plot(self, **kwargs: Any) -> Any:
        """Components kept, principal-component amplitudes and the synthesis
        error per line (matplotlib; :func:`fbsfast.plots.otpa_figure`)."""
        return otpa_figure(self, **kwargs)


def _edges(bands: Any, freq: np.ndarray) -> np.ndarray:
    edges = np.asarray(bands, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or not np.all(np.isfinite(edges)) or np.any(np.diff(edges) <= 0):
        raise ValueError(f"bands must be at least two increasing finite band edges in Hz, got {bands!r}")
    # each band [lo, hi), as Validation.band_error_db reads them
    idx = np.digitize(freq, edges) - 1
    counts = np.bincount(idx[(idx >= 0) & (idx < edges.size - 1)], minlength=edges.size - 1)
    if np.any(counts == 0):
        b = int(np.flatnonzero(counts == 0)[0])
        raise ValueError(f"bands: no line in the band {edges[b]:g}–{edges[b + 1]:g} Hz")
    return edges


def _labels(value: Any, name: str) -> list[str]:
    if isinstance(value, str) or value is None:
        raise ValueError(f"{name} must be a sequence of channel labels, got {value!r}")
    out = [str(x) for x in value]
    if not out:
        raise ValueError(f"{name}: no channel given")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} names a channel twice: {sorted({x for x in out if out.count(x) > 1})}")
    return out


def _rule(rtol: Any, n_components: Any, n_ref: int) -> tuple[float | None, int | None]:
    if n_components is not None:
        if rtol is not None:
            raise ValueError("give rtol or n_components, not both")
        if isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer)) or not (
                1 <= n_components <= n_ref):
            raise ValueError(f"n_components must be an integer from 1 to the {n_ref} references, "
                             f"got {n_components!r}")
        return None, int(n_components)
    r = DEFAULT_RTOL if rtol is None else rtol
    if isinstance(r, bool) or not isinstance(r, (int, float, np.floating, np.integer)) or not (
            np.isfinite(r) and 0 <= r < 1):
        raise ValueError(f"rtol must be a number in [0, 1) (relative to the largest principal component), "
                         f"got {rtol!r}")
    return float(r), None


def _check_psd(s: np.ndarray, freq: np.ndarray, channels: Sequence[str], what: str) -> None:
    """Refuse a CSD with an eigenvalue below ``−PSD_RTOL`` of its largest on a line."""
    # each line in units of its own power of two: the test is scale-free, LAPACK's is not at 1e±300
    lam = np.linalg.eigvalsh(times_pow2(s, -pow2_exponent(s, (1, 2))))
    top = np.maximum(np.abs(lam).max(axis=1), np.finfo(float).tiny)
    bad = lam[:, 0] < -PSD_RTOL * top
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{what} is not positive semi-definite at line {k} ({freq[k]:g} Hz): eigenvalue "
                         f"{lam[k, 0]:.3e} against the largest {top[k]:.3e} (channels {list(channels)[:6]}); a CSD "
                         f"of operating data is E[u uᴴ] >= 0 — estimate it from spectra or time data")


def _from_spectra(sp: Spectra, references: Any, targets: Any) -> tuple[Any, ...]:
    """The reference CSD, the target-by-reference CSD and the target autos of a Welch record."""
    rl = sp.reference_labels or tuple(f"ref{j}" for j in range(sp.G_xx.shape[1]))
    tl = sp.response_labels or tuple(f"resp{j}" for j in range(sp.G_yx.shape[1]))
    refs = list(rl) if references is None else _labels(references, "references")
    tgts = list(tl) if targets is None else _labels(targets, "targets")
    ri = _pick(rl, refs, "reference", "the Welch record's references")
    ti = _pick(tl, tgts, "target", "the Welch record's responses")
    Grr = sp.G_xx[:, ri][:, :, ri]
    Gtr = sp.G_yx[:, ti][:, :, ri]
    return np.asarray(sp.frequencies, float), refs, tgts, Grr, Gtr, np.asarray(sp.G_yy)[:, ti]


def _pick(have: Sequence[str], want: Sequence[str], what: str, where: str) -> np.ndarray:
    pos = {c: i for i, c in enumerate(have)}
    missing = [w for w in want if w not in pos]
    if missing:
        raise ValueError(f"{what} {missing[0]!r} is not among {where} ({list(have)[:6]})")
    return np.asarray([pos[w] for w in want], dtype=np.intp)


def otpa(data: Operating | Spectra, references: Sequence[str] | None = None, targets: Sequence[str] | None = None,
         *, target_data: Operating | None = None, rtol: float | None = None, n_components: int | None = None,
         threads: int | None = None) -> OTPA:
    """Operational transmissibilities ``T = G_tr G_rr⁻¹`` per line with
    principal-component cross-talk cancellation (module docstring).

    Parameters
    ----------
    data : Operating or fbsfast.measure.Spectra
        Operating spectra ``(n_lines, n_channels, n_cases)`` or a CSD holding
        the references (and the targets unless ``target_data`` is given); or
        the Welch record of time data, :func:`fbsfast.measure.spectra` with
        the references as its reference channels and the targets among its
        responses (``G_xx`` is ``G_rr``, ``G_yx`` is ``G_tr``).
    references, targets : sequence of str
        Channel labels (default for a Welch record: all its references /
        responses). A channel cannot be both.
    target_data : Operating, optional
        The targets' data, separately (the same lines, kind and cases as
        ``data``).
    rtol : float, optional
        Keep the principal components with amplitude ``σ_i > rtol · σ_1``
        (``σ_i = √λ_i`` of ``G_rr``); default :data:`DEFAULT_RTOL`.
    n_components : int, optional
        Keep this many on every line instead (at most the references).
    threads : int, optional
        Threads of the stacked SVD (:func:`fbsfast.linalg.svd`).

    Returns
    -------
    OTPA

    Raises
    ------
    ValueError
        An unknown or shared label, lines or cases of ``target_data`` that
        differ from ``data``'s, fewer cases than references (``T`` is then
        undetermined: each target row has ``n_references`` unknowns and only
        ``n_cases`` equations), a CSD that is not positive semi-definite, a
        bad ``rtol``/``n_components``.
    """
    if isinstance(data, Spectra):
        if target_data is not None:
            raise ValueError("target_data is for Operating data; a Welch record holds the targets as responses")
        freq, refs, tgts, Grr, Gtr, t_auto = _from_spectra(data, references, targets)
        kind = "csd"
    elif isinstance(data, Operating):
        refs = _labels(references, "references")
        tgts = _labels(targets, "targets")
        tdat = data if target_data is None else target_data
        if not isinstance(tdat, Operating):
            raise ValueError(f"target_data must be an Operating, got {type(tdat).__name__}")
        if tdat is not data:
            check_same_lines(data.freq, tdat.freq, "target_data vs data")
            if tdat.kind != data.kind:
                raise ValueError(f"target_data is {tdat.kind} but data is {data.kind}")
            if data.kind == "csd":
                raise ValueError("target_data as a separate CSD has no cross-spectra with the references: give "
                                 "one CSD of references and targets, or spectra")
            if tdat.cases != data.cases:
                raise ValueError(f"target_data's cases {list(tdat.cases)[:4]} are not data's {list(data.cases)[:4]}")
        freq = data.freq
        ri = data.channel_index(refs)
        ti = tdat.channel_index(tgts)
        kind = data.kind
    else:
        raise ValueError(f"data must be an fbsfast.Operating or a fbsfast.measure.Spectra, got {type(data).__name__}")
    shared = [x for x in tgts if x in set(refs)]
    if shared:
        raise ValueError(f"channel {shared[0]!r} is both a reference and a target")
    rule_rtol, fixed = _rule(rtol, n_components, len(refs))
    nr = len(refs)

    if kind == "spectra":
        Ur = data.data[:, ri, :]
        Ut = tdat.data[:, ti, :]
        nc = Ur.shape[2]
        if nc < nr:
            raise ValueError(f"{nc} operating cases for {nr} references: T is undetermined (each target's row has "
                             f"{nr} unknowns and only {nc} equations per line); record at least {nr} cases "
                             f"(blocks), or use fewer references")
        # each line in units of a power of two of its own references and targets (exact): T and the
        # truncation are scale-free, and neither the SVD nor the products under- or overflow at 1e±300
        er, et = pow2_exponent(Ur, (1, 2)), pow2_exponent(Ut, (1, 2))
        Urs, Uts = times_pow2(Ur, -er), times_pow2(Ut, -et)
        U, S, Vh = linalg.svd(Urs, threads=threads)        # U_r = U Σ Vᴴ per line
        sigma = np.ldexp(S / np.sqrt(nc), er[:, :, 0])     # principal-component amplitudes √λ of G_rr
        k = _kept(sigma, rule_rtol, fixed)
        inv = np.where(np.arange(S.shape[1])[None, :] < k[:, None], 1.0 / np.where(S > 0, S, 1.0), 0.0)
        # T = U_t V_k Σ_k⁻¹ U_kᴴ  (= G_tr G_rr⁺ with the same truncation)
        T = times_pow2((Uts @ Vh.conj().transpose(0, 2, 1)) * inv[:, None, :] @ U.conj().transpose(0, 2, 1),
                       et - er)
        t_auto = tdat.sel(tgts).auto()                   # refused where a target's power leaves float64
        ref_data, tgt_data = Ur, Ut
    else:
        if isinstance(data, Operating):
            idx = np.concatenate([ri, ti])
            _check_psd(data.data[:, idx][:, :, idx], freq, refs + tgts, "the CSD of references and targets")
            Grr = data.data[:, ri][:, :, ri]
            Gtr = data.data[:, ti][:, :, ri]
            t_auto = np.einsum("kii->ki", data.data[:, ti][:, :, ti]).real
        else:
            _check_psd(Grr, freq, refs, "the Welch record's reference CSD G_xx")
        # as above, G_rr in units of an even power of two (so that √λ scales back exactly)
        eg, eh = pow2_exponent(Grr, (1, 2)), pow2_exponent(Gtr, (1, 2))
        eg += eg % 2
        U, S, Vh = linalg.svd(times_pow2(Grr, -eg), threads=threads)   # G_rr = U Λ Uᴴ (PSD: SVD = EVD)
        sigma = np.ldexp(np.sqrt(S), eg[:, :, 0] // 2)
        k = _kept(sigma, rule_rtol, fixed)
        inv = np.where(np.arange(S.shape[1])[None, :] < k[:, None], 1.0 / np.where(S > 0, S, 1.0), 0.0)
        T = times_pow2((times_pow2(Gtr, -eh) @ U) * inv[:, None, :] @ U.conj().transpose(0, 2, 1), eh - eg)
        ref_data, tgt_data = Grr, Gtr
    return OTPA(np.asarray(freq, float), tuple(refs), tuple(tgts), np.ascontiguousarray(T), k, sigma, rule_rtol,
                fixed, kind, ref_data, tgt_data, np.asarray(t_auto, float))


def _kept(sigma: np.ndarray, rtol: float | None, fixed: int | None) -> np.ndarray:
    """Principal components kept per line: a fixed count, or ``σ_i > rtol σ_1`` (never an exact zero)."""
    positive = np.count_nonzero(sigma > 0, axis=1)
    if fixed is not None:
        return np.minimum(fixed, positive).astype(np.int64)
    return np.count_nonzero(sigma > rtol * sigma[:, :1], axis=1).astype(np.int64)
