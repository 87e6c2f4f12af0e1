"""Impact (hammer) testing: from a triggered time history to FRFs.

A record with one force (hammer) channel and response channels is cut into
one record per hit and averaged over the hits it accepts (:func:`impact`);
a roving-hammer run, one impact DoF per file or per segment, becomes one FRF
matrix, responses × impact DoFs (:func:`roving_hammer`).

**Trigger.** A hit is a rising crossing of the force channel through
``level`` (``f[i−1] < level ≤ f[i]``); its record starts ``pretrigger``
samples before the crossing and holds ``record_length`` samples (the FFT
length: ``record_length // 2 + 1`` lines at ``fs / record_length`` Hz). The
next hit is looked for after the end of the record, so a second pulse inside
a record is that record's double hit, not a new hit.

**Rejection**, per hit, the first reason found (in this order) with the
channel it was found on, in the hit table (:class:`Hit`):

- ``"incomplete"`` — the record runs past the start or the end of the data;
- ``"overload"`` — a sample of a channel at or above ``(1 − clip_tolerance) ·
  full_scale`` of that channel (its measurement range), when ranges are given;
- ``"clipped"`` — a flat-topped peak: the largest ``|x|`` of a channel in the
  record held by ``flat_top`` or more consecutive samples (an ADC at its
  limit repeats its code; a sampled smooth peak does not);
- ``"double hit"`` — after the first pulse (from the trigger, the force
  rising to ``double_hit`` of its peak in the record) has decayed below
  ``double_hit / 2`` of the peak, the force rises again to ``double_hit`` of
  the peak or more (the hysteresis keeps noise on the tail from counting; the
  second pulse may be the larger);
- ``"low coherence"`` — the hit is not explained by the FRF of the other
  accepted hits: with the windowed spectra ``X_k``, ``Y_ik`` of hit ``k`` and
  ``H_−k = Σ_{j≠k} Y_ij conj(X_j) / Σ_{j≠k} |X_j|²`` (H1 over the others), the
  *hit coherence* is ``c_k = 1 − max_i Σ_l |Y_ik − H_−k,i X_k|² / Σ_l |Y_ik|²``
  over the lines ``l`` where ``|X_k|²`` is at least ``band`` times its largest
  (the hammer's usable band; ``band = 0.01`` is the usual −20 dB): the share of
  the response energy the others' FRF predicts, the per-hit form of the
  ordinary coherence. Hits below ``min_coherence`` are dropped worst first,
  recomputing after each, while three or more remain (with two, neither can be
  told to be the odd one).

**Windows.** Each record's force channel is multiplied by the force window
(:class:`~fbsfast.measure.ForceWindow`) and its responses by the exponential
window (:class:`~fbsfast.measure.ExponentialWindow`), both from the record's
first sample. With ``force_exponential`` (the default, Testlab's
"force-exponential") the force channel gets the exponential too: the
exponential ``e[n] = exp(−n/(τ fs))`` factors, ``e[n] = e[n − m] e[m]``, so the
windowed response is the windowed impulse response convolved with the
windowed force, and their ratio is exactly the FRF of the structure with every
pole moved by ``−1/τ`` — with the pre-trigger and without a bias of
``exp(−pretrigger/(τ fs))``. The added damping ratio ``ζ_added(f) = 1/(τ·2πf)``
is reported (:attr:`ImpactResult.added_damping`) so that a fitted modal damping
ratio can be corrected.

**Averaging.** The windowed records of the accepted hits, laid end to end,
go through the Rust Welch core with a rectangular window, ``nperseg =
record_length`` and no overlap or detrending: one segment per hit. H1
(:func:`~fbsfast.measure.h1`), H2 (``G_yy / G_xy`` per response,
:func:`~fbsfast.measure.h2` on each response's 1 × 1 system) and the
ordinary coherence follow from those averages.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data._scaled import pow2_exponent, times_pow2
from ..data.frf import FRF, RATIO
from ..data.options import OptionError
from ..data.timedata import TimeData
from .estimators import coherence_ordinary, h1, h2
from .options import ExponentialWindow, ForceWindow, WelchOptions, count_option, get_window, real_option
from .spectral import Spectra, spectra

__all__ = ["ImpactOptions", "Hit", "ImpactResult", "impact", "RovingResult", "roving_hammer", "REASONS"]

#: the reasons a hit is rejected for, in the order they are checked
REASONS = ("incomplete", "overload", "clipped", "double hit", "low coherence")
#: response quantity -> FRF quantity
_FRF_QUANTITY = {"displacement": "receptance", "velocity": "mobility", "acceleration": "accelerance"}


def _fraction(value: Any, name: str, lo: float = 0.0, hi: float = 1.0, open_lo: bool = True) -> float:
    v = real_option(value, name)
    if not (np.isfinite(v) and (v > lo if open_lo else v >= lo) and v <= hi):
        raise OptionError(name, f"{name} = {value!r} must lie in {'(' if open_lo else '['}{lo:g}, {hi:g}]")
    return v


@dataclass(frozen=True)
class ImpactOptions:
    """How hits are triggered, checked, windowed and averaged (module docstring).

    ==================  ================================  ==============================================
    option              default                           meaning
    ==================  ================================  ==============================================
    record_length       ``2048``                          samples per hit (the FFT length)
    pretrigger          ``64``                            samples kept before the trigger
    level               ``None``                          trigger level on the force (its unit, N); None:
                                                          10 % of the force's largest sample
    double_hit          ``0.1``                           a second pulse of this fraction of the peak
    full_scale          ``None``                          measurement range: one for all channels, one per
                                                          channel, or ``{label: range}``; None: unchecked
    clip_tolerance      ``1e-3``                          overload at ``(1 − clip_tolerance)·full_scale``
    flat_top            ``3``                             samples at the peak that make it clipped; 0: off
    min_coherence       ``0.9``                           the hit coherence below which a hit is dropped;
                                                          None: off
    band                ``0.01``                          lines of the hit coherence: ``|X_k|²`` ≥ band·max
    force_window        ``ForceWindow(0.1, 0.02)``        on the force channel; None: rectangular
    response_window     ``ExponentialWindow(end=0.01)``   on the responses; None: rectangular
    force_exponential   ``True``                          the force channel gets the exponential too
    scaling             ``"density"``                     of the averaged spectra (the FRFs do not depend
                                                          on it)
    threads             all cores                         of the Welch core
    ==================  ================================  ==============================================

    A bad value raises :class:`~fbsfast.OptionError` naming it.
    """

    record_length: int = 2048
    pretrigger: int = 64
    level: float | None = None
    double_hit: float = 0.1
    full_scale: Any = None
    clip_tolerance: float = 1e-3
    flat_top: int = 3
    min_coherence: float | None = 0.9
    band: float = 0.01
    force_window: ForceWindow | None = field(default_factory=lambda: ForceWindow(width=0.1, taper=0.02))
    response_window: ExponentialWindow | None = field(default_factory=lambda: ExponentialWindow(end=0.01))
    force_exponential: bool = True
    scaling: str = "density"
    threads: int | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "record_length", count_option(self.record_length, "record_length", 2))
        set_(self, "pretrigger", count_option(self.pretrigger, "pretrigger", 0))
        if self.pretrigger >= self.record_length:
            raise OptionError("pretrigger", f"pretrigger = {self.pretrigger} must be shorter than record_length = "
                                            f"{self.record_length}")
        if self.level is not None:
            set_(self, "level", real_option(self.level, "level"))
            if not (np.isfinite(self.level) and self.level > 0):
                raise OptionError("level", f"level = {self.level!r} must be a positive force (the trigger "
                                           "is on a rising slope)")
        set_(self, "double_hit", _fraction(self.double_hit, "double_hit"))
        set_(self, "clip_tolerance", _fraction(self.clip_tolerance, "clip_tolerance", hi=0.5, open_lo=False))
        set_(self, "flat_top", count_option(self.flat_top, "flat_top", 0))
        if self.flat_top == 1:
            raise OptionError("flat_top", "flat_top = 1 would call every peak clipped: use 0 (off) or 2 or more")
        if self.min_coherence is not None:
            set_(self, "min_coherence", _fraction(self.min_coherence, "min_coherence", open_lo=False))
        set_(self, "band", _fraction(self.band, "band"))
        for name, kind in (("force_window", ForceWindow), ("response_window", ExponentialWindow)):
            w = getattr(self, name)
            if w is not None and not isinstance(w, kind):
                raise OptionError(name, f"{name} must be a fbsfast.measure.{kind.__name__} or None, got {w!r}")
            if w is not None:
                w.check(self.record_length)
        if self.force_window is not None:
            width = get_window(self.force_window, self.record_length)
            if width[self.pretrigger] < 1.0:
                raise OptionError("force_window", f"the force window ends before the trigger (sample "
                                                  f"{self.pretrigger} of the record): widen it")
        if not isinstance(self.force_exponential, (bool, np.bool_)):
            raise OptionError("force_exponential", f"force_exponential must be True or False, got "
                                                   f"{self.force_exponential!r}")
        if self.scaling not in ("density", "spectrum"):
            raise OptionError("scaling", f"scaling must be 'density' or 'spectrum', got {self.scaling!r}")
        if self.threads is not None:
            set_(self, "threads", WelchOptions(threads=self.threads).threads)  # the Welch core's rule


@dataclass(frozen=True)
class Hit:
    """One row of the hit table.

    ``time`` (s) and ``sample`` of the trigger, ``peak`` the largest force in
    the record, ``accepted``; a rejected hit has its ``reason`` (one of
    :data:`REASONS`), the ``channel`` it was found on and a ``detail``;
    ``coherence`` is the hit coherence (NaN where not computed)."""

    time: float
    sample: int
    peak: float
    accepted: bool
    reason: str | None = None
    channel: str | None = None
    detail: str = ""
    coherence: float = float("nan")


@dataclass(frozen=True)
class ImpactResult:
    """The averaged result of one impact run.

    Attributes
    ----------
    h1, h2 : FRF — ``(n_lines, n_resp, 1)``, outputs the response labels,
        input the impact DoF.
    coherence : (n_lines, n_resp) float — the ordinary coherence.
    spectra : Spectra — ``G_xx``, ``G_yx``, ``G_yy`` of the windowed records,
        one segment per accepted hit.
    hits : tuple of Hit — every hit found, accepted or not, in time order.
    tau : float or None — the exponential window's decay constant (s).
    added_damping : (n_lines,) float or None — ``1/(τ·2πf)`` on each line
        (``inf`` at 0 Hz): subtract it from a damping ratio fitted to ``h1``.
    records : (n_hits, n_channels, record_length) float — the raw (unwindowed)
        records of every complete hit, force first (for plots).
    record_start : (n_hits,) int — each hit's first sample (``-1``: incomplete).
    windows : ((record_length,), (record_length,)) float — the windows applied
        to the force channel and to the responses.
    fs : float — Hz.
    force_channel : str — the force channel's label.
    options : ImpactOptions
    """

    h1: FRF
    h2: FRF
    coherence: np.ndarray
    spectra: Spectra
    hits: tuple[Hit, ...]
    tau: float | None
    added_damping: np.ndarray | None
    records: np.ndarray
    record_start: np.ndarray
    windows: tuple[np.ndarray, np.ndarray]
    fs: float
    force_channel: str
    options: ImpactOptions

    @property
    def frequencies(self) -> np.ndarray:
        return self.h1.freq

    @property
    def accepted(self) -> tuple[Hit, ...]:
        return tuple(h for h in self.hits if h.accepted)

    @property
    def rejected(self) -> tuple[Hit, ...]:
        return tuple(h for h in self.hits if not h.accepted)


def _as_timedata(data: Any, fs: Any, channels: Any, force: Any) -> TimeData:
    if isinstance(data, TimeData):
        if fs is not None or channels is not None:
            raise ValueError("fs and channels come with a TimeData: give them only with an array")
        return data
    if fs is None:
        raise ValueError("an array needs fs (the sampling rate, Hz); or give a fbsfast.TimeData")
    arr = np.asarray(data)
    n = arr.shape[0] if arr.ndim == 2 else 1
    names = [f"{i}:S" for i in range(n)] if channels is None else list(channels)
    if len(names) != n:
        raise ValueError(f"{len(names)} channel labels for {n} channels in data (shape {arr.shape})")
    f = force if force is not None else 0
    k = names.index(f) if isinstance(f, str) and f in names else f
    quantities = ["force" if i == k else "acceleration" for i in range(n)]
    return TimeData(arr, names, fs, quantities=quantities)


def _force_index(td: TimeData, force: Any) -> int:
    if force is None:
        found = [i for i, q in enumerate(td.quantities) if q == "force"]
        if len(found) != 1:
            raise ValueError(f"give force= (the hammer channel): the data has {len(found)} force channels "
                             f"{[td.channels[i] for i in found]}")
        return found[0]
    if isinstance(force, (int, np.integer)) and not isinstance(force, bool):
        if not -td.n_channels <= force < td.n_channels:
            raise ValueError(f"force = {force} names no channel of the {td.n_channels}")
        return int(force) % td.n_channels
    if isinstance(force, str):
        if force not in td.channels:
            raise ValueError(f"force channel {force!r} is not among the channels {list(td.channels)}")
        return td.channels.index(force)
    raise ValueError(f"force must be a channel label or index, got {force!r}")


def _full_scale(value: Any, channels: Sequence[str], known: Sequence[str]) -> np.ndarray | None:
    """The range of each of ``channels``; a mapping may name any of the data's ``known`` channels."""
    if value is None:
        return None
    if isinstance(value, Mapping):
        unknown = [k for k in value if k not in known]
        if unknown:
            raise OptionError("full_scale", f"full_scale names channels {unknown} that are not in the data")
        r = np.array([value.get(c, np.inf) for c in channels], dtype=float)
    else:
        try:
            r = np.broadcast_to(np.asarray(value, dtype=float), (len(channels),)).copy()
        except (TypeError, ValueError):
            raise OptionError("full_scale", f"full_scale must be one range, one per channel ({len(channels)}) or "
                                            f"{{label: range}}, got {value!r}") from None
    bad = ~(r > 0)
    if bad.any():
        raise OptionError("full_scale", f"full_scale of channel {channels[int(np.argmax(bad))]!r} is "
                                        f"{r[int(np.argmax(bad))]!r}: a measurement range must be positive")
    return r


