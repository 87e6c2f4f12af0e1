"""Craig–Bampton reduction feeding FBS (Ch. 2.5): against the full model,
convergence with the number of fixed-interface modes, two reduced
components coupled in an Assembly against the assembled model, and against
SDynPy's own ``System.reduce_craig_bampton`` on the same matrices."""

import numpy as np
import peers
import pytest
import scipy.linalg as sla

from fbsfast import Assembly, MCKModel
from fbsfast.models.cms import craig_bampton
from fbsfast.models import lattice

FREQ = np.linspace(2.0, 200.0, 150)


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))))


def band_err(a, b):
    """The error over the whole band, ‖H − H_ref‖ / ‖H_ref‖ (all lines together:
    single lines near an anti-resonance of the reference would dominate a per-line maximum)."""
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_reduced_interface_frfs_converge_and_are_exact_statically():
    M, C, K = lattice(4, 5, seed=2)
    mck = MCKModel(M, K, C=C)
    boundary = ["1:+X", "2:+X", "20:+X"]
    direct = mck.frf(FREQ, boundary, boundary)
    errors = []
    for m in (0, 4, 8, 12, 17):
        cb = craig_bampton(mck, boundary, n_modes=m)
        assert cb.M.shape == (3 + m, 3 + m)
        errors.append(band_err(cb.frf(FREQ).data, direct.data))
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[2] < 0.1 and errors[-1] < 1e-10, errors  # all 17 interior modes: exact
    # static completeness: at a near-zero line the Guyan (m = 0) model is exact already
    f0 = [1e-3]
    g = craig_bampton(MCKModel(M, K), boundary, n_modes=0)
    assert rel(g.frf(f0).data, MCKModel(M, K).frf(f0, boundary, boundary).data) < 1e-9
    # interior DoFs are recovered through T
    cb = craig_bampton(mck, boundary, n_modes=17)
    assert rel(cb.frf(FREQ, ["7:+X"], ["1:+X"]).data, mck.frf(FREQ, ["7:+X"], ["1:+X"]).data) < 1e-9
    # f_max selects the fixed-interface modes
    cbf = craig_bampton(mck, boundary, f_max=float(cb.freq_hz[5]) + 1e-9)
    assert cbf.n_modes == 6


def test_two_reduced_components_couple_to_the_assembled_model_in_band():
    """Two lattices joined at three DoFs: coupled in an Assembly from their
    Craig–Bampton FRFs, against the directly assembled model, in-band."""
    Ma, Ca, Ka = lattice(4, 5, seed=1)
    Mb, Cb, Kb = lattice(4, 4, seed=2)
    A = MCKModel(Ma, Ka, C=Ca)
    B = MCKModel(Mb, Kb, C=Cb)
    ia, ib = ["18:+X", "19:+X", "20:+X"], ["1:+X", "2:+X", "3:+X"]
    # reference: B's interface DoFs merged into A's
    na, nb = 20, 16
    L = np.zeros((na + nb, na + nb - 3))
    L[:na, :na] = np.eye(na)
    for j in range(3):
        L[na + j, 17 + j] = 1.0
    L[na + 3:, na:] = np.eye(nb - 3)
    ref = MCKModel(*(L.T @ sla.block_diag(X, Y) @ L for X, Y in ((Ma, Mb), (Ka, Kb))),
                   C=L.T @ sla.block_diag(Ca, Cb) @ L)
    band = np.linspace(2.0, 60.0, 120)  # in-band: well below the reduced models' fixed-interface cut-off
    Href = ref.frf(band, ["1:+X", f"{na + 2}:+X"], ["2:+X"]).data
    errors = {}
    for m in (4, 10, 17):
        cba = craig_bampton(A, ia, n_modes=m)
        cbb = craig_bampton(B, ib, n_modes=min(m, 13))
        Ya = cba.frf(band, ["1:+X", "2:+X"] + ia, ["1:+X", "2:+X"] + ia)
        Yb = cbb.frf(band, ["5:+X"] + ib, ["5:+X"] + ib)
        asm = Assembly()
        asm.add("A", Ya)
        asm.add("B", Yb)
        asm.connect("A", ia, "B", ib, name="J")
        errors[m] = band_err(asm.couple(["A/1:+X", "B/5:+X"], ["A/2:+X"]).data, Href)
    assert errors[4] > errors[10] > errors[17], errors
    assert errors[17] < 1e-9, errors  # every fixed-interface mode: the exact assembly
    assert errors[10] < 1e-2, errors


