"""The 3-D Euler–Bernoulli frame builder :func:`fbsfast.models.frame`
against closed-form beam theory and plain numpy / scipy references."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from fbsfast.models import frame

E, NU, RHO = 2.1e11, 0.3, 7850.0
G = E / (2 * (1 + NU))
A, IY, IZ, J = 3.0e-4, 2.5e-9, 2.25e-8, 8.0e-9  # a 30 × 10 mm-ish section, Iy ≠ Iz


def dense(model):
    return model.K.toarray(), model.M.toarray()


def chain(direction, length=1.2, n_el=6, **kw):
    """A straight chain of ``n_el`` elements from the origin along ``direction``."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    x = np.linspace(0.0, length, n_el + 1)[:, None] * d
    el = [(i, i + 1) for i in range(n_el)]
    return frame(x, el, E=E, nu=NU, rho=RHO, A=A, Iy=IY, Iz=IZ, J=J, **kw)


def cantilever_tip(model, load):
    """Static response of the tip node (the last one) to a tip load ``load``
    (6,), node 0 clamped by deleting its DoFs from dense K."""
    K, _ = dense(model)
    Kc = K[6:, 6:]
    f = np.zeros(Kc.shape[0])
    f[-6:] = load
    return np.linalg.solve(Kc, f)[-6:]


def local_axes(d, up):
    """Independent construction of the local (x, y, z) triad: z = up ⟂ x."""
    ex = d / np.linalg.norm(d)
    ez = up - (up @ ex) * ex
    ez /= np.linalg.norm(ez)
    return ex, np.cross(ez, ex), ez


# ---------------------------------------------------------------------------
# 1. bending of a cantilever, any orientation
# ---------------------------------------------------------------------------


def test_cantilever_tip_deflection_along_global_x():
    L, P = 1.2, 250.0
    b = chain([1, 0, 0], L)
    # load in global Z bends about local y (Iy), in global Y about local z (Iz)
    uz = cantilever_tip(b, [0, 0, P, 0, 0, 0])
    uy = cantilever_tip(b, [0, P, 0, 0, 0, 0])
    assert uz[2] == pytest.approx(P * L**3 / (3 * E * IY), rel=1e-9)
    assert uy[1] == pytest.approx(P * L**3 / (3 * E * IZ), rel=1e-9)
    # tip slopes: θy = −dw/dx, θz = +dv/dx
    assert uz[4] == pytest.approx(-P * L**2 / (2 * E * IY), rel=1e-9)
    assert uy[5] == pytest.approx(P * L**2 / (2 * E * IZ), rel=1e-9)
    assert np.abs(uz[[0, 1, 3, 5]]).max() < 1e-12 * abs(uz[2])
    assert np.abs(uy[[0, 2, 3, 4]]).max() < 1e-12 * abs(uy[1])


def test_cantilever_along_global_z_uses_global_y_as_up():
    """An element parallel to the default ``up`` (Z) takes local z = global Y,
    local y = Y × Z = X."""
    L, P = 0.8, 40.0
    b = chain([0, 0, 1], L, n_el=4)
    uy = cantilever_tip(b, [0, P, 0, 0, 0, 0])
    ux = cantilever_tip(b, [P, 0, 0, 0, 0, 0])
    assert uy[1] == pytest.approx(P * L**3 / (3 * E * IY), rel=1e-9)
    assert ux[0] == pytest.approx(P * L**3 / (3 * E * IZ), rel=1e-9)


@pytest.mark.parametrize("up", [None, [0.3, -1.0, 0.4]])
def test_cantilever_skew_axis_proves_the_transformation(up):
    """A chain along a skew axis: a tip load along the local z (y) axis
    deflects by ``PL³/(3EIy)`` (``PL³/(3EIz)``) along it and nowhere else."""
    rng = np.random.default_rng(7)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    L, P = 1.5, 120.0
    b = chain(d, L, n_el=7, up=up)
    ex, ey, ez = local_axes(d, np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, float))
    for axis, I in ((ez, IY), (ey, IZ)):
        u = cantilever_tip(b, np.r_[P * axis, 0, 0, 0])[:3]
        delta = P * L**3 / (3 * E * I)
        assert u @ axis == pytest.approx(delta, rel=1e-9)
        # no displacement along the axis or the other bending direction
        assert np.linalg.norm(u - (u @ axis) * axis) < 1e-9 * delta
    # with a round section (Iy = Iz) every perpendicular load bends alike
    r = frame(np.linspace(0, L, 6)[:, None] * d, [(i, i + 1) for i in range(5)], E=E, A=A, Iy=IZ, Iz=IZ, J=J)
    p = np.cross(d, rng.normal(size=3))
    p *= P / np.linalg.norm(p)
    u = cantilever_tip(r, np.r_[p, 0, 0, 0])[:3]
    delta = P * L**3 / (3 * E * IZ)
    np.testing.assert_allclose(u, p / P * delta, rtol=0, atol=1e-9 * delta)


# ---------------------------------------------------------------------------
# 2. axial and torsion
# ---------------------------------------------------------------------------


