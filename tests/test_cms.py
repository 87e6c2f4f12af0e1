"""Fictitious-mass modal coupling (seed 001): against the directly
assembled discrete model (written out here with numpy), convergence with
the number of component modes, sensitivities against central differences,
and the road response (eqs. 22–26) against a per-line numpy evaluation."""

import numpy as np
import pytest
import scipy.linalg as sla

from fbsfast import MCKModel
from fbsfast.models.cms import Component, Link, ModalCoupling
from fbsfast.models import beam, lattice, vehicle
from fbsfast.models.road import iso8608, road_response, track_inputs

FREQ = np.linspace(2.0, 150.0, 200)


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))))


def two_lattices():
    Ma, Ca, Ka = lattice(3, 4, seed=1)
    Mb, Cb, Kb = lattice(3, 3, seed=2)
    A = MCKModel(Ma, Ka, C=Ca)
    B = MCKModel(Mb, Kb, C=Cb)
    ia = ["10:+X", "11:+X", "12:+X"]
    ib = ["1:+X", "2:+X", "3:+X"]
    return (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib)


def direct_reference(Ma, Ca, Ka, Mb, Cb, Kb, pairs, k, c, m):
    """The assembled model by hand: block diagonal plus one spring-damper
    (and a link mass, half at each end) per pair."""
    na, nb = Ma.shape[0], Mb.shape[0]
    M = sla.block_diag(Ma, Mb)
    C = sla.block_diag(Ca, Cb)
    K = sla.block_diag(Ka, Kb)
    for i, j in pairs:
        idx = [i, na + j]
        E = np.array([[1.0, -1.0], [-1.0, 1.0]])
        K[np.ix_(idx, idx)] += k * E
        C[np.ix_(idx, idx)] += c * E
        M[np.ix_(idx, idx)] += m * 0.5 * np.eye(2)
    return M, C, K, na + nb


@pytest.fixture(scope="module")
def pair():
    return two_lattices()


def coupling(pair, n_a=None, n_b=None, mf=0.5, k=3e5, c=4.0, m=0.05):
    (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib) = pair
    ca = Component("A", A, ia, fictitious_mass=mf, n_modes=n_a)
    cb = Component("B", B, ib, fictitious_mass=mf, n_modes=n_b)
    link = Link.spring("J", [f"A/{x}" for x in ia], [f"B/{x}" for x in ib], stiffness=k, damper=c, mass=m)
    return ModalCoupling([ca, cb], [link])


def test_all_modes_reproduce_the_assembled_model_exactly(pair):
    (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib) = pair
    mc = coupling(pair)
    M, C, K, n = direct_reference(Ma, Ca, Ka, Mb, Cb, Kb, [(9, 0), (10, 1), (11, 2)], 3e5, 4.0, 0.05)
    lam = sla.eigh(K, M, eigvals_only=True)
    f_direct = np.sqrt(np.maximum(lam, 0)) / (2 * np.pi)
    f_coupled = mc.modes().freq_hz
    np.testing.assert_allclose(f_coupled, f_direct, rtol=1e-9, atol=1e-9)
    # FRFs at DoFs of both components, against the direct solve of the hand-assembled model
    ref = MCKModel(M, K, C=C)
    outs, ins = ["A/1:+X", "A/11:+X", "B/5:+X"], ["A/2:+X", "B/9:+X"]
    H = mc.frf(FREQ, outs, ins).data
    Href = ref.frf(FREQ, ["1:+X", "11:+X", "17:+X"], ["2:+X", "21:+X"]).data
    assert rel(H, Href) < 1e-9
    # and the coupling's own assembled() reference is that model
    np.testing.assert_allclose(mc.assembled().frf(FREQ, outs, ins).data, Href, rtol=1e-9)
    # truncation in all the coupled modes (eq. 13) changes nothing; the damping coupling is kept
    assert rel(mc.frf(FREQ, outs, ins, n_modes=mc.n).data, Href) < 1e-9
    # accelerance
    w = 2 * np.pi * FREQ
    acc = mc.frf(FREQ, outs, ins, quantity="accelerance").data
    assert rel(acc, -(w**2)[:, None, None] * Href) < 1e-9


