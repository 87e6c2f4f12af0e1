"""fbsfast.svd, fbsfast.pinv and fbsfast.kernel against numpy."""

from __future__ import annotations

import os
import threading
import time
import tracemalloc

import numpy as np
import pytest

import fbsfast
from conftest import (
    crandn,
    ill_conditioned_stack,
    kept_count,
    lm_fbs_ref,
    blockdiag,
    pinv_ref,
    random_stack,
    random_sym,
    rel_err,
    svd_pinv,
    tpinv_pyfbs,
    with_singular_values,
)

SHAPES = [(7, 4), (4, 7), (5, 5)]

# A spectrum of condition 1e12 with a clear gap between the part every
# truncation below keeps (condition <= 1e3) and the part it drops.
GAPPED = np.array([1.0, 0.3, 0.1, 0.02, 1e-3, 1e-8, 1e-10, 1e-12])
# Per-line scales: the relative rules do not care, the absolute ones see
# different numbers of singular values above atol on different lines.
SCALES = np.array([1.0, 10.0, 0.1, 1.0, 3.0, 0.3])

TRUNCATIONS = [
    dict(rtol=1e-5),
    dict(rcond=1e-5),
    dict(atol=1e-6),
    dict(atol=1.5e-2),  # 2, 3 or 4 values per line depending on the scale
    dict(rtol=1e-6, atol=1e-7),
    dict(rank=4),
    dict(rank=3, rtol=1e-5),
    dict(trunc=3),
    dict(trunc=3, mode="remove"),
    dict(trunc=4, mode="keep"),
]


def gapped_stack(rng, m=8, n=8):
    k = min(m, n)
    s = np.tile(GAPPED[:k], (len(SCALES), 1)) * SCALES[:, None]
    return with_singular_values(rng, s, m, n)


# ---------------------------------------------------------------------------
# svd
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("m,n", SHAPES)
def test_svd_matches_numpy_and_reconstructs(rng, m, n):
    a = random_stack(rng, 6, m, n)
    U, S, Vh = fbsfast.svd(a)
    k = min(m, n)
    assert U.shape == (6, m, k) and S.shape == (6, k) and Vh.shape == (6, k, n)
    assert U.dtype == np.complex128 and S.dtype == np.float64 and Vh.dtype == np.complex128
    Sn = np.linalg.svd(a, compute_uv=False)
    assert np.max(np.abs(S - Sn) / Sn[:, :1]) <= 1e-12
    assert np.all(np.diff(S, axis=-1) <= 0)
    assert rel_err((U * S[:, None, :]) @ Vh, a) <= 1e-12
    eye = np.broadcast_to(np.eye(k), (6, k, k))
    assert np.max(np.abs(U.conj().transpose(0, 2, 1) @ U - eye)) <= 1e-12
    assert np.max(np.abs(Vh @ Vh.conj().transpose(0, 2, 1) - eye)) <= 1e-12


@pytest.mark.parametrize("m,n", SHAPES)
def test_svd_vectors_equal_numpy_up_to_a_phase(rng, m, n):
    # Well separated singular values: the singular vectors are unique up to
    # a unit phase per triplet (u_i e^{iφ}, e^{-iφ} v_iᴴ).
    k = min(m, n)
    s = 2.0 ** -np.arange(k)
    a = with_singular_values(rng, np.tile(s, (5, 1)), m, n)
    U, S, Vh = fbsfast.svd(a)
    Un, Sn, Vhn = np.linalg.svd(a, full_matrices=False)
    phase = np.einsum("lij,lij->lj", Un.conj(), U)  # <u_numpy, u_fbsfast> per triplet
    assert np.max(np.abs(np.abs(phase) - 1.0)) <= 1e-10
    assert rel_err(U, Un * phase[:, None, :]) <= 1e-10
    assert rel_err(Vh, phase.conj()[:, :, None] * Vhn) <= 1e-10
    assert rel_err(S, Sn) <= 1e-12


def test_svd_2d_and_batched_input(rng):
    a2 = crandn(rng, (5, 3))
    U, S, Vh = fbsfast.svd(a2)
    assert U.shape == (5, 3) and S.shape == (3,) and Vh.shape == (3, 3)
    assert rel_err(S, np.linalg.svd(a2, compute_uv=False)) <= 1e-12
    assert rel_err(U @ np.diag(S) @ Vh, a2) <= 1e-12

    a4 = crandn(rng, (2, 3, 4, 6))
    U, S, Vh = fbsfast.svd(a4)
    assert U.shape == (2, 3, 4, 4) and S.shape == (2, 3, 4) and Vh.shape == (2, 3, 4, 6)
    assert rel_err(S, np.linalg.svd(a4, compute_uv=False)) <= 1e-12
    assert rel_err((U * S[..., None, :]) @ Vh, a4) <= 1e-12
    # every batch entry is its own line
    U1, S1, Vh1 = fbsfast.svd(a4[1, 2])
    assert rel_err(S[1, 2], S1) <= 1e-14


