"""Small built-in models with exact coupled answers.

Two free-free spring–mass–damper chains, A and B, whose receptances are the
direct inverse of the dynamic stiffness (eq. 4.40), ``H(ω) = (K − ω²M +
iωC)⁻¹``, and whose assembly is solved directly in physical coordinates —
the exact reference an LM-FBS coupling must reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .modal import MCKModel

__all__ = ["chain", "dynamic_stiffness", "receptance", "TwoChains", "two_chains", "lattice", "primal_assembly",
           "TwoLattices", "two_lattices", "beam", "frame", "Vehicle", "vehicle"]


def chain(n: int, mass: float = 1.0, stiffness: float = 1e5, damping: float = 5.0, seed: int = 0):
    """``(M, C, K)`` of a free-free chain of ``n`` masses with springs and
    dampers between neighbours; masses and stiffnesses vary by up to ±30 %
    (seeded) so that no two modes coincide."""
    rng = np.random.default_rng(seed)
    m = mass * (1.0 + 0.3 * rng.uniform(-1, 1, n))
    k = stiffness * (1.0 + 0.3 * rng.uniform(-1, 1, n - 1))
    c = damping * (1.0 + 0.3 * rng.uniform(-1, 1, n - 1))

    def spring_matrix(v: np.ndarray) -> np.ndarray:
        S = np.zeros((n, n))
        for i, vi in enumerate(v):
            S[i : i + 2, i : i + 2] += vi * np.array([[1.0, -1.0], [-1.0, 1.0]])
        return S

    return np.diag(m), spring_matrix(c), spring_matrix(k)


def dynamic_stiffness(M, C, K, freq: np.ndarray) -> np.ndarray:
    """``Z(ω) = K − ω²M + iωC`` for every line, ``(n_lines, n, n)``."""
    w = 2 * np.pi * np.asarray(freq, dtype=float)[:, None, None]
    return K[None] - w**2 * M[None] + 1j * w * C[None]


def receptance(M, C, K, freq: np.ndarray) -> np.ndarray:
    """Receptance ``H(ω) = Z(ω)⁻¹`` by direct inversion (eq. 4.40)."""
    return np.linalg.inv(dynamic_stiffness(M, C, K, freq))


@dataclass
class TwoChains:
    """Two chains joined at (A's last DoF, B's first DoF)."""

    freq: np.ndarray
    Y_A: np.ndarray
    Y_B: np.ndarray
    Bu: np.ndarray
    #: ``K⁻¹`` per line and constraint, ``(n_lines, 1)``; None for rigid
    flexibility: np.ndarray | None
    #: the exact coupled receptance on all ``n_A + n_B`` DoFs
    exact: np.ndarray

    @property
    def n_dofs(self) -> int:
        return self.Y_A.shape[1] + self.Y_B.shape[1]


def two_chains(
    n_a: int = 4,
    n_b: int = 5,
    n_lines: int = 400,
    f_max: float = 200.0,
    joint_stiffness: complex | None = None,
    seed: int = 0,
) -> TwoChains:
    """A coupling problem with an exact answer.

    ``joint_stiffness=None`` joins the two DoFs rigidly; a (complex) value
    puts a spring ``k(1 + iη)`` between them (eq. 4.1 with ``[K]``).
    """
    freq = np.linspace(f_max / n_lines, f_max, n_lines)
    Ma, Ca, Ka = chain(n_a, seed=seed)
    Mb, Cb, Kb = chain(n_b, mass=0.7, stiffness=2e5, seed=seed + 1)
    n = n_a + n_b
    Y_A = receptance(Ma, Ca, Ka, freq)
    Y_B = receptance(Mb, Cb, Kb, freq)
    Bu = np.zeros((1, n))
    Bu[0, n_a - 1], Bu[0, n_a] = 1.0, -1.0
    M = np.zeros((n, n))
    C = np.zeros((n, n))
    K = np.zeros((n, n), dtype=complex)
    for (Mi, Ci, Ki), o, ni in [((Ma, Ca, Ka), 0, n_a), ((Mb, Cb, Kb), n_a, n_b)]:
        M[o : o + ni, o : o + ni] = Mi
        C[o : o + ni, o : o + ni] = Ci
        K[o : o + ni, o : o + ni] = Ki
    if joint_stiffness is None:
        # Primal assembly: the two interface DoFs become one.
        exact = primal_assembly(dynamic_stiffness(M, C, K, freq), [(n_a - 1, n_a)])
        flexibility = None
    else:
        K = K + joint_stiffness * (Bu.T @ Bu)
        exact = np.linalg.inv(dynamic_stiffness(M, C, K, freq))
        flexibility = np.full((n_lines, 1), 1.0 / joint_stiffness, dtype=complex)
    return TwoChains(freq, Y_A, Y_B, Bu, flexibility, exact)


def lattice(nx: int, ny: int, mass: float = 0.5, stiffness: float = 2e5, damping: float = 4.0, seed: int = 0):
    """``(M, C, K)`` of an ``nx × ny`` grid of masses, each joined to its
    neighbours by springs and dampers (one out-of-plane DoF per mass, DoF
    ``i·ny + j``), weakly grounded so that it has no rigid-body mode; the
    values vary by up to ±30 % (seeded)."""
    rng = np.random.default_rng(seed)
    n = nx * ny
    M = np.diag(mass * (1.0 + 0.3 * rng.uniform(-1, 1, n)))
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    for i in range(nx):
        for j in range(ny):
            for a, b in ((i + 1, j), (i, j + 1)):
                if a < nx and b < ny:
                    p, q = i * ny + j, a * ny + b
                    for S, v in ((K, stiffness), (C, damping)):
                        v = v * (1.0 + 0.3 * rng.uniform(-1, 1))
                        S[p, p] += v
                        S[q, q] += v
                        S[p, q] -= v
                        S[q, p] -= v
    K += np.diag(np.full(n, 0.01 * stiffness))
    C += np.diag(np.full(n, 0.02 * damping))
    return M, C, K


def primal_assembly(Z: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Receptance of the rigidly assembled model on all DoFs: the DoFs of
    each pair ``(keep, merge)`` become one (``u = L q``, ``H = L (Lᵀ Z L)⁻¹ Lᵀ``)."""
    n = Z.shape[-1]
    merged = {b: a for a, b in pairs}
    keep = [g for g in range(n) if g not in merged]
    col = {g: c for c, g in enumerate(keep)}
    L = np.zeros((n, len(keep)))
    for g in range(n):
        L[g, col[merged.get(g, g)]] = 1.0
    return L[None] @ np.linalg.inv(L.T[None] @ Z @ L[None]) @ L.T[None]