def test_fictitious_masses_converge_faster_than_free_interface_modes():
    """Two free beams joined end to end by stiff springs (w and θ): the
    coupled modes from a few component modes are far better with
    fictitious masses than with free-interface modes, converge to 1e-6 as
    modes are added, and so do the FRFs."""
    b0 = beam(n_elements=20, length=1.0)
    A = MCKModel(b0.M, b0.K, C=1e-5 * b0.K, dofs=b0.dofs)
    B = MCKModel(b0.M, b0.K, C=1e-5 * b0.K, dofs=b0.dofs)
    ia, ib = ["b20:+Z", "b20:+RY"], ["b0:+Z", "b0:+RY"]
    k = {"Z": 1e9, "RY": 1e7}
    links = [Link.spring(f"J{d}", f"A/b20:+{d}", f"B/b0:+{d}", stiffness=k[d]) for d in ("Z", "RY")]
    # the reference: the assembled model by hand
    n = A.n
    Kr = sla.block_diag(A.K.toarray(), B.K.toarray())
    Mr = sla.block_diag(A.M.toarray(), B.M.toarray())
    for d, (i, j) in (("Z", (A.dofs.index("b20:+Z"), B.dofs.index("b0:+Z"))),
                      ("RY", (A.dofs.index("b20:+RY"), B.dofs.index("b0:+RY")))):
        idx = [i, n + j]
        Kr[np.ix_(idx, idx)] += k[d] * np.array([[1.0, -1.0], [-1.0, 1.0]])
    lam = sla.eigh(Kr, Mr, eigvals_only=True)
    f_ref = np.sqrt(lam[lam > 1e-12 * lam.max()]) / (2 * np.pi)  # the elastic modes
    f_ref = f_ref[:6]
    m_beam = float(np.trace(A.M.toarray())) / n

    def worst(n_modes, mf):
        ca = Component("A", A, ia, fictitious_mass={"Z": mf, "RY": mf * 1e-3}, n_modes=n_modes)
        cb = Component("B", B, ib, fictitious_mass={"Z": mf, "RY": mf * 1e-3}, n_modes=n_modes)
        f = ModalCoupling([ca, cb], links).modes().freq_hz
        f = f[f > 0][:6]
        return float(np.max(np.abs(f - f_ref) / f_ref))

    mf = 20 * m_beam
    errs_free = [worst(nm, 0.0) for nm in (8, 12, 16)]
    errs_fm = [worst(nm, mf) for nm in (8, 12, 16, 24, 32)]
    assert errs_fm[0] < 0.2 * errs_free[0], (errs_fm, errs_free)  # far better with few modes
    # converging, down to the floor of the reference itself: eigh of the stiff
    # (k = 1e9) assembled model resolves the frequencies to about 1e-7, below
    # which the last errors differ by the BLAS's rounding alone
    floor = 1e-6
    assert all(b < a or b < floor for a, b in zip(errs_fm, errs_fm[1:])), errs_fm
    assert errs_fm[-1] < floor, errs_fm
    # FRFs converge as modes are added too (in-band, against the direct solve of the assembled model)
    ref = MCKModel(Mr, Kr, C=1e-5 * sla.block_diag(A.K.toarray(), B.K.toarray()))
    f = np.linspace(5.0, 300.0, 120)
    want = ref.frf(f, ["1:+X"], [f"{n + 6}:+X"]).data
    errors = []
    for nm in (8, 16, 32, A.n):
        ca = Component("A", A, ia, fictitious_mass={"Z": mf, "RY": mf * 1e-3}, n_modes=nm)
        cb = Component("B", B, ib, fictitious_mass={"Z": mf, "RY": mf * 1e-3}, n_modes=nm)
        got = ModalCoupling([ca, cb], links).frf(f, [f"A/{A.dofs[0]}"], [f"B/{B.dofs[5]}"]).data
        errors.append(rel(got, want))
    assert errors[0] > errors[1] > errors[2] > errors[3], errors
    assert errors[2] < 5e-3 and errors[3] < 1e-8, errors  # no residual flexibility: exact with every mode


def test_free_modes_recovered_from_fictitious_mass_modes(pair):
    """Eq. 27: with every mode kept the unloaded component's frequencies
    come back exactly; with fewer they are approached from above."""
    (Ma, Ca, Ka, A, ia), _ = pair
    f_free = np.sqrt(np.maximum(sla.eigh(Ka, Ma, eigvals_only=True), 0)) / (2 * np.pi)
    full = Component("A", A, ia, fictitious_mass=2.0)
    np.testing.assert_allclose(full.free_modes().freq_hz, f_free, rtol=1e-9)
    assert np.all(full.freq_hz[:-1] < f_free[:-1] + 1e-9)  # the masses lower the frequencies
    part = Component("A", A, ia, fictitious_mass=2.0, n_modes=8)
    f8 = part.free_modes().freq_hz
    assert np.all(f8 >= f_free[:8] * (1 - 1e-12))


