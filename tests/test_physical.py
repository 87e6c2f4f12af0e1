"""Physics: LM-FBS coupling and decoupling against directly assembled models."""

from __future__ import annotations

import numpy as np
import pytest

import fbsfast
from fbsfast.models import two_chains
from conftest import blockdiag, rel_err

METHODS = ["svd", "lu", "auto"]
JOINTS = [None, 2e4, 2e4 * (1 + 0.05j)]


# ---------------------------------------------------------------------------
# the built-in example
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("k", JOINTS, ids=["rigid", "spring", "complex_spring"])
def test_two_chains_example(method, k):
    ex = two_chains(n_a=4, n_b=5, n_lines=200, joint_stiffness=k)
    assert (ex.flexibility is None) == (k is None)
    out = fbsfast.lm_fbs([ex.Y_A, ex.Y_B], ex.Bu, interface_flexibility=ex.flexibility, method=method)
    assert out.shape == ex.exact.shape == (200, 9, 9)
    assert rel_err(out, ex.exact) <= 1e-9
    # restricted output: the same block of the exact receptance
    rows, cols = [0, 3, 8], [4, 5]
    part = fbsfast.lm_fbs(
        [ex.Y_A, ex.Y_B], ex.Bu, interface_flexibility=ex.flexibility, rows=rows, cols=cols, method=method
    )
    assert rel_err(part, ex.exact[:, rows][:, :, cols]) <= 1e-9
    # and the coupling changed the answer: it is not the uncoupled block diagonal
    assert rel_err(blockdiag([ex.Y_A, ex.Y_B]), ex.exact) > 1e-2


def test_two_chains_rigid_is_the_stiff_spring_limit():
    rigid = two_chains(n_lines=100)
    stiff = two_chains(n_lines=100, joint_stiffness=1e12)
    out = fbsfast.lm_fbs([stiff.Y_A, stiff.Y_B], stiff.Bu, interface_flexibility=stiff.flexibility)
    assert rel_err(out, rigid.exact) <= 1e-5


# ---------------------------------------------------------------------------
# an independent model: two Euler–Bernoulli beams joined at two points
# ---------------------------------------------------------------------------


def beam(n_el: int, length: float, EI: float = 2.8e3, rhoA: float = 3.14, alpha: float = 8.0, beta: float = 2e-6):
    """``(M, C, K)`` of a free-free Euler–Bernoulli beam of ``n_el`` elements,
    DoFs ``(w_0, θ_0, w_1, θ_1, …)``; Rayleigh damping ``C = αM + βK``."""
    h = length / n_el
    ke = EI / h**3 * np.array(
        [
            [12, 6 * h, -12, 6 * h],
            [6 * h, 4 * h**2, -6 * h, 2 * h**2],
            [-12, -6 * h, 12, -6 * h],
            [6 * h, 2 * h**2, -6 * h, 4 * h**2],
        ]
    )
    me = rhoA * h / 420 * np.array(
        [
            [156, 22 * h, 54, -13 * h],
            [22 * h, 4 * h**2, 13 * h, -3 * h**2],
            [54, 13 * h, 156, -22 * h],
            [-13 * h, -3 * h**2, -22 * h, 4 * h**2],
        ]
    )
    n = 2 * (n_el + 1)
    K = np.zeros((n, n))
    M = np.zeros((n, n))
    for e in range(n_el):
        s = slice(2 * e, 2 * e + 4)
        K[s, s] += ke
        M[s, s] += me
    return M, alpha * M + beta * K, K


def dynamic_stiffness(M, C, K, freq):
    w = 2 * np.pi * freq[:, None, None]
    return K[None] - w**2 * M[None] + 1j * w * C[None]


FREQ = np.linspace(5.0, 3000.0, 120)
# Beam A: 4 elements over 0.4 m (10 DoFs); beam B: 3 elements over 0.3 m (8 DoFs).
MA, CA, KA = beam(4, 0.4)
MB, CB, KB = beam(3, 0.3, EI=1.5e3, rhoA=2.0)
NA, NB = MA.shape[0], MB.shape[0]
N = NA + NB
# Two connection points: A's nodes 3 and 4 to B's nodes 0 and 1 (deflections).
CONNECT = [(2 * 3, NA + 2 * 0), (2 * 4, NA + 2 * 1)]


def beam_receptances():
    Y_A = np.linalg.inv(dynamic_stiffness(MA, CA, KA, FREQ))
    Y_B = np.linalg.inv(dynamic_stiffness(MB, CB, KB, FREQ))
    return Y_A, Y_B


def assembled_rigid():
    """Primal assembly: B's connection DoFs become A's (u = L q)."""
    Z = dynamic_stiffness(
        np.block([[MA, np.zeros((NA, NB))], [np.zeros((NB, NA)), MB]]),
        np.block([[CA, np.zeros((NA, NB))], [np.zeros((NB, NA)), CB]]),
        np.block([[KA, np.zeros((NA, NB))], [np.zeros((NB, NA)), KB]]),
        FREQ,
    )
    slaves = [b for _, b in CONNECT]
    keep = [i for i in range(N) if i not in slaves]
    L = np.eye(N)[:, keep]
    for a, b in CONNECT:
        L[b, keep.index(a)] = 1.0
    Zq = L.T[None] @ Z @ L[None]
    return L[None] @ np.linalg.inv(Zq) @ L.T[None]


