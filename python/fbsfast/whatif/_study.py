"""One what-if call (:func:`whatif`: baseline and edited target, band
levels, deltas, each with its ±kσ) and the path ranking per band and
operating case (:func:`rank_paths`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..auralisation import P_REF, ImpulseOptions, SynthesisOptions, ThirdOctaves
from ..data._scaled import pow2_exponent, times_pow2
from ..data.bands import band_weights
from ..uncertainty import CHUNK_BYTES, linear_variance
from ._baselines import Baseline, CoupledBaseline, State, TPABaseline
from ._edits import Edit, Mute, checked_edits
from ._signals import WhatIfSignals, edited_signals

__all__ = ["WhatIf", "PathRanking", "whatif", "whatif_signals", "rank_paths", "checked_bands"]

#: dB per unit relative power: ``∂(10 log10 S) = κ ∂S / S``
KAPPA = 10.0 / np.log(10.0)


def checked_bands(freq: np.ndarray, bands: Any) -> np.ndarray:
    """Bands ``(n_bands, 2)`` in Hz from edges ``(n + 1,)`` or pairs ``(n, 2)``; each holds two lines or more."""
    if bands is None:
        return np.array([[freq[0], freq[-1]]], dtype=float)
    try:
        b = np.asarray(bands, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"bands must be band edges (n + 1,) or pairs (n, 2) in Hz, got {bands!r}") from None
    if b.ndim == 1:
        if b.size < 2:
            raise ValueError(f"bands: {b.size} edge given; band edges need two or more")
        b = np.stack([b[:-1], b[1:]], axis=1)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] == 0:
        raise ValueError(f"bands has shape {np.shape(bands)}: give edges (n + 1,) or pairs (n, 2) in Hz")
    for k, (lo, hi) in enumerate(b):
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise ValueError(f"band {k} ({lo:g}, {hi:g}) Hz: needs finite edges with f_lo < f_hi")
        n = int(np.count_nonzero((freq >= lo) & (freq <= hi)))
        if n < 2:
            raise ValueError(f"band {k} ({lo:g}–{hi:g} Hz) holds {n} frequency line(s): a band level needs two "
                             f"or more (the lines run {freq[0]:g}–{freq[-1]:g} Hz)")
    return b


class _Levels:
    """Band levels of states of one baseline and the variances of their combinations.

    With ``P_k = mean_c |u_kc|²`` the line power and ``ω_kb = w_kb / Δf_k``
    (``w`` the trapezoid weights of :func:`fbsfast.data.bands.band_weights`,
    ``Δf`` the line spacing: the spectra are line amplitudes, their PSD is
    ``P/Δf``) the band power is ``S_b = Σ_k ω_kb P_k`` (``= band_rms² `` of
    the PSD) and the level ``L_b = 10 log10(S_b / p_ref²)``."""

    def __init__(self, base: Baseline, bands: np.ndarray, reference: float) -> None:
        self.base = base
        self.freq = base.freq
        self.bands = bands
        df = np.gradient(self.freq) if self.freq.size > 1 else np.ones(1)
        self.omega = np.stack([band_weights(self.freq, tuple(b)) / df for b in bands])     # (n_bands, n_lines)
        self.slices = []
        for row in self.omega:
            nz = np.flatnonzero(row)
            self.slices.append(slice(int(nz[0]), int(nz[-1]) + 1))
        self.reference = reference

    def power(self, spectrum: np.ndarray) -> np.ndarray:
        """``S_b`` ``(n_bands, …)`` of spectra ``(n_lines, …, n_cases)``."""
        P = np.mean(np.abs(spectrum) ** 2, axis=-1)
        return np.tensordot(self.omega, P, axes=(1, 0))

    def scaled_power(self, spectrum: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``S_b`` of spectra ``(n_lines, …, n_cases)`` as ``(S_b 2^(-2 e_b), e_b)``
        (``(n_bands, …)``, ``(n_bands,)``): each band's lines in units of a power
        of two of their largest amplitude, so no square under- or overflows at
        any scale of the spectra (a path scaled by 1e300, loads of 1e-200 N)."""
        out = np.empty((len(self.bands),) + spectrum.shape[1:-1])
        exps = np.empty(len(self.bands), dtype=int)
        for b, sl in enumerate(self.slices):
            x = spectrum[sl]
            e = int(pow2_exponent(x).max())
            P = np.mean(np.abs(times_pow2(x, -e)) ** 2, axis=-1)
            out[b] = np.tensordot(self.omega[b, sl], P, axes=(0, 0))
            exps[b] = e
        return out, exps

    def decibels(self, scaled: np.ndarray, e: np.ndarray) -> np.ndarray:
        """``10 log10(S_b / p_ref²)`` of :meth:`scaled_power`'s pair (``-inf`` where ``S_b = 0``)."""
        shape = (-1,) + (1,) * (scaled.ndim - 1)
        with np.errstate(divide="ignore"):
            return (10.0 * np.log10(scaled) + (20.0 * np.log10(2.0) * e).reshape(shape)
                    - 20.0 * np.log10(self.reference))

    def level(self, spectrum: np.ndarray, what: str = "the target") -> np.ndarray:
        """``L_b = 10 log10(S_b / p_ref²)`` ``(n_bands,)`` in dB re ``reference``
        (``S_b = band_rms²`` of the PSD, :func:`fbsfast.data.bands.band_rms`), at
        any scale (:meth:`scaled_power`). A band without power (every path
        muted) has no level: a ValueError naming it."""
        S, e = self.scaled_power(spectrum)
        if not np.all(S > 0):
            b = int(np.flatnonzero(~(S > 0))[0])
            raise ValueError(f"{what} has no power in band {b} ({self.bands[b][0]:g}–{self.bands[b][1]:g} "
                             "Hz): its level is −∞ dB (every path muted?)")
        return self.decibels(S, e)

    def variance(self, states: Sequence[State], coefs: Sequence[float]) -> np.ndarray | None:
        """``var(Σ_s a_s L_b(s))`` per band to first order, ``a`` = ``coefs``
        (``(1,)``: a level, ``(1, −1)``: a delta):
        ``δ(Σ a_s L_s) = κ Σ_k ω_kb Re[(Σ_s a_s h_s,k / S_s,b) δθ_k]`` and for a
        circular error ``E[Re(z)²] = ½ E|z|²``, summed over the independent sources."""
        if not self.base.sources:
            return None
        S = [self.power(s.spectrum) for s in states]
        out = np.zeros(len(self.bands))
        for b, band in enumerate(self.slices):
            for i, src in enumerate(self.base.sources):
                # the lines of the band in chunks of about CHUNK_BYTES of form: memory bounded by the chunk
                width = 1 if src.part is None else len(src.part.row_pos) * len(src.part.col_pos)
                step = max(1, CHUNK_BYTES // (16 * max(width, 1)))
                for a0 in range(band.start, band.stop, step):
                    sl = slice(a0, min(band.stop, a0 + step))
                    w = self.omega[b, sl]
                    G = sum(a / Sb[b] * s.forms[i](sl) for s, a, Sb in zip(states, coefs, S) if a != 0)
                    G = G * w.reshape((-1,) + (1,) * (G.ndim - 1))
                    if src.part is not None:
                        out[b] += linear_variance(src.model, src.part, G[:, None], sl).sum() / 2
                    else:
                        out[b] += np.sum((np.abs(G) * src.model[sl]) ** 2) / 2
        bad = ~np.isfinite(out)
        if bad.any():
            b = int(np.flatnonzero(bad)[0])
            raise ValueError(f"band {b} ({self.bands[b][0]:g}–{self.bands[b][1]:g} Hz): the variance of the level "
                             "is not finite (an error far beyond a first-order model, or the FRFs' units)")
        return KAPPA**2 * out


@dataclass(frozen=True)
class WhatIf:
    """The result of :func:`whatif`: the baseline and edited target
    spectra ``(n_lines, n_cases)``, their band levels (dB re
    ``reference``), the deltas ``edited − baseline`` ``(n_bands,)`` and —
    where the baseline carries uncertainty — the first-order standard
    deviation of each (None otherwise); ``k`` the coverage factor of the
    intervals (2: about 95 %)."""

    freq: np.ndarray
    target: str
    edits: tuple[Edit, ...]
    bands: np.ndarray
    baseline: np.ndarray
    edited: np.ndarray
    baseline_level: np.ndarray
    edited_level: np.ndarray
    delta: np.ndarray
    baseline_std: np.ndarray | None
    edited_std: np.ndarray | None
    delta_std: np.ndarray | None
    reference: float
    k: float = 2.0
    baseline_by_path: np.ndarray | None = field(default=None, repr=False)
    edited_by_path: np.ndarray | None = field(default=None, repr=False)
    paths: tuple[str, ...] = ()
    study: Baseline | None = field(default=None, repr=False, compare=False)

    def signals(self, forces: Any, **kwargs: Any) -> WhatIfSignals:
        """The baseline and edited target as time signals from force time
        histories: :func:`whatif_signals` of this result's baseline and edits."""
        return whatif_signals(self, None, forces, **kwargs)

    def interval(self) -> tuple[np.ndarray, np.ndarray]:
        """``delta ∓ k σ`` per band (needs uncertainty)."""
        if self.delta_std is None:
            raise ValueError("the baseline carries no uncertainty: give uncertainty= (assembly) or "
                             "transfer_uncertainty=/force_std= (component TPA)")
        return self.delta - self.k * self.delta_std, self.delta + self.k * self.delta_std

    @property
    def significant(self) -> np.ndarray | None:
        """Per band: the change is larger than its ``k σ`` (None without uncertainty)."""
        return None if self.delta_std is None else np.abs(self.delta) > self.k * self.delta_std

    def describe(self) -> str:
        """The edits in words, e.g. ``"softening GUIL to 0.5 × its stiffness"``."""
        return " and ".join(e.describe() for e in self.edits) or "no edit"

    def summary(self, band: int | None = None) -> str:
        """One sentence per band (or for band index ``band``): "softening GUIL
        to 0.5 × its stiffness lowers B/mic:reri:S by 2.1 ± 0.4 dB in
        80–100 Hz" (``± k σ``; "not significant" where ``|Δ| ≤ k σ``)."""
        idx = range(len(self.bands)) if band is None else [int(band)]
        what = self.describe()
        out = []
        for b in idx:
            d = float(self.delta[b])
            lo, hi = self.bands[b]
            verb = "lowers" if d < 0 else "raises"
            ks = None if self.delta_std is None else self.k * float(self.delta_std[b])
            s = f"{what} {verb} {self.target} by {_pm(abs(d), ks)} dB in {lo:g}–{hi:g} Hz"
            if self.delta_std is not None and abs(d) <= self.k * float(self.delta_std[b]):
                s += f" (not significant at ±{self.k:g}σ)"
            out.append(s[0].upper() + s[1:])
        return "\n".join(out)

    def table(self) -> str:
        """Baseline, edited and delta per band with their ``± k σ``."""
        k = self.k
        rows = [f"{'band [Hz]':>15} {'baseline [dB]':>18} {'edited [dB]':>18} {'delta [dB]':>16}"]
        def cell(v: np.ndarray, s: np.ndarray | None, b: int, width: int) -> str:
            return (f"{v[b]:.2f}" + ("" if s is None else f" ± {k * s[b]:.2f}")).rjust(width)

        for b, (lo, hi) in enumerate(self.bands):
            rows.append(f"{f'{lo:g}–{hi:g}':>15} {cell(self.baseline_level, self.baseline_std, b, 18)} "
                        f"{cell(self.edited_level, self.edited_std, b, 18)} {cell(self.delta, self.delta_std, b, 16)}")
        return "\n".join(rows)


def _pm(value: float, ks: float | None, sign: bool = False) -> str:
    """``value ± ks`` with one decimal, more where the interval would read ``± 0.0``."""
    n = 1 if ks is None or ks >= 0.05 else min(4, 1 + int(np.ceil(-np.log10(max(ks, 1e-4)) - 1.3)))
    v = f"{value:+.{n}f}" if sign else f"{value:.{n}f}"
    return v if ks is None else f"{v} ± {ks:.{n}f}"


def _baseline(value: Any) -> Baseline:
    if not isinstance(value, (CoupledBaseline, TPABaseline)):
        raise ValueError(f"baseline must be a whatif.CoupledBaseline or whatif.TPABaseline, got "
                         f"{type(value).__name__}")
    return value


def _reference(value: Any) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"reference must be a positive number, got {value!r}") from None
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"reference must be a positive number, got {value!r}")
    return r