@dataclass
class TwoLattices:
    """Two lattices joined rigidly along an edge (A's last column of masses
    to B's first): a coupling with a multi-DoF interface."""

    freq: np.ndarray
    Y_A: np.ndarray
    Y_B: np.ndarray
    Bu: np.ndarray
    exact: np.ndarray


def two_lattices(nx: int = 5, ny: int = 6, n_lines: int = 1024, f_max: float = 300.0, seed: int = 1) -> TwoLattices:
    """Two ``nx × ny`` lattices, ``ny`` interface DoF pairs, exact answer."""
    freq = np.linspace(2.0, f_max, n_lines)
    Ma, Ca, Ka = lattice(nx, ny, seed=seed)
    Mb, Cb, Kb = lattice(nx, ny, mass=0.4, seed=seed + 1)
    na = nx * ny
    n = 2 * na
    pairs = [((nx - 1) * ny + j, na + j) for j in range(ny)]
    Z = np.zeros((n_lines, n, n), dtype=complex)
    Z[:, :na, :na] = dynamic_stiffness(Ma, Ca, Ka, freq)
    Z[:, na:, na:] = dynamic_stiffness(Mb, Cb, Kb, freq)
    Bu = np.zeros((ny, n))
    for k, (a, b) in enumerate(pairs):
        Bu[k, a], Bu[k, b] = 1.0, -1.0
    return TwoLattices(
        freq,
        np.linalg.inv(Z[:, :na, :na]),
        np.linalg.inv(Z[:, na:, na:]),
        Bu,
        primal_assembly(Z, pairs),
    )


