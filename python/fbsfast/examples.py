"""Small built-in models with exact coupled answers.

Two free-free spring–mass–damper chains, A and B, whose receptances are the
direct inverse of the dynamic stiffness (eq. 4.40), ``H(ω) = (K − ω²M +
iωC)⁻¹``, and whose assembly is solved directly in physical coordinates —
the exact reference an LM-FBS coupling must reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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

    from .modal import MCKModel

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