def _k(value: Any) -> float:
    try:
        k = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"k must be a positive number, got {value!r}") from None
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"k must be a positive number, got {value!r}")
    return k


def _sqrt(v: np.ndarray | None) -> np.ndarray | None:
    return None if v is None else np.sqrt(np.maximum(v, 0.0))


def whatif(baseline: Any, edits: Any, *, bands: Any = None, reference: float = 2e-5, k: float = 2.0) -> WhatIf:
    """Apply ``edits`` (all together) to ``baseline`` and compare: the new
    target spectrum, its band levels and the change from the baseline,
    each with its first-order ``± k σ`` from the FRF (and force) errors.

    Parameters
    ----------
    baseline : CoupledBaseline or TPABaseline
    edits : Edit or sequence of Edit
        :class:`Scale`, :class:`Mute`, :class:`Replace`, :class:`ScaleStiffness`.
    bands : array_like, optional
        Band edges ``(n + 1,)`` or pairs ``(n, 2)`` in Hz (default: all the
        lines as one band); each holds two lines or more.
    reference : float
        The level's reference (default 20 µPa: a pressure target; ``1`` for
        dB re one unit). Deltas do not depend on it.
    k : float
        The coverage factor of the intervals and the summary (2: ±2σ).

    Returns
    -------
    WhatIf

    Notes
    -----
    The delta's variance is that of ``Δ = L_edit − L_base`` itself, not
    ``σ_edit² + σ_base²``: both predictions read the same measured FRFs, so
    their errors are correlated; to first order
    ``δΔ = (∂L_edit/∂Y − ∂L_base/∂Y) δY`` (the package docstring).
    """
    base = _baseline(baseline)
    ed = tuple(checked_edits(edits))
    lev = _Levels(base, checked_bands(base.freq, bands), _reference(reference))
    kk = _k(k)
    s0 = base.state(())
    s1 = base.state(list(ed))
    L0, L1 = lev.level(s0.spectrum, "the baseline target"), lev.level(s1.spectrum, "the edited target")
    v0 = lev.variance([s0], [1.0])
    v1 = lev.variance([s1], [1.0])
    vd = lev.variance([s1, s0], [1.0, -1.0])
    return WhatIf(base.freq, base.target, ed, lev.bands, s0.spectrum, s1.spectrum, L0, L1, L1 - L0, _sqrt(v0),
                  _sqrt(v1), _sqrt(vd), lev.reference, kk, s0.by_path, s1.by_path, tuple(base.paths), base)


