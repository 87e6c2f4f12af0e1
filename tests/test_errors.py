"""Bad input gives a clear ValueError naming the argument; singular lines never give NaN."""

from __future__ import annotations

import re

import numpy as np
import pytest

import fbsfast
from conftest import blockdiag, lm_fbs_ref, random_stack, random_sym, rel_err

NF, NA, NB = 8, 4, 5
N = NA + NB


@pytest.fixture
def coupling(rng):
    Y_A = random_sym(rng, NF, NA)
    Y_B = random_sym(rng, NF, NB)
    Bu = fbsfast.signed_boolean([(0, NA + 1), (2, NA + 3)], N)
    return Y_A, Y_B, Bu


def where(arg, line, row, col):
    """The documented non-finite message: argument, then line, row, column."""
    return rf"^{re.escape(arg)} is not finite \(.*\) at line {line}, row {row}, column {col}\b"


# ---------------------------------------------------------------------------
# NaN / Inf
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, complex(0, np.nan), complex(1, np.inf)])
@pytest.mark.parametrize("threads", [1, 2])
def test_non_finite_a(rng, bad, threads):
    a = random_stack(rng, 10, 3, 4)
    a[7, 0, 0] = bad  # a later line
    a[4, 2, 3] = bad  # the first offending line...
    a[4, 2, 1] = bad  # ...and its first offending entry in row-major order
    with pytest.raises(ValueError, match=where("a", 4, 2, 1)):
        fbsfast.pinv(a, threads=threads)
    with pytest.raises(ValueError, match=where("a", 4, 2, 1)):
        fbsfast.svd(a, threads=threads)
    with pytest.raises(ValueError, match=where("a", 4, 2, 1)):
        fbsfast.svd(a, compute_uv=False, threads=threads)
    # batch and 2-D inputs
    with pytest.raises(ValueError, match=where("a", 0, 2, 1)):
        fbsfast.pinv(a[4], threads=threads)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("arg", ["x", "C", "y"])
def test_non_finite_kernel_arguments(rng, arg, threads):
    args = {"x": random_stack(rng, 9, 3, 4), "C": random_stack(rng, 9, 3, 4), "y": random_stack(rng, 9, 3, 5)}
    bad = args[arg]
    bad[8, 1, 1] = np.nan
    bad[5, 1, 3] = np.inf
    bad[5, 2, 0] = np.nan
    with pytest.raises(ValueError, match=where(arg, 5, 1, 3)):
        fbsfast.kernel(args["x"], args["C"], args["y"], threads=threads)
    for method in ["lu", "auto"]:
        with pytest.raises(ValueError, match=where(arg, 5, 1, 3)):
            fbsfast.kernel(args["x"], args["C"], args["y"], method=method, threads=threads)


def test_non_finite_kernel_first_line_wins_across_arguments(rng):
    x, C, y = random_stack(rng, 9, 2, 4), random_stack(rng, 9, 4, 4), random_stack(rng, 9, 4, 5)
    x[6, 0, 0] = np.nan
    y[3, 1, 2] = np.nan
    with pytest.raises(ValueError, match=where("y", 3, 1, 2)):
        fbsfast.kernel(x, C, y, threads=2)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("method", ["svd", "lu", "auto"])
