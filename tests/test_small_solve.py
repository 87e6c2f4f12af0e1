"""The small-interface solve (issue 17): LU without a condition estimate for
``method="lu"``, the certified LU of ``method="svd"``, the shortcut to the
SVD where the pivots or the estimate prove a truncation, and the prefetching
gathers — every path against numpy, line by line, and independent of the
thread count."""

from __future__ import annotations

import numpy as np
import pytest

import fbsfast
from fbsfast.coupling import coupling_problem
from fbsfast.data.options import solve_options


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def _complex(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _with_condition(rng: np.random.Generator, m: int, cond: float, rank: int | None = None) -> np.ndarray:
    """An m x m complex matrix with singular values from 1 down to 1/cond (or exactly rank `rank`)."""
    u, _ = np.linalg.qr(_complex(rng, m, m))
    v, _ = np.linalg.qr(_complex(rng, m, m))
    s = np.logspace(0, -np.log10(cond), m)
    if rank is not None:
        s[rank:] = 0.0
    return (u * s) @ v.conj().T


def _pinv_kernel(x: np.ndarray, c: np.ndarray, y: np.ndarray, rtol: float) -> np.ndarray:
    """x pinv(C) y per line with numpy's SVD and the relative cut-off ``rtol``."""
    u, s, vh = np.linalg.svd(c)
    keep = s > rtol * s[:, :1]
    inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    return x @ (np.conj(np.swapaxes(vh, 1, 2)) @ (inv[:, :, None] * (np.conj(np.swapaxes(u, 1, 2)) @ y)))


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-line relative Frobenius difference."""
    return np.linalg.norm(a - b, axis=(1, 2)) / np.maximum(np.linalg.norm(b, axis=(1, 2)), 1e-300)


def _mixed_stack(m: int, seed: int = 0) -> np.ndarray:
    """Lines of every kind the policy tells apart: well conditioned, near the
    cut-off, rank-deficient by rounding only, exactly rank-deficient."""
    rng = _rng(seed)
    kinds = [1e1, 1e3, 1e6, 1e9, 1e11, None, None, None]
    lines = []
    for k, cond in enumerate(kinds * 4):
        if cond is None and m > 1:
            lines.append(_with_condition(rng, m, 10.0, rank=max(1, m - 1 - k % 5)))
        elif cond is None:
            lines.append(_with_condition(rng, m, 1e20))          # a 1 x 1 line below every cut-off
        else:
            lines.append(_with_condition(rng, m, cond))
    return np.stack(lines)


# 61, 100: the recursive small LU; 161: faer's LU (above small_lu::MAX_DIM = 160)
@pytest.mark.parametrize("m", [1, 2, 7, 30, 61, 100, 161])
@pytest.mark.parametrize("rtol", [1e-15, 1e-10, 1e-6])
def test_svd_method_matches_numpy_pinv_on_every_kind_of_line(m: int, rtol: float) -> None:
    c = _mixed_stack(m, seed=m)
    rng = _rng(100 + m)
    nf = c.shape[0]
    x, y = _complex(rng, nf, 13, m), _complex(rng, nf, m, 3)
    got = fbsfast.kernel(x, c, y, rtol=rtol)
    ref = _pinv_kernel(x, c, y, rtol)
    # lines whose smallest kept singular value sits at the cut-off within a factor 100 are
    # ill-posed for any method (the reference itself moves by rounding); compare the others
    s = np.linalg.svd(c, compute_uv=False)
    ratio = s / (rtol * s[:, :1])
    posed = np.all((ratio > 100.0) | (ratio < 0.01), axis=1)
    assert posed.sum() >= nf // 2
    err = _rel(got, ref)[posed]
    # the error a backward-stable solve may have: rounding times the kept condition number
    kept_cond = np.array([s_[0] / s_[s_ > rtol * s_[0]][-1] if s_[1:].size or s_[0] > 0 else 1.0
                          for s_ in s])[posed]
    assert np.all(err <= 1e-12 * np.maximum(kept_cond, 1.0) + 1e-13), (err.max(), kept_cond[np.argmax(err)])


@pytest.mark.parametrize("m", [5, 30, 60])
def test_the_certificate_keeps_no_line_the_truncation_cuts(m: int) -> None:
    """One singular value sweeps through every cut-off (1 down to 1e-16 in 120
    lines), the others between 1 and 0.1: the certified LU of ``method="svd"``
    (one iteration of Hager's estimator, ``‖C‖₁`` bounded by ``|re| + |im|``)
    must hand every line the truncation cuts to the SVD. A line it wrongly kept
    would be off by O(1), far above the rounding of the kept condition number."""
    rng = _rng(7 + m)
    nf = 120
    lines = []
    for e in np.linspace(0, 16, nf):
        u, _ = np.linalg.qr(_complex(rng, m, m))
        v, _ = np.linalg.qr(_complex(rng, m, m))
        sv = np.append(np.logspace(0, -1, m - 1), 10.0 ** -e)
        lines.append((u * sv) @ v.conj().T)
    c = np.stack(lines)
    x, y = _complex(rng, nf, 7, m), _complex(rng, nf, m, 3)
    s = np.linalg.svd(c, compute_uv=False)
    for rtol in (1e-15 * m, 1e-12, 1e-8, 1e-4):
        got = fbsfast.kernel(x, c, y, method="svd", rtol=rtol)
        ref = _pinv_kernel(x, c, y, rtol)
        ratio = s / (rtol * s[:, :1])
        posed = np.all((ratio > 3.0) | (ratio < 1 / 3.0), axis=1)
        kept_cond = np.array([s_[0] / s_[s_ > rtol * s_[0]][-1] for s_ in s])
        err = _rel(got, ref)
        assert posed.sum() >= nf - 10
        assert np.all(err[posed] <= 1e-13 * m * kept_cond[posed]), (rtol, err[posed].max())


@pytest.mark.parametrize("m", [5, 30, 60, 120, 160, 161])
def test_lu_method_matches_numpy_solve_on_well_posed_lines(m: int) -> None:
    rng = _rng(m)
    nf = 24
    c = np.stack([_with_condition(rng, m, cond) for cond in np.logspace(0, 8, nf)])
    x, y = _complex(rng, nf, 9, m), _complex(rng, nf, m, 4)
    got = fbsfast.kernel(x, c, y, method="lu")
    ref = x @ np.linalg.solve(c, y)
    cond = np.linalg.cond(c)
    assert np.all(_rel(got, ref) <= 1e-14 * cond + 1e-13)


def test_lu_method_takes_the_svd_on_numerically_singular_lines() -> None:
    """A line singular up to rounding (a redundant constraint: two equal rows)
    has a pivot at rounding level: method="lu" solves it by the truncated SVD,
    like method="svd", instead of returning the huge LU answer."""
    rng = _rng(3)
    m, nf = 12, 6
    c = _complex(rng, nf, m, m)
    c[:, -1] = c[:, 0] * (1 + 1e-17)            # exactly dependent up to rounding
    c[:, :, -1] = c[:, :, 0]
    x, y = _complex(rng, nf, 5, m), _complex(rng, nf, m, 2)
    lu = fbsfast.kernel(x, c, y, method="lu")
    svd = fbsfast.kernel(x, c, y, method="svd")
    ref = _pinv_kernel(x, c, y, 1e-15)
    assert np.all(np.isfinite(lu))
    assert np.max(_rel(lu, ref)) < 1e-8
    assert np.max(_rel(svd, ref)) < 1e-8
    _, info = fbsfast.kernel(x, c, y, method="lu", return_info=True)
    assert np.all(info.rank < m)


@pytest.mark.parametrize("m", [40, 100])
@pytest.mark.parametrize("method", ["svd", "lu", "auto"])
def test_results_do_not_depend_on_the_thread_count(method: str, m: int) -> None:
    c = _mixed_stack(m, seed=9)
    rng = _rng(10)
    nf = c.shape[0]
    x, y = _complex(rng, nf, 17, m), _complex(rng, nf, m, 3)
    opts = {} if method == "lu" else {"rtol": 1e-10}
    one = fbsfast.kernel(x, c, y, method=method, threads=1, **opts)
    two = fbsfast.kernel(x, c, y, method=method, threads=2, **opts)
    np.testing.assert_array_equal(one, two)


def _coupling(m: int, no: int = 41, ni: int = 4, seed: int = 0, nf: int = 16):
    rng = _rng(seed)
    ya = _complex(rng, nf, ni + m, ni + m)
    yb = _complex(rng, nf, no + m, no + m)
    ya, yb = ya + np.swapaxes(ya, 1, 2), yb + np.swapaxes(yb, 1, 2)
    n = ni + m + no + m
    bu = fbsfast.signed_boolean([(ni + i, ni + m + no + i) for i in range(m)], n)
    rows, cols = np.arange(ni + m, ni + m + no), np.arange(ni)
    ref = yb[:, :no, no:] @ np.linalg.solve(ya[:, ni:, ni:] + yb[:, no:, no:], ya[:, ni:, :ni])
    return ya, yb, bu, rows, cols, ref


@pytest.mark.parametrize("m", [3, 30, 60])
@pytest.mark.parametrize("method", ["lu", "svd"])
def test_targeted_coupling_from_the_full_blocks_matches_numpy(m: int, method: str) -> None:
    """lm_fbs reads x, Cc and y in place from the full Y (prefetched gathers, x
    after the factorisation) and must equal numpy on the contiguous blocks."""
    ya, yb, bu, rows, cols, ref = _coupling(m, seed=m)
    got = fbsfast.lm_fbs([ya, yb], bu, rows=rows, cols=cols, method=method)
    assert np.max(_rel(got, ref)) < 1e-10
    # strided views of the same data (negative strides, a transposed layout) read the same
    yb_t = np.ascontiguousarray(np.swapaxes(yb, 1, 2)).swapaxes(1, 2)
    got_t = fbsfast.lm_fbs([ya[:, ::-1, ::-1][:, ::-1, ::-1], yb_t], bu, rows=rows, cols=cols, method=method)
    np.testing.assert_array_equal(got, got_t)
    # negative strides: x's rows are then a view of Y_B read backwards
    yb_r = np.ascontiguousarray(yb[:, ::-1, ::-1])[:, ::-1, ::-1]
    assert yb_r.strides[1] < 0 and yb_r.strides[2] < 0
    got_r = fbsfast.lm_fbs([ya, yb_r], bu, rows=rows, cols=cols, method=method)
    assert np.max(_rel(got_r, ref)) < 1e-10


def test_a_nan_in_a_prefetched_row_is_still_named() -> None:
    ya, yb, bu, rows, cols, _ = _coupling(20, seed=1)
    yb = yb.copy()
    yb[5, 7, 41 + 3] = np.nan                    # an x entry: output row 7, interface column 3
    with pytest.raises(fbsfast.NonFiniteError, match="line 5"):
        fbsfast.lm_fbs([ya, yb], bu, rows=rows, cols=cols, method="lu")


def test_a_nan_in_x_read_in_place_by_the_adjoints_is_named() -> None:
    """Assembly.adjoints reads x = Y_B[outputs, interface] as a view (no gather,
    no check before): a NaN there reaches a = x Cc⁻¹ and is located."""
    ya, yb, bu, rows, cols, _ = _coupling(20, seed=2)
    yb = yb.copy()
    yb[3, 9, 41 + 5] = np.nan
    problem, _ = coupling_problem([ya, yb], bu)
    with pytest.raises(fbsfast.NonFiniteError, match="line 3, row 9, column 46"):
        problem.adjoints(list(rows), list(cols), solve_options(None, method="lu").check(20))