def test_cantilever_axial_and_torsion_on_a_skew_axis():
    d = np.array([1.0, 2.0, -0.5])
    d /= np.linalg.norm(d)
    L, P, T = 2.0, 5e3, 30.0
    b = chain(d, L, n_el=5)
    u = cantilever_tip(b, np.r_[P * d, 0, 0, 0])
    np.testing.assert_allclose(u[:3], P * L / (E * A) * d, rtol=1e-9, atol=1e-12 * P * L / (E * A))
    assert np.abs(u[3:]).max() < 1e-9 * P * L / (E * A)
    t = cantilever_tip(b, np.r_[0, 0, 0, T * d])
    np.testing.assert_allclose(t[3:], T * L / (G * J) * d, rtol=1e-9, atol=1e-12 * T * L / (G * J))
    assert np.abs(t[:3]).max() < 1e-9 * T * L / (G * J) * L
    # an explicit G overrides nu
    g = cantilever_tip(chain(d, L, n_el=5, G=0.5 * G), np.r_[0, 0, 0, T * d])
    assert g[3:] @ d == pytest.approx(2 * T * L / (G * J), rel=1e-9)


# ---------------------------------------------------------------------------
# 3. free-free modes
# ---------------------------------------------------------------------------


def test_free_free_bending_frequencies_and_six_rigid_body_modes():
    L, n_el = 1.0, 20
    K, M = dense(chain([1, 0, 0], L, n_el=n_el))
    lam, phi = sla.eigh(K, M)
    rigid = np.abs(lam) < 1e-9 * lam.max()
    assert rigid.sum() == 6
    assert rigid[:6].all()
    f = np.sqrt(lam[6:]) / (2 * np.pi)
    shapes = phi[:, 6:]
    beta_l = 4.730040745
    for comp, I in ((2, IY), (1, IZ)):  # Z deflection: about y;  Y deflection: about z
        # the lowest elastic mode whose translation is mostly in that direction
        t = np.stack([np.sum(shapes[k::6] ** 2, axis=0) for k in range(3)])
        first = int(np.argmax(t[comp] > 0.9 * t.sum(axis=0)))
        exact = beta_l**2 * np.sqrt(E * I / (RHO * A * L**4)) / (2 * np.pi)
        assert f[first] == pytest.approx(exact, rel=5e-3)


# ---------------------------------------------------------------------------
# 4. rigid-body fields, mass matrix
# ---------------------------------------------------------------------------


def random_frame(rng, **kw):
    x = rng.uniform(-1, 1, size=(6, 3))
    el = [(0, 1), (1, 2), (2, 3), (3, 0), (1, 4), (4, 5), (5, 2), (0, 5)]
    m = len(el)
    props = dict(E=E * rng.uniform(0.5, 1.5, m), rho=RHO * rng.uniform(0.5, 1.5, m), A=A * rng.uniform(0.5, 2, m),
                 Iy=IY * rng.uniform(0.5, 2, m), Iz=IZ * rng.uniform(0.5, 2, m), J=J * rng.uniform(0.5, 2, m))
    props.update(kw)
    return x, el, props


def test_rigid_body_fields_are_stress_free_and_mass_is_exact():
    rng = np.random.default_rng(3)
    x, el, props = random_frame(rng, up=rng.normal(size=(8, 3)))
    model = frame(x, el, **props)
    K, M = dense(model)
    n = len(x)
    fields = []
    for k in range(3):
        r = np.zeros((n, 6))
        r[:, k] = 1.0
        fields.append(r)
        th = np.zeros(3)
        th[k] = 1.0
        r = np.zeros((n, 6))
        r[:, :3] = np.cross(th, x)
        r[:, 3:] = th
        fields.append(r)
    for r in fields:
        r = r.ravel()
        assert np.linalg.norm(K @ r) < 1e-8 * np.linalg.norm(K, 2) * np.linalg.norm(r)
    # ... and they are the only ones: exactly 6 zero eigenvalues of K
    ev = np.linalg.eigvalsh(K)
    assert np.sum(np.abs(ev) < 1e-9 * ev.max()) == 6
    assert np.abs(K - K.T).max() <= 1e-12 * np.abs(K).max()
    assert np.abs(M - M.T).max() <= 1e-12 * np.abs(M).max()
    assert np.linalg.eigvalsh(M).min() > 0
    lengths = np.linalg.norm(x[[j for _, j in el]] - x[[i for i, _ in el]], axis=1)
    mass = np.sum(props["rho"] * props["A"] * lengths)
    for k in range(3):
        r = fields[2 * k].ravel()
        assert r @ M @ r == pytest.approx(mass, rel=1e-12)
    # a rigid rotation θ: the consistent mass integrates the linear field
    # exactly, ρA ∫|θ × x|² ds over each element plus its torsion ρ(Iy + Iz) L (θ·e_x)²
    for th in (np.eye(3)[0], np.eye(3)[2], rng.normal(size=3)):
        r = np.zeros((n, 6))
        r[:, :3] = np.cross(th, x)
        r[:, 3:] = th
        r = r.ravel()
        ref = 0.0
        for e, (i, j) in enumerate(el):
            ex = (x[j] - x[i]) / lengths[e]
            a, b, le = np.cross(th, x[i]), np.cross(th, ex), lengths[e]
            ref += props["rho"][e] * props["A"][e] * (le * a @ a + le**2 * a @ b + le**3 / 3 * b @ b)
            ref += props["rho"][e] * (props["Iy"][e] + props["Iz"][e]) * le * (th @ ex) ** 2
        assert r @ M @ r == pytest.approx(ref, rel=1e-10)


