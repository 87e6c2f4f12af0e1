"""FRF synthesis from modal and MCK models, damping, truncated-mode
compensation and reciprocity helpers, against direct solves."""

import numpy as np
import pytest

import fbsfast
from fbsfast import FRF, Assembly, MCKModel, ModalModel, Rayleigh, Structural, residual
from fbsfast.models import beam, lattice
from fbsfast.identities import (
    blocked_force_transmissibility,
    displacement_transmissibility,
    fixed_force_from_free_transmissibility,
    vibroacoustic_blocked,
    vibroacoustic_from_volume_source,
)

FREQ = np.linspace(1.0, 120.0, 240)


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))))


@pytest.fixture(scope="module")
def lat():
    M, C, K = lattice(3, 4, seed=3)
    return M, C, K


def test_modal_synthesis_with_all_modes_equals_the_direct_solve(lat):
    M, _, K = lat
    a, b = 0.8, 2e-5
    mck = MCKModel(M, K, C=a * M + b * K)
    direct = mck.frf(FREQ)
    for damping in (Rayleigh(a, b), None):  # None: ratios from C (exact for proportional C)
        mm = mck.modal(damping=damping)
        assert mm.n_modes == 12
        assert rel(mm.frf(FREQ).data, direct.data) < 1e-9
    # structural damping K(1 + iη)
    s = MCKModel(M, K, eta=0.04)
    assert rel(s.modal(damping=Structural(0.04)).frf(FREQ).data, s.frf(FREQ).data) < 1e-9
    assert rel(s.modal().frf(FREQ).data, s.frf(FREQ).data) < 1e-9  # η taken from the model
    # quantities
    w = 2 * np.pi * FREQ
    mob = mck.modal(damping=Rayleigh(a, b)).frf(FREQ, quantity="accelerance")
    assert rel(mob.data, -(w**2)[:, None, None] * direct.data) < 1e-9


def test_complex_modes_equal_the_direct_solve_with_non_proportional_damping(lat):
    M, C, K = lat  # C: dampers between neighbours, not proportional to M or K
    rng = np.random.default_rng(1)
    C = C + np.diag(rng.uniform(0, 3, M.shape[0]))
    mck = MCKModel(M, K, C=C)
    cm = mck.complex_modes()
    assert cm.n_poles == 24
    assert rel(cm.frf(FREQ).data, mck.frf(FREQ).data) < 1e-9
    # the poles come in conjugate pairs for a real model
    lam = cm.eigenvalues
    gap = np.abs(lam.conj()[:, None] - lam[None, :]).min(axis=1)
    assert gap.max() < 1e-8 * np.abs(lam).max()
    # a proportional approximation is measurably wrong here
    approx = mck.modal().frf(FREQ)
    assert rel(approx.data, mck.frf(FREQ).data) > 1e-3


def test_sparse_fe_direct_solve_and_modal_synthesis_on_a_beam():
    b = beam(30, eta=0.01)
    f = np.linspace(5.0, 800.0, 200)
    o, i = ["b0:+Z", "b15:+Z", "b30:+RY"], ["b0:+Z", "b7:+RY"]
    direct = b.frf(f, o, i)
    mm = b.modal(b.n)  # all modes (dense eigh)
    # both sides are exact to rounding times the stiffness' spread over the band:
    # eps (f_max / f_line)^2, the direct solve's condition at the lowest line
    # (near the rigid-body modes) and the low modes' error from eigh alike
    tol = 10 * np.finfo(float).eps * (mm.freq_hz.max() / f.min()) ** 2
    assert tol < 1e-5
    assert rel(mm.frf(f, o, i).data, direct.data) < tol
    sp = b.modal(12)  # a few modes by shift-invert Lanczos, rigid-body modes included
    assert np.sum(sp.freq_hz == 0) == 2
    assert np.allclose(sp.freq_hz, mm.freq_hz[:12], rtol=1e-8, atol=1e-6)


def test_rust_synthesis_kernel_agrees_with_numpy_einsum():
    rng = np.random.default_rng(2)
    nf, p, q, r = 50, 7, 4, 9
    L, R = rng.standard_normal((p, r)), rng.standard_normal((q, r))
    d = rng.standard_normal((nf, r)) + 1j * rng.standard_normal((nf, r))
    ref = np.einsum("or,kr,ir->koi", L, d, R)
    assert rel(fbsfast._core.modal_sum(L, np.ascontiguousarray(R.T), d, 2), ref) < 1e-13
    Lc = L + 1j * rng.standard_normal((p, r))
    Rc = R + 1j * rng.standard_normal((q, r))
    ref = np.einsum("or,kr,ir->koi", Lc, d, Rc)
    assert rel(fbsfast._core.modal_sum(Lc, np.ascontiguousarray(Rc.T), d, 2), ref) < 1e-13