def whatif_signals(result_or_baseline: Any, edits: Any, forces: Any, *, replaced_forces: Any = None,
                   impulse: ImpulseOptions | None = None, options: SynthesisOptions | None = None,
                   bands: ThirdOctaves | None = None, reference: float | None = None,
                   quantity: str | None = None) -> WhatIfSignals:
    """The new signal of a what-if edit: the baseline's and the edited
    target's time signals, per path and in total, their levels (overall,
    A-weighted, third octaves) and the deltas — the time side of
    :func:`whatif` (the equations: :mod:`fbsfast.whatif._signals`).

    Parameters
    ----------
    result_or_baseline : WhatIf, CoupledBaseline or TPABaseline
        A :func:`whatif` result (its baseline and edits; ``edits`` None or
        the same) or a baseline.
    edits : Edit or sequence of Edit
        As :func:`whatif` (None with a WhatIf: its own).
    forces : TimeData
        Force time histories of the baseline's force DoFs (component TPA:
        its forces' labels; an assembly: its inputs), SI, at a sampling rate
        whose ``rfftfreq`` grid is the baseline's lines (or pass
        ``impulse=ImpulseOptions(grid="interpolate")``).
    replaced_forces : TimeData, optional
        The new force signals of a ``Replace(path, …, kind="force")`` (a
        spectrum has no time history: without them that edit is refused).
    impulse, options
        :class:`~fbsfast.auralisation.ImpulseOptions`,
        :class:`~fbsfast.auralisation.SynthesisOptions` of the synthesis.
    bands : ThirdOctaves, optional
        The third octaves of the levels (default: as
        :func:`fbsfast.auralisation.signal_levels`).
    reference : float, optional
        dB re (default: the WhatIf's, else 20 µPa).
    quantity : str, optional
        The target's quantity (default ``"pressure"`` for a ``NODE:S`` target).

    Returns
    -------
    WhatIfSignals
        ``.write_wavs(dir)`` writes the baseline and edited total on one
        common scale for an A/B listening comparison.
    """
    if isinstance(result_or_baseline, WhatIf):
        if result_or_baseline.study is None:
            raise ValueError("this WhatIf carries no baseline (made by hand?): pass its baseline and edits")
        base = result_or_baseline.study
        own = result_or_baseline.edits
        if edits is not None and tuple(checked_edits(edits)) != own:
            raise ValueError(f"edits differ from the WhatIf's own ({result_or_baseline.describe()}): pass None, or "
                             "the baseline with the new edits")
        edits = own
        ref = result_or_baseline.reference if reference is None else reference
    else:
        base = _baseline(result_or_baseline)
        if edits is None:
            raise ValueError("edits is None: give the edits (an Edit or a sequence), or a WhatIf result")
        ref = P_REF if reference is None else reference
    return edited_signals(base, edits, forces, replaced_forces=replaced_forces, impulse=impulse, options=options,
                          bands=bands, reference=_reference(ref), quantity=quantity)


