"""fbsfast.lm_fbs against the pyFBS numpy expression."""

from __future__ import annotations

import numpy as np
import pytest

import fbsfast
from fbsfast import _core
from conftest import (
    blockdiag,
    crandn,
    kept_count,
    lm_fbs_ref,
    pinv_ref,
    random_sym,
    random_unitary,
    rel_err,
)

METHODS = ["svd", "lu", "auto"]
NF, NA, NB = 8, 5, 6
N = NA + NB
# (A's DoF, B's DoF) in global numbering
PAIRS = [(1, NA + 0), (3, NA + 2), (4, NA + 5)]
M = len(PAIRS)


@pytest.fixture
def problem(rng):
    Y_A = random_sym(rng, NF, NA)
    Y_B = random_sym(rng, NF, NB)
    Bu = fbsfast.signed_boolean(PAIRS, N)
    return Y_A, Y_B, Bu


def test_signed_boolean():
    B = fbsfast.signed_boolean([(0, 3), (2, None), (1, 4), (4, -1)], 5)
    expected = np.array(
        [
            [1, 0, 0, -1, 0],
            [0, 0, 1, 0, 0],
            [0, 1, 0, 0, -1],
            [0, 0, 0, 0, 1],
        ],
        dtype=float,
    )
    np.testing.assert_array_equal(B, expected)
    assert _core.uses_gathers(B.astype(complex))


@pytest.mark.parametrize("method", METHODS)
def test_list_tuple_and_single_array_match_reference(problem, method):
    Y_A, Y_B, Bu = problem
    Y = blockdiag([Y_A, Y_B])
    ref = lm_fbs_ref(Y, Bu)
    out_list = fbsfast.lm_fbs([Y_A, Y_B], Bu, method=method)
    assert out_list.shape == (NF, N, N) and out_list.dtype == np.complex128
    assert rel_err(out_list, ref) <= 1e-10
    assert rel_err(fbsfast.lm_fbs((Y_A, Y_B), Bu, method=method), ref) <= 1e-10
    assert rel_err(fbsfast.lm_fbs(Y, Bu, method=method), ref) <= 1e-10
    assert rel_err(fbsfast.lm_fbs([Y], Bu, method=method), ref) <= 1e-10
    # the coupling did something: the result is not the uncoupled Y
    assert rel_err(out_list, Y) > 1e-3


@pytest.mark.parametrize("method", METHODS)
def test_three_substructures_and_ground(rng, method):
    sizes = [4, 5, 3]
    Ys = [random_sym(rng, NF, k) for k in sizes]
    n = sum(sizes)
    # A–B, B–C, A–C and C to the ground (global DoFs: A 0-3, B 4-8, C 9-11)
    pairs = [(3, 4), (8, 9), (0, 11), (10, None)]
    Bu = fbsfast.signed_boolean(pairs, n)
    ref = lm_fbs_ref(blockdiag(Ys), Bu)
    out = fbsfast.lm_fbs(Ys, Bu, method=method)
    assert rel_err(out, ref) <= 1e-10
    # the grounded DoF does not move: its row and column vanish
    assert np.max(np.abs(out[:, 10, :])) <= 1e-10 * np.max(np.abs(out))
    assert np.max(np.abs(out[:, :, 10])) <= 1e-10 * np.max(np.abs(out))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", ["real_dense", "complex_dense", "weighted_sparse", "complex_boolean"])
def test_general_operators(problem, rng, method, kind):
    Y_A, Y_B, Bu0 = problem
    if kind == "real_dense":
        Bu = rng.standard_normal((M, N))
        assert not _core.uses_gathers(Bu.astype(complex))
    elif kind == "complex_dense":
        Bu = crandn(rng, (M, N))
        assert not _core.uses_gathers(Bu)
    elif kind == "weighted_sparse":
        Bu = Bu0 * np.array([[2.5], [-0.5], [1.5]]) + 0j
        Bu[1, 7] = 0.25j
        assert _core.uses_gathers(Bu.astype(complex))
    else:
        Bu = Bu0.astype(complex)  # complex dtype, Boolean values
    assert np.linalg.matrix_rank(Bu) == M
    ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu)
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu, method=method)
    assert rel_err(out, ref) <= 1e-10
    # a transposed (Fortran-ordered) B is read correctly
    BuF = np.asfortranarray(Bu)
    assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], BuF, method=method), ref) <= 1e-10