def test_non_finite_Y(coupling, method, threads):
    Y_A, Y_B, Bu = coupling
    Y = blockdiag([Y_A, Y_B])
    # on the interface (DoF 0 of A), two lines
    Y[6, 0, 3] = np.nan
    Y[2, 0, 5] = np.inf
    with pytest.raises(ValueError, match=where("Y", 2, 0, 5)):
        fbsfast.lm_fbs(Y, Bu, method=method, threads=threads)
    # substructure Y[1], local indices; 2-D interface entries and a direct entry
    Yb = Y_B.copy()
    Yb[7, 1, 3] = np.nan
    Yb[3, 3, 1] = complex(0, np.inf)
    with pytest.raises(ValueError, match=where("Y[1]", 3, 3, 1)):
        fbsfast.lm_fbs([Y_A, Yb], Bu, method=method, threads=threads)
    # an entry only in the direct term Y[R, Q] (not on the interface)
    Ya = Y_A.copy()
    Ya[5, 1, 3] = np.nan
    with pytest.raises(ValueError, match=where("Y[0]", 5, 1, 3)):
        fbsfast.lm_fbs([Ya, Y_B], Bu, method=method, threads=threads)
    # ... which is not read when it is outside rows/cols and the interface
    out = fbsfast.lm_fbs([Ya, Y_B], Bu, rows=[0, 2, 5], cols=[0, 2, 5], method=method, threads=threads)
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("threads", [1, 2])
def test_non_finite_Y_with_a_dense_operator(coupling, rng, threads):
    Y_A, Y_B, _ = coupling
    Bu = rng.standard_normal((2, N))  # applied with matrix products
    Yb = Y_B.copy()
    Yb[6, 2, 2] = np.nan
    Yb[4, 0, 4] = np.nan
    with pytest.raises(ValueError, match=where("Y[1]", 4, 0, 4)):
        fbsfast.lm_fbs([Y_A, Yb], Bu, threads=threads)


def test_nan_outside_the_support_of_a_dense_operator(coupling, rng):
    Y_A, Y_B, Bu = coupling  # Bu is Boolean on DoFs 0, 2 (A) and 5, 7 (B)
    Bf = rng.standard_normal((2, N))  # a dense equilibrium operator: the dense path
    Ya = Y_A.copy()
    Ya[3, 1, 0] = np.nan  # row 1 of A: not in Bu's support, not in rows
    # the entry is never read, so the result is that of the clean data
    out = fbsfast.lm_fbs([Ya, Y_B], Bu, Bf, rows=[0, 2], cols=[0, 2])
    Y = blockdiag([Y_A, Y_B])
    assert rel_err(out, lm_fbs_ref(Y, Bu, Bf)[:, [0, 2]][:, :, [0, 2]]) <= 1e-10


@pytest.mark.parametrize("threads", [1, 2])
def test_non_finite_interface_flexibility(coupling, threads):
    Y_A, Y_B, Bu = coupling
    full = np.ones((NF, 2, 2), dtype=complex)
    full[7, 0, 0] = np.nan
    full[3, 1, 0] = np.inf
    with pytest.raises(ValueError, match=where("interface_flexibility", 3, 1, 0)):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=full, threads=threads)
    diag = np.ones((NF, 2))
    diag[6, 0] = np.nan
    diag[1, 1] = np.nan
    # (nf, m) is one row per line: the constraint is the column
    with pytest.raises(ValueError, match=r"^interface_flexibility is not finite .* at line 1, .*column 1\b"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=diag, threads=threads)
    with pytest.raises(ValueError, match="interface_flexibility is not finite"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=np.inf, threads=threads)
    with pytest.raises(ValueError, match="interface_flexibility is not finite"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=[1.0, np.nan], threads=threads)


def test_non_finite_operators(coupling):
    Y_A, Y_B, Bu = coupling
    bad = Bu.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"Bu is not finite .*\(1, 3\)"):
        fbsfast.lm_fbs([Y_A, Y_B], bad)
    with pytest.raises(ValueError, match=r"Bf is not finite .*\(1, 3\)"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, bad)


# ---------------------------------------------------------------------------
# shapes
# ---------------------------------------------------------------------------


def test_kernel_shape_mismatches(rng):
    x, C, y = random_stack(rng, 4, 2, 3), random_stack(rng, 4, 5, 3), random_stack(rng, 4, 5, 6)
    fbsfast.kernel(x, C, y)  # consistent
    with pytest.raises(ValueError, match=r"^x: has 4 columns but C has 3 columns"):
        fbsfast.kernel(random_stack(rng, 4, 2, 4), C, y)
    with pytest.raises(ValueError, match=r"^y: has 4 rows but C has 5 rows"):
        fbsfast.kernel(x, C, random_stack(rng, 4, 4, 6))
    with pytest.raises(ValueError, match=r"different numbers of lines: x has 4, C has 3, y has 4"):
        fbsfast.kernel(x, C[:3], y)
    with pytest.raises(ValueError, match=r"^x must be a stack of matrices"):
        fbsfast.kernel(np.ones(3), C, y)