def assembled_springs(k):
    """Connection springs ``k_i`` between the connected DoFs, in the stiffness."""
    Kc = np.zeros((N, N), dtype=complex)
    for ki, (a, b) in zip(k, CONNECT):
        v = np.zeros(N)
        v[a], v[b] = 1.0, -1.0
        Kc += ki * np.outer(v, v)
    M = np.block([[MA, np.zeros((NA, NB))], [np.zeros((NB, NA)), MB]])
    C = np.block([[CA, np.zeros((NA, NB))], [np.zeros((NB, NA)), CB]])
    K = np.block([[KA, np.zeros((NA, NB))], [np.zeros((NB, NA)), KB]]) + Kc
    return np.linalg.inv(dynamic_stiffness(M, C, K, FREQ))


@pytest.mark.parametrize("method", METHODS)
def test_beams_rigid_two_points(method):
    Y_A, Y_B = beam_receptances()
    Bu = fbsfast.signed_boolean(CONNECT, N)
    exact = assembled_rigid()
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu, method=method)
    assert rel_err(out, exact) <= 1e-9
    # the two connected pairs move together
    for a, b in CONNECT:
        assert rel_err(out[:, a, :], out[:, b, :]) <= 1e-9
    rows = [0, 1, 6, NA + 7]
    part = fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=rows, cols=[NA + 5], method=method)
    assert rel_err(part, exact[:, rows][:, :, [NA + 5]]) <= 1e-9


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("form", ["vector", "per_line", "full"])
def test_beams_flexible_two_points(method, form):
    k = np.array([5e5 * (1 + 0.02j), 2e6])  # 2×2 diagonal connection stiffness
    Y_A, Y_B = beam_receptances()
    Bu = fbsfast.signed_boolean(CONNECT, N)
    exact = assembled_springs(k)
    gamma = {
        "vector": 1.0 / k,
        "per_line": np.tile(1.0 / k, (len(FREQ), 1)),
        "full": np.tile(np.diag(1.0 / k), (len(FREQ), 1, 1)),
    }[form]
    out = fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=gamma, method=method)
    assert rel_err(out, exact) <= 1e-9
    # the joint is not rigid: the connected DoFs move differently
    assert rel_err(out[:, CONNECT[0][0], :], out[:, CONNECT[0][1], :]) > 1e-3


# ---------------------------------------------------------------------------
# decoupling and reciprocity
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["svd", "auto"])
def test_decoupling_recovers_the_component(method):
    Y_A, Y_B = beam_receptances()
    Bu = fbsfast.signed_boolean(CONNECT, N)
    Y_AB = fbsfast.lm_fbs([Y_A, Y_B], Bu, method=method)
    # Remove B: its negated admittance, compatible with AB at *all* of B's
    # DoFs (extended interface); the interface problem is rank-deficient
    # (rank = number of connection DoFs) and needs the pseudo-inverse.
    Bd = fbsfast.signed_boolean([(NA + j, N + j) for j in range(NB)], N + NB)
    out, info = fbsfast.lm_fbs([Y_AB, -Y_B], Bd, rows=range(NA), cols=range(NA), method=method, return_info=True)
    assert rel_err(out, Y_A) <= 1e-8
    assert np.all(info.method == "svd") and np.all(info.rank < NB)
    # the same with an explicit truncation to the connection DoFs
    out = fbsfast.lm_fbs([Y_AB, -Y_B], Bd, rows=range(NA), cols=range(NA), rank=len(CONNECT), method=method)
    assert rel_err(out, Y_A) <= 1e-8
    # standard interface (the connection DoFs only): exact, well conditioned
    Bs = fbsfast.signed_boolean([(b, N + b - NA) for _, b in CONNECT], N + NB)
    for m in METHODS:
        out = fbsfast.lm_fbs([Y_AB, -Y_B], Bs, rows=range(NA), cols=range(NA), method=m)
        assert rel_err(out, Y_A) <= 1e-8, m


def test_decoupling_the_two_chains_example():
    ex = two_chains(n_a=6, n_b=8, n_lines=150)
    na, nb = ex.Y_A.shape[1], ex.Y_B.shape[1]
    n = na + nb
    Y_AB = fbsfast.lm_fbs([ex.Y_A, ex.Y_B], ex.Bu)
    Bd = np.zeros((nb, n + nb))
    Bd[np.arange(nb), na + np.arange(nb)] = 1.0
    Bd[np.arange(nb), n + np.arange(nb)] = -1.0
    Ya = fbsfast.lm_fbs([Y_AB, -ex.Y_B], Bd, rows=range(na), cols=range(na))
    assert rel_err(Ya, ex.Y_A) <= 1e-8


@pytest.mark.parametrize("method", METHODS)
def test_reciprocity(method):
    Y_A, Y_B = beam_receptances()
    assert rel_err(Y_A, Y_A.transpose(0, 2, 1)) <= 1e-10  # the components are reciprocal
    Bu = fbsfast.signed_boolean(CONNECT, N)
    for gamma in [None, np.array([1e-6, 3e-7 + 1e-8j])]:
        H = fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=gamma, method=method)
        assert rel_err(H, H.transpose(0, 2, 1)) <= 1e-10
    ex = two_chains(joint_stiffness=2e4 * (1 + 0.05j), n_lines=100)
    H = fbsfast.lm_fbs([ex.Y_A, ex.Y_B], ex.Bu, interface_flexibility=ex.flexibility, method=method)
    assert rel_err(H, H.transpose(0, 2, 1)) <= 1e-10
