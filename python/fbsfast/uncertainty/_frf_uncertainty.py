"""The random error of a measured FRF (:class:`FRFUncertainty`,
:func:`h1_variance`) and what the propagation and the Monte Carlo read of it:
the second moments of its linear images on a part's entries
(:func:`moments`, :func:`linear_variance`) and the entries a sample perturbs
(:func:`sampled_entries`). They read the model's own representation (a
variance, or the FRF and a relative level kept lazy; the squared gains), so
they live with it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..data.frf import FRF
from ..measure import SINGULAR_RCOND, MeasuredFRF, Spectra, coherence_partial, h1

if TYPE_CHECKING:  # annotations only: ._parts imports this module
    from ._parts import Part


#: the largest standard deviation whose square (a variance) is finite in float64
MAX_STD = float(np.sqrt(np.finfo(float).max))
#: the smallest non-zero standard deviation whose square is a normal float64 (no digits lost)
MIN_STD = float(np.sqrt(np.finfo(float).tiny))


def _variance_range(std: np.ndarray, name: str, hint: str, first_line: int = 0) -> None:
    """A model held as a variance: every std's square must be a normal float64 (or 0). ``std`` may be
    the chunk of lines from ``first_line`` on (the index in the error counts from the whole FRF)."""
    bad = (std > MAX_STD) | ((std > 0) & (std < MIN_STD))
    if bad.any():
        idx = tuple(int(i) + (first_line if k == 0 else 0) for k, i in enumerate(np.argwhere(bad)[0]))
        v = float(std[(idx[0] - first_line, *idx[1:])])
        raise ValueError(f"{name}: the std {v:.3g} at (line, output, input) {idx} has no float64 variance (its "
                         f"square {'overflows' if v > 1 else 'underflows'}); {hint}")


def checked_array(value: Any, name: str, *, where: str = "index", complex_ok: bool = False,
                  nonnegative: bool = True, copy: bool = True) -> np.ndarray:
    """``value`` as a new float (``complex_ok``: complex) array whose every
    entry is finite (and ``>= 0`` where ``nonnegative``): the one check of
    the arrays and numbers given to the uncertainty entry points (variances,
    standard deviations, levels, gains, coherences, spectra). Anything else
    is a ``ValueError`` naming ``name`` and the first offending entry by its
    ``where`` index (e.g. ``"(line, output, input)"``); the shape is the
    caller's to check. A complex array whose imaginary parts are all 0 is
    real. ``copy=False``, for a caller that only reads it: ``value`` itself
    (or its real view) where it already is such an array."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from None
    if a.dtype == object:
        try:
            a = a.astype(complex)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from None
    if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.number):
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__} of dtype {a.dtype}")

    def at(bad: np.ndarray) -> str:
        return f" at {where} {tuple(int(i) for i in np.argwhere(bad)[0])}" if a.ndim else ""

    if np.iscomplexobj(a) and not complex_ok:
        bad = a.imag != 0
        if bad.any():
            raise ValueError(f"{name} must be real, got the complex value {complex(a[bad].flat[0])!r}{at(bad)}")
        a = a.real
    a = (np.array if copy else np.asarray)(a, dtype=complex if np.iscomplexobj(a) else float)
    bad = np.isnan(a)
    if bad.any():
        raise ValueError(f"{name} is NaN{at(bad)}")
    bad = np.isinf(a)
    if bad.any():
        raise ValueError(f"{name} is infinite{at(bad)}")
    if nonnegative and not np.iscomplexobj(a):
        bad = a < 0
        if bad.any():
            raise ValueError(f"{name} is negative ({float(a[bad].flat[0]):g}){at(bad)}")
    return a


def _frf_array(frf: Any, copy: bool = True) -> np.ndarray:
    """The nominal FRF ``(n_lines, n_out, n_in)`` of an error model (an FRF's data is checked already;
    ``copy=False``: an array given is not copied, for a caller that only reads it)."""
    if isinstance(frf, FRF):
        return frf.data
    H = checked_array(frf, "frf", where="(line, output, input)", complex_ok=True, nonnegative=False, copy=copy)
    H = H.astype(complex, copy=False)        # the relative model reads its interleaved real view
    if H.ndim != 3:
        raise ValueError(f"frf must have shape (n_lines, n_outputs, n_inputs), got {H.shape}")
    return H


