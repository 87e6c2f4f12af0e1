"""Regression tests for the modal-model defects of issue 16: left
eigenvectors of non-symmetric models, truncation of per-mode damping,
conjugate pairs kept together, and overdamped (ζ ≥ 1) modes."""

import numpy as np
import pytest
import scipy.sparse as sp

from fbsfast import MCKModel, ModalModel, ModalViscous, Structural
from fbsfast.models.damping import Combined
from fbsfast.models import lattice

FREQ = np.linspace(1.0, 120.0, 240)


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))))


@pytest.fixture(scope="module")
def lat():
    return lattice(3, 4, seed=3)


# ------------------------------------------------------------ left eigenvectors
def test_complex_modes_of_a_non_symmetric_model_use_left_eigenvectors(lat):
    M, C, K = lat
    K = K.copy()
    K[0, 1] += 0.2 * K[0, 0]  # a non-symmetric stiffness (e.g. a follower force / gyroscopic-like term)
    mck = MCKModel(M, K, C=C)
    direct = mck.frf(FREQ)
    cm = mck.complex_modes()
    assert rel(cm.frf(FREQ).data, direct.data) < 1e-9  # the figure: 2e-9
    # the right-only pairing (what 0.1 did: psi psi^T / z^T A z) is far off: the test can fail
    n = M.shape[0]
    A = np.block([[C, M], [M, np.zeros_like(M)]])
    B = np.block([[K, np.zeros_like(M)], [np.zeros_like(M), -M]])
    import scipy.linalg as sla

    lam, z = sla.eig(-B, A)
    a = np.einsum("ir,ij,jr->r", z, A, z)
    w = 2 * np.pi * FREQ
    H_right_only = np.einsum("ir,kr,jr->kij", z[:n], 1.0 / (a * (1j * w[:, None] - lam)), z[:n])
    assert rel(H_right_only, direct.data) > 1e-3
    # the left vectors are not the right ones here, and the FRF is not reciprocal, like the model
    assert not np.allclose(cm.left_shapes, cm.shapes)
    H = cm.frf([33.0]).data[0]
    assert abs(H[0, 1] - H[1, 0]) > 1e-3 * abs(H[0, 1])


def test_complex_modes_of_a_non_symmetric_mass_and_damping(lat):
    M, C, K = lat
    rng = np.random.default_rng(5)
    n = M.shape[0]
    C2 = C + 0.3 * rng.uniform(0, 1, (n, n))  # non-symmetric damping
    M2 = M + np.triu(0.01 * np.diag(M).mean() * rng.uniform(0, 1, (n, n)), 1)
    mck = MCKModel(M2, K, C=C2)
    assert rel(mck.complex_modes().frf(FREQ).data, mck.frf(FREQ).data) < 1e-8


def test_complex_modes_with_structural_damping_have_no_conjugate_pairs(lat):
    M, C, K = lat
    mck = MCKModel(M, K, C=C, eta=0.05)
    cm = mck.complex_modes()
    assert rel(cm.frf(FREQ).data, mck.frf(FREQ).data) < 1e-8
    part = mck.complex_modes(n_modes=6)
    assert part.n_poles == 12


def test_real_modes_refuse_a_non_symmetric_model(lat):
    M, C, K = lat
    K2 = K.copy()
    K2[0, 1] += 0.2 * K2[0, 0]
    with pytest.raises(ValueError, match=r"K is not symmetric \(\|K\[0,1\] − K\[1,0\]\|.*complex_modes"):
        MCKModel(M, K2).modal()
    with pytest.raises(ValueError, match=r"K is not symmetric"):
        MCKModel(sp.csc_matrix(M), sp.csc_matrix(K2)).modal()
    M2 = M.copy()
    M2[2, 0] += 1e-3
    with pytest.raises(ValueError, match=r"M is not symmetric \(\|M\[0,2\] − M\[2,0\]\| = 0.001"):
        MCKModel(M2, K).modal()
    # rounding-level asymmetry (an assembled FE model) is accepted
    K3 = K.copy()
    K3[0, 1] *= 1 + 1e-14
    assert MCKModel(M, K3).modal().n_modes == 12


# ------------------------------------------------------------ truncation
def test_truncate_slices_per_mode_damping(lat):
    M, C, K = lat
    mm = MCKModel(M, K, C=C).modal()  # per-mode ratios phi^T C phi / 2w, one per mode
    assert np.asarray(mm.damping.zeta).shape == (12,)
    tr = mm.truncate(f_max=100.0)
    keep = np.flatnonzero(mm.freq_hz <= 100.0)
    assert 0 < tr.n_modes == keep.size < 12
    np.testing.assert_array_equal(tr.damping.zeta, np.asarray(mm.damping.zeta)[keep])
    # the truncated synthesis is the full one's sum over the kept modes
    H = tr.frf([10.0, 50.0]).data
    ref = ModalModel(mm.freq_hz[keep], mm.shapes[:, keep], mm.dofs, np.asarray(mm.damping.zeta)[keep])
    np.testing.assert_allclose(H, ref.frf([10.0, 50.0]).data, rtol=1e-13)
    # truncate by count keeps the lowest modes, in frequency order, with their own ratios
    z = np.linspace(0.01, 0.12, 12)
    perm = np.random.default_rng(0).permutation(12)
    shuffled = ModalModel(mm.freq_hz[perm], mm.shapes[:, perm], mm.dofs, ModalViscous(z[perm]))
    low = shuffled.truncate(n_modes=4)
    order = np.argsort(mm.freq_hz)[:4]
    np.testing.assert_array_equal(low.damping.zeta, z[order])
    np.testing.assert_array_equal(low.freq_hz, mm.freq_hz[order])