def test_Y_shape_mismatches(coupling):
    Y_A, Y_B, Bu = coupling
    with pytest.raises(ValueError, match=r"different numbers of frequency lines: Y\[0\] has 8, Y\[1\] has 5"):
        fbsfast.lm_fbs([Y_A, Y_B[:5]], Bu)
    with pytest.raises(ValueError, match=r"^Y\[1\] must be square .*\(8, 5, 4\)"):
        fbsfast.lm_fbs([Y_A, Y_B[:, :, :4]], Bu)
    with pytest.raises(ValueError, match=r"^Y must be square .*\(8, 9, 8\)"):
        fbsfast.lm_fbs(blockdiag([Y_A, Y_B])[:, :, :8], Bu[:, :8])
    with pytest.raises(ValueError, match=r"^Y must be \(n_lines, n, n\)"):
        fbsfast.lm_fbs(blockdiag([Y_A, Y_B])[None], Bu)
    with pytest.raises(ValueError, match=r"^Y\[0\] must be a stack of matrices"):
        fbsfast.lm_fbs([np.ones(3), Y_B], Bu)


def test_operator_shape_mismatches(coupling):
    Y_A, Y_B, Bu = coupling
    with pytest.raises(ValueError, match=r"^Bu has 8 columns but Y has 9 DoFs"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu[:, :8])
    with pytest.raises(ValueError, match=r"^Bu has 10 columns but Y has 9 DoFs"):
        fbsfast.lm_fbs([Y_A, Y_B], np.hstack([Bu, np.zeros((2, 1))]))
    with pytest.raises(ValueError, match=r"^Bf has 7 columns but Y has 9 DoFs"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, Bu[:, :7])
    with pytest.raises(ValueError, match=r"^Bf has 1 rows but Bu has 2"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, Bu[:1])
    with pytest.raises(ValueError, match=r"^Bf has 3 rows but Bu has 2"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, np.vstack([Bu, Bu[:1]]))
    with pytest.raises(ValueError, match=r"^Bu must be a matrix"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu[None])
    # a 1-D B is one constraint
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu[0])
    assert rel_err(out, lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu[:1])) <= 1e-10


@pytest.mark.parametrize(
    "G,msg",
    [
        (np.ones((NF, 3)), r"has shape \(8, 3\), expected \(8, 2\)"),
        (np.ones((NF - 1, 2)), r"has shape \(7, 2\), expected \(8, 2\)"),
        (np.ones(3), r"has shape \(3,\), expected \(2,\)"),
        (np.ones((2, 2, 2)), r"has shape \(2, 2, 2\), expected \(8, 2, 2\)"),
        (np.ones((NF, 3, 3)), r"has shape \(8, 3, 3\)"),
        (np.ones((1, 2, 3)), r"has shape \(1, 2, 3\)"),
        (np.ones((NF, 2, 2, 1)), r"has shape \(8, 2, 2, 1\)"),
    ],
)
def test_interface_flexibility_shape(coupling, G, msg):
    Y_A, Y_B, Bu = coupling
    with pytest.raises(ValueError, match=r"^interface_flexibility " + msg):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=G)


# ---------------------------------------------------------------------------
# empty arrays and dtypes
# ---------------------------------------------------------------------------