def test_compensation_errors_drop_in_order():
    """Beam FE model, 10 kept modes (to 992 Hz) for a 1–800 Hz band: the error
    against the direct solve drops from none to static to dynamic to
    polynomial; metric: mean over lines of the relative Frobenius error."""
    b = beam(20, eta=0.01)
    f = np.linspace(1.0, 800.0, 400)
    o, i = ["b0:+Z", "b10:+Z", "b5:+RY", "b13:+Z"], ["b0:+Z", "b20:+RY", "b7:+Z"]
    exact = b.frf(f, o, i).data
    mm = b.modal(10)
    Hk = mm.frf(f, o, i)

    def err(H):
        return float(np.mean(np.linalg.norm(H.data - exact, axis=(1, 2)) / np.linalg.norm(exact, axis=(1, 2))))

    e_none = err(Hk)
    e_static = err(residual.static(Hk, b).frf)
    e_dyn = err(residual.dynamic(Hk, b, first_flexible_hz=mm.freq_hz[2]).frf)
    e_poly = err(residual.polynomial(Hk, b, 3).frf)
    assert e_none > 2 * e_static > 4 * e_dyn > 8 * e_poly, (e_none, e_static, e_dyn, e_poly)
    # a least-squares polynomial over more lines, and measured data as the reference
    measured = b.frf(f[::40], o, i)
    lsq = residual.polynomial(Hk, measured, 2, lines_hz=measured.freq)
    assert err(lsq.frf) < e_static
    # residual attachment modes at the DoFs of interest compensate too
    ra = b.modal(10, residual_dofs=sorted(set(o + i)))
    assert ra.n_modes == 10 + len(set(o + i))
    assert err(ra.frf(f, o, i)) < e_static


def test_coupling_truncated_components_is_better_with_compensation():
    """Two beams joined end to end (deflection and rotation, rigid) make one
    longer beam: its direct solve is the exact assembly."""
    f = np.linspace(2.0, 600.0, 300)
    A, B, AB = beam(12, length=0.6, prefix="a"), beam(8, length=0.4, prefix="c"), beam(20, length=1.0, prefix="x")
    exact = AB.frf(f, ["x0:+Z", "x20:+Z"], ["x0:+Z", "x16:+Z"]).data
    la, lb = ["a0:+Z", "a12:+Z", "a12:+RY"], ["c0:+Z", "c0:+RY", "c4:+Z", "c8:+Z"]

    def coupled(fa: FRF, fb: FRF):
        asm = Assembly().add("A", fa).add("B", fb)
        asm.connect("A", ["a12:+Z", "a12:+RY"], "B", ["c0:+Z", "c0:+RY"])
        return asm.couple(["A/a0:+Z", "B/c8:+Z"], ["A/a0:+Z", "B/c4:+Z"]).data

    ma, mb = A.modal(6), B.modal(6)
    raw = coupled(ma.frf(f, la, la), mb.frf(f, lb, lb))
    comp = coupled(residual.dynamic(ma.frf(f, la, la), A, first_flexible_hz=ma.freq_hz[2]).frf,
                   residual.dynamic(mb.frf(f, lb, lb), B, first_flexible_hz=mb.freq_hz[2]).frf)
    full = coupled(A.frf(f, la, la), B.frf(f, lb, lb))
    assert rel(full, exact) < 1e-8  # the coupling itself is exact

    def e(x):
        return float(np.median(np.abs(x - exact) / np.abs(exact)))

    assert e(comp) < 0.2 * e(raw), (e(raw), e(comp))