def test_scipy_sparse_operators(problem):
    sp = pytest.importorskip("scipy.sparse")
    Y_A, Y_B, Bu = problem
    Y = blockdiag([Y_A, Y_B])
    ref = lm_fbs_ref(Y, Bu)
    for conv in [sp.csr_matrix, sp.csc_matrix, sp.coo_matrix, sp.lil_matrix]:
        assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], conv(Bu)), ref) <= 1e-10, conv
    # COO with duplicate entries: they add up, as in scipy
    rows, cols = np.nonzero(Bu)
    vals = Bu[rows, cols]
    dup = sp.coo_matrix((np.r_[vals / 2, vals / 2], (np.r_[rows, rows], np.r_[cols, cols])), shape=Bu.shape)
    assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], dup), ref) <= 1e-10
    # sparse Bf with a dense Bu, and complex sparse data
    Bf = Bu.astype(complex)
    Bf[0] *= 2.0
    Bf[2, 2] = 0.5j
    ref_f = lm_fbs_ref(Y, Bu, Bf)
    assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], Bu, sp.csr_matrix(Bf)), ref_f) <= 1e-10
    assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], sp.csr_array(Bu), sp.csr_array(Bf)), ref_f) <= 1e-10
    with pytest.raises(ValueError, match=r"Bu has 10 columns but Y has 11 DoFs"):
        fbsfast.lm_fbs([Y_A, Y_B], sp.csr_matrix(Bu[:, :10]))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", ["scaled", "other_pairs", "dense", "boolean_bu_dense_bf"])
def test_bf_different_from_bu(problem, rng, method, kind):
    Y_A, Y_B, Bu = problem
    if kind == "scaled":
        Bf = Bu * np.array([[2.0], [-1.0], [0.5]])
    elif kind == "other_pairs":
        Bf = fbsfast.signed_boolean([(0, NA + 0), (3, NA + 1), (4, NA + 4)], N)
    elif kind == "dense":
        Bu = rng.standard_normal((M, N))
        Bf = rng.standard_normal((M, N))
    else:
        Bf = rng.standard_normal((M, N)) + 1j * rng.standard_normal((M, N))
    ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu, Bf)
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu, Bf, method=method)
    assert rel_err(out, ref) <= 1e-10
    assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], Bu, Bf=Bf, method=method), ref) <= 1e-10
    if kind != "scaled":
        # Bf really is used (not silently replaced by Bu)
        assert rel_err(out, lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu)) > 1e-6


SELECTIONS = {
    "ints": ([10, 0, 7, 7], [2, 9]),
    "negative": ([-1, -11, 4], [-2, 3]),
    "mask": (np.arange(N) % 3 == 0, np.arange(N) >= 5),
    "range": (range(NA), range(NA, N)),
    "ndarray": (np.array([3, 1, 8], dtype=np.int32), np.array([0], dtype=np.uint8)),
    "scalar": (4, 9),
    "slice": (slice(2, 9, 3), slice(None)),
    "only_rows": ([5, 6], None),
    "only_cols": (None, [0, 10]),
}


def _as_index(sel):
    if sel is None:
        return np.arange(N)
    if isinstance(sel, slice):
        return np.arange(N)[sel]
    a = np.atleast_1d(np.asarray(sel))
    if a.dtype == bool:
        return np.flatnonzero(a)
    return np.where(a < 0, a + N, a)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", list(SELECTIONS))