def _triggers(f: np.ndarray, level: float, pre: int, length: int) -> list[int]:
    rising = np.flatnonzero((f[:-1] < level) & (f[1:] >= level)) + 1
    hits: list[int] = []
    next_free = 0
    for i in rising.tolist():
        if i >= next_free:
            hits.append(i)
            next_free = i - pre + length
    return hits


def _flat_top(x: np.ndarray, run: int) -> bool:
    a = np.abs(x)
    m = a.max()
    if m == 0:
        return False
    at = np.concatenate(([0], (a == m).astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(at))
    return bool(np.any(edges[1::2] - edges[::2] >= run))


def _double_hit(f: np.ndarray, pre: int, fraction: float) -> tuple[bool, int, float]:
    """Whether the force ``f`` of one record holds a second pulse, its sample and its height.

    From the trigger: the first pulse rises to ``fraction`` of the record's peak,
    ends where the force falls below half of that, and any later sample at
    ``fraction`` of the peak or more starts a second pulse (which may be the
    larger one)."""
    peak = f.max()
    after = f[pre:]
    up = np.flatnonzero(after >= fraction * peak)
    if up.size == 0:
        return False, -1, 0.0
    decayed = np.flatnonzero(after[up[0]:] < 0.5 * fraction * peak)
    if decayed.size == 0:
        return False, -1, 0.0
    e = int(up[0] + decayed[0])
    again = np.flatnonzero(after[e:] >= fraction * peak)
    if again.size == 0:
        return False, -1, 0.0
    return True, pre + e + int(again[0]), float(after[e:].max() / peak)


def _hit_coherence(X: np.ndarray, Y: np.ndarray, band: float) -> tuple[np.ndarray, np.ndarray]:
    """The hit coherence of every hit (module docstring) and the response that sets it.

    X (K, nl) and Y (K, ny, nl) are the windowed records' spectra."""
    K = X.shape[0]
    # the force and each response in units of their own power of two: e is a ratio, and no square under- or
    # overflows at any scale of the data
    X = times_pow2(X, -pow2_exponent(X))
    Y = times_pow2(Y, -pow2_exponent(Y, (0, 2)))
    syx = np.einsum("kil,kl->il", Y, X.conj())
    sxx = np.einsum("kl,kl->l", X, X.conj()).real
    c = np.empty(K)
    worst = np.empty(K, dtype=int)
    for k in range(K):  # a loop over hits, not lines
        xx = sxx - (X[k] * X[k].conj()).real
        H = (syx - Y[k] * X[k].conj()) / np.where(xx > 0, xx, np.inf)
        p = np.abs(X[k]) ** 2
        lines = p >= band * p.max()
        r = Y[k][:, lines] - H[:, lines] * X[k][lines]
        e = (np.abs(r) ** 2).sum(axis=1) / np.maximum((np.abs(Y[k][:, lines]) ** 2).sum(axis=1), np.finfo(float).tiny)
        worst[k] = int(np.argmax(e))
        c[k] = 1.0 - e[worst[k]]
    return c, worst


def _frf_quantity(quantities: Sequence[str], labels: Sequence[str]) -> str:
    qs = {_FRF_QUANTITY.get(q, RATIO) for q in quantities}
    if len(qs) > 1:
        raise ValueError(f"the responses measure different quantities {dict(zip(labels, quantities))}: one FRF "
                         "holds one; select the channels of one quantity (TimeData.select)")
    return qs.pop()


def impact(data: Any, force: Any = None, responses: Sequence[str] | None = None, *, fs: Any = None,
           channels: Sequence[str] | None = None, impact_label: str | None = None,
           options: ImpactOptions | None = None, **fields: Any) -> ImpactResult:
    """FRFs of one impact run, averaged over the accepted hits (module docstring).

    Parameters
    ----------
    data : TimeData, or (n_channels, n_samples) array with ``fs``
        The record: the force (hammer) channel and the responses.
    force : str or int, optional
        The force channel (label or index); default the one channel whose
        quantity is ``"force"`` (index 0 for an array).
    responses : sequence of str, optional
        The response channels; default every other channel.
    fs, channels
        Only with an array: the sampling rate (Hz) and the channel labels
        (default ``"0:S"``, ``"1:S"``, …; the responses read as accelerations).
    impact_label : str, optional
        The impact DoF, the FRFs' input; default the force channel's label.
    options : ImpactOptions, optional
        Or its fields as keyword arguments (not both).

    Returns
    -------
    ImpactResult

    Raises
    ------
    ValueError
        No hit found, no hit accepted (the reasons counted), responses of mixed
        quantities, unknown channels; :class:`~fbsfast.OptionError` for a bad option.
    """
    if options is None:
        options = ImpactOptions(**fields)
    elif not isinstance(options, ImpactOptions):
        raise ValueError(f"options must be a fbsfast.measure.ImpactOptions, got {type(options).__name__}")
    elif fields:
        raise ValueError(f"give options or its fields, not both (options and {', '.join(fields)} were given); "
                         "dataclasses.replace(options, ...) changes a field")
    o = options
    td = _as_timedata(data, fs, channels, force)
    fi = _force_index(td, force)
    if responses is None:
        ri = [i for i in range(td.n_channels) if i != fi]
    else:
        names = [responses] if isinstance(responses, str) else list(responses)
        missing = [r for r in names if r not in td.channels]
        if missing:
            raise ValueError(f"responses {missing} are not among the channels {list(td.channels)}")
        ri = [td.channels.index(r) for r in names]
        if fi in ri:
            raise ValueError(f"the force channel {td.channels[fi]!r} cannot also be a response")
    if not ri:
        raise ValueError("no response channel: the data holds only the force")
    order = [fi, *ri]
    labels = [td.channels[i] for i in order]
    quantity = _frf_quantity([td.quantities[i] for i in ri], labels[1:])
    x = np.asarray(td.data, dtype=np.float64)[order]
    f = x[0]
    n, L, pre = x.shape[1], o.record_length, o.pretrigger
    if n < L:
        raise ValueError(f"record_length = {L} is longer than the data ({n} samples)")
    level = o.level if o.level is not None else 0.1 * float(np.abs(f).max())
    if not level > 0:
        raise ValueError(f"the force channel {labels[0]!r} holds no force (all samples zero)")
    trig = _triggers(f, level, pre, L)
    if not trig:
        raise ValueError(f"no hit: the force channel {labels[0]!r} never rises through level = {level:g} "
                         f"(its largest sample is {f.max():g})")
    scale = _full_scale(o.full_scale, labels, td.channels)

    # ---- the checks on the raw records, per hit
    n_hits = len(trig)
    starts = np.array([i - pre if (i - pre >= 0 and i - pre + L <= n) else -1 for i in trig])
    records = np.stack([x[:, s:s + L] if s >= 0 else np.zeros((len(order), L)) for s in starts])
    rows: list[dict[str, Any]] = []
    for k, i in enumerate(trig):
        row: dict[str, Any] = dict(time=td.start + i / td.fs, sample=int(i), accepted=True)
        rec = records[k]
        row["peak"] = float(f[max(i - pre, 0):i - pre + L].max())
        if starts[k] < 0:
            row.update(accepted=False, reason="incomplete", channel=labels[0],
                       detail=f"the record {i - pre}:{i - pre + L} runs outside the data 0:{n}")
        if row["accepted"] and scale is not None:
            over = np.abs(rec) >= (1.0 - o.clip_tolerance) * scale[:, None]
            if over.any():
                c = int(np.argmax(over.any(axis=1)))
                row.update(accepted=False, reason="overload", channel=labels[c],
                           detail=f"|x| reaches {np.abs(rec[c]).max():g} of the range {scale[c]:g}")
        if row["accepted"] and o.flat_top:
            for c in range(len(order)):
                if _flat_top(rec[c], o.flat_top):
                    row.update(accepted=False, reason="clipped", channel=labels[c],
                               detail=f"its peak {np.abs(rec[c]).max():g} is held for {o.flat_top} samples or more")
                    break
        if row["accepted"]:
            dbl, j, height = _double_hit(rec[0], pre, o.double_hit)
            if dbl:
                row.update(accepted=False, reason="double hit", channel=labels[0],
                           detail=f"a second pulse {(j - pre) / td.fs * 1e3:.3g} ms after the trigger, "
                                  f"{height:.0%} of the peak")
        rows.append(row)

    # ---- the windows, per channel, and the hit coherence
    wf = np.ones(L) if o.force_window is None else get_window(o.force_window, L, td.fs)
    wr = np.ones(L) if o.response_window is None else get_window(o.response_window, L, td.fs)
    if o.force_exponential:
        wf = wf * wr
    windowed = records.copy()
    windowed[:, 0] *= wf
    windowed[:, 1:] *= wr
    coh = np.full(n_hits, np.nan)
    cand = [k for k in range(n_hits) if rows[k]["accepted"]]
    if o.min_coherence is not None and len(cand) >= 3:
        spec = np.fft.rfft(windowed[cand], axis=-1)
        alive = list(range(len(cand)))
        while True:
            c, worst = _hit_coherence(spec[alive, 0], spec[alive, 1:], o.band)
            for a, ck in zip(alive, c):
                coh[cand[a]] = ck
            m = int(np.argmin(c))
            if c[m] >= o.min_coherence or len(alive) < 3:
                break
            k = cand[alive[m]]
            rows[k].update(accepted=False, reason="low coherence", channel=labels[1 + worst[m]],
                           detail=f"hit coherence {c[m]:.3g} < min_coherence = {o.min_coherence:g}")
            del alive[m]
    hits = tuple(Hit(coherence=float(coh[k]), **rows[k]) for k in range(n_hits))
    good = [k for k in range(n_hits) if hits[k].accepted]
    if not good:
        counts = {r: sum(h.reason == r for h in hits) for r in REASONS}
        raise ValueError(f"no hit accepted of the {n_hits} found: " + ", ".join(f"{v} {r}" for r, v in counts.items()
                                                                                 if v))

    # ---- the averages over the accepted hits: one boxcar segment per hit in the Rust core
    flat = windowed[good].transpose(1, 0, 2).reshape(len(order), len(good) * L)
    s = spectra(flat, td.fs, references=[0], responses=list(range(1, len(order))), window="boxcar",
                nperseg=L, noverlap=0, detrend=None, scaling=o.scaling, threads=o.threads)
    H1 = h1(s.G_yx, s.G_xx, threads=o.threads)
    nl, ny = s.G_yx.shape[:2]
    # H2 = G_yy / G_xy per response: each response's 1 × 1 system as a "line" of h2
    H2 = h2(s.G_yx.reshape(nl * ny, 1, 1), s.G_yy.reshape(nl * ny, 1, 1).astype(complex),
            threads=o.threads).reshape(nl, ny, 1)
    gamma = coherence_ordinary(s.G_yx, s.G_xx, s.G_yy)[:, :, 0]
    impact_dof = labels[0] if impact_label is None else impact_label
    outs = labels[1:]
    tau = None if o.response_window is None else o.response_window.decay_constant(L, td.fs)
    added = None if o.response_window is None else o.response_window.added_damping(s.frequencies, L, td.fs)
    return ImpactResult(
        h1=FRF(s.frequencies, H1, outs, [impact_dof], quantity),
        h2=FRF(s.frequencies, H2, outs, [impact_dof], quantity),
        coherence=gamma, spectra=s, hits=hits, tau=tau, added_damping=added,
        records=records, record_start=starts, windows=(wf, wr), fs=td.fs, force_channel=labels[0], options=o,
    )


@dataclass(frozen=True)
class RovingResult:
    """A roving-hammer run: ``h1``, ``h2`` — :class:`~fbsfast.FRF` ``(n_lines,
    n_resp, n_impacts)``, inputs the impact DoFs in the order of the runs;
    ``coherence`` ``(n_lines, n_resp, n_impacts)``; ``hits`` — the hit table of
    each impact DoF; ``runs`` — each run's :class:`ImpactResult`."""

    h1: FRF
    h2: FRF
    coherence: np.ndarray
    hits: dict[str, tuple[Hit, ...]]
    runs: tuple[ImpactResult, ...]


def roving_hammer(runs: Sequence[Any], force: Any = None, responses: Sequence[str] | None = None, *,
                  options: ImpactOptions | None = None, **fields: Any) -> RovingResult:
    """One FRF matrix from a roving-hammer run: one impact DoF per file or per segment.

    Parameters
    ----------
    runs : sequence of TimeData or of (TimeData, impact_label)
        One per impact DoF; a bare TimeData's impact DoF is its force
        channel's label. A segment of a longer record is
        ``data.between(t0, t1)``. Every run holds the same response channels
        (any order; the first run's order is kept) at the same sampling rate.
    force, responses, options, fields
        As :func:`impact`, the same for every run.
    """
    if isinstance(runs, (TimeData, str)) or not isinstance(runs, Sequence) or not runs:
        raise ValueError("runs must be a non-empty sequence of TimeData or (TimeData, impact_label) pairs")
    if options is None:
        options = ImpactOptions(**fields)
    elif fields:
        raise ValueError(f"give options or its fields, not both (options and {', '.join(fields)} were given)")
    results: list[ImpactResult] = []
    for k, run in enumerate(runs):
        td, label = run if isinstance(run, tuple) else (run, None)
        if not isinstance(td, TimeData):
            raise ValueError(f"run {k} must be a TimeData or a (TimeData, impact_label) pair, got {type(td).__name__}")
        try:
            results.append(impact(td, force, responses, impact_label=label, options=options))
        except ValueError as e:
            raise type(e)(f"run {k} ({label or 'impact at its force channel'}): {e}") from None
    first = results[0]
    outs = first.h1.outputs
    inputs = [r.h1.inputs[0] for r in results]
    dup = sorted({i for i in inputs if inputs.count(i) > 1})
    if dup:
        raise ValueError(f"impact DoFs {dup} appear in more than one run: one run per impact DoF")
    cols1, cols2, cohs = [], [], []
    for k, r in enumerate(results):
        if r.fs != first.fs:
            raise ValueError(f"run {k} is sampled at {r.fs:g} Hz but run 0 at {first.fs:g} Hz")
        if set(r.h1.outputs) != set(outs):
            raise ValueError(f"run {k} has the responses {sorted(set(r.h1.outputs) ^ set(outs))} that run 0 "
                             "has not (or lacks them): every run needs the same response channels")
        if r.h1.quantity != first.h1.quantity:
            raise ValueError(f"run {k} measures {r.h1.quantity} but run 0 {first.h1.quantity}")
        idx = [r.h1.outputs.index(o) for o in outs]
        cols1.append(r.h1.data[:, idx, 0])
        cols2.append(r.h2.data[:, idx, 0])
        cohs.append(r.coherence[:, idx])
    f = first.frequencies
    return RovingResult(
        h1=FRF(f, np.stack(cols1, axis=-1), outs, inputs, first.h1.quantity),
        h2=FRF(f, np.stack(cols2, axis=-1), outs, inputs, first.h1.quantity),
        coherence=np.stack(cohs, axis=-1),
        hits={i: r.hits for i, r in zip(inputs, results)},
        runs=tuple(results),
    )