def test_empty_arrays(coupling, rng):
    Y_A, Y_B, Bu = coupling
    with pytest.raises(ValueError, match=r"^a is empty \(shape \(0, 3, 3\)\)"):
        fbsfast.pinv(np.zeros((0, 3, 3)))
    with pytest.raises(ValueError, match=r"^a is empty"):
        fbsfast.svd(np.zeros((4, 0, 3)))
    with pytest.raises(ValueError, match=r"^a is empty"):
        fbsfast.pinv(np.zeros((2, 3, 0), dtype=complex))
    with pytest.raises(ValueError, match=r"^Y is an empty list"):
        fbsfast.lm_fbs([], Bu)
    with pytest.raises(ValueError, match=r"^Y\[1\] is empty"):
        fbsfast.lm_fbs([Y_A, np.zeros((NF, 0, 0))], Bu[:, :NA])
    with pytest.raises(ValueError, match=r"^Bu has no rows"):
        fbsfast.lm_fbs([Y_A, Y_B], np.zeros((0, N)))
    with pytest.raises(ValueError, match=r"^y is empty"):
        fbsfast.kernel(random_stack(rng, 2, 2, 3), random_stack(rng, 2, 3, 3), np.zeros((2, 3, 0)))
    with pytest.raises(ValueError, match=r"^rows is empty"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=[])


@pytest.mark.parametrize(
    "value,dtype",
    [
        (np.array([["a", "b"], ["c", "d"]]), "<U1"),
        (np.ones((2, 2, 2), dtype=object), "object"),
        (np.ones((2, 2, 2), dtype=bool), "bool"),
        (np.array([["1", "2"], ["3", "4"]], dtype="S1"), "S1"),
        (np.zeros((2, 2), dtype="datetime64[s]"), "datetime64"),
    ],
)
def test_non_numeric_dtypes(coupling, rng, value, dtype):
    Y_A, Y_B, Bu = coupling
    numeric = re.escape("must be numeric")
    with pytest.raises(ValueError, match=rf"^a {numeric}.*{re.escape(dtype)}"):
        fbsfast.pinv(value)
    with pytest.raises(ValueError, match=rf"^a {numeric}"):
        fbsfast.svd(value)
    with pytest.raises(ValueError, match=rf"^C {numeric}"):
        fbsfast.kernel(np.eye(2), value, np.eye(2))
    with pytest.raises(ValueError, match=rf"^Y {numeric}"):
        fbsfast.lm_fbs(value, np.ones((1, 2)))
    with pytest.raises(ValueError, match=rf"^Y\[1\] {numeric}"):
        fbsfast.lm_fbs([Y_A, value], Bu)
    with pytest.raises(ValueError, match=rf"^Bu {numeric}"):
        fbsfast.lm_fbs([Y_A, Y_B], np.broadcast_to(value.ravel()[:1], (2, N)))
    with pytest.raises(ValueError, match=rf"^interface_flexibility {numeric}"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=value.ravel()[:2])


def test_ragged_and_string_inputs(coupling):
    Y_A, Y_B, Bu = coupling
    with pytest.raises(ValueError, match=r"^a is not an array"):
        fbsfast.pinv([[1.0, 2.0], [3.0]])
    with pytest.raises(ValueError, match=r"^a must be numeric"):
        fbsfast.pinv("abc")
    with pytest.raises(ValueError, match=r"^interface_flexibility must be numeric"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility="stiff")
    with pytest.raises(ValueError, match=r"^a must be a stack of matrices.*\(3,\)"):
        fbsfast.pinv(np.ones(3))
    with pytest.raises(ValueError, match=r"^a must be a stack of matrices"):
        fbsfast.pinv(2.0)


# ---------------------------------------------------------------------------
# rows / cols
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "sel,msg",
    [
        ([N], rf"index {N} is out of range for {N} DoFs"),
        ([0, N + 3], rf"index {N + 3} is out of range for {N} DoFs"),
        ([-N - 1], rf"index {-N - 1} is out of range for {N} DoFs"),
        ([], r"is empty"),
        (np.zeros(N, dtype=bool), r"is empty"),
        (np.ones(N - 1, dtype=bool), rf"is a boolean mask of length {N - 1}, expected {N}"),
        ([1.0, 2.0], r"must hold integer DoF indices"),
        (["a"], r"must hold integer DoF indices"),
        ([[0, 1]], r"must be a 1-D sequence"),
        (slice(5, 2), r"is empty"),
    ],
)
@pytest.mark.parametrize("name", ["rows", "cols"])
def test_bad_rows_and_cols(coupling, sel, msg, name):
    Y_A, Y_B, Bu = coupling
    with pytest.raises(ValueError, match=rf"^{name} {msg}"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, **{name: sel})