def test_rows_and_cols(problem, rng, method, name):
    Y_A, Y_B, Bu = problem
    rows, cols = SELECTIONS[name]
    r, c = _as_index(rows), _as_index(cols)
    for B in [Bu, rng.standard_normal((M, N))]:  # gathers and dense products
        ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), B)[:, r][:, :, c]
        out = fbsfast.lm_fbs([Y_A, Y_B], B, rows=rows, cols=cols, method=method)
        assert out.shape == (NF, len(r), len(c))
        assert rel_err(out, ref) <= 1e-10
        out = fbsfast.lm_fbs(blockdiag([Y_A, Y_B]), B, rows=rows, cols=cols, method=method)
        assert rel_err(out, ref) <= 1e-10


def _flexibilities(rng):
    """Every accepted shape of Γ and the (nf, m, m) array it stands for."""
    full = 0.3 * crandn(rng, (NF, M, M))
    diag = 0.3 * crandn(rng, (NF, M))
    vec = 0.3 * crandn(rng, M)
    one = 0.3 * crandn(rng, (1, M, M))
    return {
        "full": (full, full),
        "per_line_diag": (diag, diag[:, :, None] * np.eye(M)),
        "vector": (vec, np.broadcast_to(np.diag(vec), (NF, M, M))),
        "vector_list": (vec.tolist(), np.broadcast_to(np.diag(vec), (NF, M, M))),
        "scalar": (0.2 - 0.1j, np.broadcast_to((0.2 - 0.1j) * np.eye(M), (NF, M, M))),
        "real_scalar": (0.5, np.broadcast_to(0.5 * np.eye(M), (NF, M, M))),
        "numpy_scalar": (np.float32(0.25), np.broadcast_to(0.25 * np.eye(M), (NF, M, M))),
        "one_matrix": (one, np.broadcast_to(one, (NF, M, M))),
        "strided_full": (full[:, ::-1, ::-1], full[:, ::-1, ::-1]),
    }


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    "shape",
    ["full", "per_line_diag", "vector", "vector_list", "scalar", "real_scalar", "numpy_scalar", "one_matrix", "strided_full"],
)
def test_interface_flexibility_shapes(problem, rng, method, shape):
    Y_A, Y_B, Bu = problem
    G, G_full = _flexibilities(rng)[shape]
    for B in [Bu, rng.standard_normal((M, N))]:
        ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), B, G=G_full)
        out = fbsfast.lm_fbs([Y_A, Y_B], B, interface_flexibility=G, method=method)
        assert rel_err(out, ref) <= 1e-10
        # Γ is used: the rigid result differs
        assert rel_err(out, lm_fbs_ref(blockdiag([Y_A, Y_B]), B)) > 1e-6
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=G, rows=[0, 9], cols=[3], method=method)
    ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu, G=G_full)[:, [0, 9]][:, :, [3]]
    assert rel_err(out, ref) <= 1e-10


TRUNC_OPTS = [
    dict(rtol=1e-3),
    dict(rcond=0.2),
    dict(atol=0.5),
    dict(rtol=0.05, atol=0.1),
    dict(rank=2),
    dict(trunc=1),
    dict(trunc=2, mode="keep"),
    dict(trunc=0),
]


@pytest.mark.parametrize("opts", TRUNC_OPTS, ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()))
@pytest.mark.parametrize("method", ["svd", "auto"])
def test_truncation_options(problem, opts, method):
    Y_A, Y_B, Bu = problem
    Y = blockdiag([Y_A, Y_B])
    ref = lm_fbs_ref(Y, Bu, pinv=lambda c: pinv_ref(c, **opts))
    out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu, method=method, return_info=True, **opts)
    assert rel_err(out, ref) <= 1e-10
    s = np.linalg.svd(Bu @ Y @ Bu.T, compute_uv=False)
    kw = {("rtol" if k == "rcond" else k): v for k, v in opts.items()}
    np.testing.assert_array_equal(info.rank, kept_count(s, **kw))
    # a line is solved by LU only if nothing was truncated on it
    assert np.all(info.rank[info.method == "lu"] == M)