@dataclass(frozen=True)
class PathRanking:
    """Paths ranked per band and operating case (:func:`rank_paths`).

    ``level`` ``(n_cases, n_bands, n_paths)``: each path's contribution as
    a band level (dB re ``reference``); ``share`` its band power over the
    sum of the paths' band powers; ``mute_delta`` the change of the target's
    band level when the path is muted (re-synthesis without it), with its
    first-order ``mute_std`` (None without uncertainty); ``target_level``
    ``(n_cases, n_bands)`` the target's level (and ``target_std``)."""

    cases: tuple[str, ...]
    paths: tuple[str, ...]
    bands: np.ndarray
    level: np.ndarray
    share: np.ndarray
    mute_delta: np.ndarray
    mute_std: np.ndarray | None
    target_level: np.ndarray
    target_std: np.ndarray | None
    target: str
    k: float = 2.0

    def _index(self, case: str | int, band: int) -> tuple[int, int]:
        if isinstance(case, str):
            if case not in self.cases:
                raise ValueError(f"unknown operating case {case!r}; the cases are {list(self.cases)}")
            c = self.cases.index(case)
        else:
            c = int(case)
        if not -len(self.bands) <= int(band) < len(self.bands):
            raise ValueError(f"band index {band} out of range for {len(self.bands)} bands")
        return c, int(band)

    def order(self, case: str | int = 0, band: int = 0) -> list[str]:
        """The paths by contribution level in a band and case, largest first."""
        c, b = self._index(case, band)
        return [self.paths[i] for i in np.argsort(-self.level[c, b], kind="stable")]

    def table(self, case: str | int = 0, band: int = 0) -> str:
        c, b = self._index(case, band)
        lo, hi = self.bands[b]
        ts = None if self.target_std is None else self.k * self.target_std[c, b]
        head = f"{self.target}, {self.cases[c]}, {lo:g}–{hi:g} Hz: {_pm(self.target_level[c, b], ts)} dB"
        rows = [head, f"{'rank':>4}  {'path':<16} {'level [dB]':>10} {'share':>7} {'muted [dB]':>16}"]
        for r, name in enumerate(self.order(c, b), 1):
            i = self.paths.index(name)
            m = _pm(self.mute_delta[c, b, i], None if self.mute_std is None else self.k * self.mute_std[c, b, i],
                    sign=True)
            rows.append(f"{r:>4}  {name:<16} {self.level[c, b, i]:10.1f} {self.share[c, b, i]:7.1%} {m:>16}")
        return "\n".join(rows)