def test_node_names_labels_and_element_by_element_assembly():
    """Labels from ``node_names``; the global K and M are the single-element
    models (each with its own properties and ``up``) scattered and added."""
    rng = np.random.default_rng(5)
    x, el, props = random_frame(rng)
    ups = rng.normal(size=(len(el), 3))
    names = [f"n{k}" for k in range(len(x))]
    model = frame(x, el, node_names=names, up=ups, **props)
    assert model.dofs[:7] == ["n0:+X", "n0:+Y", "n0:+Z", "n0:+RX", "n0:+RY", "n0:+RZ", "n1:+X"]
    assert len(model.dofs) == 6 * len(x)
    assert model.K.format == "csc" and model.M.format == "csc"
    K = np.zeros((6 * len(x),) * 2)
    M = np.zeros_like(K)
    for e, (i, j) in enumerate(el):
        one = frame(x[[i, j]], [(0, 1)], up=ups[e], **{k: v[e] for k, v in props.items()})
        dof = np.r_[6 * i + np.arange(6), 6 * j + np.arange(6)]
        K[np.ix_(dof, dof)] += one.K.toarray()
        M[np.ix_(dof, dof)] += one.M.toarray()
    np.testing.assert_allclose(model.K.toarray(), K, rtol=0, atol=1e-12 * np.abs(K).max())
    np.testing.assert_allclose(model.M.toarray(), M, rtol=0, atol=1e-12 * np.abs(M).max())


# ---------------------------------------------------------------------------
# 5. the MCKModel's direct solve
# ---------------------------------------------------------------------------


def test_frf_equals_dense_inverse():
    rng = np.random.default_rng(11)
    x, el, props = random_frame(rng)
    alpha, beta, eta = 2.0, 1e-5, 0.02
    model = frame(x, el, eta=eta, damping=(alpha, beta), **props)
    K, M = dense(model)
    f = 7.5
    w = 2 * np.pi * f
    Z = K * (1 + 1j * eta) - w**2 * M + 1j * w * (alpha * M + beta * K)
    H = np.linalg.inv(Z)
    outs, ins = ["3:+Z", "1:+RX", "5:+Y"], ["0:+Y", "4:+RZ"]
    frf = model.frf([f], outputs=outs, inputs=ins)
    io = [model.dofs.index(o) for o in outs]
    ii = [model.dofs.index(i) for i in ins]
    ref = H[np.ix_(io, ii)]
    assert np.linalg.norm(frf.data[0] - ref) < 1e-8 * np.linalg.norm(ref)
    # a damping matrix is passed through as C
    C = rng.uniform(0, 1, size=K.shape)
    C = 1e-3 * (C @ C.T)
    m2 = frame(x, el, damping=C, **props)
    H2 = np.linalg.inv(K - w**2 * M + 1j * w * C)
    got = m2.frf([f], outputs=outs, inputs=ins).data[0]
    assert np.linalg.norm(got - H2[np.ix_(io, ii)]) < 1e-8 * np.linalg.norm(H2[np.ix_(io, ii)])


# ---------------------------------------------------------------------------
# 6. input errors
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "nodes, elements, kw, match",
    [
        ([[0, 0, 0], [0, 0, 0], [1, 0, 0]], [(0, 1), (1, 2)], {}, "element 0 .* zero length"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 2)], {}, "out of range"),
        ([[0, 0, 0], [1, 0, 0]], [(-1, 1)], {}, "out of range"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1.5)], {}, "integer"),
        ([[0, 0], [1, 0]], [(0, 1)], {}, r"nodes must be \(n, 3\)"),
        ([[0, 0, 0], [1, 0, 0]], [0, 1], {}, "pairs"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [(0, 1)], {}, "node 2 is not connected"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"A": -1.0}, "A must be finite and > 0"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"Iz": 0.0}, "Iz must be"),
        ([[0, 0, 0], [1, 0, 0], [1, 1, 0]], [(0, 1), (1, 2)], {"E": [1e9, 2e9, 3e9]}, "one value per element"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"nu": 0.7}, "Poisson"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"node_names": ["a"]}, "1 names for 2 nodes"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"node_names": ["a", "a"]}, "unique"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"up": [0, 0, 0]}, "non-zero"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"damping": np.eye(3)}, r"damping matrix has shape \(3, 3\)"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"damping": (1.0, -1.0)}, "alpha, beta"),
        ([[0, 0, 0], [1, 0, 0]], [(0, 1)], {"eta": -0.1}, "eta"),
    ],
)
def test_bad_input_is_a_clear_error(nodes, elements, kw, match):
    with pytest.raises(ValueError, match=match):
        frame(nodes, elements, **kw)
