"""Poles by poly-reference LSCF (PolyMAX), issue 33 point 1: FRFs generated
from a known modal model — two modes 5 % apart and a nearly repeated pair
(80 and 80.04 Hz, same damping) separated only by their shapes at the two
references — give every pole to 1e-6 in frequency and 1e-4 in damping at a
sufficient order, participation vectors along the shapes at the references,
and the same poles as a direct numpy implementation of the same equations."""

from __future__ import annotations

import numpy as np
import pytest

import fbsfast
from fbsfast.data.options import OptionError
from fbsfast.ema import LscfOptions, lscf, overdamped
from fbsfast.models.modal import ModalModel

FN = np.array([50.0, 52.5, 80.0, 80.04, 120.0])
ZETA = np.array([0.01, 0.012, 0.01, 0.01, 0.015])
DOFS = [f"{i}:+Z" for i in range(8)]


def shapes() -> np.ndarray:
    phi = np.random.default_rng(1).standard_normal((len(DOFS), FN.size))
    # the nearly repeated pair: orthogonal participation at the references
    phi[:2, 2] = [1.0, 0.2]
    phi[:2, 3] = [-0.2, 1.0]
    return phi


@pytest.fixture(scope="module")
def frf() -> fbsfast.FRF:
    model = ModalModel(FN, shapes(), DOFS, damping=ZETA)
    return model.frf(np.linspace(30.0, 150.0, 1200), outputs=DOFS, inputs=DOFS[:2])


def nearest(order, f):
    i = int(np.argmin(np.abs(order.frequencies - f)))
    return order.frequencies[i], order.damping[i], order.participation[i]


def mac(a, b):
    return abs(np.vdot(a, b)) ** 2 / (np.vdot(a, a).real * np.vdot(b, b).real)


# ---------------------------------------------------------------------------
# an independent reference: the same equations, formed directly per order
# ---------------------------------------------------------------------------

def lscf_numpy(freq, h, n):
    """Peeters et al. 2004 eqs. 3-10 written out: Γ, Υ_o, R, S_o, T_o, M for
    order ``n`` alone, α_n = I, the companion matrix, λ = −ln ξ / Δt."""
    dt = 1.0 / (2.0 * freq[-1])
    nf, n_out, m = h.shape
    xi = np.exp(-1j * 2 * np.pi * freq[:, None] * dt * np.arange(n + 1)[None, :])   # Γ (nf, n+1)
    r = np.real(xi.conj().T @ xi)
    big_m = np.zeros(((n + 1) * m, (n + 1) * m))
    for o in range(n_out):
        ups = (xi[:, :, None] * h[:, o, None, :]).reshape(nf, -1)                 # Υ_o rows ξ ⊗ H_o
        s = np.real(xi.conj().T @ ups)
        t = np.real(ups.conj().T @ ups)
        big_m += t - s.T @ np.linalg.solve(r, s)
    alpha = -np.linalg.solve(big_m[: n * m, : n * m], big_m[: n * m, n * m:])      # [α_0; …; α_{n−1}]
    comp = np.zeros((n * m, n * m))
    comp[: -m, m:] = np.eye((n - 1) * m)
    comp[-m:, :] = -np.hstack([alpha[j * m:(j + 1) * m].T for j in range(n)])
    return -np.log(np.linalg.eigvals(comp).astype(complex)) / dt


def test_the_assembly_gives_the_poles_of_a_direct_numpy_implementation():
    model = ModalModel(FN[:3], shapes()[:4, :3], DOFS[:4], damping=ZETA[:3])
    freq = np.linspace(35.0, 100.0, 300)
    h = model.frf(freq, outputs=DOFS[:4], inputs=DOFS[:2])
    res = lscf(h, max_order=8)
    for n in range(1, 9):
        ref = lscf_numpy(freq, h.data, n)
        ref = ref[np.isfinite(ref) & ((ref.imag > 0) | (np.abs(ref.imag) < 1e-9 * np.abs(ref)))]
        got = res.order(n)
        mine = np.concatenate([got.poles, got.unstable, got.real])
        assert mine.size == ref.size, n
        for lam in ref:
            assert np.min(np.abs(mine - lam)) <= 1e-8 * abs(lam), (n, lam)


def test_clean_poles_to_1e6_in_frequency_and_1e4_in_damping(frf):
    res = lscf(frf, band=(30.0, 150.0), max_order=30)
    assert res.max_order == 30 and res.references == tuple(DOFS[:2]) and res.n_lines == 1200
    assert res.dt == pytest.approx(1 / 300)
    phi = shapes()
    for n in (20, 30):
        order = res.order(n)
        assert np.all(order.damping > 0) and np.all(order.poles.imag > 0)
        assert np.all(np.diff(order.frequencies) >= 0)
        for k, (f, z) in enumerate(zip(FN, ZETA)):
            fe, ze, lv = nearest(order, f)
            assert abs(fe / f - 1) <= 1e-6, (n, f, fe)
            assert abs(ze / z - 1) <= 1e-4, (n, z, ze)
            # the participation vector is the shape at the references (the pair apart by it)
            assert mac(lv, phi[:2, k]) >= 0.9999, (n, k)
            assert np.linalg.norm(lv) == pytest.approx(1.0)
    # too low an order cannot hold the five modes at that accuracy: the test can fail
    fe, ze, _ = nearest(res.order(6), FN[3])
    assert abs(fe / FN[3] - 1) > 1e-6 or abs(ze / ZETA[3] - 1) > 1e-4