def test_svd_result_is_a_namedtuple_and_compute_uv_false(rng):
    a = random_stack(rng, 4, 6, 3)
    res = fbsfast.svd(a)
    assert isinstance(res, fbsfast.SVDResult)
    assert res.U is res[0] and res.S is res[1] and res.Vh is res[2]
    S = fbsfast.svd(a, compute_uv=False)
    assert isinstance(S, np.ndarray) and S.shape == (4, 3)
    assert rel_err(S, np.linalg.svd(a, compute_uv=False)) <= 1e-12
    assert rel_err(S, res.S) <= 1e-14
    S2 = fbsfast.svd(a[0], compute_uv=False)
    assert S2.shape == (3,)


def test_svd_full_matrices(rng):
    sq = random_stack(rng, 3, 4, 4)
    U, S, Vh = fbsfast.svd(sq, full_matrices=True)
    assert U.shape == (3, 4, 4) and Vh.shape == (3, 4, 4)
    assert rel_err((U * S[:, None, :]) @ Vh, sq) <= 1e-12
    with pytest.raises(ValueError, match="full_matrices"):
        fbsfast.svd(random_stack(rng, 3, 4, 5), full_matrices=True)
    with pytest.raises(ValueError, match="full_matrices"):
        fbsfast.svd(random_stack(rng, 3, 5, 4), full_matrices=True)


def test_svd_hermitian_flag_is_accepted(rng):
    x = random_stack(rng, 3, 4, 4)
    h = x + x.conj().transpose(0, 2, 1)
    S = fbsfast.svd(h, hermitian=True, compute_uv=False)
    assert rel_err(S, np.linalg.svd(h, compute_uv=False)) <= 1e-12


# ---------------------------------------------------------------------------
# pinv
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 3, 8])
def test_pinv_symmetric_stacks_match_numpy(rng, n):
    a = random_sym(rng, 20, n)
    p = fbsfast.pinv(a)
    assert p.shape == a.shape and p.dtype == np.complex128
    assert rel_err(p, np.linalg.pinv(a)) <= 1e-10


@pytest.mark.parametrize("m,n", SHAPES)
def test_pinv_rectangular_matches_numpy(rng, m, n):
    a = random_stack(rng, 10, m, n)
    p = fbsfast.pinv(a)
    assert p.shape == (10, n, m)
    assert rel_err(p, np.linalg.pinv(a)) <= 1e-10
    p2 = fbsfast.pinv(a[3])
    assert p2.shape == (n, m)
    assert rel_err(p2, np.linalg.pinv(a[3])) <= 1e-10
    p4 = fbsfast.pinv(a.reshape(2, 5, m, n))
    assert p4.shape == (2, 5, n, m)
    assert rel_err(p4.reshape(10, n, m), p) <= 1e-14


def test_pinv_ill_conditioned_without_truncation(rng):
    kappa = 1e12
    a = ill_conditioned_stack(rng, 6, 8, kappa)
    p = fbsfast.pinv(a)
    # Without truncation every singular value is inverted: two backward
    # stable SVDs (faer, LAPACK) then agree only to about κ·ε. We allow
    # 1e-14·κ (1e-2 here), ~100× κ·ε; the observed difference is ~1e-5.
    tol = 1e-14 * kappa
    assert rel_err(p, np.linalg.pinv(a)) <= tol
    # a = U Σ Vᴴ is invertible: the pseudo-inverse is the inverse.
    assert rel_err(p, np.linalg.inv(a)) <= tol
    info = fbsfast.pinv(a, return_info=True)[1]
    assert np.all(info.rank == 8)
    assert np.allclose(info.cond, kappa, rtol=1e-2)


@pytest.mark.parametrize("opts", TRUNCATIONS, ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()))
@pytest.mark.parametrize("m,n", [(8, 8), (10, 8), (8, 11)])
def test_pinv_truncated_ill_conditioned_matches_reference(rng, opts, m, n):
    a = gapped_stack(rng, m, n)
    p, info = fbsfast.pinv(a, return_info=True, **opts)
    ref = pinv_ref(a, **opts)
    assert rel_err(p, ref) <= 1e-10
    s = np.linalg.svd(a, compute_uv=False)
    np.testing.assert_array_equal(info.rank, kept_count(s, **{"rtol" if k == "rcond" else k: v for k, v in opts.items()}))
    assert np.all(info.kept_cond[info.rank > 0] <= 1e5)


