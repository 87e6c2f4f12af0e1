"""Poles by poly-reference LSCF (PolyMAX): :func:`lscf`.

Sources: Guillaume, Verboven, Vanlanduit, Van der Auweraer, Peeters, "A
poly-reference implementation of the least-squares complex frequency-domain
estimator", IMAC XXI (2003); Peeters, Van der Auweraer, Guillaume, Leuridan,
"The PolyMAX frequency-domain method: a new standard for modal parameter
estimation?", Shock and Vibration 11 (2004) -- equation numbers are that
paper's. The numerics are in Rust (``fbsfast_core::ema::lscf``).

Model (eqs. 1-2): each output row ``H_o(ω)`` (``1 × m`` over the ``m``
references) is a right matrix fraction with real coefficients in the z-domain
basis ``ξ = exp(−iωΔt)``, ``Δt = 1/(2 f_max)`` with ``f_max`` the band's highest line::

    H_o(ω) ≈ N_o(ω) D(ω)⁻¹,   N_o = Σ_j ξʲ β_oj,   D = Σ_j ξʲ α_j   (j = 0..n)

The linearised least-squares error ``N_o − H_o D`` over the band's lines
(unit weighting) gives ``R = Re ΓᴴΓ``, ``S_o = Re ΓᴴΥ_o``, ``T_o = Re
Υ_oᴴΥ_o`` and, with the numerators eliminated, the reduced normal equations
``M = Σ_o (T_o − S_oᵀR⁻¹S_o)`` (eq. 7), assembled once for the highest order
(in parallel over outputs; ``R`` is the same for every output). Every order
``n = 1..max_order`` is the exact least-squares solution of its own order,
read from that one assembly through the Cholesky factor of ``R``. With
``α_n = I`` (eq. 8) the denominator is ``[α_0; …; α_{n−1}] = −A⁻¹B``
(``A``, ``B`` the leading blocks of ``M_n``); the roots ``ξ_r`` of ``det
D(ξ)`` are the eigenvalues of the block companion matrix (eq. 9), whose
eigenvectors end in the modal participation vectors ``l_r``; the
continuous-time poles are ``λ_r = −ln(ξ_r)/Δt`` (eq. 10 with this sign of
``ξ``), natural frequency ``f = |λ|/2π``, damping ratio ``ζ = −Re λ/|λ|``.

Of each conjugate pair the positive-frequency pole is kept; stable poles
(``ζ > 0``) are the physical candidates, unstable ones (``ζ ≤ 0``) and real
poles (over-damped: two real poles are one mode with ``ω_n = √(λ₁λ₂)``,
``ζ = −(λ₁+λ₂)/(2ω_n) > 1``, :func:`overdamped`; seed 002 §4.2) are
reported beside them, not dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..data._arrays import resolve_threads
from ..data._scaled import times_pow2
from ..data.frf import FRF
from ..data.options import OptionError


@dataclass(frozen=True)
class LscfOptions:
    """Settings of :func:`lscf`: the highest model order (every order
    ``1..max_order`` is estimated; the companion matrices are ``n·m``
    square for ``m`` references) and the worker threads (``None``:
    ``FBSFAST_NUM_THREADS``, else every core)."""

    max_order: int = 64
    threads: int | None = None

    def __post_init__(self) -> None:
        n = self.max_order
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise OptionError("max_order", f"max_order must be an integer >= 1, got {n!r}")
        object.__setattr__(self, "max_order", int(n))
        if self.threads is not None:
            try:
                object.__setattr__(self, "threads", resolve_threads(self.threads))
            except ValueError as e:
                raise OptionError("threads", str(e)) from None

    @property
    def resolved_threads(self) -> int:
        return resolve_threads(self.threads)


def frequency_hz(poles: np.ndarray) -> np.ndarray:
    """Undamped natural frequency ``|λ|/2π`` (Hz) of continuous-time poles."""
    return np.abs(poles) / (2 * np.pi)


def damping_ratio(poles: np.ndarray) -> np.ndarray:
    """``ζ = −Re λ/|λ|``: negative for an unstable pole, 1 for a real one."""
    lam = np.asarray(poles, dtype=complex)
    a = np.abs(lam)
    return np.divide(-lam.real, a, out=np.ones_like(a), where=a > 0)


def overdamped(lam1: complex, lam2: complex) -> tuple[float, float]:
    """The mode of two real poles (seed 002 §4.2): ``f = √(λ₁λ₂)/2π``,
    ``ζ = −(λ₁+λ₂)/(2√(λ₁λ₂))`` (``ζ > 1`` for two stable poles of one sign,
    ``ζ < −1`` for two unstable ones)."""
    l1, l2 = complex(lam1), complex(lam2)
    if l1.imag != 0 or l2.imag != 0:
        raise ValueError(f"overdamped takes two real poles, got {l1} and {l2}")
    prod = l1.real * l2.real
    if not prod > 0:
        raise ValueError(f"real poles {l1.real:g} and {l2.real:g} of opposite sign (or zero) are no mode")
    wn = np.sqrt(prod)
    return float(wn / (2 * np.pi)), float(-(l1.real + l2.real) / (2 * wn))


@dataclass(frozen=True)
class OrderPoles:
    """The poles of one model order, each group sorted by frequency.

    ``poles`` (stable, ``Im λ > 0``) with their ``participation`` vectors
    ``(n, m)`` (unit norm, largest entry real positive, over the references);
    ``unstable`` poles (``Re λ ≥ 0``) with ``unstable_participation``;
    ``real`` poles; ``dropped``: companion eigenvalues with no
    continuous-time pole (negative real roots at the Nyquist frequency, zero
    roots), all ``n·m`` of them when the order's system was singular."""

    order: int
    poles: np.ndarray
    participation: np.ndarray
    unstable: np.ndarray
    unstable_participation: np.ndarray
    real: np.ndarray
    dropped: int

    @property
    def frequencies(self) -> np.ndarray:
        """Natural frequencies (Hz) of the stable poles."""
        return frequency_hz(self.poles)

    @property
    def damping(self) -> np.ndarray:
        """Damping ratios of the stable poles."""
        return damping_ratio(self.poles)