def amax(H: np.ndarray) -> float:
    """The largest ``|re|``, ``|im|`` of ``H`` (reductions of views: no temporary of ``H``'s size)."""
    if H.size == 0:
        return 0.0
    parts = (H.real, H.imag) if np.iscomplexobj(H) else (H,)
    return float(max(max(np.max(x), -np.min(x)) for x in parts))


def pow2(x: np.ndarray, e: int) -> np.ndarray:
    """``x · 2^e``, exact (a new array; float or complex)."""
    if e == 0:
        return np.array(x)
    if np.iscomplexobj(x):
        return np.ldexp(x.real, e) + 1j * np.ldexp(x.imag, e)
    return np.ldexp(x, e)


def unit_exponent(models: Any) -> int:
    """The exponent ``e`` of the power of two ``2^e`` nearest the largest
    error std of any entry of the ``models``: the propagation forms its
    moments in units of ``2^e`` (``E|δ|²/4^e``) so that FRFs anywhere in
    float64's range (1e-300 … 1e300) neither under- nor overflow in the
    variances, whose own range is only the square root of float64's."""
    top = max((u._std_scale() for u in models), default=0.0)
    return int(np.frexp(top)[1]) if top > 0 and np.isfinite(top) else 0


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
    H = _frf_array(frf, copy=False)
    if isinstance(n_averages, bool) or not isinstance(n_averages, (int, np.integer)) or n_averages < 1:
        raise ValueError(f"n_averages must be a positive integer, got {n_averages!r}")
    return _h1_variance(H, coherence, float(n_averages))