# ---------------------------------------------------------------------------
# options
# ---------------------------------------------------------------------------


def test_bad_method_and_mode(coupling, rng):
    Y_A, Y_B, Bu = coupling
    a = random_stack(rng, 2, 3, 3)
    with pytest.raises(ValueError, match=r"^method must be 'svd', 'lu' or 'auto', got 'qr'"):
        fbsfast.lm_fbs([Y_A, Y_B], Bu, method="qr")
    with pytest.raises(ValueError, match=r"^method must be"):
        fbsfast.kernel(a, a, a, method="LU")
    for f in [lambda **k: fbsfast.pinv(a, **k), lambda **k: fbsfast.lm_fbs([Y_A, Y_B], Bu, **k)]:
        with pytest.raises(ValueError, match=r"^mode must be 'remove' or 'keep', got 'drop'"):
            f(trunc=1, mode="drop")
        with pytest.raises(ValueError, match=r"^mode must be"):
            f(mode="Keep")


@pytest.mark.parametrize("which", ["pinv", "kernel", "lm_fbs"])
def test_inconsistent_truncation_options(coupling, rng, which):
    Y_A, Y_B, Bu = coupling  # m = 2 constraints
    a = random_stack(rng, 2, 2, 2)
    call = {
        "pinv": lambda **k: fbsfast.pinv(a, **k),
        "kernel": lambda **k: fbsfast.kernel(a, a, a, **k),
        "lm_fbs": lambda **k: fbsfast.lm_fbs([Y_A, Y_B], Bu, **k),
    }[which]
    with pytest.raises(ValueError, match=r"^give rcond or rtol, not both"):
        call(rcond=1e-3, rtol=1e-3)
    with pytest.raises(ValueError, match=r"^give rank or trunc, not both"):
        call(rank=1, trunc=1)
    with pytest.raises(ValueError, match=r"^trunc=3 removes more singular values than the 2 there are"):
        call(trunc=3)
    with pytest.raises(ValueError, match=r"^trunc=3 removes more"):
        call(trunc=3, mode="remove")
    call(trunc=3, mode="keep")  # keeping more than there are is fine
    call(trunc=2)  # removing all of them too (a zero pseudo-inverse)
    with pytest.raises(ValueError, match=r"^rtol must be finite and >= 0, got -1"):
        call(rtol=-1)
    with pytest.raises(ValueError, match=r"^rtol must be finite and >= 0"):
        call(rcond=-1e-3)
    with pytest.raises(ValueError, match=r"^rtol must be finite and >= 0"):
        call(rtol=np.inf)
    with pytest.raises(ValueError, match=r"^atol must be finite and >= 0, got -0.5"):
        call(atol=-0.5)
    with pytest.raises(ValueError, match=r"^atol must be finite and >= 0"):
        call(atol=np.nan)
    with pytest.raises(ValueError, match=r"^rtol must be a real scalar"):
        call(rtol="small")
    with pytest.raises(ValueError, match=r"^rank must be a non-negative integer"):
        call(rank=-1)
    with pytest.raises(ValueError, match=r"^rank must be a non-negative integer"):
        call(rank=1.5)
    with pytest.raises(ValueError, match=r"^trunc must be a non-negative integer"):
        call(trunc=-1)
    with pytest.raises(ValueError, match=r"^threads must be a positive integer, got 0"):
        call(threads=0)
    with pytest.raises(ValueError, match=r"^threads must be a positive integer"):
        call(threads=-2)
    with pytest.raises(ValueError, match=r"^threads must be a positive integer"):
        call(threads=1.5)
    with pytest.raises(ValueError, match=r"^threads must be a positive integer"):
        call(threads=True)
    if which != "pinv":
        with pytest.raises(ValueError, match=r"^cond_limit must be >= 1"):
            call(cond_limit=0.5)
        with pytest.raises(ValueError, match=r"^cond_limit must be"):
            call(cond_limit="big")


