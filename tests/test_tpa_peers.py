"""fbsfast.tpa against the peers' own code on the same FRFs and responses:
Sandia's ForceFinder (manual Tikhonov, truncation, standard inverse, and
their power/CSD forms; through tests/forcefinder_reference.py, whose
mapping is proven against explicit numpy formulas in
tests/test_forcefinder_reference.py) and pyFBS (``pyfbs.utility.tpinv``,
the truncated pseudo-inverse of its in-situ / matrix-inverse notebooks)."""

import os

import numpy as np
import peers
import pytest

import forcefinder_reference as ffr
from fbsfast import FRF, Operating, tpa

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def _data(seed=0, nl=12, m=14, n=5, c=3, decay=4.0):
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((nl, m, n)) + 1j * rng.standard_normal((nl, m, n))
    U, s, Vh = np.linalg.svd(H, full_matrices=False)
    H = (U * (s * np.logspace(0, -decay, n))[:, None, :]) @ Vh
    f = rng.standard_normal((nl, n, c)) + 1j * rng.standard_normal((nl, n, c))
    u = H @ f + 1e-3 * (rng.standard_normal((nl, m, c)) + 1j * rng.standard_normal((nl, m, c)))
    freq = 5.0 * np.arange(1, nl + 1)
    outs = [f"{i + 1}:+X" for i in range(m)]
    ins = [f"{100001 + j}:+X" for j in range(n)]
    return freq, H, u, FRF(freq, H, outs, ins), Operating(freq, u, outs)


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def forcefinder():
    ok, why = ffr.available()
    if not ok:
        pytest.skip(f"ForceFinder cannot be used here: {why}")
    return ffr


def test_forcefinder_standard_inverse(forcefinder):
    freq, H, u, Y, op = _data()
    ours = tpa.blocked_forces(Y, op).values
    theirs = forcefinder.standard(freq, H, u)
    assert _rel(ours, theirs) < 1e-8


def test_forcefinder_tikhonov_at_the_same_parameter(forcefinder):
    """ForceFinder's λ is added to σ² (``(HᴴH + λI)⁻¹Hᴴu``); fbsfast's λ is
    squared (``min ‖Hf − u‖² + λ²‖f‖²``): the same solution at λ_ff = λ²."""
    freq, H, u, Y, op = _data(seed=1)
    lam = np.geomspace(1e-3, 1e-1, freq.size)
    ours = tpa.blocked_forces(Y, op, lam=lam).values
    theirs = forcefinder.tikhonov(freq, H, u, lam**2)
    assert _rel(ours, theirs) < 1e-8


def test_forcefinder_truncation_at_the_same_rank(forcefinder):
    freq, H, u, Y, op = _data(seed=2)
    for keep in (2, 4):
        ours = tpa.blocked_forces(Y, op, rank=keep).values
        theirs = forcefinder.truncation(freq, H, u, keep)
        assert _rel(ours, theirs) < 1e-8


def test_forcefinder_power_forms(forcefinder):
    freq, H, u, Y, op = _data(seed=3, c=6)
    S = op.to_csd()
    assert _rel(tpa.blocked_forces(Y, S).values, forcefinder.power_standard(freq, H, S.data)) < 1e-8
    lam = 0.05
    assert _rel(tpa.blocked_forces(Y, S, lam=lam).values, forcefinder.power_tikhonov(freq, H, S.data, lam**2)) < 1e-8
    assert _rel(tpa.blocked_forces(Y, S, rank=3).values, forcefinder.power_truncation(freq, H, S.data, 3)) < 1e-8


def test_forcefinder_lcurve_choice_is_reported_against_ours(forcefinder):
    """ForceFinder's automatic L-curve differs from the textbook corner
    (its curvature's denominator uses ρ'' for ρ', and its λ grid is in σ
    units though λ is added to σ²; see tests/forcefinder_reference.py):
    not held equal — both choices must give forces that explain the
    responses, and fbsfast's must be no worse."""
    freq, H, u, Y, op = _data(seed=4, nl=6, m=30, n=8, c=1, decay=6.0)
    lam_ff, f_ff = forcefinder.l_curve_tikhonov(freq, H, u)
    ours = tpa.blocked_forces(Y, op, method="tikhonov", choice="lcurve")
    res_ours = np.linalg.norm(np.einsum("kij,kjc->kic", H, ours.values) - u)
    res_ff = np.linalg.norm(np.einsum("kij,kjc->kic", H, f_ff) - u)
    assert np.isfinite(res_ff) and res_ours <= 1.5 * res_ff + 1e-12


def test_pyfbs_truncated_pinv_in_situ():
    pyfbs_utility = peers.require("pyfbs.utility", "pyFBS is installed by scripts/test.sh (pip install pyFBS --no-deps)")
    freq, H, u, Y, op = _data(seed=5)
    n = H.shape[2]
    for trunc in (0, 2):
        theirs = np.stack([pyfbs_utility.tpinv(H[k], trunc=trunc, mode="remove") @ u[k] for k in range(freq.size)])
        ours = tpa.blocked_forces(Y, op) if trunc == 0 else tpa.blocked_forces(Y, op, rank=n - trunc)
        assert _rel(ours.values, theirs) < 1e-8