def rank_paths(baselines: Any, *, bands: Any = None, reference: float = 2e-5, k: float = 2.0) -> PathRanking:
    """Rank the paths per band and per operating case.

    ``baselines``: one baseline or a mapping ``{case name: baseline}`` —
    e.g. one :class:`CoupledBaseline` per speed and road
    (:meth:`fbsfast.datasets.RoadNoise.operating` runs), all with the same
    paths and lines. Per case and band: each path's contribution level
    ``10 log10(Σ_k ω_kb mean_c |c_p,kc|² / p_ref²)``, its share of the
    paths' band power, and what muting it does to the target (``Δ ± k σ``,
    as :func:`whatif` with ``Mute(path)``). Options as :func:`whatif`."""
    items = list(baselines.items()) if isinstance(baselines, Mapping) else [("baseline", baselines)]
    if not items:
        raise ValueError("baselines is empty: give a baseline or {case: baseline}")
    bases = [(str(n), _baseline(b)) for n, b in items]
    first = bases[0][1]
    for name, b in bases[1:]:
        if list(b.paths) != list(first.paths) or b.freq.shape != first.freq.shape or \
                not np.allclose(b.freq, first.freq, rtol=1e-12, atol=0):
            raise ValueError(f"operating case {name!r} has other paths or lines than {bases[0][0]!r}")
    band_arr = checked_bands(first.freq, bands)
    ref, kk = _reference(reference), _k(k)
    nC, nB, nP = len(bases), len(band_arr), len(first.paths)
    level = np.zeros((nC, nB, nP))
    share = np.zeros((nC, nB, nP))
    mute = np.zeros((nC, nB, nP))
    mute_std = np.zeros((nC, nB, nP)) if first.uncertain else None
    tl = np.zeros((nC, nB))
    ts = np.zeros((nC, nB)) if first.uncertain else None
    for c, (_, base) in enumerate(bases):
        lev = _Levels(base, band_arr, ref)
        s0 = base.state(())
        L0 = lev.level(s0.spectrum)
        tl[c] = L0
        if ts is not None:
            ts[c] = np.sqrt(np.maximum(lev.variance([s0], [1.0]), 0.0))
        Sp, ep = lev.scaled_power(s0.by_path)                       # (n_bands, n_paths), at any scale
        level[c] = lev.decibels(Sp, ep)
        tot = Sp.sum(axis=1, keepdims=True)
        share[c] = Sp / np.where(tot > 0, tot, 1.0)
        for p, name in enumerate(base.paths):
            s1 = base.state([Mute(name)])
            mute[c, :, p] = lev.level(s1.spectrum, f"the target without {name} ({bases[c][0]})") - L0
            if mute_std is not None:
                mute_std[c, :, p] = np.sqrt(np.maximum(lev.variance([s1, s0], [1.0, -1.0]), 0.0))
    return PathRanking(tuple(n for n, _ in bases), tuple(first.paths), band_arr, level, share, mute, mute_std, tl, ts,
                       first.target, kk)