@pytest.mark.parametrize("opts", [dict(rank=2), dict(trunc=1), dict(rtol=0.5)], ids=str)
def test_lu_with_explicit_truncation_is_refused(problem, opts):
    """method='lu' does not truncate: truncation options are an error, not ignored."""
    Y_A, Y_B, Bu = problem
    with pytest.raises(ValueError, match="method='lu' solves without truncation"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, method="lu", **opts)
    # the same options with method='svd' are honoured
    ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu, pinv=lambda c: pinv_ref(c, **opts))
    assert rel_err(fbsfast.lm_fbs([Y_A, Y_B], Bu, **opts), ref) <= 1e-10


def test_single_line_2d_input(problem):
    Y_A, Y_B, Bu = problem
    out = fbsfast.lm_fbs([Y_A[3], Y_B[3]], Bu)
    assert out.shape == (N, N)
    assert rel_err(out, lm_fbs_ref(blockdiag([Y_A[3:4], Y_B[3:4]]), Bu)[0]) <= 1e-10
    out = fbsfast.lm_fbs(blockdiag([Y_A, Y_B])[3], Bu, rows=[1], cols=[2, 3], interface_flexibility=0.1)
    assert out.shape == (1, 2)


def _takagi(rng, s):
    """A complex symmetric matrix ``U diag(s) Uᵀ`` with singular values ``s``."""
    u = random_unitary(rng, 1, len(s))[0]
    return (u * s) @ u.T


def _ill_problem(rng, ill_lines, s=(1.0, 1e-3, 1e-12)):
    """Y_A, Y_B, Bu with Bu Y Buᵀ = U diag(s) Uᵀ (condition 1e12) on ill_lines."""
    Y_A = random_sym(rng, NF, NA)
    Y_B = random_sym(rng, NF, NB)
    ca = [i for i, _ in PAIRS]
    cb = [j - NA for _, j in PAIRS]
    for line in ill_lines:
        S = _takagi(rng, np.array(s))
        Y_B[line][np.ix_(cb, cb)] = S - Y_A[line][np.ix_(ca, ca)]
    assert np.allclose(Y_B, Y_B.transpose(0, 2, 1))
    return Y_A, Y_B, fbsfast.signed_boolean(PAIRS, N)


@pytest.mark.parametrize("method", ["svd", "auto"])
@pytest.mark.parametrize("opts", [dict(rtol=1e-8), dict(atol=1e-9), dict(rcond=1e-6)], ids=str)
def test_ill_conditioned_interface_lines_with_truncation(rng, method, opts):
    ill = [1, 4, 5]
    Y_A, Y_B, Bu = _ill_problem(rng, ill)
    Y = blockdiag([Y_A, Y_B])
    C = Bu @ Y @ Bu.T
    cond = np.linalg.cond(C)
    assert np.all(cond[ill] > 1e11) and np.all(np.delete(cond, ill) < 1e6)
    ref = lm_fbs_ref(Y, Bu, pinv=lambda c: pinv_ref(c, **opts))
    out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu, method=method, return_info=True, **opts)
    # the kept part of every line has condition <= 1e3: tight agreement
    assert rel_err(out, ref) <= 1e-10
    expected_rank = np.full(NF, M)
    expected_rank[ill] = 2
    np.testing.assert_array_equal(info.rank, expected_rank)
    np.testing.assert_array_equal(info.truncated, expected_rank < M)
    assert np.all(info.method[ill] == "svd")
    if method == "auto":
        assert np.all(np.delete(info.method, ill) == "lu")
    sv = info.singular_values[ill]
    np.testing.assert_allclose(info.cond[ill], sv[:, 0] / sv[:, -1])
    np.testing.assert_allclose(info.cond[ill], 1e12, rtol=1e-2)
    np.testing.assert_allclose(info.kept_cond[ill], 1e3, rtol=1e-6)