def test_threads_zero_everywhere(coupling, rng):
    a = random_stack(rng, 2, 3, 3)
    with pytest.raises(ValueError, match=r"^threads must be a positive integer, got 0"):
        fbsfast.svd(a, threads=0)


# ---------------------------------------------------------------------------
# panics and singular lines
# ---------------------------------------------------------------------------


def test_rust_panic_is_a_runtime_error(rng):
    for _ in range(2):  # twice: the pool survives a panic
        with pytest.raises(RuntimeError, match="internal error.*deliberate test panic"):
            fbsfast._core._debug_panic()
    # the interpreter and the thread pools still work
    a = random_stack(rng, 16, 3, 3)
    assert rel_err(fbsfast.pinv(a, threads=2), np.linalg.pinv(a)) <= 1e-10
    assert rel_err(fbsfast.pinv(a, threads=1), np.linalg.pinv(a)) <= 1e-10


@pytest.mark.parametrize("method", ["svd", "lu", "auto"])
@pytest.mark.parametrize("rigid", [True, False])
def test_zero_interface_line_gives_finite_output(coupling, method, rigid):
    Y_A, Y_B, Bu = coupling
    ca, cb = [0, 2], [1, 3]
    Y_A, Y_B = Y_A.copy(), Y_B.copy()
    # line 3: Bu Y Buᵀ (+ Γ) = Y_A[ca, ca] + Y_B[cb, cb] (+ Γ) is exactly zero
    Y_A[3][np.ix_(ca, ca)] = 0.0
    Y_B[3][np.ix_(cb, cb)] = 0.0
    G = None
    if not rigid:
        G = np.full((NF, 2), 0.1 + 0.05j)
        G[3] = 0.0
    out, info = fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=G, method=method, return_info=True)
    assert np.all(np.isfinite(out))
    assert info.rank[3] == 0 and np.all(np.delete(info.rank, 3) == 2)
    assert info.method[3] == "svd"
    assert np.isinf(info.cond[3])
    # a zero pseudo-inverse: the line is left uncoupled, as numpy's pinv does
    Y = blockdiag([Y_A, Y_B])
    Gf = None if G is None else G[:, :, None] * np.eye(2)
    assert rel_err(out, lm_fbs_ref(Y, Bu, G=Gf)) <= 1e-10
    assert rel_err(out[3], Y[3]) <= 1e-15


def test_zero_and_singular_kernel_lines(rng):
    C = random_stack(rng, 5, 4, 4)
    C[1] = 0.0
    C[3, :, 2] = 0.0  # exactly singular
    x, y = random_stack(rng, 5, 2, 4), random_stack(rng, 5, 4, 3)
    for method in ["svd", "lu", "auto"]:
        v, info = fbsfast.kernel(x, C, y, method=method, return_info=True)
        assert np.all(np.isfinite(v)), method
        assert np.all(v[1] == 0), method
        assert info.rank[1] == 0 and info.rank[3] == 3, method
        assert info.method[1] == "svd" and info.method[3] == "svd", method
        assert rel_err(v, x @ np.linalg.pinv(C) @ y) <= 1e-10, method


def test_lu_on_redundant_constraints_falls_back_to_svd(rng):
    Y_A, Y_B = random_sym(rng, 16, 5), random_sym(rng, 16, 6)
    Bu = fbsfast.signed_boolean([(1, 5), (3, 7), (4, 10)], 11)
    Bu2 = np.vstack([Bu, Bu[1]])  # a constraint given twice: a singular interface
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu2, method="lu")
    assert rel_err(out, lm_fbs_ref(blockdiag([Y_A, Y_B]), Bu)) <= 1e-8


def test_an_output_too_large_is_a_memory_error_not_a_panic():
    a = np.broadcast_to(np.eye(2, dtype=complex), (10**12, 2, 2))  # a view: no memory used
    with pytest.raises(MemoryError):
        fbsfast.svd(a)