def test_orders_to_128_on_two_references_in_one_call(frf):
    res = lscf(frf, max_order=128, threads=2)
    assert res.max_order == 128
    top = res.order(128)
    # every companion eigenvalue accounted for: n·m = pairs·2 + real + dropped
    assert 2 * (top.poles.size + top.unstable.size) + top.real.size + top.dropped == 128 * 2
    for f, z in zip(FN, ZETA):
        fe, ze, _ = nearest(top, f)
        assert abs(fe / f - 1) <= 1e-6 and abs(ze / z - 1) <= 1e-4
    one = lscf(frf, max_order=12, threads=1)
    two = lscf(frf, max_order=12, threads=2)
    np.testing.assert_allclose(one.order(12).poles, two.order(12).poles, rtol=1e-9)


def test_a_sub_band_uses_its_own_lines_and_f_max(frf):
    res = lscf(frf, band=(70.0, 130.0), max_order=40)   # the modes below the band need a few more orders
    in_band = frf.freq[(frf.freq >= 70) & (frf.freq <= 130)]
    assert res.band == (70.0, 130.0) and res.dt == pytest.approx(1 / (2 * in_band[-1]))   # f_max: its last line
    assert res.n_lines == int(np.count_nonzero((frf.freq >= 70) & (frf.freq <= 130)))
    for f, z in zip(FN[2:], ZETA[2:]):
        fe, ze, _ = nearest(res.order(40), f)
        assert abs(fe / f - 1) <= 1e-6 and abs(ze / z - 1) <= 1e-4


def test_bad_input_is_refused_naming_it(frf):
    with pytest.raises(ValueError, match=r"band \(10, 150\) Hz is not inside the FRF's lines \(30–150 Hz\)"):
        lscf(frf, band=(10.0, 150.0), max_order=4)
    with pytest.raises(ValueError, match="band must be"):
        lscf(frf, band=(100.0, 50.0), max_order=4)
    with pytest.raises(ValueError, match=r"has 4 lines but model order 20 with 8 outputs and 2 inputs needs at least"):
        lscf(frf.lines(slice(0, 4)), max_order=20)
    bad = frf.copy()
    bad.data[700, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"not finite at line 700 \(100.05\d* Hz\), output 3:\+Z, input 1:\+Z"):
        lscf(bad, max_order=4)
    with pytest.raises(OptionError, match="max_order must be an integer >= 1"):
        lscf(frf, max_order=0)
    with pytest.raises(ValueError, match="frf must be an fbsfast.FRF"):
        lscf(frf.data, max_order=4)
    partial = fbsfast.FRF(frf.freq, frf.data, frf.outputs, frf.inputs,
                          present=np.eye(8, 2, dtype=bool) | np.ones((8, 2), bool) & (np.arange(8)[:, None] != 5))
    with pytest.raises(ValueError, match=r"frf is partial: entry \(5:\+Z, 0:\+Z\)"):
        lscf(partial, max_order=4)
    # the compiled core checks the same things for a direct caller
    with pytest.raises(ValueError, match="omega"):
        fbsfast._core.lscf(frf.data, 2 * np.pi * frf.freq[::-1].copy(), LscfOptions(max_order=4))
    with pytest.raises(ValueError, match='no attribute "max_order"'):
        fbsfast._core.lscf(frf.data, 2 * np.pi * frf.freq, object())


def test_overdamped_pair_and_unstable_poles_are_reported():
    f, z = overdamped(-2.0, -8.0)
    assert f == pytest.approx(4.0 / (2 * np.pi)) and z == pytest.approx(10.0 / 8.0)
    assert overdamped(2.0, 8.0)[1] == pytest.approx(-1.25)
    with pytest.raises(ValueError, match="opposite sign"):
        overdamped(-1.0, 1.0)
    assert fbsfast.ema.damping_ratio(np.array([1j * 5 + 1.0]))[0] < 0


def test_companion_eigenvalue_step_matches_lapack():
    """``_core.eigenvalues`` (lscf's companion step, timed by benchmark 22's floor) against
    numpy's LAPACK eigvals on a block companion matrix and a dense one; bad input named."""
    from fbsfast import _core

    rng = np.random.default_rng(5)
    n, m = 30, 4
    c = np.zeros((n * m, n * m))
    c[np.arange(n * m - m), np.arange(m, n * m)] = 1.0
    c[-m:] = 0.3 * rng.standard_normal((m, n * m))
    for a in (c, rng.standard_normal((120, 120))):
        got, ref = _core.eigenvalues(a), np.linalg.eigvals(a)
        assert got.shape == ref.shape
        dist = np.abs(got[:, None] - ref[None, :])
        assert dist.min(axis=1).max() < 1e-9 * np.abs(ref).max() and dist.min(axis=0).max() < 1e-9 * np.abs(ref).max()
    with pytest.raises(ValueError, match="square"):
        _core.eigenvalues(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="not finite"):
        _core.eigenvalues(np.full((2, 2), np.nan))