def test_pinv_truncation_counts_on_the_gapped_spectrum(rng):
    # The documented rules, spelled out on the known spectrum (independent
    # of the kept_count helper).
    a = gapped_stack(rng)
    rank = lambda **kw: fbsfast.pinv(a, return_info=True, **kw)[1].rank  # noqa: E731
    assert np.all(rank() == 8)  # nothing is below 1e-15·s_max
    assert np.all(rank(rtol=1e-5) == 5)
    assert np.all(rank(rtol=1e-9) == 6)
    assert np.all(rank(rtol=1e-11) == 7)
    assert np.all(rank(rank=2) == 2)
    assert np.all(rank(rank=20) == 8)
    assert np.all(rank(trunc=3) == 5)
    assert np.all(rank(trunc=8) == 0)
    assert np.all(rank(trunc=0) == 8)
    assert np.all(rank(trunc=3, mode="keep") == 3)
    # the threshold still applies with the count rules
    assert np.all(rank(trunc=3, rtol=0.05) == 3)
    assert np.all(rank(trunc=3, mode="keep", rtol=0.2) == 2)
    assert np.all(rank(rank=6, rtol=1e-2) == 4)
    # atol is absolute: line scales 1, 10, .1, 1, 3, .3 → s_5 = 1e-3·scale
    np.testing.assert_array_equal(rank(atol=2.5e-3), [4, 5, 3, 4, 5, 4])
    # atol and rtol add up: the cut-off is 5e-3 + 5e-3·s_max (either alone
    # keeps 4 on the last line, where s = .3, .09, .03, .006, …)
    np.testing.assert_array_equal(rank(atol=5e-3, rtol=5e-3), [4, 4, 3, 4, 4, 3])
    assert rank(atol=5e-3)[5] == 4 and rank(rtol=5e-3)[5] == 4


def test_pinv_rank_deficient_with_truncation(rng):
    # exactly rank 4 lines of 7×6 (two zero singular values)
    s = np.tile([2.0, 1.0, 0.5, 0.1], (5, 1))
    a = with_singular_values(rng, s, 7, 6)
    for opts in [dict(rtol=1e-10), dict(atol=1e-9), dict(rank=4), dict(trunc=2)]:
        p, info = fbsfast.pinv(a, return_info=True, **opts)
        assert np.all(info.rank == 4), opts
        assert rel_err(p, svd_pinv(a, 4)) <= 1e-10, opts
    # and the Penrose conditions of the kept part
    p = fbsfast.pinv(a, rtol=1e-10)
    assert rel_err(a @ p @ a, a) <= 1e-10
    assert rel_err(p @ a @ p, p) <= 1e-10


def test_pinv_matches_pyfbs_tpinv(rng):
    # pyFBS tpinv keeps a number of singular values and applies no
    # threshold; on well-conditioned kept parts the two agree.
    a = gapped_stack(rng)
    for trunc in [3, 4, 5, 7]:
        assert rel_err(fbsfast.pinv(a, trunc=trunc), tpinv_pyfbs(a, trunc, "remove")) <= 1e-10
    for trunc in [1, 3, 5]:
        assert rel_err(fbsfast.pinv(a, trunc=trunc, mode="keep"), tpinv_pyfbs(a, trunc, "keep")) <= 1e-10
    b = random_stack(rng, 6, 5, 5)  # full rank, moderate condition
    assert rel_err(fbsfast.pinv(b, trunc=0), tpinv_pyfbs(b, 0)) <= 1e-10
    assert rel_err(fbsfast.pinv(b, trunc=2), tpinv_pyfbs(b, 2)) <= 1e-10
    assert rel_err(fbsfast.pinv(b, trunc=2, mode="keep"), tpinv_pyfbs(b, 2, "keep")) <= 1e-10


def test_pinv_return_info(rng):
    a = random_stack(rng, 7, 6, 4)
    a[2] = with_singular_values(rng, [1.0, 0.3, 0.1, 1e-7], 6, 4)[0]
    p, info = fbsfast.pinv(a, return_info=True, rtol=1e-5)
    assert isinstance(info, fbsfast.SolveInfo)
    s = np.linalg.svd(a, compute_uv=False)
    assert info.size == 4
    assert info.rank.shape == (7,) and info.cond.shape == (7,) and info.method.shape == (7,)
    np.testing.assert_array_equal(info.rank, np.sum(s > 1e-5 * s[:, :1], axis=-1))
    assert info.rank[2] == 3 and np.sum(info.rank == 4) == 6
    # the singular values are exact to 1e-12 of the largest (below): the ratio
    # to the smallest, to 1e-12 of itself times the condition number
    cond = s[:, 0] / s[:, -1]
    assert np.all(np.abs(info.cond - cond) <= 1e-12 * cond**2), (info.cond, cond)
    assert info.singular_values.shape == (7, 4)
    assert np.max(np.abs(info.singular_values - s) / s[:, :1]) <= 1e-12
    assert list(info.method) == ["svd"] * 7
    np.testing.assert_array_equal(info.truncated, info.rank < 4)
    np.testing.assert_allclose(info.kept_cond, s[:, 0] / s[np.arange(7), info.rank - 1], rtol=1e-10)
    assert "7 lines" in repr(info) and "1 truncated" in repr(info)
    # the pseudo-inverse is the same with and without the info (to rounding: without it, full-rank
    # lines are certified and applied through their thin QR instead of the SVD)
    fast = fbsfast.pinv(a, rtol=1e-5)
    assert np.max(np.abs(p - fast)) <= 1e-12 * np.max(np.abs(p))
    # batched input: info arrays take the batch shape
    _, info4 = fbsfast.pinv(a[:6].reshape(2, 3, 6, 4), return_info=True)
    assert info4.rank.shape == (2, 3) and info4.singular_values.shape == (2, 3, 4)