def test_rigid_connections_equal_the_primal_assembly(pair):
    (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib) = pair
    ca = Component("A", A, ia)
    cb = Component("B", B, ib)
    mc = ModalCoupling([ca, cb], rigid=[(f"A/{a}", f"B/{b}") for a, b in zip(ia, ib)])
    # primal assembly: B's interface DoFs merged into A's
    na, nb = 12, 9
    L = np.zeros((na + nb, na + nb - 3))
    L[:na, :na] = np.eye(na)
    for j in range(3):
        L[na + j, 9 + j] = 1.0
    L[na + 3:, na:] = np.eye(nb - 3)
    M = L.T @ sla.block_diag(Ma, Mb) @ L
    K = L.T @ sla.block_diag(Ka, Kb) @ L
    C = L.T @ sla.block_diag(Ca, Cb) @ L
    ref = MCKModel(M, K, C=C)
    H = mc.frf(FREQ, ["A/1:+X", "B/9:+X"], ["A/11:+X"]).data
    Href = ref.frf(FREQ, ["1:+X", f"{na + 6}:+X"], ["11:+X"]).data
    assert rel(H, Href) < 1e-9
    assert mc.n == 12 + 9 - 3


def test_structural_links_with_inner_dofs_and_loss_factors(pair):
    """A structural link with its own DoF (a mass between two springs) and
    structural damping, against the hand-assembled model."""
    (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib) = pair
    k1, k2, mS, eta = 2e5, 1e5, 0.3, 0.08
    K = np.array([[k1, 0, -k1], [0, k2, -k2], [-k1, -k2, k1 + k2]])
    Mh = np.diag([0.0, 0.0, mS])
    link = Link("S", ("A/12:+X", "B/1:+X", "S/m:+X"), K=K, M=Mh, loss_factor=eta)
    mc = ModalCoupling([Component("A", A, ["12:+X"], 0.5), Component("B", B, ["1:+X"], 0.5)], [link])
    assert mc.inner == ["S/m:+X"]
    n = 12 + 9 + 1
    Mr = sla.block_diag(Ma, Mb, np.zeros((1, 1)))
    Kr = sla.block_diag(Ka, Kb, np.zeros((1, 1))).astype(complex)
    Cr = sla.block_diag(Ca, Cb, np.zeros((1, 1)))
    idx = [11, 12, 21]
    Kr[np.ix_(idx, idx)] += K * (1 + 1j * eta)
    Mr[np.ix_(idx, idx)] += Mh
    ref = MCKModel(Mr, Kr, C=Cr)
    H = mc.frf(FREQ, ["A/3:+X", "S/m:+X"], ["B/7:+X"]).data
    Href = ref.frf(FREQ, ["3:+X", f"{n}:+X"], ["19:+X"]).data
    assert rel(H, Href) < 1e-9