def sdynpy_system():
    import os

    peers.require("sdynpy", "scripts/test.sh installs it from PyPI")   # probed in a subprocess first
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # SDynPy imports Qt; no display here
    try:
        from sdynpy.core.sdynpy_system import System
        from sdynpy.core.sdynpy_coordinate import coordinate_array
    except Exception as exc:  # pragma: no cover - depends on the environment
        pytest.skip(f"SDynPy cannot be imported here ({type(exc).__name__}: {exc}); "
                    "scripts/test.sh installs it from PyPI")
    return System, coordinate_array


def test_against_sdynpy_reduce_craig_bampton():
    System, coordinate_array = sdynpy_system()
    M, C, K = lattice(4, 5, seed=4)
    n = M.shape[0]
    coords = coordinate_array(np.arange(1, n + 1), 1)  # node k, direction +X
    system = System(coords, M, K, C)
    boundary_idx = np.array([0, 1, 19])
    for m in (3, 9):
        red = system.reduce_craig_bampton(boundary_idx, m)
        cb = craig_bampton(MCKModel(M, K, C=C), [f"{i + 1}:+X" for i in boundary_idx], n_modes=m)
        # the same reduced eigenvalues (the bases differ by order and mode signs)
        f_sd = np.sort(np.sqrt(np.abs(sla.eigh(red.K, red.M, eigvals_only=True))))
        f_fb = np.sort(np.sqrt(np.abs(sla.eigh(cb.K, cb.M, eigvals_only=True))))
        np.testing.assert_allclose(f_fb, f_sd, rtol=1e-9)
        # the same fixed-interface frequencies
        lam_sd = np.sort(np.diag(red.K)[:m])  # SDynPy puts the fixed-base modes first, mass-normalised
        np.testing.assert_allclose(np.sqrt(lam_sd) / (2 * np.pi), cb.freq_hz, rtol=1e-9)
        # and the same boundary FRFs: SDynPy's transformation applied to physical DoFs
        T = red.transformation
        w = 2 * np.pi * FREQ
        Z = red.K[None] - w[:, None, None] ** 2 * red.M[None] + 1j * w[:, None, None] * red.C[None]
        H_sd = T[boundary_idx] @ np.linalg.solve(Z, np.broadcast_to(T[boundary_idx].T, (FREQ.size,) + T[boundary_idx].T.shape))
        assert rel(cb.frf(FREQ).data, H_sd) < 1e-9


def test_bad_input():
    M, C, K = lattice(3, 3)
    mck = MCKModel(M, K)
    with pytest.raises(ValueError, match="unknown boundary DoF '99:\\+X'"):
        craig_bampton(mck, ["99:+X"])
    with pytest.raises(ValueError, match="n_modes must be an integer between 0 and 8"):
        craig_bampton(mck, ["1:+X"], n_modes=9)
    with pytest.raises(ValueError, match="nothing to reduce"):
        craig_bampton(mck, [f"{i}:+X" for i in range(1, 10)])
    # a boundary that does not hold the interior: K_ii singular (a free lattice with a free part)
    Kf = np.zeros((3, 3))
    Kf[:2, :2] = [[1.0, -1.0], [-1.0, 1.0]]
    with pytest.raises(ValueError, match="K_ii is singular"):
        craig_bampton(MCKModel(np.eye(3), Kf), ["1:+X"])
    K2 = K.copy()
    K2[0, 1] += 1.0
    with pytest.raises(ValueError, match="K is not symmetric"):
        craig_bampton(MCKModel(M, K2), ["1:+X"])