def test_pinv_zero_and_rank_deficient_lines_are_finite(rng):
    a = random_stack(rng, 4, 5, 5)
    a[0] = 0.0
    # line 1: exactly rank 3 (two zero rows and a zero column)
    a[1, 3, :] = 0.0
    a[1, 1, :] = 0.0
    a[1, :, 4] = 0.0
    # line 2: rank 3 by repeated rows (singular in exact arithmetic only)
    a[2, 3] = a[2, 0]
    a[2, 4] = 2.0 * a[2, 1]
    for opts in [{}, dict(rtol=1e-12), dict(rank=5), dict(trunc=1), dict(trunc=5, mode="keep"), dict(atol=1e-12)]:
        p, info = fbsfast.pinv(a, return_info=True, **opts)
        assert np.all(np.isfinite(p)), opts
        assert np.all(p[0] == 0), opts
        assert info.rank[0] == 0, opts
        assert np.isinf(info.cond[0]), opts
        assert info.rank[3] == (4 if opts.get("trunc") == 1 else 5)
    p, info = fbsfast.pinv(a, return_info=True, rtol=1e-12)
    assert list(info.rank) == [0, 3, 3, 5]
    assert rel_err(p, np.linalg.pinv(a, rcond=1e-12)) <= 1e-10
    assert np.all(info.cond[:3] > 1e12)
    # default threshold: the exactly rank-deficient line is rank 3 too
    p, info = fbsfast.pinv(a, return_info=True)
    assert info.rank[1] == 3
    assert rel_err(p[[0, 1, 3]], np.linalg.pinv(a[[0, 1, 3]])) <= 1e-10


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64, np.int32, np.complex64])
def test_pinv_and_svd_convert_dtypes(rng, dtype):
    x = rng.standard_normal((5, 4, 4)) * 10
    if np.issubdtype(dtype, np.complexfloating):
        x = x + 1j * rng.standard_normal((5, 4, 4)) * 10
    a = x.astype(dtype)
    ref_in = a.astype(np.complex128)
    p = fbsfast.pinv(a)
    assert p.dtype == np.complex128
    assert rel_err(p, fbsfast.pinv(ref_in)) <= 1e-15
    assert rel_err(fbsfast.svd(a, compute_uv=False), fbsfast.svd(ref_in, compute_uv=False)) <= 1e-15
    # python lists too
    assert rel_err(fbsfast.pinv(a.tolist()), fbsfast.pinv(ref_in)) <= 1e-15


def _views(a):
    return {
        "transpose": a.transpose(0, 2, 1),
        "slice": a[::2, :, 1:],
        "neg_rows": a[:, ::-1],
        "neg_all": a[::-1, ::-1, ::-1],
        "fortran": np.asfortranarray(a),
        "line_stride": a[1::3],
    }


@pytest.mark.parametrize("view", ["transpose", "slice", "neg_rows", "neg_all", "fortran", "line_stride"])
def test_non_contiguous_inputs(rng, view):
    a = random_stack(rng, 9, 6, 5)
    v = _views(a)[view]
    c = np.ascontiguousarray(v)
    assert rel_err(fbsfast.pinv(v), fbsfast.pinv(c)) <= 1e-14
    assert rel_err(fbsfast.pinv(v), np.linalg.pinv(c)) <= 1e-10
    assert rel_err(fbsfast.svd(v, compute_uv=False), fbsfast.svd(c, compute_uv=False)) <= 1e-14
    U, S, Vh = fbsfast.svd(v)
    assert rel_err((U * S[:, None, :]) @ Vh, c) <= 1e-12
    p, q = v.shape[-1], v.shape[-2]
    x = random_stack(rng, v.shape[0], 3, p)
    y = random_stack(rng, v.shape[0], q, 2)
    assert rel_err(fbsfast.kernel(x, v, y), fbsfast.kernel(x, c, y)) <= 1e-14
    # non-contiguous x and y as well
    xv = np.ascontiguousarray(x.transpose(0, 2, 1)).transpose(0, 2, 1)
    yv = np.ascontiguousarray(y[:, :, ::-1])[:, :, ::-1]
    assert xv.strides != x.strides and yv.strides[-1] < 0
    assert rel_err(fbsfast.kernel(xv, v, yv), fbsfast.kernel(x, c, y)) <= 1e-14