def test_reciprocity_helpers(lat):
    M, C, K = lat
    mck = MCKModel(M, K, C=C)
    H = mck.frf(FREQ)
    i, j = ["1:+X", "5:+X", "9:+X"], ["4:+X", "8:+X"]
    Tx = displacement_transmissibility(H, i, j)
    TF = blocked_force_transmissibility(H, j, i)
    assert rel(fixed_force_from_free_transmissibility(Tx).data, TF.data) < 1e-10
    # against the fixed structure: reactions R_j = Z_jr Z_rr⁻¹ F_r (r: the free DoFs)
    w = 2 * np.pi * FREQ
    Z = K[None] - w[:, None, None] ** 2 * M[None] + 1j * w[:, None, None] * C[None]
    jj = [3, 7]
    rr = [k for k in range(M.shape[0]) if k not in jj]
    react = Z[:, jj][:, :, rr] @ np.linalg.inv(Z[:, rr][:, :, rr])
    ii = [rr.index(k) for k in (0, 4, 8)]
    assert rel(TF.data, react[:, :, ii]) < 1e-9


def test_transmissibilities_are_ratios_that_to_refuses(lat):
    """Issue 31 E6: force/force and pressure/motion ratios were tagged "receptance", so ``.to("mobility")``
    multiplied their outputs by iω without a word. They are "ratio" FRFs now, which ``.to()`` refuses."""
    M, C, K = lat
    H = MCKModel(M, K, C=C).frf(FREQ)
    i, j = ["1:+X", "5:+X", "9:+X"], ["4:+X", "8:+X"]
    Tx = displacement_transmissibility(H.to("mobility"), i, j)
    assert rel(Tx.data, displacement_transmissibility(H, i, j).data) < 1e-10   # v/v = x/x
    blocked = FRF(FREQ, np.ones((FREQ.size, 2, 1)), ["s1:+Z", "s2:+Z"], ["mic:S"])
    ratios = [Tx, blocked_force_transmissibility(H, j, i), fixed_force_from_free_transmissibility(Tx),
              vibroacoustic_blocked(blocked)]
    for T in ratios:
        assert T.quantity == "ratio"
        for q in ("receptance", "mobility", "accelerance"):
            with pytest.raises(ValueError, match="cannot convert a ratio"):
                T.to(q)
    assert FRF(FREQ, Tx.data, Tx.outputs, Tx.inputs, "ratio").quantity == "ratio"
    with pytest.raises(ValueError, match=r"quantity must be one of \['accelerance', 'mobility', 'receptance', "
                                         r"'ratio'\], got 'transmissibility'"):
        FRF(FREQ, Tx.data, Tx.outputs, Tx.inputs, "transmissibility")
    with pytest.raises(ValueError, match=r"quantity must be one of"):
        H.to("ratio")


def test_vibroacoustic_reciprocity_gives_pressure_per_force():
    """p = cᵀ x (a quasi-static acoustic output, c = −κ a): a volume displacement V at the microphone
    raises the pressure by κV, which pushes on the structure with f = κ a V = −c V, so x/V = −H c and, by
    reciprocity, p/F = cᵀ H = −(v/Q)ᵀ with Q = iω V. (This model used to load the structure with +cV,
    unphysical, which hid the helper's sign error.)"""
    M, C, K = lattice(2, 3, seed=5)
    mck = MCKModel(M, K, C=C)
    H = mck.frf(FREQ).data
    c = np.linspace(0.5, 2.0, 6)
    w = 2 * np.pi * FREQ
    x_per_Q = -(H @ c)[:, :, None] / (1j * w)[:, None, None]
    meas = FRF(FREQ, x_per_Q, [f"{k + 1}:+X" for k in range(6)], ["mic:reri:S"])
    pF = vibroacoustic_from_volume_source(meas)
    assert pF.outputs == ("mic:reri:S",) and pF.inputs == meas.outputs
    assert rel(pF.data, (c @ H)[:, None, :]) < 1e-12
    acc = vibroacoustic_from_volume_source(meas.to("accelerance"), source="volume_velocity")
    assert rel(acc.data, pF.data) < 1e-12
    with pytest.raises(ValueError, match="scalar labels"):
        vibroacoustic_from_volume_source(FRF(FREQ, x_per_Q, meas.outputs, ["mic:+X"]))