def test_ill_conditioned_interface_without_truncation(rng):
    ill = [2, 6]
    kappa = 1e12
    Y_A, Y_B, Bu = _ill_problem(rng, ill, s=(1.0, 1e-6, 1 / kappa))
    Y = blockdiag([Y_A, Y_B])
    out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu, return_info=True)
    assert np.all(info.rank == M)
    ref = lm_fbs_ref(Y, Bu)
    good = np.setdiff1d(np.arange(NF), ill)
    assert rel_err(out[good], ref[good]) <= 1e-10
    # Inverting σ = 1e-12 amplifies rounding by κ: fbsfast and numpy agree
    # to about κ·ε only; we allow 1e-14·κ (~100 κ·ε).
    assert rel_err(out[ill], ref[ill]) <= 1e-14 * kappa


def test_redundant_constraints(problem):
    # A compatibility row given twice: Bu Y Buᵀ is singular. With a
    # truncation the redundant direction is dropped and the answer is that
    # of the non-redundant constraints ("auto" sees the condition estimate
    # and uses the SVD).
    Y_A, Y_B, Bu = problem
    Bu2 = np.vstack([Bu, Bu[1]])
    ref = lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu)
    for method in ["svd", "auto"]:
        out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu2, method=method, rtol=1e-10, return_info=True)
        assert rel_err(out, ref) <= 1e-9, method
        assert np.all(info.rank == M), method
        assert np.all(info.method == "svd"), method
        assert info.size == M + 1
    # "lu" sees the numerically singular lines and solves them by SVD too
    out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu2, method="lu", return_info=True)
    assert np.all(np.isfinite(out))
    assert rel_err(out, ref) <= 1e-8
    assert np.all(info.method == "svd")


@pytest.mark.parametrize("method", METHODS)
def test_return_info_matches_numpy(problem, rng, method):
    Y_A, Y_B, Bu = problem
    Bf = Bu * np.array([[1.0], [2.0], [-1.0]])
    G = 0.2 * crandn(rng, (NF, M))
    Y = blockdiag([Y_A, Y_B])
    C = Bu @ Y @ Bf.T + G[:, :, None] * np.eye(M)
    s = np.linalg.svd(C, compute_uv=False)
    out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu, Bf, interface_flexibility=G, method=method, return_info=True)
    assert rel_err(out, lm_fbs_ref(Y, Bu, Bf, G=C - Bu @ Y @ Bf.T)) <= 1e-10
    assert isinstance(info, fbsfast.SolveInfo)
    assert info.size == M
    assert info.rank.shape == info.cond.shape == info.method.shape == (NF,)
    assert info.singular_values.shape == (NF, M)
    if method == "svd":
        assert np.all(info.method == "svd")
        assert np.max(np.abs(info.singular_values - s) / s[:, :1]) <= 1e-12
        np.testing.assert_allclose(info.cond, s[:, 0] / s[:, -1], rtol=1e-10)
        np.testing.assert_array_equal(info.rank, kept_count(s))
        assert not info.truncated.any()
        np.testing.assert_allclose(info.kept_cond, info.cond, rtol=1e-12)
    else:
        # well-conditioned random interface: LU everywhere
        assert np.all(info.method == "lu")
        assert np.all(info.rank == M)
        assert np.all(np.isnan(info.singular_values))
        kappa1 = np.linalg.norm(C, 1, axis=(-2, -1)) * np.linalg.norm(np.linalg.inv(C), 1, axis=(-2, -1))
        assert np.all(info.cond <= kappa1 * (1 + 1e-10))
        assert np.all(info.cond >= kappa1 / 10)
    # without return_info: the same result
    assert np.array_equal(out, fbsfast.lm_fbs([Y_A, Y_B], Bu, Bf, interface_flexibility=G, method=method))


def test_info_of_a_truncated_coupling(problem):
    Y_A, Y_B, Bu = problem
    Y = blockdiag([Y_A, Y_B])
    s = np.linalg.svd(Bu @ Y @ Bu.T, compute_uv=False)
    _, info = fbsfast.lm_fbs([Y_A, Y_B], Bu, rank=2, return_info=True)
    assert np.all(info.rank == 2) and np.all(info.truncated)
    np.testing.assert_allclose(info.kept_cond, s[:, 0] / s[:, 1], rtol=1e-10)
    np.testing.assert_allclose(info.cond, s[:, 0] / s[:, 2], rtol=1e-10)
