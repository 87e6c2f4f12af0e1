"""Frequency-dependent channel weights: how much each channel is trusted on
each spectral line.

A weighted least-squares fit ``min ‖W^{1/2}(A x − b)‖`` with ``W =
diag(w)`` trusts the channels in proportion to ``w``; the best linear
unbiased estimate takes ``w = 1/σ²``, the inverse variance of each channel.
A measurement's quality changes along the band — coherence drops at
anti-resonances, a sensor saturates around one mode — so the weights are a
stack ``w(ω)`` ``(n_lines, n_channels)``, one row per line:
:class:`LineWeights` holds it with the frequency lines and the channel
labels. It is made from

- the **coherence** ``γ²(ω)`` of H1 estimates (:func:`from_coherence`):
  ``w = γ²/(1 − γ²)``, the inverse of the relative variance
  ``var(|Ĥ₁|)/|H|² ≈ (1 − γ²)/(2 n_d γ²)`` of an H1 estimate from ``n_d``
  averages (Bendat & Piersol) up to the constant ``2 n_d``;
- a supplied **variance** ``σ²(ω)`` (:func:`from_variance`): ``w = 1/σ²``;
- a **callable** of frequency (:func:`from_callable`): ``w(f)`` on the
  whole frequency vector, or ``w(f, label)`` per channel;
- **constants** (:func:`constant`): one number, or one per channel.

The weights are used by the virtual point transformation
(:class:`fbsfast.vpt.VPT`'s ``Wu``/``Wf``: ``T_u(ω) = (R_uᵀ W(ω) R_u)⁻¹
R_uᵀ W(ω)`` on every line) and by the blocked-force inversion
(:func:`fbsfast.tpa.identify_forces`'s ``weights``: ``min ‖W(ω)^{1/2}(H f −
u)‖``), and convert to an array (``np.asarray(w)``) for SEMM's ``weights``.
Weights constant over the lines keep the unweighted code paths (the fast
path of a static weighting).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from . import dofs
from ._arrays import check_fits

__all__ = ["LineWeights", "from_coherence", "from_variance", "from_callable", "constant", "for_channels"]

#: the default cap of the coherence in :func:`from_coherence` (largest weight 999)
MAX_COHERENCE = 0.999
#: how far a coherence may exceed 1 by rounding before it is refused
COHERENCE_SLACK = 1e-9
#: the smallest variance whose weight ``1/σ²`` is finite (a smaller one claims an exact channel, like 0)
MIN_VARIANCE = float(np.nextafter(1.0 / np.finfo(float).max, 1.0))
#: more averages than this overflow the weights of :func:`from_coherence` (far beyond any measurement)
_MAX_AVERAGES = 10**300


def _real(values: Any, what: str) -> np.ndarray:
    """``values`` as a new float array: complex numbers (a non-zero imaginary
    part: numpy would keep the real part with only a ``ComplexWarning``) and
    anything that is not a number are a ``ValueError`` naming ``what``. A
    complex array whose imaginary parts are all 0 is read as its real part."""
    try:
        a = np.asarray(values)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be real numbers, got {type(values).__name__}") from None
    check_fits(a.shape, float, what)   # before the copy and the passes over it (a broadcast view is 16 bytes)
    if np.iscomplexobj(a):
        bad = a.imag != 0
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0]) if a.ndim else ()
            raise ValueError(f"{what} must be real numbers, got the complex value {complex(a[idx])!r}"
                             + (f" at index {idx}" if idx else ""))
        a = a.real
    if a.dtype == np.bool_ or not (np.issubdtype(a.dtype, np.number) or a.dtype == object):
        raise ValueError(f"{what} must be real numbers, got dtype {a.dtype}")
    try:
        return np.array(a, dtype=float)
    except (TypeError, ValueError):   # an object array holding complex numbers or strings
        raise ValueError(f"{what} must be real numbers") from None


def _real_scalar(value: Any, what: str) -> float:
    """A real finite number, else a ``ValueError`` naming ``what``."""
    try:
        a = _real(value, what)
    except ValueError:
        a = np.array(np.nan)
    if a.ndim != 0 or not np.isfinite(a):
        raise ValueError(f"{what} must be a finite real number, got {value!r}")
    return float(a)


def _first_bad(values: np.ndarray, bad: np.ndarray) -> tuple[int, int]:
    k, c = np.argwhere(bad)[0]
    return int(k), int(c)


def _where(freq: np.ndarray | None, labels: Sequence[str], k: int, c: int) -> str:
    at = f"line {k}" + (f" ({freq[k]:g} Hz)" if freq is not None else "")
    return f"{at}, channel {labels[c]!r}"


def _check_values(values: np.ndarray, freq: np.ndarray | None, labels: Sequence[str], what: str) -> None:
    """Finite and >= 0, else a ValueError naming the first bad line and channel."""
    bad = ~np.isfinite(values)
    if bad.any():
        k, c = _first_bad(values, bad)
        raise ValueError(f"{what}: {_where(freq, labels, k, c)}: {float(values[k, c])} is not finite")
    bad = values < 0
    if bad.any():
        k, c = _first_bad(values, bad)
        raise ValueError(f"{what}: {_where(freq, labels, k, c)}: {float(values[k, c]):g} is negative "
                         "(weights are >= 0)")


class LineWeights:
    """Channel weights per spectral line.

    Parameters
    ----------
    freq : array_like (n_lines,)
        The frequency lines in Hz (finite, increasing).
    labels : sequence of str
        The channels, ``NODE:DIR`` (stored canonical: a reversed label is the
        same channel, a weight has no sign).
    values : array_like (n_lines, n_channels)
        The weights: finite and ``>= 0`` (0 drops a channel on that line).

    Raises
    ------
    ValueError
        Wrong shape, duplicated labels, or a negative / non-finite weight
        (naming its line, frequency and channel).

    Notes
    -----
    The values are a read-only copy: ``np.asarray(w)`` or :attr:`values`
    gives the ``(n_lines, n_channels)`` array (e.g. for
    :func:`fbsfast.hybrid`'s ``weights=``).
    """

    __array_priority__ = 10.0

    def __init__(self, freq: Any, labels: Sequence[str], values: Any):
        f = _real(freq, "freq").reshape(-1) if np.ndim(freq) <= 1 else None
        if f is None or f.size == 0:
            raise ValueError(f"freq must be a non-empty 1-D array of lines, got shape {np.shape(freq)}")
        if not np.all(np.isfinite(f)) or np.any(np.diff(f) <= 0):
            raise ValueError("freq must be finite and strictly increasing")
        if isinstance(labels, str):
            raise ValueError(f"labels must be a sequence of channel labels, got the string {labels!r}")
        canon, _signs = dofs.canonical(list(labels), "weight label")
        try:
            shape = np.shape(values)
        except ValueError:          # ragged nested lists: _real names them below
            shape = None
        if shape is not None and shape != (f.size, len(canon)):   # by shape, before any copy
            raise ValueError(f"values must be (n_lines, n_channels) = ({f.size}, {len(canon)}), got {shape}")
        v = _real(values, "values")
        _check_values(v, f, canon, "weights")
        f.setflags(write=False)
        v.setflags(write=False)
        self._freq = f
        self._labels = tuple(canon)
        self._values = v

    @property
    def freq(self) -> np.ndarray:
        """The lines in Hz ``(n_lines,)`` (read-only)."""
        return self._freq

    @property
    def labels(self) -> tuple[str, ...]:
        """The channels (canonical labels)."""
        return self._labels

    @property
    def values(self) -> np.ndarray:
        """The weights ``(n_lines, n_channels)`` (read-only)."""
        return self._values

    @property
    def n_lines(self) -> int:
        return self._freq.size

    @property
    def shape(self) -> tuple[int, int]:
        return self._values.shape

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        if copy:
            return np.array(self._values, dtype=dtype)
        return self._values if dtype is None else self._values.astype(dtype)

    def __len__(self) -> int:
        return len(self._labels)

    def __repr__(self) -> str:
        v = self._values
        return (f"LineWeights({self.n_lines} lines {self._freq[0]:g}-{self._freq[-1]:g} Hz, {len(self)} channels, "
                f"{'constant' if self.is_constant() else 'frequency-dependent'}, range {v.min():.3g}-{v.max():.3g})")

    def is_constant(self) -> bool:
        """Whether every line has the same weights (the static fast path)."""
        return bool(np.all(self._values == self._values[:1]))

    def sel(self, labels: Sequence[str]) -> LineWeights:
        """The weights of ``labels`` (in that order); an unknown label is a
        ``ValueError`` naming it and the closest known ones."""
        if isinstance(labels, str):
            labels = [labels]
        idx = dofs.index_of(list(self._labels), labels, "weighted channel")
        return LineWeights(self._freq, [self._labels[i] for i in idx], self._values[:, idx])

    def __mul__(self, other: Any) -> LineWeights:
        """The product of two weightings of the same lines and channels (e.g.
        coherence × a trust function), or a scaling by a number ≥ 0."""
        if isinstance(other, LineWeights):
            if other.n_lines != self.n_lines or not np.allclose(other.freq, self._freq, rtol=1e-12, atol=0):
                raise ValueError("weights on different frequency lines cannot be multiplied")
            other = other.sel(self._labels).values
        else:
            other = _real(other, "the factor")
            if other.ndim != 0:
                raise ValueError("LineWeights multiply by LineWeights or by a number")
        return LineWeights(self._freq, self._labels, self._values * other)

    __rmul__ = __mul__


# ------------------------------------------------------------------ makers
def _stack(values: Any, freq: Any, labels: Sequence[str], what: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    f = _real(freq, "freq").reshape(-1)
    canon, _ = dofs.canonical(list(labels), "weight label")
    v = _real(values, what)
    if v.shape != (f.size, len(canon)):
        raise ValueError(f"{what} must be (n_lines, n_channels) = ({f.size}, {len(canon)}), got {v.shape}")
    bad = np.isnan(v)
    if bad.any():
        k, c = _first_bad(v, bad)
        raise ValueError(f"{what}: {_where(f, canon, k, c)}: NaN")
    return f, v, canon


def from_coherence(coherence: Any, freq: Any, labels: Sequence[str], *, n_averages: float | None = None,
                   min_coherence: float = 0.0, max_coherence: float = MAX_COHERENCE) -> LineWeights:
    """Weights from the coherence ``γ²`` of H1 estimates: ``w = γ²/(1 − γ²)``.

    Parameters
    ----------
    coherence : array_like (n_lines, n_channels)
        The (multiple) coherence of each channel on each line, in ``[0, 1]``.
    freq, labels
        The lines (Hz) and the channels.
    n_averages : float, optional
        The number of independent averages ``n_d`` of the estimates (a real
        number > 0: overlapped segments are worth fewer, and H1 on ``q``
        references has ``n_d − q + 1``; :func:`fbsfast.measure.line_weights`
        passes that): the weights are then ``2 n_d γ²/(1 − γ²)``, the inverse
        relative variance of ``|Ĥ₁|`` itself (comparable across measurements
        with different averaging).
    min_coherence : float
        Lines where ``γ² < min_coherence`` get weight 0 (the channel is
        dropped there).
    max_coherence : float
        ``γ²`` is capped at this value before the ratio, so a coherence of 1
        gives the finite weight ``max/(1 − max)`` (999 by default) instead of
        an infinite one.

    Raises
    ------
    ValueError
        A coherence outside ``[0, 1]`` or NaN (naming line and channel), or
        bad ``min_coherence``/``max_coherence``/``n_averages``.
    """
    f, g, canon = _stack(coherence, freq, labels, "coherence")
    min_coherence = _real_scalar(min_coherence, "min_coherence")
    max_coherence = _real_scalar(max_coherence, "max_coherence")
    if not (0.0 <= min_coherence < 1.0):
        raise ValueError(f"min_coherence must be in [0, 1), got {min_coherence!r}")
    if not (min_coherence <= max_coherence < 1.0) or max_coherence <= 0:
        raise ValueError(f"max_coherence must be in (max(0, min_coherence), 1), got {max_coherence!r}")
    bad = (g < 0) | (g > 1 + COHERENCE_SLACK)
    if bad.any():
        k, c = _first_bad(g, bad)
        raise ValueError(f"coherence: {_where(f, canon, k, c)}: {float(g[k, c]):g} is outside [0, 1]")
    scale = 1.0
    if n_averages is not None:
        if isinstance(n_averages, bool) or not isinstance(n_averages, (int, float, np.integer, np.floating)) \
                or not n_averages > 0:
            raise ValueError(f"n_averages must be a positive number, got {n_averages!r}")
        scale = 2.0 * float(min(n_averages, _MAX_AVERAGES))
        if n_averages > _MAX_AVERAGES or not np.isfinite(scale * max_coherence / (1.0 - max_coherence)):
            raise ValueError("n_averages is too large: the weights 2 n_d γ²/(1 − γ²) overflow")
    gc = np.minimum(g, max_coherence)
    w = scale * gc / (1.0 - gc)
    w[g < min_coherence] = 0.0
    return LineWeights(f, canon, w)


def from_variance(variance: Any, freq: Any, labels: Sequence[str], *,
                  min_variance: float | None = None) -> LineWeights:
    """Weights from the variance ``σ²`` of each channel: ``w = 1/σ²`` (the
    best linear unbiased estimate's weighting).

    Parameters
    ----------
    variance : array_like (n_lines, n_channels)
        ``σ²`` per line and channel, ``>= 0``; ``inf`` gives weight 0 (no
        information on that line).
    freq, labels
        The lines (Hz) and the channels.
    min_variance : float, optional
        A zero variance claims an exact channel and an infinite weight: it is
        refused unless ``min_variance > 0`` is given, which caps every weight
        at ``1/min_variance`` (variances below it are raised to it). A
        variance so small that ``1/σ²`` overflows (below about ``5.6e-309``,
        :data:`MIN_VARIANCE`) makes the same claim — an exact channel — and
        is treated like 0: refused without ``min_variance``, capped with it.
        The weights are therefore always finite.

    Raises
    ------
    ValueError
        A complex, negative or NaN variance, a zero one (or one below
        :data:`MIN_VARIANCE`) without ``min_variance``, naming line and
        channel; a ``min_variance`` that is not a real number in
        ``[MIN_VARIANCE, inf)``.
    """
    f, s, canon = _stack(variance, freq, labels, "variance")
    bad = s < 0
    if bad.any():
        k, c = _first_bad(s, bad)
        raise ValueError(f"variance: {_where(f, canon, k, c)}: {float(s[k, c]):g} is negative")
    if min_variance is not None:
        mv = _real_scalar(min_variance, "min_variance")
        if not mv >= MIN_VARIANCE:
            raise ValueError(f"min_variance must be a finite number >= {MIN_VARIANCE:.3g} (its inverse, the "
                             f"largest weight, finite), got {min_variance!r}")
        s = np.maximum(s, mv)
    bad = s < MIN_VARIANCE
    if bad.any():
        k, c = _first_bad(s, bad)
        what = "a zero variance" if s[k, c] == 0 else f"the variance {float(s[k, c]):g} (its inverse overflows)"
        raise ValueError(f"variance: {_where(f, canon, k, c)}: {what} gives an infinite weight (an exact "
                         "channel); give min_variance= to cap the weights at 1/min_variance")
    w = 1.0 / s
    return LineWeights(f, canon, w)


def from_callable(func: Callable[..., Any], freq: Any, labels: Sequence[str]) -> LineWeights:
    """Weights from a function of frequency, called once on the whole
    frequency vector (never line by line).

    Parameters
    ----------
    func : callable
        ``func(f)`` with ``f`` the lines ``(n_lines,)`` returning
        ``(n_lines, n_channels)``, ``(n_lines,)`` (the same for every
        channel) or a number; or ``func(f, label)`` (two parameters),
        called once per channel, returning ``(n_lines,)`` or a number.
    freq, labels
        The lines (Hz) and the channels.

    Raises
    ------
    ValueError
        A result of the wrong shape (naming the channel for ``func(f,
        label)``) or a bad weight (naming line and channel).
    """
    if not callable(func):
        raise ValueError(f"func must be callable, got {type(func).__name__}")
    f = _real(freq, "freq").reshape(-1)
    canon, _ = dofs.canonical(list(labels), "weight label")
    n, m = f.size, len(canon)
    try:
        params = [p for p in inspect.signature(func).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty]
        per_label = len(params) >= 2
    except (TypeError, ValueError):  # builtins without a signature: one argument
        per_label = False
    if per_label:
        cols = []
        for lab in canon:
            r = _real(func(f.copy(), lab), f"func(f, {lab!r})")
            if r.ndim == 0:
                r = np.full(n, float(r))
            if r.shape != (n,):
                raise ValueError(f"func(f, {lab!r}) must return ({n},) weights or a number, got shape {r.shape}")
            cols.append(r)
        w = np.stack(cols, axis=1) if cols else np.zeros((n, 0))
    else:
        r = _real(func(f.copy()), "func(f)")
        if r.ndim == 0:
            w = np.full((n, m), float(r))
        elif r.shape == (n,) or r.shape == (n, 1):
            w = np.repeat(r.reshape(n, 1), m, axis=1)
        elif r.shape == (n, m):
            w = r
        else:
            raise ValueError(f"func(f) must return (n_lines, n_channels) = ({n}, {m}), ({n},) or a number, got "
                             f"shape {r.shape}")
    return LineWeights(f, canon, w)


def constant(value: Any, freq: Any, labels: Sequence[str]) -> LineWeights:
    """The same weights on every line: one number, one per channel
    ``(n_channels,)``, or a ``label -> weight`` mapping (channels not in it
    weigh 1)."""
    f = _real(freq, "freq").reshape(-1)
    canon, _ = dofs.canonical(list(labels), "weight label")
    row = _static_row(value, canon, "value")
    return LineWeights(f, canon, np.broadcast_to(row, (f.size, len(canon))))


def _static_row(value: Any, labels: Sequence[str], what: str) -> np.ndarray:
    m = len(labels)
    if isinstance(value, Mapping):
        canon = {dofs.parse(k, f"{what} label").label: _real_scalar(v, f"{what}[{k!r}]") for k, v in value.items()}
        unknown = [k for k in canon if k not in labels]
        if unknown:
            raise ValueError(f"{what}: no channel {unknown[0]!r}{dofs.closest(unknown[0], list(labels))}")
        return np.array([canon.get(x, 1.0) for x in labels])
    a = _real(value, what)
    if a.ndim == 0:
        return np.full(m, float(a))
    if a.shape != (m,):
        raise ValueError(f"{what} must be a number, ({m},) per channel or a label mapping, got shape {a.shape}")
    return a


def for_channels(weights: Any, labels: Sequence[str], *, freq: Any = None, n_lines: int | None = None,
                 what: str = "weights") -> np.ndarray | None:
    """``weights`` as an ``(n_lines, len(labels))`` array in the order of
    ``labels`` — the one reader of a weights argument (VPT, TPA).

    ``weights`` is None (returned as None), a :class:`LineWeights` (its
    channels selected by label; extra channels ignored, a missing one is an
    error; its lines must be ``freq`` where that is given), an
    ``(n_lines, n_channels)`` array in the order of ``labels``, or a
    constant (a number, ``(n_channels,)``, a label mapping), broadcast to
    ``n_lines`` (or ``freq``'s length). Raises ``ValueError`` naming
    ``what``, the first bad line and channel, or the mismatch.
    """
    if weights is None:
        return None
    f = None if freq is None else _real(freq, "freq").reshape(-1)
    nl = f.size if f is not None else n_lines
    if isinstance(weights, LineWeights):
        missing = [x for x in (dofs.parse(lab, "channel").label for lab in labels) if x not in weights.labels]
        if missing:
            raise ValueError(f"{what}: no weights for channel {missing[0]!r}"
                             f"{dofs.closest(missing[0], list(weights.labels))} (give every channel a weight)")
        w = weights.sel(list(labels))
        if f is not None:
            if w.n_lines != f.size or not np.allclose(w.freq, f, rtol=1e-9, atol=0):
                raise ValueError(f"{what}: the weights' {w.n_lines} lines ({w.freq[0]:g}-{w.freq[-1]:g} Hz) are "
                                 f"not the data's {f.size} lines ({f[0]:g}-{f[-1]:g} Hz)")
        elif nl is not None and w.n_lines != nl:
            raise ValueError(f"{what}: {w.n_lines} lines of weights for {nl} lines of data")
        return w.values
    if not isinstance(weights, Mapping) and np.ndim(weights) == 2:
        a = _real(weights, what)
        if a.shape[1] != len(labels) or (nl is not None and a.shape[0] != nl):
            raise ValueError(f"{what} must be (n_lines, n_channels) = ({nl if nl is not None else 'n_lines'}, "
                             f"{len(labels)}), got {a.shape}")
        _check_values(a, f, list(labels), what)
        return a
    if nl is None:
        raise ValueError(f"{what}: constant weights need the number of lines")
    row = _static_row(weights, list(labels), what)
    w = np.broadcast_to(row, (nl, len(labels)))
    _check_values(w, f, list(labels), what)
    return w