# ------------------------------------------------------------ sensitivities
def central(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


@pytest.mark.parametrize("name", ["stiffness.J", "damper.J", "mass.J", "loss_factor.J",
                                  "frequency.A.4", "frequency.B.2"])
def test_frf_sensitivities_equal_central_differences(pair, name):
    mc = coupling(pair, n_a=8, n_b=6)
    if name == "loss_factor.J":
        mc = mc.with_values({"loss_factor.J": 0.05})
    outs, ins = ["A/1:+X", "B/5:+X"], ["A/3:+X", "B/9:+X"]
    f = np.linspace(5.0, 120.0, 60)
    H, d = mc.sensitivity(f, outs, ins, [name], quantity="accelerance")
    np.testing.assert_allclose(H.data, mc.frf(f, outs, ins, quantity="accelerance").data, rtol=1e-12)
    x0 = mc.value(name)
    h = 1e-6 * x0  # small: the central difference's h² error is large on lightly damped peaks
    fd = central(lambda x: mc.with_values({name: x}).frf(f, outs, ins, quantity="accelerance").data, x0, h)
    err = np.max(np.abs(d[name] - fd)) / np.max(np.abs(fd))
    assert err < 1e-6, err
    assert np.max(np.abs(fd)) > 0  # the parameter acts


def test_modal_damping_ratio_sensitivity_of_a_component_with_modal_ratios(pair):
    (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib) = pair
    zeta = np.linspace(0.01, 0.04, 7)
    ca = Component("A", MCKModel(Ma, Ka), ia, fictitious_mass=0.5, n_modes=7, damping=zeta)
    cb = Component("B", B, ib, fictitious_mass=0.5, n_modes=6)
    link = Link.spring("J", [f"A/{x}" for x in ia], [f"B/{x}" for x in ib], stiffness=3e5, damper=4.0)
    mc = ModalCoupling([ca, cb], [link])
    f = np.linspace(5.0, 120.0, 40)
    outs, ins = ["A/1:+X"], ["B/9:+X"]
    for name in ("damping.A.3", "frequency.A.5"):  # eq. 19: ∂B_rr/∂ω_r = 2ζ_r with modal ratios
        _, d = mc.sensitivity(f, outs, ins, [name])
        x0 = mc.value(name)
        fd = central(lambda x: mc.with_values({name: x}).frf(f, outs, ins).data, x0, 1e-4 * x0)
        assert np.max(np.abs(d[name] - fd)) / np.max(np.abs(fd)) < 1e-6


def test_coupled_mode_frequency_and_damping_sensitivities(pair):
    mc = coupling(pair, n_a=8, n_b=6)
    names = ["stiffness.J", "mass.J", "damper.J", "frequency.A.4"]
    res = mc.mode_sensitivity(names, n_modes=6)
    for name in names:
        x0 = mc.value(name)
        h = 1e-5 * x0

        def at(x, key):
            m = mc.with_values({name: x}).modes()
            el = m.freq_hz > 1e-6
            return (m.freq_hz if key == "freq" else m.zeta)[el][:6]

        fd_f = central(lambda x: at(x, "freq"), x0, h)
        fd_z = central(lambda x: at(x, "zeta"), x0, h)
        scale_f = np.max(np.abs(fd_f)) or 1.0
        assert np.max(np.abs(res["dfreq"][name] - fd_f)) <= 1e-6 * scale_f + 1e-14, name
        assert np.max(np.abs(res["dzeta"][name] - fd_z)) <= 1e-6 * np.max(np.abs(fd_z)) + 1e-14, name


def test_bad_inputs_are_refused_clearly(pair):
    (Ma, Ca, Ka, A, ia), (Mb, Cb, Kb, B, ib) = pair
    with pytest.raises(ValueError, match="unknown interface DoF of 'A' '99:\\+X'"):
        Component("A", A, ["99:+X"])
    with pytest.raises(ValueError, match="must be a non-empty string without '/'"):
        Component("A/x", A, ia)
    with pytest.raises(ValueError, match="fictitious_mass has shape"):
        Component("A", A, ia, fictitious_mass=np.ones((2, 2)))
    with pytest.raises(ValueError, match="positive semi-definite"):
        Component("A", A, ia, fictitious_mass=-1.0)
    ca, cb = Component("A", A, ia), Component("B", B, ib)
    with pytest.raises(ValueError, match="is not an interface DoF of 'A'"):
        ModalCoupling([ca, cb], [Link.spring("J", "A/1:+X", "B/1:+X", stiffness=1.0)])
    with pytest.raises(ValueError, match="no component 'C'"):
        ModalCoupling([ca, cb], [Link.spring("J", "C/1:+X", "B/1:+X", stiffness=1.0)])
    with pytest.raises(ValueError, match="duplicated component names"):
        ModalCoupling([ca, ca])
    mc = ModalCoupling([ca, cb], [Link.spring("J", "A/10:+X", "B/1:+X", stiffness=1e5)])
    with pytest.raises(ValueError, match="no link 'K'"):
        mc.sensitivity(FREQ, ["A/1:+X"], ["A/1:+X"], ["stiffness.K"])
    with pytest.raises(ValueError, match="keeps 12 modes"):
        mc.sensitivity(FREQ, ["A/1:+X"], ["A/1:+X"], ["frequency.A.12"])
    with pytest.raises(ValueError, match="has no modal damping ratios"):
        mc.sensitivity(FREQ, ["A/1:+X"], ["A/1:+X"], ["damping.A.1"])
    with pytest.raises(ValueError, match="unknown output of 'A' '77:\\+X'"):
        mc.frf(FREQ, ["A/77:+X"], ["A/1:+X"])
    with pytest.raises(ValueError, match="link 'J' needs at least one of K, C, M"):
        Link("J", ("A/1:+X",))


# ------------------------------------------------------------ road response (eqs. 22–26)
@pytest.fixture(scope="module")
def car():
    v = vehicle()
    comps = [Component(name, v.components[name], v.interfaces[name],
                       fictitious_mass=({"Z": 40.0} if name == "body" else {"Z": 300.0}), f_max=150.0)
             for name in ("body", "front", "rear")]
    links = [Link.spring(n, a, b, stiffness=k, damper=c, mass=m) for n, a, b, k, c, m in v.links]
    return v, ModalCoupling(comps, links)


def test_vehicle_modal_coupling_matches_the_assembled_vehicle(car):
    v, mc = car
    ref = mc.assembled()
    f = np.linspace(0.5, 50.0, 100)
    ins = [v.tracks["left"][0], v.tracks["right"][1]]
    H = mc.frf(f, v.outputs, ins, quantity="accelerance").data
    Href = ref.frf(f, v.outputs, ins, quantity="accelerance").data
    assert rel(H, Href) < 5e-3  # component modes up to 150 Hz (3x the band), as the paper's Table 3
    # and converging: modes up to 600 Hz
    comps = [Component(name, v.components[name], v.interfaces[name],
                       fictitious_mass=({"Z": 40.0} if name == "body" else {"Z": 300.0}), f_max=600.0)
             for name in ("body", "front", "rear")]
    fine = ModalCoupling(comps, list(mc.links.values()))
    assert rel(fine.frf(f, v.outputs, ins, quantity="accelerance").data, Href) < 1e-5
    # the coupled frequencies below 50 Hz within 0.1 % of the direct ones (Table 4: < 0.34 %)
    lam = sla.eigh(ref.K.toarray(), ref.M.toarray(), eigvals_only=True)
    f_dir = np.sqrt(lam[lam > 1e-12 * lam.max()]) / (2 * np.pi)
    f_cms = mc.modes().freq_hz
    f_cms = f_cms[f_cms > 0]
    low = f_dir[(f_dir > 0.5) & (f_dir < 50.0)]
    got = np.array([f_cms[np.argmin(np.abs(f_cms - x))] for x in low])
    assert low.size >= 5 and np.max(np.abs(got / low - 1)) < 1e-3


def test_road_psd_rms_and_their_sensitivities(car):
    v, mc = car
    f = np.linspace(0.5, 50.0, 300)
    speed = 60 / 3.6
    S = track_inputs(iso8608(f, "C", speed, quantity="acceleration"), 2, coherence=0.3)
    tau = v.wheelbase / speed
    params = ["stiffness.front_l", "damper.rear_r", "mass.front_r", "frequency.body.7"]
    res = road_response(mc, f, v.outputs, v.tracks, S, delay=tau, input_mass=v.input_mass, parameters=params)
    # eq. 22–24 by hand, per line
    ins = [v.tracks["left"][0], v.tracks["right"][0], v.tracks["left"][1], v.tracks["right"][1]]
    H = mc.frf(f, v.outputs, ins, quantity="accelerance").data * v.input_mass
    psd = np.empty((f.size, len(v.outputs)))
    for k in range(f.size):
        Ht = H[k, :, :2] + np.exp(-2j * np.pi * f[k] * tau) * H[k, :, 2:]
        psd[k] = np.real(np.diag(Ht @ S[k] @ Ht.conj().T))
    np.testing.assert_allclose(res.psd, psd, rtol=1e-10)
    np.testing.assert_allclose(res.rms, np.sqrt(np.trapezoid(psd, f, axis=0)), rtol=1e-12)
    # a seat RMS of a sensible size for a class C road at 60 km/h: 0.05–5 m/s^2
    assert 0.05 < res.rms[0] < 5.0
    # eq. 25–26 against central differences of the whole chain
    for name in params:
        x0 = mc.value(name)
        h = 1e-6 * x0

        def rms(x):
            return road_response(mc.with_values({name: x}), f, v.outputs, v.tracks, S, delay=tau,
                                 input_mass=v.input_mass).rms

        fd = central(rms, x0, h)
        assert np.max(np.abs(res.drms[name] - fd)) <= 1e-6 * np.max(np.abs(fd)), name
    ranking = res.ranking("body/seat:+Z")
    assert [r[0] for r in ranking][0] in params and len(ranking) == len(params)
    assert ranking[0][1] >= ranking[-1][1]


# ------------------------------------------------------------ issue 31 C5: a mass matrix not positive definite
def _chain(masses):
    n = len(masses)
    K = 1e4 * (2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1))
    return MCKModel(np.diag(np.asarray(masses, float)), K, dofs=[f"n{i}:+X" for i in range(n)]), K