def _h1_variance(H: np.ndarray, coherence: Any, dof: float) -> np.ndarray:
    """:func:`h1_variance` with a real number of (effective) averages ``dof > 0``. In cache-sized chunks
    of lines (:data:`CHUNK_BYTES`): no temporary of the FRF's size, only the result."""
    g = checked_array(coherence, "coherence", where="(line, output, input)", copy=False)
    try:
        g = np.broadcast_to(g, H.shape)
    except ValueError:
        raise ValueError(f"coherence has shape {g.shape}; it must broadcast to the FRF's {H.shape}") from None
    nf = H.shape[0]
    step = max(1, min(nf, CHUNK_BYTES // max(16 * H.shape[1] * H.shape[2], 1)))
    chunks = [slice(a, min(nf, a + step)) for a in range(0, nf, step)]
    for sl in chunks:                        # the coherence first, over all lines: its error comes first
        bad = (g[sl] <= 0) | (g[sl] > 1)
        if bad.any():
            at = np.argwhere(bad)[0]
            idx = (int(at[0]) + sl.start, *(int(i) for i in at[1:]))
            raise ValueError(f"coherence must be in (0, 1]; it is {float(g[idx])!r} at (line, output, input) {idx}")
    out = np.empty(H.shape)
    for sl in chunks:
        gc = g[sl]
        # σ = √((1 − γ²)/(n_d γ²)) |H|, formed as a std first: a variance beyond float64 is refused, not inf or 0
        with np.errstate(over="ignore"):
            std = np.sqrt((1.0 - gc) / (dof * gc)) * np.abs(H[sl])
        _variance_range(std, "frf", "give the FRF in other units, or use FRFUncertainty.relative (any scale)",
                        sl.start)
        np.square(std, out=out[sl])
    return out


def _mimo_h1_variance(spectra: Spectra, H1: np.ndarray, H: np.ndarray) -> np.ndarray:
    """``E|δH_ij|² = (1 − γ²_ij·rest)/(n γ²_ij·rest) |H_ij|²``, ``n = n_d − n_ref + 1``
    (Bendat & Piersol, 4th ed., §9.3) with the effective number of averages ``n_d`` of overlapped
    segments (:func:`fbsfast.measure.effective_averages`), the partial coherence from the H1 estimate ``H1``."""
    g = coherence_partial(spectra.G_yx, spectra.G_xx, spectra.G_yy, H=H1)
    n = spectra.degrees_of_freedom
    return _h1_variance(H, np.minimum(g, 1.0, out=g), n)


def _gain(value: Any, n_lines: int, n: int, what: str) -> np.ndarray | None:
    """A per-channel gain std as ``(1 | n_lines, n)`` (real, ≥ 0, finite), squared."""
    if value is None:
        return None
    s = checked_array(value, what, where="(line, channel)" if np.ndim(value) == 2 else "channel")
    if s.ndim == 1:
        s = s[None]
    if s.ndim != 2 or s.shape[1] != n or s.shape[0] not in (1, n_lines):
        raise ValueError(f"{what} has shape {np.shape(value)}; it must be ({n},) or ({n_lines}, {n}) "
                         "(one relative std per channel, or per line and channel)")
    if np.any(s > MAX_STD):
        raise ValueError(f"{what}: a relative std of {float(s.max()):g} has no finite variance")
    s2 = s**2
    s2.setflags(write=False)
    return s2


def _validated_variance(variance: Any) -> np.ndarray:
    v = checked_array(variance, "variance", where="(line, output, input)")
    if v.ndim != 3:
        raise ValueError(f"variance must have shape (n_lines, n_outputs, n_inputs), got {v.shape}")
    v.setflags(write=False)
    return v


class FRFUncertainty:
    """The random error of a measured FRF ``H`` ``(n_lines, n_out, n_in)``:
    an independent part and, optionally, gain (calibration) errors.

    - **Independent part**: ``variance`` ``E|δH|²`` per line and entry
      (real, ≥ 0) of a complex circular error independent between entries
      and lines.
    - **Gain errors** (correlated within a line): ``output_gain`` — one
      relative complex circular error ``ε_j`` per output channel (sensor)
      and line, of standard deviation ``s_j``, common to the channel's whole
      row: ``δH[j, l] = H[j, l] ε_j``; ``input_gain`` — one per input
      (force gauge, hammer tip), common to its column:
      ``δH[j, l] = H[j, l] ε_l``. Each is independent of the other and of
      the independent part, between channels and between lines; the nominal
      ``frf`` is the ``H`` they multiply.

    Parameters
    ----------
    variance : (n_lines, n_out, n_in) array_like, optional
        ``E|δH|²`` of the independent part; ``None``: no independent part
        (then ``frf`` is required).
    output_gain : (n_out,) or (n_lines, n_out) array_like, optional
        Relative standard deviation ``s_j`` of each output channel's gain
        error (``0.02``: 2 %).
    input_gain : (n_in,) or (n_lines, n_in) array_like, optional
        Of each input's gain error.
    frf : FRF or (n_lines, n_out, n_in) array_like, optional
        The nominal FRF; required with gain errors (normally the measured
        FRF the uncertainty belongs to).

    Build it from a variance, from a standard deviation (:meth:`from_std`),
    from the coherence of an H1 estimate (:meth:`from_coherence`), as a
    relative level (:meth:`relative`, which keeps the FRF and the level and
    computes variances only where they are read) or from gain errors alone
    (:meth:`gain`).
    """

    __slots__ = ("_var", "_H", "_level", "_out_gain2", "_in_gain2", "_shape", "_cache", "_top")

    def __init__(self, variance: Any = None, output_gain: Any = None, input_gain: Any = None, *,
                 frf: Any = None) -> None:
        H = None if frf is None else _frf_array(frf)
        v = None if variance is None else _validated_variance(variance)
        if v is None and H is None:
            raise ValueError("give a variance (the independent part) or the nominal frf with gain errors")
        if v is not None and H is not None and v.shape != H.shape:
            raise ValueError(f"variance has shape {v.shape}; frf has {H.shape} (lines, outputs, inputs)")
        shape = v.shape if v is not None else H.shape
        if H is None and (output_gain is not None or input_gain is not None):
            raise ValueError("gain errors multiply the nominal FRF: give frf= with output_gain/input_gain")
        self._init(v, H, None, _gain(output_gain, shape[0], shape[1], "output_gain"),
                   _gain(input_gain, shape[0], shape[2], "input_gain"))

    @classmethod
    def _owned(cls, var: np.ndarray, H: np.ndarray, output_gain: Any, input_gain: Any) -> FRFUncertainty:
        """The constructor on a variance made for it (finite, ≥ 0, of ``H``'s shape) and a checked ``H``
        that no caller writes: both kept as they are, not copied (an FRF-sized copy of each)."""
        var.setflags(write=False)
        u = cls.__new__(cls)
        n_lines, n_out, n_in = var.shape
        u._init(var, H, None, _gain(output_gain, n_lines, n_out, "output_gain"),
                _gain(input_gain, n_lines, n_in, "input_gain"))
        return u

    def _init(self, var, H, level, out2, in2) -> None:
        self._var = var
        self._H = H
        self._level = level
        self._out_gain2 = out2
        self._in_gain2 = in2
        self._shape = tuple(int(n) for n in (var.shape if var is not None else H.shape))
        self._cache = None
        self._top = None

    def _std_scale(self) -> float:
        """The largest error std of any entry (independent part or a gain's), read once and kept."""
        if self._top is None:
            top = 0.0
            h = amax(self._H) * np.sqrt(2.0) if self._H is not None else 0.0
            if self._var is not None and self._var.size:
                top = float(np.sqrt(self._var.max()))
            if self._level is not None:
                top = max(top, self._level * h)
            for g in (self._out_gain2, self._in_gain2):
                if g is not None and g.size:
                    top = max(top, float(np.sqrt(g.max())) * h)
            self._top = top
        return self._top

    def __repr__(self) -> str:
        kind = ("relative" if self._level is not None else "variance" if self._var is not None else "none")
        gains = [g for g, s in (("output", self._out_gain2), ("input", self._in_gain2)) if s is not None]
        return (f"FRFUncertainty(shape={self._shape}, independent={kind}"
                + (f", gains={'+'.join(gains)}" if gains else "") + ")")

    @classmethod
    def from_std(cls, std: Any) -> FRFUncertainty:
        """From the standard deviation ``σ = √(E|δH|²)`` (≥ 0; the model holds ``σ²``, so a
        non-zero ``σ`` must lie in ``MIN_STD … MAX_STD``, about 1.5e-154 … 1.3e154)."""
        s = checked_array(std, "std", where="(line, output, input)")
        if s.ndim != 3:
            raise ValueError(f"std must have shape (n_lines, n_outputs, n_inputs), got {s.shape}")
        _variance_range(s, "std", "give the FRF in other units, or use FRFUncertainty.relative (any scale)")
        return cls(s**2)

    @classmethod
    def from_coherence(cls, frf: Any, coherence: Any, n_averages: int) -> FRFUncertainty:
        """Of an H1 estimate: ``E|δH|² = (1 − γ²)/(n_d γ²) |H|²`` (see :func:`h1_variance`)."""
        return cls(h1_variance(frf, coherence, n_averages))

    @classmethod
    def from_spectra(cls, spectra: Spectra, *, output_gain: Any = None, input_gain: Any = None,
                     rcond: float = SINGULAR_RCOND, threads: int | None = None) -> FRFUncertainty:
        """The random error of the H1 estimate of a measurement's spectra
        (:func:`fbsfast.measure.spectra`), with the H1 estimate as its
        nominal FRF.

        The rule of :func:`h1_variance`, ``E|δH_ij|² = (1 − γ²)/(n γ²) |H_ij|²``,
        read per entry with the partial coherence ``γ²_{y_i x_j·rest}`` of
        response ``i`` with reference ``j`` conditioned on the other
        references (:func:`fbsfast.measure.coherence_partial`) and
        ``n = n_eff − n_ref + 1`` (Bendat & Piersol, *Random Data*, 4th ed.,
        §9.3, the MIMO random error of H1). It equals the least-squares
        ``G_nn,i [G_xx⁻¹]_jj / n`` of the residual noise, and for one
        reference the ordinary-coherence rule with ``n_eff``. ``n_eff`` is
        ``spectra.effective_averages``: the ``n_d`` segments averaged, worth
        fewer independent ones where they overlap (Welch 1967, the window's
        correlation with itself shifted by the step:
        :func:`fbsfast.measure.effective_averages`; ``n_eff = n_d`` without
        overlap, about ``0.947 n_d`` for Hann at 50 %, ``0.52 n_d`` at 75 %).

        ``output_gain``, ``input_gain``: optional gain errors, as the constructor.

        Raises
        ------
        ValueError
            What :func:`fbsfast.measure.h1` refuses (a singular line named,
            fewer averages than references), overlapped averages worth no
            more than ``n_ref − 1`` independent ones, a partial coherence of 0.
        """
        if not isinstance(spectra, Spectra):
            raise ValueError(f"spectra must be a fbsfast.measure.Spectra, got {type(spectra).__name__}")
        H = h1(spectra.G_yx, spectra.G_xx, n_averages=spectra.n_averages, rcond=rcond, threads=threads)
        return cls._owned(_mimo_h1_variance(spectra, H, H), H, output_gain, input_gain)

    @classmethod
    def from_measurement(cls, measured: MeasuredFRF, *, output_gain: Any = None, input_gain: Any = None,
                         rcond: float = SINGULAR_RCOND, threads: int | None = None) -> FRFUncertainty:
        """The random error of a measured FRF (:func:`fbsfast.measure.frf`),
        with its FRF as the nominal one: the rule of :meth:`from_spectra`
        (partial coherence, ``n_d − n_ref + 1`` degrees of freedom) on the
        measurement's spectra, scaled by the estimate's own ``|H_ij|``.

        For H1 this is :meth:`from_spectra` exactly. For H2 and Hv it is the
        same first-order error (Bendat & Piersol, 4th ed., §9.3: where the
        coherence is high the estimators' random errors agree; they differ
        in bias, not in scatter): an approximation where the coherence is low.

        ``output_gain``, ``input_gain``: optional gain errors, as the
        constructor; ``rcond``, ``threads``: of the H1 solve that the
        partial coherence of an H2/Hv measurement needs.
        """
        if not isinstance(measured, MeasuredFRF):
            raise ValueError(f"measured must be a fbsfast.measure.MeasuredFRF (of measure.frf), got "
                             f"{type(measured).__name__}")
        s, H = measured.spectra, measured.frf.data
        H1 = H if measured.estimator == "H1" else h1(s.G_yx, s.G_xx, n_averages=s.n_averages, rcond=rcond,
                                                     threads=threads)
        # the FRF's own data is the caller's to change: copied, as the constructor does
        return cls._owned(_mimo_h1_variance(s, H1, H), np.array(H, dtype=complex), output_gain, input_gain)

    @classmethod
    def relative(cls, frf: Any, level: float, *, output_gain: Any = None,
                 input_gain: Any = None) -> FRFUncertainty:
        """A relative independent error of standard deviation ``level · |H|``
        (and optional gain errors, as the constructor).

        Lazy: the FRF and the level are kept; a propagation computes the
        variance of only the entries it reads, and :attr:`variance` is
        computed on first access.

        The propagation forms ``(level·H/2^e)²`` in units of the largest
        error (:func:`unit_exponent`), so FRFs anywhere in float64's range
        propagate; only :attr:`variance` itself is limited to stds below
        ``MAX_STD`` (about 1.3e154).

        Raises
        ------
        ValueError
            A ``level`` that is not a finite real number ``>= 0``, or one
            whose std ``level·|H|`` overflows float64 on some entry (a
            relative std of ``1e300``).
        """
        H = _frf_array(frf)
        if isinstance(level, bool) or np.ndim(level) != 0:
            raise ValueError(f"level must be a finite relative standard deviation >= 0, got {level!r}")
        try:
            lv = float(checked_array(level, "level"))
        except ValueError:
            raise ValueError(f"level must be a finite relative standard deviation >= 0, got {level!r}") from None
        top = amax(H) * np.sqrt(2.0)       # |H| <= √2 max(|re|, |im|)
        if lv > 0 and top > 0 and np.log2(lv) + np.log2(top) >= 1024:   # lv·top beyond float64, without computing it
            raise ValueError(f"level={lv:g}: the error's std level·|H| overflows float64 (|H| up to {top:.3g}); a "
                             "relative standard deviation is a small number (0.01: 1 %)")
        u = cls.__new__(cls)
        u._init(None, H, lv, _gain(output_gain, H.shape[0], H.shape[1], "output_gain"),
                _gain(input_gain, H.shape[0], H.shape[2], "input_gain"))
        return u

    @classmethod
    def gain(cls, frf: Any, outputs: Any = None, inputs: Any = None) -> FRFUncertainty:
        """Gain (calibration) errors only: relative standard deviations per
        output channel (``outputs``) and per input (``inputs``), each
        ``(n,)`` or ``(n_lines, n)``; no independent part."""
        if outputs is None and inputs is None:
            raise ValueError("give outputs= and/or inputs= (the gains' relative standard deviations)")
        return cls(None, outputs, inputs, frf=frf)

    # ---------------------------------------------------------- the model
    @property
    def shape(self) -> tuple[int, int, int]:
        return self._shape  # type: ignore[return-value]

    @property
    def has_gains(self) -> bool:
        """Whether gain errors (correlated within a line) are part of the model."""
        return self._out_gain2 is not None or self._in_gain2 is not None

    @property
    def variance(self) -> np.ndarray:
        """``E|δH|²`` of the independent part per line and entry (computed
        on first access for a relative model; zeros without one)."""
        if self._var is not None:
            return self._var
        if self._cache is None:
            if self._level is not None and self._std_scale() > MAX_STD:
                raise ValueError(f"the variance (level·|H|)² of this relative model overflows float64 (std up to "
                                 f"{self._std_scale():.3g}); read .std, or give the FRF in smaller units")
            v = (self._level * np.abs(self._H)) ** 2 if self._level is not None else np.zeros(self._shape)
            v.setflags(write=False)
            self._cache = v
        return self._cache

    @property
    def std(self) -> np.ndarray:
        """``σ = √(E|δH|²)`` of the independent part per line and entry."""
        if self._var is None and self._level is not None:
            return self._level * np.abs(self._H)      # not through its square (underflow below 1e-154)
        return np.sqrt(self.variance)

    @property
    def output_gain(self) -> np.ndarray | None:
        """The output channels' relative gain std ``(n_lines, n_out)`` (or ``None``)."""
        g = self._out_gain2
        return None if g is None else np.broadcast_to(np.sqrt(g), (self._shape[0], self._shape[1]))

    @property
    def input_gain(self) -> np.ndarray | None:
        """The inputs' relative gain std ``(n_lines, n_in)`` (or ``None``)."""
        g = self._in_gain2
        return None if g is None else np.broadcast_to(np.sqrt(g), (self._shape[0], self._shape[2]))

    @property
    def marginal_variance(self) -> np.ndarray:
        """``E|δH|²`` of each entry with everything: the independent part
        plus ``|H|² (s_j² + s_l²)`` of the gains (the entries' covariance
        is not in it)."""
        v = np.array(self.variance)
        if self.has_gains:
            s2 = np.zeros(self._shape)
            if self._out_gain2 is not None:
                s2 += self._out_gain2[:, :, None]
            if self._in_gain2 is not None:
                s2 += self._in_gain2[:, None, :]
            v += s2 * np.abs(self._H) ** 2
        return v

    def _independent(self, lines: slice, ri: Any, ci: Any, e: int = 0) -> tuple[str, np.ndarray] | None:
        """The independent part on a block in units of ``4^e``
        (:func:`unit_exponent`): ``("variance", V)`` ``(n, r, c)`` or
        ``("relative", Hf²)`` ``(n, r, 2c)`` (the squared real and imaginary
        parts of ``level·H/2^e``, interleaved), or ``None``."""
        if self._var is not None:
            V = _block(self._var, lines, ri, ci)
            return "variance", (V if e == 0 else np.ldexp(V, -2 * e))
        if self._level is None or self._level == 0.0:
            return None
        h = _block(self._H, lines, ri, ci)
        try:
            f = h.view(np.float64)
        except ValueError:           # a view whose last axis is strided
            f = np.ascontiguousarray(h).view(np.float64)
        f = np.ldexp(f, -e) * self._level      # level·H/2^e: neither its square nor level² overflow
        np.square(f, out=f)
        return "relative", f


# ------------------------------------------------------------------ the moments of its linear images
def _block(X: np.ndarray, lines: slice, ri: Any, ci: Any) -> np.ndarray:
    """``X[lines][:, ri][:, :, ci]``: a view where ``ri`` and ``ci`` are slices."""
    if isinstance(ri, slice) or isinstance(ci, slice):
        return X[lines, ri, ci]
    return X[lines][:, ri][:, :, ci]


def _axis(pos: Sequence[int]) -> tuple[np.ndarray, Any]:
    """The order that sorts FRF positions and the index of the sorted ones:
    a slice where they are a contiguous range (the gather is then a view)."""
    p = np.asarray(pos, dtype=np.intp)
    order = np.argsort(p, kind="stable")
    s = p[order]
    if s.size and s[-1] - s[0] + 1 == s.size:
        return order, slice(int(s[0]), int(s[-1]) + 1)
    return order, s


def _left(A: np.ndarray, cov: bool) -> np.ndarray:
    """``|A|²`` ``(n, p, k)``, or ``A_ok conj(A_o'k)`` ``(n, p², k)`` for a covariance."""
    if not cov:
        return np.square(A.real) + np.square(A.imag)
    n, p, k = A.shape
    return (A[:, :, None, :] * A.conj()[:, None, :, :]).reshape(n, p * p, k)


def _right(B: np.ndarray, cov: bool) -> np.ndarray:
    """``|B|²`` ``(n, k, q)``, or ``B_li conj(B_li')`` ``(n, k, q²)`` for a covariance."""
    if not cov:
        return np.square(B.real) + np.square(B.imag)
    n, k, q = B.shape
    return (B[:, :, :, None] * B.conj()[:, :, None, :]).reshape(n, k, q * q)


def _real_times(V: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``V @ M`` for a real ``V``: a complex ``M`` is multiplied as its
    interleaved real view (no complex copy of ``V``)."""
    if not np.iscomplexobj(M):
        return V @ M
    return (V @ np.ascontiguousarray(M).view(np.float64)).view(np.complex128)


#: bytes of one line-chunk's gathered block in :func:`moments` (cache-sized work arrays)
CHUNK_BYTES = 2_000_000


def moments(u: FRFUncertainty, part: Part, Lf: np.ndarray, R: np.ndarray, cov: bool, e: int = 0) -> np.ndarray:
    """The second moments of ``δ = Lf δH R`` for one substructure's error
    ``δH`` on a part's rows and columns: the variance ``(n_lines, p, q)``
    or the covariance ``(n_lines, p·q, p·q)`` (``cov``), in units of
    ``4^e`` (:func:`unit_exponent`).

    Independent part: ``Σ_kl |L_ok|² var_kl |R_li|²`` (covariance:
    ``Σ_kl L_ok R_li var_kl conj(L_o'k R_li')``); output gains
    ``Σ_j s_j² |L_oj|² |(H R)_ji|²``; input gains
    ``Σ_l s_l² |(L H)_ol|² |R_li|²``. Rows and columns are sorted so that
    contiguous FRF positions are read as views, and the lines are taken in
    cache-sized chunks: real batched GEMMs over the stacked lines, a
    memory-bound glue (numpy) whose cost is reading the block once.
    """
    nf, p, r = Lf.shape
    c, q = R.shape[1:]
    ro, ri = _axis(part.row_pos)
    co, ci = _axis(part.col_pos)
    Lf = Lf[:, :, ro]
    R = R[:, co, :]
    rows = np.asarray(part.row_pos, dtype=np.intp)[ro]
    cols = np.asarray(part.col_pos, dtype=np.intp)[co]
    s2o = None if u._out_gain2 is None else u._out_gain2[:, rows]
    s2i = None if u._in_gain2 is None else u._in_gain2[:, cols]
    P, K = (p * p, q * q) if cov else (p, q)
    out = np.zeros((nf, P, K), dtype=complex if cov else float)
    step = max(1, min(nf, CHUNK_BYTES // max(16 * r * c, 1)))
    for a in range(0, nf, step):
        sl = slice(a, min(nf, a + step))
        Lc, Rc = Lf[sl], R[sl]
        PL, QR = _left(Lc, cov), _right(Rc, cov)
        acc = out[sl]
        ind = u._independent(sl, ri, ci, e)
        if ind is not None:
            kind, V = ind
            acc += PL @ _real_times(V, QR if kind == "variance" else np.repeat(QR, 2, axis=1))
        if s2o is not None or s2i is not None:
            Hc = pow2(_block(u._H, sl, ri, ci), -e)
            if s2o is not None:
                g = s2o if s2o.shape[0] == 1 else s2o[sl]
                acc += PL @ (g[:, :, None] * _right(Hc @ Rc, cov))
            if s2i is not None:
                g = s2i if s2i.shape[0] == 1 else s2i[sl]
                acc += (_left(Lc @ Hc, cov) * g[:, None, :]) @ QR
    if cov:
        out = out.reshape(nf, p, p, q, q).transpose(0, 1, 3, 2, 4).reshape(nf, p * q, p * q)
    return out


def linear_variance(u: FRFUncertainty, part: Part, G: np.ndarray, lines: slice, e: int = 0) -> np.ndarray:
    """``E|Σ_jl G_kjl δH_jl|²`` ``(n, K)`` for the lines ``lines`` and
    coefficients ``G`` ``(n, K, r, c)`` on a part's rows and columns (the
    independent part and the gains), in units of ``4^e``."""
    ro, ri = _axis(part.row_pos)
    co, ci = _axis(part.col_pos)
    G = G[:, :, ro][:, :, :, co]
    out = np.zeros(G.shape[:2])
    ind = u._independent(lines, ri, ci, e)
    if ind is not None:
        kind, V = ind
        if kind == "relative":
            V = V[..., 0::2] + V[..., 1::2]
        out += np.einsum("nkjl,njl->nk", np.square(G.real) + np.square(G.imag), V)
    if u.has_gains:
        Hc = pow2(_block(u._H, lines, ri, ci), -e)
        rows = np.asarray(part.row_pos, dtype=np.intp)[ro]
        cols = np.asarray(part.col_pos, dtype=np.intp)[co]
        if u._out_gain2 is not None:
            s2 = u._out_gain2[:, rows]
            g = np.einsum("nkjl,njl->nkj", G, Hc)
            out += np.einsum("nkj,nj->nk", np.abs(g) ** 2, s2 if s2.shape[0] == 1 else s2[lines])
        if u._in_gain2 is not None:
            s2 = u._in_gain2[:, cols]
            g = np.einsum("nkjl,njl->nkl", G, Hc)
            out += np.einsum("nkl,nl->nk", np.abs(g) ** 2, s2 if s2.shape[0] == 1 else s2[lines])
    return out


# ------------------------------------------------------------------ the entries a Monte Carlo sample perturbs
def _gathered_std(u: FRFUncertainty, part: Part) -> np.ndarray:
    """The independent part's std on a part's entries ``(n_lines, r, c)``
    (numpy gather: glue); a relative model's as ``level·|H|`` itself, whose
    square would underflow for FRFs below about 1e-154."""
    if u._var is not None:
        return np.sqrt(u._var[:, part.row_pos][:, :, part.col_pos])
    if u._level is None:
        return np.zeros((u.shape[0], len(part.row_pos), len(part.col_pos)))
    return u._level * np.abs(u._H[:, part.row_pos][:, :, part.col_pos])


def sampled_entries(u: FRFUncertainty, part: Part) -> tuple[np.ndarray | None, ...]:
    """What :func:`monte_carlo` perturbs on a part's entries: the standard
    deviation of the independent part there (None without one) and, where
    the model has gain errors, the nominal FRF there and the gains' standard
    deviations on the part's rows and columns (each None where absent)."""
    independent = u._var is not None or u._level is not None
    std = np.ascontiguousarray(_gathered_std(u, part)) if independent else None
    H = rg = cg = None
    if u.has_gains:    # the gains multiply the model's nominal FRF at the part's entries
        H = np.ascontiguousarray(u._H[:, part.row_pos][:, :, part.col_pos], dtype=complex)
        if u._out_gain2 is not None:
            rg = np.ascontiguousarray(u.output_gain[:, part.row_pos], dtype=float)
        if u._in_gain2 is not None:
            cg = np.ascontiguousarray(u.input_gain[:, part.col_pos], dtype=float)
    return std, H, rg, cg
