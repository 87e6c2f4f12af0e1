"""Norms and levels that hold over float64's whole range (1e-300 … 1e300).

A square ``|x|²`` under- or overflows for ``|x|`` beyond about 1e±154, so a
mean square is formed in units of a power of two of the data's largest
modulus (exact scaling, as LAPACK's ``zlassq``), and the result scaled back.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: a sum of squares in this range was formed without over- or underflow (each square ≤ the sum ≤ 2^400, and
#: the squares that underflowed lose at most n·2^-1074 against 2^-400): outside it, scale by a power of two first
SAFE_SQUARE_SUMS = (2.0**-400, 2.0**400)

#: a power (a square) below this has lost bits to gradual underflow (2⁻¹⁰⁰⁰ ≈ 9e-302, near the subnormals)
POWER_UNDERFLOW = 2.0**-1000


def pow2_exponent(a: np.ndarray, axis: Any = None) -> np.ndarray:
    """The exponent ``e`` (``keepdims`` along ``axis``) with ``|a| / 2^e < 1``
    at the largest modulus, ``0`` where ``a`` is all zero."""
    top = np.max(np.abs(a), axis=axis, keepdims=True, initial=0.0)
    return np.frexp(top)[1]


#: a line norm inside [2^-460, 2^500] from the plain sum of squares is exact to
#: rounding: no square overflowed (each ≤ norm² ≤ 2^1000), and the squares that
#: underflowed lose at most n·2^-1074 against a norm² ≥ 2^-920
_PLAIN_NORM = (2.0 ** -460, 2.0 ** 500)


def line_norms(x: np.ndarray) -> np.ndarray:
    """``√Σ|x|²`` of each line (over every axis but the first), over float64's
    whole range: one pass of the plain sum of squares, and the scaled form
    (:func:`rms`) only where a line's norm leaves :data:`_PLAIN_NORM`."""
    x = np.asarray(x)
    flat = x.reshape(x.shape[0], -1)   # a view where x is contiguous
    parts = flat.view(np.float64) if flat.dtype == np.complex128 and flat.flags.c_contiguous else None
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        if parts is not None:
            n = np.sqrt(np.einsum("ij,ij->i", parts, parts))   # no temporary of the data's size
        else:
            n = np.sqrt(np.sum(np.abs(flat) ** 2, axis=1))
    bad = ~((n >= _PLAIN_NORM[0]) & (n <= _PLAIN_NORM[1]))
    if bad.any():   # extreme lines (or all zero): in units of their own power of two
        n[bad] = rms(flat[bad], axis=1) * np.sqrt(flat.shape[1])
    return n


def rms(x: Any, axis: Any = None) -> np.ndarray:
    """``√(mean |x|²)`` along ``axis``, without under- or overflow of the squares."""
    a = np.abs(np.asarray(x))
    if a.size == 0:
        return np.sqrt(np.mean(a ** 2, axis=axis))
    e = pow2_exponent(a, axis)
    r = np.ldexp(np.sqrt(np.mean(np.square(np.ldexp(a, -e)), axis=axis, keepdims=True)), e)
    return r.reshape(np.mean(a, axis=axis).shape) if axis is not None else r.reshape(())


def mean_ratio(num: np.ndarray, den: np.ndarray, axis: int) -> np.ndarray:
    """``mean Re(conj(den) num) / mean |den|²`` along ``axis`` (``num`` broadcast
    against ``den``), each in units of its own power of two: the level
    derivative ``Re(Ȳ ∂Y) / |Y|²`` where ``Y`` and ``∂Y`` are at any scale."""
    en = pow2_exponent(num, axis)
    ed = pow2_exponent(den, axis)
    n, d = times_pow2(num, -en), times_pow2(den, -ed)
    top = np.mean(np.real(np.conj(d) * n), axis=axis, keepdims=True)
    bottom = np.mean(np.abs(d) ** 2, axis=axis, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.ldexp(top / bottom, en - ed)
    return np.squeeze(out, axis=axis)


def times_pow2(x: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``x · 2^e``, exact (float or complex)."""
    if np.iscomplexobj(x):
        return np.ldexp(x.real, e) + 1j * np.ldexp(x.imag, e)
    return np.ldexp(x, e)