@pytest.mark.parametrize("M, msg", [
    (np.diag([1.0, 0.0, 1.0, 1.0]), r"DoF 'n1:\+X' has M\[1, 1\] = 0 \(1 DoF\(s\) without a positive mass"),
    (np.diag([1.0, 1.0, -2.0, 0.0]), r"DoF 'n2:\+X' has M\[2, 2\] = -2 \(2 DoF\(s\)"),
    (np.array([[1.0, 2.0, 0, 0], [2.0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]),
     r"its leading 2 × 2 block \(the DoFs up to 'n1:\+X'\) has an eigenvalue <= 0"),
])
def test_a_mass_matrix_not_positive_definite_is_named(M, msg):
    """Issue 31 C5: a Component on a model with a massless DoF leaked
    scipy's LinAlgError ("the leading minor of order 2 of B is not positive
    definite"); now a ValueError naming M, what is wrong and the DoF."""
    _, K = _chain([1.0] * 4)
    model = MCKModel(M, K, dofs=[f"n{i}:+X" for i in range(4)])
    with pytest.raises(ValueError, match="component 'A': the mass matrix M is not positive definite: " + msg):
        Component("A", model, ["n0:+X"])
    with pytest.raises(ValueError, match=r"the mass matrix M \+ M_F \(the fictitious masses on\) is not positive"):
        Component("A", model, ["n0:+X"], fictitious_mass=1.0)


def test_craig_bampton_names_a_massless_interior_dof():
    from fbsfast.models.cms import craig_bampton

    model, _ = _chain([1.0, 1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"M on the interior DoFs \(M_ii, of the fixed-interface modes\) is not "
                                         r"positive definite: DoF 'n2:\+X' has M\[2, 2\] = 0"):
        craig_bampton(model, ["n0:+X"], n_modes=2)
    assert craig_bampton(model, ["n0:+X", "n2:+X"], n_modes=2).n_modes == 2     # massless on the boundary: fine
    assert craig_bampton(model, ["n0:+X"]).n_modes == 0                          # Guyan needs no M_ii


def test_a_dof_massless_but_for_its_fictitious_mass_needs_a_link_mass():
    """A massless interface DoF has modes with a fictitious mass on it, but
    eq. 8 removes that mass again: the coupled mass is singular unless a
    link brings one. Named, instead of LinAlgError; with a link mass, the
    coupled modes are the assembled model's."""
    A, Ka = _chain([1.0, 1.0, 1.0, 0.0])
    B, Kb = _chain([1.0] * 4)
    ca, cb = Component("A", A, ["n3:+X"], fictitious_mass=1.0), Component("B", B, ["n0:+X"], fictitious_mass=1.0)
    bare = ModalCoupling([ca, cb], [Link.spring("J", ["A/n3:+X"], ["B/n0:+X"], stiffness=1e4)])
    with pytest.raises(ValueError, match=r"the coupled mass matrix M \(eq. 8.*is not positive definite: DoFs without "
                                         r"a mass of their own: \['A/n3:\+X'\]"):
        bare.modes()
    with pytest.raises(ValueError, match="component 'A': I − φ_IᵀM_Fφ_I .* is not positive definite"):
        ca.free_modes()
    massed = ModalCoupling([ca, cb], [Link.spring("J", ["A/n3:+X"], ["B/n0:+X"], stiffness=1e4, mass=0.5)])
    M, _, K, _ = direct_reference(A.M, np.zeros((4, 4)), Ka, B.M, np.zeros((4, 4)), Kb, [(3, 0)], 1e4, 0.0, 0.5)
    f_direct = np.sqrt(np.maximum(sla.eigh(K, M, eigvals_only=True), 0)) / (2 * np.pi)
    np.testing.assert_allclose(massed.modes().freq_hz, f_direct, rtol=1e-9, atol=1e-9)
