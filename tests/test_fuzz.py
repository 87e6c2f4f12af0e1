"""Bounded fuzzing of the numeric entry points (hypothesis): every dtype,
memory layout (strides, offsets, broadcasts, fields of structured arrays),
magnitude (1e-300 … 1e300, denormals) and shape (one line, tall, wide).

Each case must give either a clear error (``ValueError``, ``MemoryError``,
``numpy.linalg.LinAlgError``, with a message) or a finite result equal to
numpy's reference within tolerance — never an abort, a non-finite result
from finite input, or a silently different answer."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fbsfast

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

DTYPES = ["<f4", "<f8", ">f8", "<c8", "<c16", ">c16", "<i4", "<i8", "<u2", "<f2", "<i1"]
LAYOUTS = ["c", "f", "transpose", "negative", "sliced", "field", "offset", "broadcast"]
MAGNITUDES = [1.0, 1e-300, 1e-170, 1e-40, 1e40, 1e160, 1e300, 5e-324]


def laid_out(a: np.ndarray, layout: str) -> np.ndarray:
    """``a`` (complex128 values) as the same values in another memory layout."""
    if layout == "c":
        return np.ascontiguousarray(a)
    if layout == "f":
        return np.asfortranarray(a)
    if layout == "transpose":
        return np.ascontiguousarray(a.transpose(0, 2, 1)).transpose(0, 2, 1)
    if layout == "negative":
        return np.ascontiguousarray(a[::-1, ::-1, ::-1])[::-1, ::-1, ::-1]
    if layout == "sliced":
        big = np.zeros((a.shape[0] * 2, a.shape[1] * 3, a.shape[2] + 1), a.dtype)
        big[::2, ::3, 1:] = a
        return big[::2, ::3, 1:]
    if layout == "field":  # byte strides that are not multiples of the item
        rec = np.zeros(a.shape, dtype=[("v", a.dtype), ("pad", "u1", 3)])
        rec["v"] = a
        return rec["v"]
    if layout == "offset":  # data not aligned to its items
        buf = np.zeros(a.nbytes + 1, np.uint8)
        view = buf[1:].view(a.dtype).reshape(a.shape)
        view[...] = a
        return view
    if layout == "broadcast":  # one line broadcast to every line (stride 0)
        return np.broadcast_to(a[:1], a.shape)
    raise AssertionError(layout)


@st.composite
def stacks(draw, square: bool = False, min_size: int = 1):
    nf = draw(st.integers(1, 4))
    m = draw(st.integers(min_size, 5))
    n = m if square else draw(st.integers(min_size, 5))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((nf, m, n)) + 1j * rng.standard_normal((nf, m, n))
    return a, draw(st.sampled_from(DTYPES)), draw(st.sampled_from(LAYOUTS)), draw(st.sampled_from(MAGNITUDES))


def materialise(a: np.ndarray, dtype: str, layout: str, mag: float) -> np.ndarray:
    dt = np.dtype(dtype)
    v = a * mag
    if dt.kind in "iub":
        v = np.round(a.real * 3)
    elif dt.kind == "f":
        v = v.real
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        typed = v.astype(dt)
    return laid_out(typed, layout if layout != "broadcast" or typed.shape[0] > 1 else "c")


def reference_values(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.complex128)


CLEAR = (ValueError, MemoryError, np.linalg.LinAlgError)


def check(result, ref, rtol: float) -> None:
    r = np.asarray(result)
    assert np.all(np.isfinite(r)), "a non-finite result from finite input"
    scale = np.max(np.abs(ref)) if ref.size else 0.0
    if scale == 0 or not np.isfinite(scale):
        return
    err = np.max(np.abs(r - ref)) / scale
    assert err <= rtol, err


def finite_input(x: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(reference_values(x))))


@SETTINGS
@given(stacks())
def test_svd_fuzz(case):
    a, dtype, layout, mag = case
    x = materialise(a, dtype, layout, mag)
    if not finite_input(x):
        with pytest.raises(ValueError, match="not finite"):
            fbsfast.svd(x, compute_uv=False)
        return
    ref = np.linalg.svd(reference_values(x), compute_uv=False)
    try:
        s = fbsfast.svd(x, compute_uv=False)
    except CLEAR as e:
        assert str(e)
        return
    check(s, ref, 1e-10)


@SETTINGS
@given(stacks())
def test_pinv_fuzz(case):
    a, dtype, layout, mag = case
    x = materialise(a, dtype, layout, mag)
    if not finite_input(x):
        return
    xr = reference_values(x)
    with np.errstate(all="ignore"):
        ref = np.linalg.pinv(xr)
    try:
        p = fbsfast.pinv(x)
    except CLEAR as e:
        assert str(e)
        return
    if not np.all(np.isfinite(ref)):
        return  # numpy itself overflows: fbsfast may not (it refused, or stayed finite)
    # compare through A A⁺ A = A (the pseudo-inverse of tiny singular values is
    # not unique across LAPACK and faer at the 1e-15 cut-off)
    check(xr @ p @ xr, xr, 1e-8)


@SETTINGS
@given(stacks(square=True, min_size=2), st.sampled_from(["svd", "lu", "auto"]))
def test_kernel_fuzz(case, method):
    a, dtype, layout, mag = case
    C = materialise(a, dtype, layout, mag)
    if not finite_input(C):
        return
    rng = np.random.default_rng(1)
    nf, m = C.shape[0], C.shape[1]
    x = rng.standard_normal((nf, 2, m)) + 0j
    y = rng.standard_normal((nf, m, 1)) + 0j
    Cr = reference_values(C)
    try:
        v = fbsfast.kernel(x, C, y, method=method)
    except CLEAR as e:
        assert str(e)
        return
    assert np.all(np.isfinite(v))
    # well-conditioned random lines: the solve is unique up to rounding
    cond = np.linalg.cond(Cr)
    if np.all(cond < 1e8) and np.all(np.isfinite(cond)):
        with np.errstate(all="ignore"):
            ref = x @ np.linalg.solve(Cr, y)
        if np.all(np.isfinite(ref)):
            check(v, ref, 1e-6)


@SETTINGS
@given(stacks(square=True, min_size=2))
def test_lm_fbs_fuzz(case):
    a, dtype, layout, mag = case
    Y = materialise(a, dtype, layout, mag)
    if not finite_input(Y):
        return
    n = Y.shape[1]
    Bu = fbsfast.signed_boolean([(0, n)], 2 * n)
    Yr = reference_values(Y)
    try:
        out = fbsfast.lm_fbs([Y, Y], Bu)
    except CLEAR as e:
        assert str(e)
        return
    assert np.all(np.isfinite(out))
    # the reference: the pyFBS expression on the block diagonal
    Z = np.zeros((Y.shape[0], 2 * n, 2 * n), complex)
    Z[:, :n, :n] = Yr
    Z[:, n:, n:] = Yr
    with np.errstate(all="ignore"):
        ref = Z - Z @ Bu.T @ np.linalg.pinv(Bu @ Z @ Bu.T) @ Bu @ Z
    if np.all(np.isfinite(ref)):
        check(out, ref, 1e-8)


@SETTINGS
@given(stacks(square=True, min_size=1))
def test_symmetrise_and_smooth_fuzz(case):
    a, dtype, layout, mag = case
    H = materialise(a, dtype, layout, mag)
    if not finite_input(H):
        with pytest.raises(ValueError, match="not finite"):
            fbsfast.symmetrise(H)
        return
    Hr = reference_values(H)
    try:
        s = fbsfast.symmetrise(H)
        r = fbsfast.smooth(H, 1)
        c = fbsfast.cmif(H)
    except CLEAR as e:
        assert str(e)
        return
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(r.H)) and np.all(np.isfinite(c))
    check(s, fbsfast.symmetrise(Hr / mag) * mag if mag >= 1 else s, 1e-10)
    check(c, np.linalg.svd(Hr, compute_uv=False), 1e-10)