def test_truncate_slices_frequency_dependent_and_combined_damping(lat):
    M, C, K = lat
    mm = MCKModel(M, K, C=C, eta=0.02).modal()
    assert isinstance(mm.damping, Combined)
    tr = mm.truncate(n_modes=5)
    assert tr.frf(FREQ).data.shape == (FREQ.size, 12, 12)
    # (n_lines, r) frequency-dependent ratios keep their line axis
    zeta = np.tile(np.linspace(0.01, 0.05, 12), (FREQ.size, 1))
    m2 = ModalModel(mm.freq_hz, mm.shapes, mm.dofs, ModalViscous(zeta)).truncate(n_modes=3)
    assert np.asarray(m2.damping.zeta).shape == (FREQ.size, 3)
    m3 = ModalModel(mm.freq_hz, mm.shapes, mm.dofs, Structural(np.linspace(0.01, 0.1, 12))).truncate(n_modes=2)
    np.testing.assert_allclose(m3.damping.eta, np.linspace(0.01, 0.1, 12)[np.argsort(mm.freq_hz)[:2]])


# ------------------------------------------------------------ conjugate pairs, real poles
def _overdamped_2dof():
    """Two DoFs; the first mode (~20 Hz) is overdamped by a large damper."""
    M = np.diag([1.0, 1.0])
    K = np.array([[2.0, -1.0], [-1.0, 2.0]]) * 1e4
    C = np.array([[1.0, 1.0], [1.0, 1.0]]) * 150.0  # damps the in-phase mode only
    return M, C, K


def test_n_modes_keeps_conjugate_pairs_together():
    M, C, K = _overdamped_2dof()
    mck = MCKModel(M, K, C=C)
    full = mck.complex_modes()
    lam = full.eigenvalues
    assert full.real_poles.sum() == 2  # one overdamped mode: two real poles
    one = mck.complex_modes(n_modes=1)
    kept = one.eigenvalues
    # never half a pair: every complex pole's conjugate is kept with it
    for p in kept[kept.imag != 0]:
        # (a pair from the complex eigensolver is conjugate to rounding)
        assert np.any(np.abs(kept - np.conj(p)) <= 1e-12 * np.abs(p))
    # and the poles kept are the nearest the origin (one more when a pair would be split)
    nearest = np.sort(np.abs(lam))[: kept.size]
    np.testing.assert_allclose(np.sort(np.abs(kept)), nearest)
    assert kept.size in (2, 3)
    # the synthesised FRF of a real model is conjugate-symmetric in frequency
    f = np.array([3.0, 40.0])
    Hp = one.frf(f).data
    w = 2 * np.pi * f
    Hm = np.einsum("ir,kr,jr->kij", one.shapes, 1.0 / (one.modal_a * (-1j * w[:, None] - one.eigenvalues)),
                   one.left_shapes)
    np.testing.assert_allclose(Hm, Hp.conj(), rtol=1e-10, atol=1e-18)
    # all modes together are exact
    assert rel(full.frf(FREQ).data, mck.frf(FREQ).data) < 1e-9


def test_n_modes_counts_poles_in_order_of_magnitude(lat):
    M, C, K = lat
    mck = MCKModel(M, K, C=C)
    for k in (1, 3, 12):
        cm = mck.complex_modes(n_modes=k)
        assert cm.n_poles == 2 * k  # all modes oscillate: k pairs
        kept = cm.eigenvalues
        assert np.all(np.isin(np.round(kept.conj(), 6), np.round(kept, 6)))
    with pytest.raises(ValueError, match="n_modes must be an integer between 1 and 12"):
        mck.complex_modes(n_modes=0)


# ------------------------------------------------------------ ζ >= 1
def test_overdamped_modal_damping_is_the_exact_receptance():
    """ζ ≥ 1 in modal viscous damping equals the direct solve of the SDOF
    with c = 2ζω_r (critically damped and overdamped)."""
    k, m = 4e4, 1.0
    wr = np.sqrt(k / m)
    for zeta in (1.0, 1.5, 4.0):
        c = 2 * zeta * wr * m
        mm = ModalModel([wr / (2 * np.pi)], np.array([[1 / np.sqrt(m)]]), damping=zeta)
        direct = MCKModel(np.array([[m]]), np.array([[k]]), C=np.array([[c]]))
        assert rel(mm.frf(FREQ).data, direct.frf(FREQ).data) < 1e-12
        # the complex modes: two real poles
        cm = direct.complex_modes()
        if zeta > 1:
            assert cm.real_poles.all()
            assert rel(cm.frf(FREQ).data, direct.frf(FREQ).data) < 1e-9


def test_overdamped_modes_from_c_are_kept_not_clipped(lat):
    M, _, K = lat
    mck = MCKModel(M, K, C=3.0 * M + 3e-3 * K)  # proportional: ζ_r = 1.5/ω_r + 1.5e-3 ω_r
    mm = mck.modal()
    z = np.asarray(mm.damping.zeta)
    assert z.max() > 1.0  # the higher modes are overdamped
    assert rel(mm.frf(FREQ).data, mck.frf(FREQ).data) < 1e-9


def test_critically_damping_unwanted_modes_suppresses_their_peak(lat):
    """The tyre paper's use: damp an unwanted mode critically instead of removing it."""
    M, C, K = lat
    mm = MCKModel(M, K).modal(damping=0.02)
    f0 = mm.freq_hz[3]
    zeta = np.full(mm.n_modes, 0.02)
    zeta[3] = 1.0
    damped = ModalModel(mm.freq_hz, mm.shapes, mm.dofs, zeta)
    at = [f0]
    i = int(np.argmax(np.abs(mm.shapes[:, 3])))
    assert abs(damped.frf(at).data[0, i, i]) < 0.2 * abs(mm.frf(at).data[0, i, i])