@pytest.mark.parametrize("orientation", ["out_of_fluid", "into_fluid", "mixed"])
def test_vibroacoustic_reciprocity_on_an_assembled_panel_cavity_model(orientation):
    """Issue 31 E4: a panel (a lattice) closing a cavity, strongly coupled and solved exactly as one
    system per line — ``Z x − a p = F`` (the pressure pushes the panel along ``a``) and
    ``p = κ (V − aᵀx)`` (``V`` the source's volume, ``Q = iω V``). The pressure per force with the source
    off and the panel's velocity per volume velocity with the forces off give p/F = −v/Q whichever way
    the DoFs point (``a`` into or out of the fluid, or some of each): the helper's old default
    (``normal="into_fluid"``) returned +v/Q, a relative error of 2.00."""
    M, C, K = lattice(2, 3, seed=5)
    n = M.shape[0]
    kappa = 1.2 * 343.0**2 / 0.05                                  # ρc²/V of a 50-litre cavity [Pa/m³]
    area = np.linspace(0.01, 0.03, n)                               # the DoFs' areas [m²]
    sign = {"out_of_fluid": np.ones(n), "into_fluid": -np.ones(n), "mixed": (-1.0) ** np.arange(n)}[orientation]
    a = sign * area                                                 # a DoF pointing into the fluid: −area
    w = 2 * np.pi * FREQ
    pF = np.empty((FREQ.size, 1, n), complex)
    x_per_Q = np.empty((FREQ.size, n, 1), complex)
    for k, wk in enumerate(w):
        Z = K - wk**2 * M + 1j * wk * C
        A = np.block([[Z, -a[:, None]], [kappa * a[None, :], np.ones((1, 1))]])
        rhs = np.zeros((n + 1, n + 1), complex)
        rhs[:n, :n] = np.eye(n)                                     # unit forces, no source
        rhs[n, n] = kappa / (1j * wk)                               # a unit volume velocity, no force
        sol = np.linalg.solve(A, rhs)
        pF[k, 0] = sol[n, :n]
        x_per_Q[k, :, 0] = sol[:n, n]
    assert np.abs(pF).min() > 0                                     # the model couples: nothing vanishes
    labels = [f"{k + 1}:+X" for k in range(n)]
    got = vibroacoustic_from_volume_source(FRF(FREQ, x_per_Q, labels, ["mic:S"]))
    assert got.outputs == ("mic:S",) and got.inputs == tuple(labels)
    assert rel(got.data, pF) < 1e-12


def test_the_retired_normal_option_says_why():
    x = FRF(FREQ, np.ones((FREQ.size, 2, 1)), ["1:+X", "2:+X"], ["mic:S"])
    with pytest.raises(ValueError, match=r"retired.*either orientation.*wrong sign"):
        vibroacoustic_from_volume_source(x, normal="into_fluid")
    with pytest.warns(DeprecationWarning, match=r"retired.*either orientation"):
        old = vibroacoustic_from_volume_source(x, normal="out_of_fluid")
    assert np.array_equal(old.data, vibroacoustic_from_volume_source(x).data)
    with pytest.raises(ValueError, match="normal='inward'"):
        vibroacoustic_from_volume_source(x, normal="inward")


def test_bad_models_are_refused_clearly(lat):
    M, C, K = lat
    phi = np.eye(3)
    with pytest.raises(ValueError, match="mode 1 is -5.0"):
        ModalModel([1.0, -5.0, 3.0], phi)
    with pytest.raises(ValueError, match=r"mode 2 is nan"):
        ModalModel([1.0, 2.0, np.nan], phi)
    with pytest.raises(ValueError, match="zeta must be finite and >= 0"):
        ModalModel([1.0, 2.0, 3.0], phi, damping=-0.1).frf(FREQ)
    with pytest.raises(ValueError, match="3 modes but freq_hz has 2"):
        ModalModel([1.0, 2.0], phi)
    with pytest.raises(ValueError, match="4 labels for 3 DoFs"):
        ModalModel([1.0, 2.0, 3.0], phi, dofs=["a:+X", "b:+X", "c:+X", "d:+X"])
    with pytest.raises(ValueError, match="undamped"):
        ModalModel([10.0], np.ones((1, 1)), damping=0.0).frf([5.0, 10.0])
    with pytest.raises(ValueError, match=r"shape \(3, 3\), expected \(12, 12\)"):
        MCKModel(M, K[:3, :3])
    free = beam(4)
    with pytest.raises(ValueError, match=r"singular at line 0 \(0 Hz\)"):
        free.frf([0.0, 10.0])
    with pytest.raises(ValueError, match="eta"):
        MCKModel(M, K, eta=-0.1)
    with pytest.raises(ValueError, match="unknown output"):
        MCKModel(M, K).frf(FREQ, outputs=["nope:+X"])