def beam(n_elements: int = 20, length: float = 1.0, E: float = 2.1e11, rho: float = 7850.0,
         width: float = 0.03, height: float = 0.01, eta: float | None = None, prefix: str = "b"):
    """A free-free Euler–Bernoulli beam FE model (cubic elements), as an
    :class:`fbsfast.MCKModel` with sparse matrices: node ``i`` has the DoFs
    ``{prefix}{i}:+Z`` (deflection) and ``{prefix}{i}:+RY`` (rotation);
    ``eta`` adds structural damping ``K(1 + iη)``."""
    import scipy.sparse as sp


    n_nodes = n_elements + 1
    L = length / n_elements
    EI = E * width * height**3 / 12
    rA = rho * width * height
    ke = EI / L**3 * np.array([[12, 6 * L, -12, 6 * L], [6 * L, 4 * L**2, -6 * L, 2 * L**2],
                               [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L**2, -6 * L, 4 * L**2]])
    me = rA * L / 420 * np.array([[156, 22 * L, 54, -13 * L], [22 * L, 4 * L**2, 13 * L, -3 * L**2],
                                  [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L**2, -22 * L, 4 * L**2]])
    rows, cols, kv, mv = [], [], [], []
    for e in range(n_elements):
        idx = np.arange(2 * e, 2 * e + 4)
        r, c = np.meshgrid(idx, idx, indexing="ij")
        rows.append(r.ravel())
        cols.append(c.ravel())
        kv.append(ke.ravel())
        mv.append(me.ravel())
    shape = (2 * n_nodes, 2 * n_nodes)
    r, c = np.concatenate(rows), np.concatenate(cols)
    K = sp.csc_matrix((np.concatenate(kv), (r, c)), shape=shape)
    M = sp.csc_matrix((np.concatenate(mv), (r, c)), shape=shape)
    labels = [f"{prefix}{i}:{d}" for i in range(n_nodes) for d in ("+Z", "+RY")]
    return MCKModel(M, K, eta=eta, dofs=labels)


#: DoF directions of a frame node, in order
FRAME_DIRECTIONS = ("+X", "+Y", "+Z", "+RX", "+RY", "+RZ")


def _per_element(name: str, value, m: int, positive: bool = True) -> np.ndarray:
    """A scalar or ``(m,)`` property as ``(m,)`` floats, finite (and > 0)."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or one number per element, got {value!r}") from None
    if v.ndim == 0:
        v = np.full(m, float(v))
    elif v.shape != (m,):
        raise ValueError(f"{name} must be a scalar or one value per element, shape ({m},), got shape {v.shape}")
    bad = ~np.isfinite(v) | (v <= 0) if positive else ~np.isfinite(v)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}: element {k} has {v[k]!r}")
    return v


def _hermite(L: np.ndarray, mass: bool) -> np.ndarray:
    """Cubic Hermite bending matrices ``(m, 4, 4)`` on ``(v1, θ1, v2, θ2)``
    with ``θ = dv/dx``: stiffness ``× EI`` or consistent mass ``× ρA``."""
    o, L2 = np.ones_like(L), L**2
    if mass:
        a = np.array([[156 * o, 22 * L, 54 * o, -13 * L], [22 * L, 4 * L2, 13 * L, -3 * L2],
                      [54 * o, 13 * L, 156 * o, -22 * L], [-13 * L, -3 * L2, -22 * L, 4 * L2]])
        return np.moveaxis(a, -1, 0) * (L / 420)[:, None, None]
    a = np.array([[12 * o, 6 * L, -12 * o, 6 * L], [6 * L, 4 * L2, -6 * L, 2 * L2],
                  [-12 * o, -6 * L, 12 * o, -6 * L], [6 * L, 2 * L2, -6 * L, 4 * L2]])
    return np.moveaxis(a, -1, 0) / (L**3)[:, None, None]


def _frame_axes(ex: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Direction cosines ``(m, 3, 3)`` (rows: local x, y, z in global
    coordinates): local z is ``up`` made normal to the element; an element
    parallel to ``up`` uses global Y instead (global Z if it is along Y)."""
    up = np.array(up, dtype=float)
    parallel = np.linalg.norm(np.cross(ex, up), axis=1) < 1e-6
    if parallel.any():
        alt = np.where(np.abs(ex[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]])
        up[parallel] = alt[parallel]
    ez = up - np.sum(up * ex, axis=1)[:, None] * ex
    ez /= np.linalg.norm(ez, axis=1)[:, None]
    ey = np.cross(ez, ex)
    return np.stack([ex, ey, ez], axis=1)