def test_misaligned_and_byteswapped_inputs(rng):
    a = random_stack(rng, 4, 3, 3)
    # big-endian complex128 is converted, not misread
    be = a.astype(">c16")
    assert rel_err(fbsfast.pinv(be), np.linalg.pinv(a)) <= 1e-10
    # an unaligned complex128 view (offset by one byte in a byte buffer)
    buf = np.zeros(a.nbytes + 1, dtype=np.uint8)
    un = np.frombuffer(buf.data, dtype=np.uint8, count=a.nbytes, offset=1).view(np.complex128).reshape(a.shape)
    un[...] = a
    assert not un.flags.aligned
    assert rel_err(fbsfast.pinv(un), np.linalg.pinv(a)) <= 1e-10


def _traced_peak(f):
    """Bytes allocated (and traced: numpy reports to tracemalloc) at the peak
    of ``f()`` above what was allocated before, and f's result."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before = tracemalloc.get_traced_memory()[0]
        out = f()
        peak = tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()
    return peak, out


@pytest.mark.parametrize("view", ["contiguous", "transpose", "neg_rows"])
def test_complex128_input_is_not_copied(rng, view):
    a = random_stack(rng, 400, 16, 16)  # 1.6 MB
    a = {"contiguous": a, "transpose": a.transpose(0, 2, 1), "neg_rows": a[:, ::-1]}[view]
    peak, p = _traced_peak(lambda: fbsfast.pinv(a))
    assert peak < p.nbytes * 1.10, f"peak {peak} B for an output of {p.nbytes} B: the input was copied"
    peak, s = _traced_peak(lambda: fbsfast.svd(a, compute_uv=False))
    assert peak < s.nbytes * 1.10 + 4096
    # a real input must be converted once: the peak shows the copy
    r = np.ascontiguousarray(a.real)
    peak, p = _traced_peak(lambda: fbsfast.pinv(r))
    assert peak >= p.nbytes * 1.9


def test_lm_fbs_does_not_copy_the_admittances(rng):
    nf, na, nb = 400, 12, 12
    Y_A, Y_B = random_sym(rng, nf, na), random_sym(rng, nf, nb)
    Bu = fbsfast.signed_boolean([(0, na), (5, na + 3)], na + nb)
    peak, out = _traced_peak(lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu))
    assert peak < out.nbytes * 1.10, f"peak {peak} B for an output of {out.nbytes} B"
    # only the requested block is allocated
    peak, out = _traced_peak(lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=[1, 2], cols=[3]))
    assert out.shape == (nf, 2, 1)
    assert peak < Y_A.nbytes / 10


# ---------------------------------------------------------------------------
# kernel
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("p,q", [(2, 6), (6, 2), (4, 4), (1, 1)])
@pytest.mark.parametrize("M,N", [(5, 5), (6, 4), (4, 6)])
def test_kernel_equals_explicit_product(rng, p, q, M, N):
    nf = 7
    x, C, y = random_stack(rng, nf, p, N), random_stack(rng, nf, M, N), random_stack(rng, nf, M, q)
    ref = x @ np.linalg.pinv(C) @ y
    methods = ["svd", "lu", "auto"]
    for method in methods:
        v, info = fbsfast.kernel(x, C, y, method=method, return_info=True)
        assert v.shape == (nf, p, q)
        assert rel_err(v, ref) <= 1e-10, method
        if M != N:  # LU needs a square C: every line is an SVD line
            assert list(info.method) == ["svd"] * nf
        elif method != "svd":
            assert list(info.method) == ["lu"] * nf, method


@pytest.mark.parametrize("opts", TRUNCATIONS, ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()))
@pytest.mark.parametrize("method", ["svd", "auto"])
def test_kernel_with_truncation(rng, opts, method):
    C = gapped_stack(rng, 8, 8)
    nf = C.shape[0]
    x, y = random_stack(rng, nf, 3, 8), random_stack(rng, nf, 8, 5)
    ref = x @ pinv_ref(C, **opts) @ y
    v, info = fbsfast.kernel(x, C, y, method=method, return_info=True, **opts)
    assert rel_err(v, ref) <= 1e-10
    # every line of C is truncated, so no method may use LU
    assert list(info.method) == ["svd"] * nf
    # and the other orientation (p > q)
    v2 = fbsfast.kernel(y.transpose(0, 2, 1), C.transpose(0, 2, 1), x.transpose(0, 2, 1), method=method, **opts)
    ref2 = y.transpose(0, 2, 1) @ pinv_ref(C.transpose(0, 2, 1), **opts) @ x.transpose(0, 2, 1)
    assert rel_err(v2, ref2) <= 1e-10


def test_kernel_auto_chooses_per_line(rng):
    nf = 6
    C = random_stack(rng, nf, 5, 5)
    C[1] = ill_conditioned_stack(rng, 1, 5, 1e12)[0]
    C[4, 4] = C[4, 0]  # exactly singular
    x, y = random_stack(rng, nf, 2, 5), random_stack(rng, nf, 5, 3)
    v, info = fbsfast.kernel(x, C, y, method="auto", rtol=1e-8, return_info=True)
    assert list(info.method) == ["lu", "svd", "lu", "lu", "svd", "lu"]
    assert info.rank[1] < 5 and info.rank[4] == 4
    assert rel_err(v, x @ np.linalg.pinv(C, rcond=1e-8) @ y) <= 1e-10
    assert np.all(np.isnan(info.singular_values[info.method == "lu"]))
    assert np.all(np.isfinite(info.singular_values[info.method == "svd"]))
    # cond_limit moves the LU/SVD border
    _, info = fbsfast.kernel(x, C, y, method="auto", rtol=1e-8, cond_limit=1.0, return_info=True)
    assert list(info.method) == ["svd"] * nf
    # method="lu" uses LU even on the ill-conditioned line, SVD on the singular one
    v, info = fbsfast.kernel(x, C, y, method="lu", return_info=True)
    assert info.method[4] == "svd" and info.method[1] == "lu"
    good = [0, 2, 3, 5]
    assert rel_err(v[good], (x @ np.linalg.pinv(C) @ y)[good]) <= 1e-10
    assert np.all(np.isfinite(v))


def test_kernel_lu_condition_estimate(rng):
    C = random_stack(rng, 10, 6, 6)
    x, y = random_stack(rng, 10, 2, 6), random_stack(rng, 10, 6, 2)
    _, info = fbsfast.kernel(x, C, y, method="lu", return_info=True)
    kappa1 = np.linalg.norm(C, 1, axis=(-2, -1)) * np.linalg.norm(np.linalg.inv(C), 1, axis=(-2, -1))
    # Hager–Higham is a lower bound of the 1-norm condition, and a good one
    assert np.all(info.cond <= kappa1 * (1 + 1e-10))
    assert np.all(info.cond >= kappa1 / 10)
    assert np.all(info.rank == 6)


def test_kernel_broadcasts_single_lines(rng):
    nf = 5
    x, C, y = random_stack(rng, nf, 3, 4), random_stack(rng, nf, 4, 4), random_stack(rng, nf, 4, 2)
    for name in ["x", "C", "y"]:
        args = {"x": x, "C": C, "y": y}
        args[name] = args[name][2]  # a 2-D argument is one line
        full = {k: (np.broadcast_to(v, (nf,) + v.shape) if v.ndim == 2 else v) for k, v in args.items()}
        ref = full["x"] @ np.linalg.pinv(full["C"]) @ full["y"]
        out = fbsfast.kernel(args["x"], args["C"], args["y"])
        assert out.shape == (nf, 3, 2)
        assert rel_err(out, ref) <= 1e-10, name
    # (1, r, c) stacks broadcast too
    out = fbsfast.kernel(x[:1], C, y[2:3])
    assert rel_err(out, x[:1] @ np.linalg.pinv(C) @ y[2:3]) <= 1e-10
    # all 2-D: a 2-D result
    out = fbsfast.kernel(x[0], C[0], y[0])
    assert out.shape == (3, 2)
    assert rel_err(out, x[0] @ np.linalg.pinv(C[0]) @ y[0]) <= 1e-10


# ---------------------------------------------------------------------------
# threads
# ---------------------------------------------------------------------------


def _coupling_problem(rng, nf=40):
    Y_A, Y_B = random_sym(rng, nf, 6), random_sym(rng, nf, 7)
    Bu = fbsfast.signed_boolean([(0, 6), (2, 9), (5, 12)], 13)
    return Y_A, Y_B, Bu


def test_results_do_not_depend_on_the_thread_count(rng):
    a = random_stack(rng, 41, 7, 5)
    x, y = random_stack(rng, 41, 2, 5), random_stack(rng, 41, 7, 3)
    Y_A, Y_B, Bu = _coupling_problem(rng, 41)
    runs = {}
    for t in (1, 2, 3):
        runs[t] = (
            fbsfast.pinv(a, rtol=1e-3, threads=t),
            fbsfast.svd(a, threads=t).U,
            fbsfast.kernel(x, a, y, threads=t),
            fbsfast.lm_fbs([Y_A, Y_B], Bu, threads=t),
            fbsfast.lm_fbs([Y_A, Y_B], Bu, method="auto", rows=[0, 3, 12], threads=t),
        )
    for t in (2, 3):
        for r1, rt in zip(runs[1], runs[t]):
            assert rel_err(rt, r1) <= 1e-12
    # (They are in fact bitwise identical: every line runs the same code.)


def _fbsfast_threads():
    names = []
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                names.append(f.read().strip())
        except OSError:
            pass
    return sum(n.startswith("fbsfast-") for n in names)


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc to count threads")
def test_num_threads_environment_variable(rng, monkeypatch):
    a = random_stack(rng, 30, 4, 4)
    ref = fbsfast.pinv(a, threads=1)
    # FBSFAST_NUM_THREADS=7 (a count no other test uses) starts a pool of 7
    # workers named fbsfast-*; an explicit threads= wins over the variable.
    monkeypatch.setenv("FBSFAST_NUM_THREADS", "7")
    before = _fbsfast_threads()
    assert np.array_equal(fbsfast.pinv(a), ref)
    # the workers name themselves when they first run: wait for them
    deadline = time.monotonic() + 5.0
    while _fbsfast_threads() - before < 7 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _fbsfast_threads() - before in (0, 7)  # 0 if a 7-pool already existed
    assert _fbsfast_threads() >= 7
    monkeypatch.setenv("FBSFAST_NUM_THREADS", " 1 ")
    assert np.array_equal(fbsfast.pinv(a), ref)
    for bad in ["abc", "0", "-2", "1.5"]:
        monkeypatch.setenv("FBSFAST_NUM_THREADS", bad)
        with pytest.raises(ValueError, match="FBSFAST_NUM_THREADS"):
            fbsfast.pinv(a)
        with pytest.raises(ValueError, match="FBSFAST_NUM_THREADS"):
            fbsfast.lm_fbs(random_sym(rng, 2, 3), fbsfast.signed_boolean([(0, 1)], 3))
        # an explicit thread count does not read the variable
        assert np.array_equal(fbsfast.pinv(a, threads=2), ref)
    monkeypatch.setenv("FBSFAST_NUM_THREADS", "")
    assert np.array_equal(fbsfast.pinv(a), ref)  # empty: every core
    monkeypatch.delenv("FBSFAST_NUM_THREADS")
    assert np.array_equal(fbsfast.pinv(a), ref)


def test_available_threads():
    n = fbsfast._core.available_threads()
    assert isinstance(n, int) and n >= 1


# ---------------------------------------------------------------------------
# concurrency
# ---------------------------------------------------------------------------


def test_concurrent_calls_from_python_threads(rng):
    n_workers = 4
    problems = []
    for _ in range(n_workers):
        Y_A, Y_B, Bu = _coupling_problem(rng, 60)
        problems.append((Y_A, Y_B, Bu, random_stack(rng, 60, 6, 6)))
    sequential = [
        (fbsfast.lm_fbs([Y_A, Y_B], Bu, threads=2), fbsfast.pinv(a, threads=2)) for Y_A, Y_B, Bu, a in problems
    ]
    results: list = [None] * n_workers
    errors: list = []
    barrier = threading.Barrier(n_workers)

    def work(i):
        try:
            Y_A, Y_B, Bu, a = problems[i]
            barrier.wait()
            out = []
            for _ in range(5):
                out.append((fbsfast.lm_fbs([Y_A, Y_B], Bu, threads=2), fbsfast.pinv(a, threads=2)))
            results[i] = out
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(n_workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors
    for i in range(n_workers):
        assert results[i] is not None
        for yc, p in results[i]:
            assert rel_err(yc, sequential[i][0]) <= 1e-12
            assert rel_err(p, sequential[i][1]) <= 1e-12
    # and the sequential answers are right
    for (Y_A, Y_B, Bu, a), (yc, p) in zip(problems, sequential):
        assert rel_err(yc, lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu)) <= 1e-10
        assert rel_err(p, np.linalg.pinv(a)) <= 1e-10


@pytest.mark.parametrize("opts", [dict(rank=2), dict(trunc=1), dict(rtol=0.5)], ids=str)
def test_kernel_lu_with_explicit_truncation_is_refused(rng, opts):
    C = random_stack(rng, 4, 4, 4)
    x, y = random_stack(rng, 4, 2, 4), random_stack(rng, 4, 4, 3)
    with pytest.raises(ValueError, match="method='lu' solves without truncation"):
        fbsfast.kernel(x, C, y, method="lu", **opts)
    assert rel_err(fbsfast.kernel(x, C, y, **opts), x @ pinv_ref(C, **opts) @ y) <= 1e-10


def _pow2(a, e):
    """``a · 2^e``, exact (also for subnormal ``a`` scaled up)."""
    return np.ldexp(a.real, e) + 1j * np.ldexp(a.imag, e)


@pytest.mark.parametrize("shape", [(6, 6), (9, 3), (3, 12), (6, 4), (20, 5), (2, 2)])
@pytest.mark.parametrize("s", [1e-300, 1e-200, 1e200, 1e300])
def test_kernel_pinv_svd_are_homogeneous_on_graded_data_at_any_scale(shape, s):
    # issue 31: x (sC)⁺ y formed Uᴴ y, x V and an explicit Ĉ⁺ unscaled, so graded lines
    # (entries down to 1e-12 of the largest) at 1e-300 lost up to 1e-6 to subnormals
    rng = np.random.default_rng(7)
    m, n = shape
    c = lambda *sh: rng.standard_normal(sh) + 1j * rng.standard_normal(sh)  # noqa: E731
    graded = lambda *sh: c(*sh) * 10.0 ** -rng.integers(0, 13, sh)  # noqa: E731
    x, C, y = graded(5, 3, n), graded(5, m, n), graded(5, m, 2)
    e = -int(np.round(np.log2(s)))
    xs, Cs, ys = x * s, C * s, y * s
    # the reference: the same (rounded) data brought to 1 exactly, at unit scale
    xu, Cu, yu = _pow2(xs, e), _pow2(Cs, e), _pow2(ys, e)
    for method in ("svd", "auto") + (("lu",) if m == n else ()):
        ref = fbsfast.kernel(xu, Cu, yu, method=method)
        tol = 1e-14 * np.abs(ref).max()
        assert np.abs(_pow2(fbsfast.kernel(xs, Cs, ys, method=method), e) - ref).max() <= tol, method
        # only C at the scale: x C⁺ y is then of the unit-scale data's size
        assert np.abs(fbsfast.kernel(xu, Cs, ys, method=method) - ref).max() <= tol, method
        _, info = fbsfast.kernel(xs, Cs, ys, method="svd", return_info=True)
        sv0 = np.linalg.svd(Cu, compute_uv=False)
        assert np.abs(_pow2(info.singular_values, e) - sv0).max() <= 1e-14 * sv0.max()
    P0 = fbsfast.pinv(Cu)
    if np.log2(np.abs(P0).max()) + e >= 1024:   # C⁺ = 2^e P0 is beyond float64: refused, never inf
        with pytest.raises(ValueError, match="pseudo-inverse overflowed"):
            fbsfast.pinv(Cs)
    else:
        assert np.abs(_pow2(fbsfast.pinv(Cs), -e) - P0).max() <= 1e-14 * np.abs(P0).max()
    S0 = fbsfast.svd(Cu, compute_uv=False)
    assert np.abs(_pow2(fbsfast.svd(Cs, compute_uv=False), e) - S0).max() <= 1e-14 * S0.max()


def test_kernel_of_a_tiny_C_whose_pseudo_inverse_overflows_but_the_product_does_not():
    # issue 31: the explicit C⁺ (chosen for a 1×1 C and two columns) overflowed at 1e311
    x = np.array([[1.0], [2.0], [3.0]], complex)
    v = fbsfast.kernel(x, np.array([[1e-311]], complex), np.array([[1e-300, 2e-300]], complex))
    assert np.allclose(v, x @ np.array([[1e11, 2e11]]), rtol=1e-12, atol=0)
    with pytest.raises(ValueError, match="overflowed"):
        fbsfast.kernel(x, np.array([[1e-311]], complex), np.array([[1.0, 2.0]], complex))


def _frac_reference(x, y, axis=0):
    """FRAC on values divided by each channel's largest modulus first (numpy, the rule's definition)."""
    sx = np.max(np.abs(x), axis=axis, keepdims=True)
    sy = np.max(np.abs(y), axis=axis, keepdims=True)
    xs, ys = x / np.where(sx > 0, sx, 1), y / np.where(sy > 0, sy, 1)
    num = np.abs(np.sum(np.conj(xs) * ys, axis=axis)) ** 2
    nx, ny = np.sum(np.abs(xs) ** 2, axis=axis), np.sum(np.abs(ys) ** 2, axis=axis)
    return np.where(nx * ny > 0, num / np.where(nx * ny > 0, nx * ny, 1), np.where((nx == 0) & (ny == 0), 1, 0))


@pytest.mark.parametrize("axis", [0, 1, -1])
def test_frac_unscaled_and_scaled_sums_agree_with_the_definition(axis):
    """fbsfast.linalg.frac forms its sums unscaled when every channel is in range and on power-of-two
    scaled values otherwise: both paths against the scaled numpy definition, including one channel at
    1e-300 among ones at 1 (the scaled path for all), zero channels, and a real input."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal((40, 5, 3)) + 1j * rng.standard_normal((40, 5, 3))
    y = x * (1.3 - 0.4j) + 0.2 * (rng.standard_normal(x.shape) + 1j * rng.standard_normal(x.shape))
    ref = _frac_reference(x, y, axis)
    assert np.max(np.abs(fbsfast.linalg.frac(x, y, axis=axis) - ref)) < 1e-14
    for s in (1e-300, 1e300):
        assert np.max(np.abs(fbsfast.linalg.frac(x * s, y, axis=axis) - ref)) < 1e-13
    mixed = x.copy()
    mixed[:, 1, 2] *= 1e-300
    mixed[:, 0, 0] = 0.0
    yz = y.copy()
    yz[:, 0, 0] = 0.0
    got = fbsfast.linalg.frac(mixed, yz, axis=axis)
    assert np.max(np.abs(got - _frac_reference(mixed, yz, axis))) < 1e-13
    assert np.max(np.abs(fbsfast.linalg.frac(x.real, y.real, axis=axis) - _frac_reference(x.real, y.real, axis))) < 1e-14
    with pytest.raises(ValueError, match="axis 3 is out of range"):
        fbsfast.linalg.frac(x, y, axis=3)
