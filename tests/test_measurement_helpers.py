"""Chapter 4 / 7 measurement helpers: the blocked form of eq. 4.39 and
eq. 4.38 on a coupled vibro-acoustic model, triangular force cells → Fz, RX
(§7.4), and the stiff-mount (blocked transfer stiffness) method of §4.5
beside eq. 4.57."""

import numpy as np
import pytest

from fbsfast import FRF, Bushing
from fbsfast.models.connectors import blocked_mount_stiffness, mount_stiffness
from fbsfast.identities import acoustic_reciprocal, vibroacoustic_blocked
from fbsfast.vpt import Channels, ForceCells, VirtualPoint

FREQ = np.linspace(5.0, 300.0, 120)


def vibroacoustic_model(n=5, seed=0):
    """A structure (n masses on springs) and a cavity of stiffness κ coupled
    through panel areas a: coordinates [x; V], V the source's volume
    displacement; p = κ(aᵀx + V) is the force conjugate to V. Two acoustic
    points (two sources, two cavities coupled by a duct) so that eq. 4.38 has
    something to swap."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(0.5, 2.0, n)
    K = np.zeros((n, n))
    k = rng.uniform(1e4, 5e4, n + 1)
    for i in range(n):
        K[i, i] += k[i] + k[i + 1]
        if i + 1 < n:
            K[i, i + 1] = K[i + 1, i] = -k[i + 1]
    kap = np.array([2e5, 3e5])  # two cavities
    a = rng.uniform(0.01, 0.05, (2, n))  # panel areas into each cavity
    kd = 5e4  # duct between the cavities (on the volume coordinates)
    N = n + 2
    Kt = np.zeros((N, N))
    Kt[:n, :n] = K
    for c in range(2):
        v = np.zeros(N)
        v[:n] = a[c]
        v[n + c] = 1.0
        Kt += kap[c] * np.outer(v, v)
    Kt[n:, n:] += kd * np.array([[1, -1], [-1, 1]])
    Mt = np.diag(np.concatenate([m, [1e-4, 2e-4]]))  # small source (acoustic) masses
    Ct = 1e-4 * Kt + 0.1 * Mt
    return Mt, Ct, Kt, n, kap, a


def Z(Mt, Ct, Kt, w):
    return Kt[None] - w[:, None, None] ** 2 * Mt[None] + 1j * w[:, None, None] * Ct[None]


def condensed(Zw, keep):
    """The impedance condensed on ``keep`` (the others free of load)."""
    H = np.linalg.inv(Zw)
    return np.linalg.inv(H[:, keep][:, :, keep])


def test_blocked_vibroacoustic_reciprocity_on_a_coupled_model():
    Mt, Ct, Kt, n, kap, a = vibroacoustic_model()
    w = 2 * np.pi * FREQ
    Zw = Z(Mt, Ct, Kt, w)
    i, j = [1, 3], [n, n + 1]  # blocked structural DoFs, volume sources
    # measurement 1: structure held at i (x_i = 0), sources drive V_j; reaction forces at i
    S = condensed(Zw, i + j)
    F_applied_per_V = S[:, :2, 2:]  # F_i = S_iV V (x_i = 0)
    R_per_Q = -F_applied_per_V / (1j * w)[:, None, None]  # the force cells read the reaction; Q = iωV
    meas = FRF(FREQ, R_per_Q, ["s1:+Z", "s3:+Z"], ["mic1:S", "mic2:S"])
    # measurement 2 (what the identity predicts): sources held (Q = 0), x_i imposed; p_j per v_i
    # p_j is the force conjugate to V_j: S_Vi x_i with V = 0
    p_per_x = S[:, 2:, :2]
    got = vibroacoustic_blocked(meas, motion="displacement")
    assert got.outputs == ("mic1:S", "mic2:S") and got.inputs == ("s1:+Z", "s3:+Z")
    np.testing.assert_allclose(got.data, p_per_x, rtol=1e-9)
    # the same through velocity and acceleration, and from a volume-acceleration source
    np.testing.assert_allclose(vibroacoustic_blocked(meas, motion="velocity").data,
                               p_per_x / (1j * w)[:, None, None], rtol=1e-9)
    meas_acc = FRF(FREQ, R_per_Q / (1j * w)[:, None, None], meas.outputs, meas.inputs)
    np.testing.assert_allclose(vibroacoustic_blocked(meas_acc, source="volume_acceleration",
                                                     motion="acceleration").data,
                               p_per_x / (1j * w)[:, None, None] ** 2, rtol=1e-9)
    applied = FRF(FREQ, F_applied_per_V / (1j * w)[:, None, None], meas.outputs, meas.inputs)
    np.testing.assert_allclose(vibroacoustic_blocked(applied, force="applied").data, p_per_x, rtol=1e-9)
    # the sign matters: the reaction read as applied gives the opposite
    assert np.allclose(vibroacoustic_blocked(applied, force="reaction").data, -p_per_x)
    with pytest.raises(ValueError, match="scalar labels"):
        vibroacoustic_blocked(FRF(FREQ, R_per_Q, ["s1:+Z", "s3:+Z"], ["m1:+X", "m2:+X"]))


def test_acoustic_reciprocity_and_the_free_form_on_the_same_model():
    Mt, Ct, Kt, n, kap, a = vibroacoustic_model(seed=3)
    w = 2 * np.pi * FREQ
    H = np.linalg.inv(Z(Mt, Ct, Kt, w))  # [x; V] per [F; p_ext]
    # eq. 4.38: p_i / Q_j = p_j / Q_i; here p per volume velocity of an (impedance) source:
    # with the volume coordinates driven by p_ext, the pressure-to-volume-velocity transfer is symmetric
    S = condensed(np.linalg.inv(H), [n, n + 1])  # p per V at the acoustic points (structure free)
    P_per_Q = FRF(FREQ, S / (1j * w)[:, None, None], ["mic1:S", "mic2:S"], ["src1:S", "src2:S"])
    rec = acoustic_reciprocal(P_per_Q)
    assert rec.outputs == ("src1:S", "src2:S")
    np.testing.assert_allclose(rec.data[:, 0, 1], P_per_Q.data[:, 1, 0], rtol=1e-12)
    np.testing.assert_allclose(P_per_Q.data[:, 0, 1], P_per_Q.data[:, 1, 0], rtol=1e-8)  # the model is reciprocal
    with pytest.raises(ValueError, match="scalar labels"):
        acoustic_reciprocal(FRF(FREQ, S, ["a:+X", "b:S"], ["c:S", "d:S"]))


def test_triangular_force_cells_give_fz_and_rx_at_the_patch():
    # three vertical cells in a triangle under the patch centre (0, 0, 0), one longitudinal
    pos = np.array([[0.10, 0.00, 0.0], [-0.05, 0.08, 0.0], [-0.05, -0.08, 0.0], [0.0, 0.0, 0.0]])
    dirs = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], [1.0, 0, 0]])
    cells = Channels(("c1:+Z", "c2:+Z", "c3:+Z", "c4:+X"), pos, dirs, ("p",) * 4)
    fc = ForceCells(cells, VirtualPoint("patch", [0.0, 0.0, 0.0], dofs=("Z", "RX", "RY")))
    rng = np.random.default_rng(0)
    f = rng.standard_normal((FREQ.size, 4, 2)) + 1j * rng.standard_normal((FREQ.size, 4, 2))
    frf = FRF(FREQ, f, list(cells.labels), ["h1:+Z", "h2:+Z"])
    res = fc.transform(frf)
    assert res.outputs == ("patch:+Z", "patch:+RX", "patch:+RY")
    np.testing.assert_allclose(res.data[:, 0], f[:, 0] + f[:, 1] + f[:, 2])  # ΣFz
    np.testing.assert_allclose(res.data[:, 1], 0.08 * f[:, 1] - 0.08 * f[:, 2], atol=1e-15)  # Σ y Fz
    np.testing.assert_allclose(res.data[:, 2], -(0.10 * f[:, 0] - 0.05 * f[:, 1] - 0.05 * f[:, 2]),
                               atol=1e-15)  # −Σ x Fz
    # a reversed cell label flips its force
    cells2 = Channels(("c1:-Z", "c2:+Z", "c3:+Z", "c4:+X"), pos, dirs, ("p",) * 4)
    r2 = ForceCells(cells2, VirtualPoint("patch", [0, 0, 0], dofs=("Z",))).transform(frf)
    np.testing.assert_allclose(r2.data[:, 0], -f[:, 0] + f[:, 1] + f[:, 2])
    # on the input side (reciprocity, eq. 4.37)
    fin = FRF(FREQ, f.transpose(0, 2, 1), ["h1:+Z", "h2:+Z"], list(cells.labels))
    np.testing.assert_allclose(fc.transform(fin, side="inputs").data, res.data.transpose(0, 2, 1))
    with pytest.raises(ValueError, match="no cell contributes to patch:\\+Y"):
        ForceCells(cells, VirtualPoint("patch", [0, 0, 0], dofs=("Y",))).matrix()


def test_stiff_mount_method_recovers_the_transfer_stiffness():
    """ISO 10846-style: a mount k1 – internal mass – k2 between a driven
    source mass and a blocked target. The blocked-force method gives the
    transfer stiffness k1 k2 / (k1 + k2 − ω² m_i) exactly; eq. 4.57 (force
    over relative displacement with the target free) gives something else."""
    k1, k2, mi, ms, eta = 4e6, 6e6, 0.8, 5.0, 0.1
    w = 2 * np.pi * FREQ
    k1c, k2c = k1 * (1 + 1j * eta), k2 * (1 + 1j * eta)
    # blocked target: DoFs [x_s, x_i], force F at the source
    Zb = np.zeros((FREQ.size, 2, 2), complex)
    Zb[:, 0, 0] = k1c - w**2 * ms
    Zb[:, 0, 1] = Zb[:, 1, 0] = -k1c
    Zb[:, 1, 1] = k1c + k2c - w**2 * mi
    x = np.linalg.solve(Zb, np.broadcast_to(np.array([1.0, 0.0]), (FREQ.size, 2))[..., None])[..., 0]
    F_blocked = k2c * x[:, 1]  # the force on the blocked target
    K = blocked_mount_stiffness(F_blocked, x[:, 0])
    np.testing.assert_allclose(K, k1c * k2c / (k1c + k2c - w**2 * mi), rtol=1e-10)
    # eq. 4.57 with the same lines (target blocked, x_t = 0) is the driving-point stiffness instead
    drive = mount_stiffness(np.ones(FREQ.size, complex), x[:, 0], np.zeros(FREQ.size))
    assert not np.allclose(drive, K, rtol=1e-2)
    # a coupled 3 × 3 mount from 4 excitations (over-determined, pseudo-inverse in Rust)
    rng = np.random.default_rng(1)
    K3 = (rng.standard_normal((3, 3)) + 3 * np.eye(3)) * 1e6 * (1 + 0.05j)
    K3 = 0.5 * (K3 + K3.T)
    Xs = rng.standard_normal((FREQ.size, 3, 4)) + 1j * rng.standard_normal((FREQ.size, 3, 4))
    Fb = K3[None] @ Xs
    np.testing.assert_allclose(blocked_mount_stiffness(Fb, Xs), np.broadcast_to(K3, (FREQ.size, 3, 3)), rtol=1e-9)
    Bushing(blocked_mount_stiffness(Fb, Xs), freq=FREQ)  # usable as a connector
    with pytest.raises(ValueError, match="x_source is zero at line 0"):
        blocked_mount_stiffness(np.ones(3), np.zeros(3))
    with pytest.raises(ValueError, match="e >= d"):
        blocked_mount_stiffness(Fb[:, :, :2], Xs[:, :, :2])