@dataclass(frozen=True)
class LscfResult:
    """Poles of every model order ``1..max_order``: ``orders[n − 1]`` (or
    :meth:`order`) is an :class:`OrderPoles`. ``band`` (Hz) and ``n_lines``
    are the lines used, ``dt`` the z-domain sampling time ``1/(2 f_max)``,
    ``references`` label the entries of the participation vectors."""

    orders: tuple[OrderPoles, ...]
    band: tuple[float, float]
    n_lines: int
    dt: float
    references: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def max_order(self) -> int:
        return len(self.orders)

    def order(self, n: int) -> OrderPoles:
        """The poles of model order ``n`` (``1..max_order``)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= self.max_order:
            raise ValueError(f"order must be an integer in 1..{self.max_order}, got {n!r}")
        return self.orders[int(n) - 1]

    def __repr__(self) -> str:
        return (f"LscfResult(orders 1..{self.max_order}, band {self.band[0]:g}–{self.band[1]:g} Hz, "
                f"{self.n_lines} lines, {len(self.outputs)} outputs × {len(self.references)} references)")


#: FRFs with their largest entry inside 2^±200 go to the core as they are (no copy): its sums of squares
#: stay far in range (found every mode to 1e±100, 2^±332)
_UNSCALED_EXPONENT = 200


def band_lines(freq: np.ndarray, band: Any) -> tuple[slice, tuple[float, float]]:
    """The lines of ``freq`` in ``band = (f_lo, f_hi)`` Hz (``None``: all),
    refusing a band that is not inside the data."""
    lo_d, hi_d = float(freq[0]), float(freq[-1])
    if band is None:
        return slice(0, freq.size), (lo_d, hi_d)
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be (f_lo, f_hi) in Hz, got {band!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"band must be finite with 0 <= f_lo < f_hi, got ({lo:g}, {hi:g}) Hz")
    slack = 1e-9 * max(abs(hi_d), 1.0)
    if lo < lo_d - slack or hi > hi_d + slack:
        raise ValueError(f"band ({lo:g}, {hi:g}) Hz is not inside the FRF's lines ({lo_d:g}–{hi_d:g} Hz)")
    k0 = int(np.searchsorted(freq, lo - slack, side="left"))
    k1 = int(np.searchsorted(freq, hi + slack, side="right"))
    return slice(k0, k1), (lo, hi)


def _by_frequency(lam: np.ndarray, vectors: np.ndarray, mask: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    ix = np.flatnonzero(mask)
    ix = ix[np.argsort(np.abs(lam[ix]), kind="stable")]
    return lam[ix], vectors[ix].reshape(ix.size, m)


def lscf(frf: FRF, band: Any = None, max_order: int = 64, *, threads: int | None = None,
         options: LscfOptions | None = None) -> LscfResult:
    """Poles and participation vectors of every model order ``1..max_order``
    by poly-reference LSCF (PolyMAX) from ``frf`` (any number of
    references: its inputs) in ``band = (f_lo, f_hi)`` Hz (default: every
    line); see the module docstring for the equations.

    Any quantity works (the poles do not depend on it). Refused with a
    ``ValueError`` naming the cause: a partial FRF, a band outside the data,
    NaN/Inf in the band (first offending line), too few lines for the order.
    ``options`` (an :class:`LscfOptions`) replaces ``max_order`` and
    ``threads``.
    """
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__}")
    opts = options if options is not None else LscfOptions(max_order=max_order, threads=threads)
    if not isinstance(opts, LscfOptions):
        raise ValueError(f"options must be an fbsfast.ema.LscfOptions, got {type(opts).__name__}")
    missing = frf.missing()
    if missing:
        o, i = missing[0]
        raise ValueError(f"frf is partial: entry ({o}, {i}) was not measured; select the measured "
                         "outputs and references (FRF.sel) before estimating poles")
    lines, used = band_lines(frf.freq, band)
    frf.require_finite(lines=lines)
    freq = frf.freq[lines]
    # the poles do not change with the FRF's scale: beyond 2^±200 (FRFs of 1e±200 found no mode before) in
    # units of the largest entry's power of two, so the normal equations' squares neither over- nor underflow
    data = frf.data[lines]
    parts = data.view(np.float64) if data.dtype == np.complex128 and data.flags.c_contiguous else np.abs(data)
    top = max(float(np.max(parts)), -float(np.min(parts))) if data.size else 0.0   # no |H| temporary
    e = int(np.frexp(top)[1]) + 1 if top > 0 else 0        # |H| <= √2 max(|Re|, |Im|) < 2^e
    if abs(e) > _UNSCALED_EXPONENT:
        data = times_pow2(data, -e)
    dt, order, poles, part, dropped = _core.lscf(data, 2 * np.pi * freq, opts)
    n_refs = data.shape[2]
    orders = []
    for n in range(1, opts.max_order + 1):
        sel = order == n
        lam, ln = poles[sel], part[sel]
        real = lam.imag == 0
        stable = ~real & (lam.real < 0)
        unstable = ~real & ~stable

        (ps, ls), (pu, lu) = _by_frequency(lam, ln, stable, n_refs), _by_frequency(lam, ln, unstable, n_refs)
        orders.append(OrderPoles(n, ps, ls, pu, lu, np.sort(lam[real].real).astype(complex), int(dropped[n - 1])))
    return LscfResult(tuple(orders), used, int(freq.size), float(dt), tuple(frf.inputs), tuple(frf.outputs))