def frame(nodes, elements, *, E=2.1e11, G=None, nu=0.3, rho=7850.0, A=np.pi * 1e-4, Iy=np.pi * 1e-8 / 4,
          Iz=np.pi * 1e-8 / 4, J=np.pi * 1e-8 / 2, eta: float | None = None, damping=None, node_names=None, up=None):
    """A 3-D Euler–Bernoulli frame (space-frame) FE model, as an
    :class:`fbsfast.MCKModel` with sparse (CSC) matrices.

    ``nodes`` ``(n, 3)`` coordinates [m]; ``elements`` ``(i, j)`` node index
    pairs. ``E``, ``G`` (default ``E / (2(1 + ν))``), ``nu``, ``rho``, ``A``,
    ``Iy``, ``Iz``, ``J``: scalars or one value per element (defaults: a
    steel rod of 20 mm diameter). Each element has axial ``EA/L``, torsion
    ``GJ/L`` and cubic bending about its local y (``EIy``, deflection along
    local z) and z (``EIz``, along local y), with the consistent mass (axial,
    polar ``ρ(Iy + Iz)``, bending; no rotary inertia). Local x runs from node
    ``i`` to ``j``; local z is ``up`` (``(3,)`` or one per element, default
    global Z) made normal to the element — global Y for an element parallel
    to it (global Z if along Y).

    Node ``k`` has the DoFs ``{name}:+X +Y +Z +RX +RY +RZ`` (``name`` =
    ``node_names[k]``, default ``str(k)``). ``eta`` adds structural damping
    ``K(1 + iη)``; ``damping`` a viscous ``C``: an ``(6n, 6n)`` matrix, or
    ``(α, β)`` for ``C = αM + βK``.
    """
    import scipy.sparse as sp


    X = np.asarray(nodes, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 2:
        raise ValueError(f"nodes must be (n, 3) coordinates of at least 2 nodes, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("nodes must be finite coordinates")
    n = X.shape[0]
    el = np.asarray(elements)
    if el.ndim != 2 or el.shape[1] != 2 or el.shape[0] == 0:
        raise ValueError(f"elements must be a non-empty sequence of (i, j) node index pairs, got shape {el.shape}")
    if el.dtype == bool or not (np.issubdtype(el.dtype, np.integer)
                                or (np.issubdtype(el.dtype, np.floating) and np.all(el == np.round(el)))):
        raise ValueError(f"elements must hold integer node indices, got dtype {el.dtype}")
    el = el.astype(np.int64)
    m = el.shape[0]
    out = (el < 0) | (el >= n)
    if out.any():
        k = int(np.argmax(out.any(axis=1)))
        raise ValueError(f"element {k} {tuple(el[k].tolist())}: node index out of range 0..{n - 1}")
    d = X[el[:, 1]] - X[el[:, 0]]
    L = np.linalg.norm(d, axis=1)
    short = 1e-12 * max(1.0, float(np.ptp(X, axis=0).max())) >= L
    if short.any():
        k = int(np.argmax(short))
        raise ValueError(f"element {k} {tuple(el[k].tolist())} has zero length (its nodes coincide)")
    loose = np.setdiff1d(np.arange(n), el.ravel())
    if loose.size:
        raise ValueError(f"node {int(loose[0])} is not connected to any element (its DoFs would be singular)")

    E_, rho_ = _per_element("E", E, m), _per_element("rho", rho, m)
    A_, Iy_, Iz_, J_ = (_per_element(k, v, m) for k, v in (("A", A), ("Iy", Iy), ("Iz", Iz), ("J", J)))
    if G is None:
        nu_ = _per_element("nu", nu, m, positive=False)
        if np.any((nu_ <= -1) | (nu_ > 0.5)):
            raise ValueError(f"nu must be a Poisson ratio in (-1, 0.5], got {nu!r}")
        G_ = E_ / (2 * (1 + nu_))
    else:
        G_ = _per_element("G", G, m)

    if up is None:
        up_ = np.tile([0.0, 0.0, 1.0], (m, 1))
    else:
        up_ = np.asarray(up, dtype=float)
        if up_.shape == (3,):
            up_ = np.tile(up_, (m, 1))
        if up_.shape != (m, 3):
            raise ValueError(f"up must be a vector (3,) or one per element ({m}, 3), got shape {np.shape(up)}")
        nrm = np.linalg.norm(up_, axis=1)
        if not np.all(np.isfinite(nrm)) or np.any(nrm == 0):
            raise ValueError("up must be finite, non-zero vectors")
        up_ = up_ / nrm[:, None]

    if node_names is None:
        names = [str(k) for k in range(n)]
    else:
        names = [str(s) for s in node_names]
        if len(names) != n:
            raise ValueError(f"node_names: {len(names)} names for {n} nodes")
        if len(set(names)) != n:
            dup = sorted({s for s in names if names.count(s) > 1})
            raise ValueError(f"node_names must be unique, repeated: {dup}")

    # local element matrices, DoFs (u, v, w, θx, θy, θz) at i, then at j
    ke = np.zeros((m, 12, 12))
    me = np.zeros((m, 12, 12))
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    bar_m = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6
    ax, tw = np.array([0, 6]), np.array([3, 9])
    ke[:, ax[:, None], ax] = (E_ * A_ / L)[:, None, None] * bar
    ke[:, tw[:, None], tw] = (G_ * J_ / L)[:, None, None] * bar
    me[:, ax[:, None], ax] = (rho_ * A_ * L)[:, None, None] * bar_m
    me[:, tw[:, None], tw] = (rho_ * (Iy_ + Iz_) * L)[:, None, None] * bar_m
    hk, hm = _hermite(L, False), _hermite(L, True)
    s = np.array([1.0, -1.0, 1.0, -1.0])  # θy = −dw/dx
    sz, sy = np.array([1, 5, 7, 11]), np.array([2, 4, 8, 10])
    ke[:, sz[:, None], sz] = (E_ * Iz_)[:, None, None] * hk
    ke[:, sy[:, None], sy] = (E_ * Iy_)[:, None, None] * (s[:, None] * hk * s)
    me[:, sz[:, None], sz] = (rho_ * A_)[:, None, None] * hm
    me[:, sy[:, None], sy] = (rho_ * A_)[:, None, None] * (s[:, None] * hm * s)

    # to global: T = blockdiag(R, R, R, R), k_g = Tᵀ k T
    R = _frame_axes(d / L[:, None], up_)
    T = np.zeros((m, 12, 12))
    for b in range(4):
        T[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = R
    kg = np.einsum("eji,ejk,ekl->eil", T, ke, T)
    mg = np.einsum("eji,ejk,ekl->eil", T, me, T)
    kg = 0.5 * (kg + kg.transpose(0, 2, 1))
    mg = 0.5 * (mg + mg.transpose(0, 2, 1))

    idx = np.concatenate([6 * el[:, :1] + np.arange(6), 6 * el[:, 1:] + np.arange(6)], axis=1)
    r = np.broadcast_to(idx[:, :, None], (m, 12, 12)).ravel()
    c = np.broadcast_to(idx[:, None, :], (m, 12, 12)).ravel()
    shape = (6 * n, 6 * n)
    K = sp.csc_matrix((kg.ravel(), (r, c)), shape=shape)
    M = sp.csc_matrix((mg.ravel(), (r, c)), shape=shape)

    C = None
    if damping is not None:
        if sp.issparse(damping) or np.ndim(damping) == 2:
            got = damping.shape if sp.issparse(damping) else np.shape(damping)
            if tuple(got) != shape:
                raise ValueError(f"damping matrix has shape {tuple(got)}, expected {shape}")
            C = damping
        elif np.shape(damping) == (2,):
            try:
                a, b = (float(v) for v in damping)
            except (TypeError, ValueError):
                raise ValueError(f"damping (alpha, beta) must be two numbers, got {damping!r}") from None
            if not (np.isfinite(a) and np.isfinite(b)) or a < 0 or b < 0:
                raise ValueError(f"damping (alpha, beta) must be finite and >= 0, got {damping!r}")
            C = sp.csc_matrix(a * M + b * K)
        else:
            raise ValueError(f"damping must be a ({6 * n}, {6 * n}) matrix or (alpha, beta) for C = alpha M + beta K, "
                             f"got {damping!r}")
    labels = [f"{name}:{dr}" for name in names for dr in FRAME_DIRECTIONS]
    return MCKModel(M, K, C=C, eta=eta, dofs=labels)


@dataclass(frozen=True)
class Vehicle:
    """A vehicle for road-input studies (the vehicle-sensitivity paper, §4–5), in
    components for :mod:`fbsfast.models.cms`: ``components`` (name → MCKModel),
    ``interfaces`` (name → interface DoFs), the suspension ``links`` as
    ``(name, a, b, stiffness, damper, mass)``, the wheels' contact DoFs per
    track ``tracks`` (``{"left": (front, rear), "right": …}``, with large
    masses ``input_mass`` that impose the road motion — the mass
    :func:`fbsfast.models.road.road_response` reads from the model), the ``seat`` output
    and the ``wheelbase`` [m]."""

    components: dict
    interfaces: dict
    links: list
    tracks: dict
    seat: str
    outputs: list
    wheelbase: float
    input_mass: float


def vehicle(*, wheelbase: float = 2.8, track: float = 1.5, body_mass: float = 1100.0,
            hub_mass: float = 40.0, seat_mass: float = 80.0, input_mass: float = 1e9, seed: int = 0) -> Vehicle:
    """A full-vehicle model in three components — the **body** (a steel
    ladder frame of 3-D beams with its lumped trim mass and a seat on a
    cushion spring), the **front** and the **rear** axle (hubs on tyres,
    an anti-roll bar between them, and the contact patches loaded by the
    large masses of the road input, eq. 22) — joined by four suspension
    links (spring, damper and a spring mass) between hub and body, ``Z``.

    The body has ~120 DoFs (bounce ~1.3 Hz, frame bending and torsion in
    the 10–60 Hz range), each axle 4 (wheel hop ~10 Hz). ``seed`` perturbs
    the left/right stiffnesses slightly so that no mode is repeated."""
    import scipy.sparse as sp


    rng = np.random.default_rng(seed)
    half = track / 2
    xs = np.linspace(-0.4, wheelbase + 0.4, 10)  # the axles at nodes 1 (x = 0) and 8 (x = wheelbase)
    nodes = [(x, y, 0.0) for y in (half, -half) for x in xs]
    names = [f"{side}{i}" for side in ("L", "R") for i in range(xs.size)]
    n_x = xs.size
    elements = [(s * n_x + i, s * n_x + i + 1) for s in (0, 1) for i in range(n_x - 1)]
    elements += [(i, n_x + i) for i in (0, 3, 5, 7, 9)]  # cross members
    fr = frame(nodes, elements, E=2.1e11, rho=7850.0, A=1.2e-3, Iy=2.5e-6, Iz=4.0e-6, J=3.0e-6,
               node_names=names)
    n = fr.n
    Mb = sp.lil_matrix(fr.M)
    Kb = sp.lil_matrix(fr.K)
    per_node = body_mass / len(nodes)
    for k in range(len(nodes)):
        for d in range(3):
            Mb[6 * k + d, 6 * k + d] += per_node
    # the seat: one Z DoF on a cushion (k, c) above the driver's node (L3)
    drv = 6 * names.index("L3") + 2
    ks, cs = 4.0e4, 350.0
    M = sp.lil_matrix((n + 1, n + 1))
    K = sp.lil_matrix((n + 1, n + 1))
    C = sp.lil_matrix((n + 1, n + 1))
    M[:n, :n] = Mb
    K[:n, :n] = Kb
    M[n, n] = seat_mass
    for (i, j), v in (((drv, drv), ks), ((n, n), ks), ((drv, n), -ks), ((n, drv), -ks)):
        K[i, j] += v
        C[i, j] += v * cs / ks
    # light proportional damping of the frame (0.5 % near 30 Hz)
    C[:n, :n] = C[:n, :n] + 1e-5 * Kb.tocsc()
    body = MCKModel(sp.csc_matrix(M), sp.csc_matrix(K), C=sp.csc_matrix(C), dofs=fr.dofs + ["seat:+Z"])
    front, rear = int(np.argmin(np.abs(xs))), int(np.argmin(np.abs(xs - wheelbase)))
    attach = {"front": (f"L{front}", f"R{front}"), "rear": (f"L{rear}", f"R{rear}")}

    def axle(k_tyre: float, k_bar: float) -> MCKModel:
        # DoFs: hub_l, hub_r, patch_l, patch_r (Z)
        kt = k_tyre * (1 + 0.02 * rng.standard_normal(2))
        Ka = np.zeros((4, 4))
        for h, p, k in ((0, 2, kt[0]), (1, 3, kt[1])):
            Ka[np.ix_([h, p], [h, p])] += k * np.array([[1, -1], [-1, 1]])
        Ka[np.ix_([0, 1], [0, 1])] += k_bar * np.array([[1, -1], [-1, 1]])
        Ca = 0.002 * Ka  # tyre hysteresis as light viscous damping
        Ma = np.diag([hub_mass, hub_mass, input_mass, input_mass])
        return MCKModel(Ma, Ka, C=Ca, dofs=["hub_l:+Z", "hub_r:+Z", "patch_l:+Z", "patch_r:+Z"])

    comps = {"body": body, "front": axle(2.2e5, 1.5e4), "rear": axle(2.0e5, 0.8e4)}
    interfaces = {"body": [f"{a}:+Z" for pair in attach.values() for a in pair],
                  "front": ["hub_l:+Z", "hub_r:+Z"], "rear": ["hub_l:+Z", "hub_r:+Z"]}
    links = []
    for axle_name, (left, right), ks_, cs_ in (("front", attach["front"], 3.0e4, 2.2e3),
                                               ("rear", attach["rear"], 3.4e4, 2.0e3)):
        for side, node in (("l", left), ("r", right)):
            k = ks_ * (1 + 0.03 * rng.standard_normal())
            links.append((f"{axle_name}_{side}", f"body/{node}:+Z", f"{axle_name}/hub_{side}:+Z", k, cs_, 3.0))
    tracks = {"left": ("front/patch_l:+Z", "rear/patch_l:+Z"), "right": ("front/patch_r:+Z", "rear/patch_r:+Z")}
    outputs = ["body/seat:+Z", "body/L3:+Z", "body/R7:+Z", "front/hub_l:+Z"]
    return Vehicle(comps, interfaces, links, tracks, "body/seat:+Z", outputs, wheelbase, input_mass)
