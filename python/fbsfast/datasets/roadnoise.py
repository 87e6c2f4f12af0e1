"""A road-noise dataset with the structure of Chapter 7 and an exact answer.

Substructure **A** is the tyre and rear suspension: a rigid knuckle (6 DoFs),
an in-plane tyre ring (the modal tyre: ring modes in the 30–300 Hz range)
with a tread/contact-patch node ``ti_l:INP`` loaded in ``+Z`` and ``+RX``,
and one link or strut per connection point (``FRLI1``, ``FRLI2``, ``GUIL``,
``SARL``, …), each a small mass on a rod from the knuckle. A has 2.5 % modal
damping on every mode: its FRFs are synthesised from all its modes by the
Rust kernel (eq. 4.41).

Substructure **B** is the trim body: a curved shell-like lattice of masses
with three DoFs per node (in-plane and out-of-plane springs), dense in modes
(a membrane-like spectrum whose modal density grows with frequency), with
proportional damping, and a closed cavity: the pressure at the microphone
``mic:reri:S`` follows the panels' volume change, ``p = −κ aᵀ x`` (weak
coupling: the air's stiffness on the panels is neglected) — and B's FRFs
respect vibro-acoustic reciprocity (eqs. 4.38–4.39): with the body's ``+Z``
pointing out of the cabin, ``p/F = −v/Q`` (see
:attr:`RoadNoise.B_volume_source`). Its FRFs come from the sparse direct
solve (eq. 4.40, Rust).

The **connectors** are the Chapter 7.5 bushings — parallel links 1e6 N/m,
guiding link 1e5 N/m, no cross coupling — and mounts with a
frequency-dependent complex stiffness ``K(ω)`` (shock-absorber top mount,
spring seat, …).

The **exact** FRFs of the assembled vehicle come from the assembled model
itself — A's matrices (with the damping matrix of its modal damping), B's,
the bushings' stiffness and the mounts' ``K(ω)`` — by one sparse direct
solve per line, only for the compared outputs and inputs; no coupling
formula is involved.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly import Assembly
from ..connectors import Bushing, Connector, Spring
from ..frf import FRF
from ..modal import MCKModel, ModalModel

__all__ = ["road_noise", "RoadNoise", "SIZES", "geometry", "Geometry"]

#: lines × body channels × interface DoFs
SIZES = {
    "S": (512, 50, 12),
    "M": (2048, 200, 30),
    "L": (4096, 1000, 60),
    "XL": (16384, 1000, 120),
}
F_MAX = 500.0
ZETA_A = 0.025
TYRE_INPUTS = ["ti_l:INP:+Z", "ti_l:INP:+RX"]
NAMED_POINTS = ["FRLI1", "FRLI2", "GUIL", "SARL", "TRLI", "UPLI1", "UPLI2", "SPRL", "ARBL", "SUBF"]
MIC = "mic:reri:S"
DIRS = ("+X", "+Y", "+Z")


def _kind(name: str) -> str:
    """Connector kind of a point: parallel link, guiding link or mount."""
    if name in ("FRLI1", "FRLI2", "TRLI", "UPLI1", "UPLI2"):
        return "parallel"
    if name in ("GUIL", "ARBL"):
        return "guiding"
    if name in ("SARL", "SPRL", "SUBF"):
        return "mount"
    k = int(name[4:])
    return ("parallel", "guiding", "mount")[k % 3]


def _points(n: int) -> list[str]:
    return NAMED_POINTS[:n] + [f"LINK{k}" for k in range(len(NAMED_POINTS), n)]


def mount_stiffness_curve(freq: np.ndarray, k0: float) -> np.ndarray:
    """A rubber mount: dynamic stiffening with frequency and a loss factor
    growing from 0.10 to 0.20 over the band."""
    f = np.asarray(freq, dtype=float)
    return k0 * (1 + 0.6 * (f / 300.0) ** 2) * (1 + 1j * (0.10 + 0.10 * f / F_MAX))


# ---------------------------------------------------------------- assembling small FE models


class _Builder:
    """Symmetric M and K assembled from lumped masses and 3-D springs."""

    def __init__(self) -> None:
        self.labels: list[str] = []
        self.index: dict[str, int] = {}
        self.rows: list[int] = []
        self.cols: list[int] = []
        self.kv: list[float] = []
        self.mdiag: dict[int, float] = {}

    def dof(self, label: str) -> int:
        if label not in self.index:
            self.index[label] = len(self.labels)
            self.labels.append(label)
        return self.index[label]

    def node(self, name: str, mass: float, dirs=DIRS) -> list[int]:
        ids = [self.dof(f"{name}:{d}") for d in dirs]
        for i in ids:
            self.mdiag[i] = self.mdiag.get(i, 0.0) + mass
        return ids

    def stiffness(self, dofs: list[int], k: np.ndarray) -> None:
        for a, i in enumerate(dofs):
            for b, j in enumerate(dofs):
                if k[a, b] != 0.0:
                    self.rows.append(i)
                    self.cols.append(j)
                    self.kv.append(float(k[a, b]))

    def spring(self, u: np.ndarray, v: np.ndarray, dofs_u: list[int], dofs_v: list[int], k3: np.ndarray) -> None:
        """A 3-D spring ``k3`` between two points whose displacements are
        ``u·q_u`` and ``v·q_v`` (3 × len(dofs) maps)."""
        T = np.concatenate([u, -v], axis=1)
        self.stiffness(dofs_u + dofs_v, T.T @ k3 @ T)

    def matrices(self, inertia: dict[int, float] | None = None):
        n = len(self.labels)
        K = sp.csc_matrix((self.kv, (self.rows, self.cols)), shape=(n, n))
        K = (K + K.T) * 0.5
        m = np.zeros(n)
        for i, v in self.mdiag.items():
            m[i] = v
        for i, v in (inertia or {}).items():
            m[i] += v
        return sp.diags(m).tocsc(), K.tocsc()


def _rod(e: np.ndarray, k_axial: float, k_transverse: float) -> np.ndarray:
    e = e / np.linalg.norm(e)
    return k_axial * np.outer(e, e) + k_transverse * (np.eye(3) - np.outer(e, e))


def _rigid_point(offset: np.ndarray) -> np.ndarray:
    """3 × 6 map of a rigid body's (u, θ) to the motion of a point at ``offset``:
    ``u + θ × r``."""
    rx, ry, rz = offset
    return np.hstack([np.eye(3), np.array([[0.0, rz, -ry], [-rz, 0.0, rx], [ry, -rx, 0.0]])])


def _suspension(points: list[str], rng: np.random.Generator):
    """A: knuckle, tyre ring, patch, links. Returns (M, K, labels, link
    positions, node positions) in A's frame (the hub 0.3 m above the patch)."""
    b = _Builder()
    knuckle = [b.dof(f"KNUC:{d}") for d in ("+X", "+Y", "+Z", "+RX", "+RY", "+RZ")]
    for i in knuckle[:3]:
        b.mdiag[i] = 12.0
    inertia = {knuckle[3]: 0.11, knuckle[4]: 0.16, knuckle[5]: 0.11}
    hub = np.array([0.0, 0.0, 0.30])
    nodes = {"KNUC": hub, "ti_l:INP": np.zeros(3)}
    # tyre ring in the wheel plane (x, z) around the hub: 16 nodes, 6 kg of tread and belt
    n_ring = 16
    ang = 2 * np.pi * np.arange(n_ring) / n_ring
    ring = []
    for k, a in enumerate(ang):
        ids = b.node(f"ti_l:R{k}", 6.0 / n_ring, DIRS)
        ring.append((ids, np.array([0.3 * np.sin(a), 0.0, 0.3 - 0.3 * np.cos(a)])))
        nodes[f"ti_l:R{k}"] = ring[-1][1]
    for k, (ids, pos) in enumerate(ring):
        # sidewall: radial, tangential and lateral springs to the rim (the knuckle)
        k_side = _rod(pos - hub, 2.2e5 * (1 + 0.1 * rng.uniform(-1, 1)), 4.0e4)
        b.spring(np.eye(3), _rigid_point(pos - hub), ids, knuckle, k_side)
        # belt: springs to the next node (tension and bending-like shear)
        nxt_ids, nxt_pos = ring[(k + 1) % n_ring]
        b.spring(np.eye(3), np.eye(3), ids, nxt_ids, _rod(nxt_pos - pos, 1.5e6, 1.2e5))
    # contact patch: a tread block under the wheel (+Y, +Z, +RX; the inputs are +Z and +RX)
    patch = [b.dof("ti_l:INP:+Y"), b.dof("ti_l:INP:+Z"), b.dof("ti_l:INP:+RX")]
    b.mdiag[patch[0]] = b.mdiag[patch[1]] = 0.6
    inertia[patch[2]] = 2e-3
    Tp = lambda r: np.array([[0.0, 0.0, 0.0], [1.0, 0.0, -r[2]], [0.0, 1.0, r[1]]])  # noqa: E731  (y, z, θx) → point
    for edge in (-0.06, 0.06):
        r = np.array([0.0, edge, 0.0])
        for ids, _pos in (ring[0], ring[1], ring[-1]):
            k3 = np.diag([2.0e4, 6.0e4, 1.5e5])
            b.spring(Tp(r), np.eye(3), patch, ids, k3)
    # camber (RX) of the tread against the rim
    b.stiffness([patch[2], knuckle[3]], 2.0e3 * np.array([[1.0, -1.0], [-1.0, 1.0]]))
    # links and struts from the knuckle to the body-side connection points
    positions = {}
    for k, name in enumerate(points):
        theta = 2 * np.pi * (k + 0.5) / max(len(points), 1)
        tip = hub + np.array([0.45 * np.cos(theta), 0.35 + 0.05 * (k % 3), 0.25 + 0.15 * np.sin(theta)])
        root = hub + 0.12 * (tip - hub) / np.linalg.norm(tip - hub)
        ids = b.node(name, 0.8 + 0.6 * rng.uniform(), DIRS)
        kind = _kind(name)
        k_ax = 3.0e4 if kind == "mount" else 2.0e7  # a strut's coil spring, or a stiff rod
        b.spring(_rigid_point(root - hub), np.eye(3), knuckle, ids, _rod(tip - root, k_ax, 2.0e5))
        positions[name] = tip
        nodes[name] = tip
    M, K = b.matrices(inertia)
    return M, K, b.labels, positions, nodes


def _body(nx: int, ny: int, rng: np.random.Generator):
    """B: a curved lattice shell, 3 DoFs per node, and a closed cavity.
    Returns (M, K, labels, c, positions) with the pressure ``p = cᵀ x``."""
    b = _Builder()
    Lx, Ly = 1.8, 1.4
    dx, dy = Lx / (nx - 1), Ly / (ny - 1)
    pos = {}
    for i in range(nx):
        for j in range(ny):
            x, y = i * dx, j * dy
            pos[i, j] = np.array([x, y, 0.08 * np.sin(np.pi * x / Lx) * np.sin(np.pi * y / Ly)])
            b.node(f"BODY{i}_{j}", 300.0 / (nx * ny) * (1 + 0.2 * rng.uniform(-1, 1)), DIRS)
    # out-of-plane (membrane) springs set so that the lattice's cut-off is ~700 Hz whatever the mesh:
    # the out-of-plane modes then fill the band with a density growing with frequency
    k_sh0 = 300.0 / (nx * ny) * (2 * np.pi * 700.0) ** 2 / (8 * 1.7)
    for i in range(nx):
        for j in range(ny):
            for di, dj, w in ((1, 0, 1.0), (0, 1, 1.0), (1, 1, 0.35), (1, -1, 0.35)):
                a, c = i + di, j + dj
                if 0 <= a < nx and 0 <= c < ny:
                    k_ax = 25 * k_sh0 * w * (1 + 0.2 * rng.uniform(-1, 1))
                    k_sh = k_sh0 * w * (1 + 0.2 * rng.uniform(-1, 1))
                    ids_u = [b.index[f"BODY{i}_{j}:{d}"] for d in DIRS]
                    ids_v = [b.index[f"BODY{a}_{c}:{d}"] for d in DIRS]
                    b.spring(np.eye(3), np.eye(3), ids_u, ids_v, _rod(pos[a, c] - pos[i, j], k_ax, k_sh))
    # closed cavity: the panels' out-of-plane motion changes the air volume, so the pressure at the
    # microphone is p = −κ aᵀx (κ = ρc²/V). Weak coupling: the air's stiffness on the panels is
    # neglected (a large cabin), which keeps K sparse; B is still reciprocal, with the source of
    # volume V loading the panels with κ a V.
    M, K = b.matrices()
    n = len(b.labels)
    kappa = 1.2 * 343.0**2 / 2.8  # ρc²/V of a 2.8 m³ cabin [Pa/m³]
    c_mic = np.zeros(n)
    for i in range(nx):
        for j in range(ny):
            c_mic[b.index[f"BODY{i}_{j}:+Z"]] = -kappa * dx * dy * (1 + 0.3 * np.cos(3.0 * i / nx + 2.0 * j / ny))
    return M, K, b.labels, c_mic, pos


# ---------------------------------------------------------------- the dataset


@dataclass
class RoadNoise:
    """A generated road-noise dataset (see :func:`road_noise`)."""

    size: str
    freq: np.ndarray
    A: FRF
    B: Any  # FRF, or a LazyFRF on disk (XL)
    connections: list[tuple[str, list[str], str, list[str], Connector, str]]
    exact: FRF
    B_volume_source: Any
    timings: dict[str, float] = field(default_factory=dict)
    body_channels: list[str] = field(default_factory=list)
    models: dict[str, Any] = field(default_factory=dict)
    noise: float = 0.0
    geometry: Geometry | None = None

    @property
    def interface_dofs(self) -> int:
        return sum(len(c[1]) for c in self.connections)

    def assembly(self, A: FRF | None = None, B: Any = None) -> Assembly:
        """The coupling problem: ``A`` and ``B`` (these FRFs by default) and
        the dataset's bushings and mounts."""
        asm = Assembly().add("A", self.A if A is None else A).add("B", self.B if B is None else B)
        for a, a_dofs, b, b_dofs, conn, name in self.connections:
            asm.connect(a, a_dofs, b, b_dofs, conn, name=name)
        return asm

    @property
    def compared_outputs(self) -> list[str]:
        return list(self.exact.outputs)

    @property
    def compared_inputs(self) -> list[str]:
        return list(self.exact.inputs)


#: where A's frame sits in the vehicle frame: the body's attachment search
#: looks 0.5 m off the link tips in x and y (:func:`_attachments`), and the
#: suspension hangs 0.8 m below the body panel
A_OFFSET = np.array([0.5, 0.5, -0.8])
#: the cabin microphone, above the middle of the body panel [m]
MIC_POSITION = np.array([0.9, 0.7, 0.5])


@dataclass(frozen=True)
class Geometry:
    """Where the dataset's nodes are, in one vehicle frame [m].

    ``positions`` maps ``"A/NODE"`` and ``"B/NODE"`` (the node part of the
    DoF labels, e.g. ``"A/FRLI1"``, ``"B/BODY3_2"``, ``"B/mic:reri"``) to
    ``(x, y, z)``; ``connections`` lists ``(name, "A/NODE", "B/NODE")``, one
    per bushing or mount.
    """

    positions: dict[str, np.ndarray]
    connections: list[tuple[str, str, str]]

    def position(self, label: str) -> np.ndarray:
        """The position of a DoF label ``sub/NODE:DIR`` (or a node ``sub/NODE``)."""
        key = label if label in self.positions else label.rsplit(":", 1)[0]
        if key not in self.positions:
            raise ValueError(f"no position for {label!r} in the road-noise geometry "
                             f"(nodes like {list(self.positions)[:4]})")
        return self.positions[key]


def _geometry(a_nodes: dict[str, np.ndarray], body_pos: dict, attach: dict[str, str]) -> Geometry:
    pos = {f"A/{n}": np.asarray(x, dtype=float) + A_OFFSET for n, x in a_nodes.items()}
    pos.update({f"B/BODY{i}_{j}": np.asarray(x, dtype=float) for (i, j), x in body_pos.items()})
    pos[f"B/{MIC.rsplit(':', 1)[0]}"] = MIC_POSITION.copy()
    return Geometry(pos, [(p, f"A/{p}", f"B/{b}") for p, b in attach.items()])


def geometry(size: str = "S") -> Geometry:
    """The node positions and connection points of :func:`road_noise` at
    ``size`` without generating its FRFs (cheap: no solve). The geometry does
    not depend on the seed."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {list(SIZES)}, got {size!r}")
    _lines, n_channels, n_iface = SIZES[size]
    points = _points(n_iface // 3)
    rng = np.random.default_rng(0)  # the stiffness scatter; the positions do not use it
    _m, _k, _l, tips, a_nodes = _suspension(points, rng)
    nx, ny = _body_grid(n_channels, len(points))
    body_pos = _body(nx, ny, rng)[4]
    return _geometry(a_nodes, body_pos, _attachments(points, tips, body_pos))


def _body_grid(n_channels: int, n_points: int) -> tuple[int, int]:
    nodes = int(np.ceil((n_channels + 3 * n_points + 3) / 3 * 1.15))
    nx = int(np.ceil(np.sqrt(nodes * 1.2)))
    ny = int(np.ceil(nodes / nx))
    return max(nx, 5), max(ny, 4)


def road_noise(size: str = "S", seed: int = 0, noise: float = 0.0, *, path: Any = None,
               threads: int | None = None, progress: bool = False) -> RoadNoise:
    """Generate a road-noise dataset (Chapter 7's structure) with its exact answer.

    Parameters
    ----------
    size : {"S", "M", "L", "XL"}
        lines × body channels × interface DoFs: S 512 × 50 × 12,
        M 2048 × 200 × 30, L 4096 × 1000 × 60, XL 16384 × 1000 × 120.
    seed : int
        Everything random (masses, stiffness scatter, noise) follows it.
    noise : float
        ``> 0`` adds measurement-like noise to A's and B's FRFs (relative,
        complex Gaussian of that standard deviation) and a reciprocity error
        of the same size between the square interface blocks' reciprocal
        pairs; the exact answer stays noiseless.
    path : directory, required for XL
        XL writes B to ``path/road_noise_XL_B.h5`` chunk by chunk (complex64;
        never fully in memory) and returns it as a :class:`~fbsfast.io.LazyFRF`.
    progress : show a progress bar (tqdm) for the long steps.

    Returns
    -------
    RoadNoise with ``A``, ``B`` (labelled FRFs), ``connections``,
    ``assembly()``, ``exact`` (the assembled vehicle's FRFs for the
    compared outputs — the microphone, link and strut outputs, a few body
    channels — and the two tyre-patch inputs), ``B_volume_source`` (body
    motion per volume velocity at the microphone, the reciprocal
    measurement), ``timings`` (s), ``geometry`` (node positions in the
    vehicle frame, :class:`Geometry`; also :func:`geometry` without the FRFs).
    """
    if size not in SIZES:
        raise ValueError(f"size must be one of {list(SIZES)}, got {size!r}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be >= 0, got {noise!r}")
    if size == "XL" and path is None:
        raise ValueError("size 'XL' is written to HDF5: give path= (a directory)")
    n_lines, n_channels, n_iface = SIZES[size]
    n_points = n_iface // 3
    rng = np.random.default_rng(seed)
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    freq = np.linspace(F_MAX / n_lines, F_MAX, n_lines)
    points = _points(n_points)

    # --- A: suspension and tyre, modal damping on every mode
    Ma, Ka, la, positions, a_nodes = _suspension(points, rng)
    mck_a = MCKModel(Ma, Ka, dofs=la)
    modal_a = mck_a.modal(damping=ZETA_A)
    a_iface = [f"{p}:{d}" for p in points for d in DIRS]
    a_out = list(dict.fromkeys(["FRLI1:+X", "SARL:+Z" if "SARL" in points else "GUIL:+Z", "KNUC:+Z"]
                               + TYRE_INPUTS + a_iface))
    a_in = TYRE_INPUTS + a_iface
    A = modal_a.frf(freq, a_out, a_in, threads=threads)
    t["A (modal synthesis)"] = time.perf_counter() - t0

    # --- B: body, proportional damping, cavity
    t1 = time.perf_counter()
    nx, ny = _body_grid(n_channels, n_points)
    Mb, Kb, lb, c_mic, pos = _body(nx, ny, rng)
    # Rayleigh damping: about 2 % at 60 Hz and 400 Hz
    w1, w2, z = 2 * np.pi * 60, 2 * np.pi * 400, 0.02
    alpha, beta = 2 * z * w1 * w2 / (w1 + w2), 2 * z / (w1 + w2)
    Cb = (alpha * Mb + beta * Kb).tocsc()
    mck_b = MCKModel(Mb, Kb, C=Cb, dofs=lb)
    # body attachment points: the nodes nearest the suspension's link tips, mapped onto the body corner
    attach = _attachments(points, positions, pos)
    b_iface = [f"{attach[p]}:{d}" for p in points for d in DIRS]
    taken = set(b_iface)
    candidates = [x for x in lb if x not in taken]
    pick = np.linspace(0, len(candidates) - 1, n_channels).round().astype(int)
    channels = [candidates[i] for i in pick]
    b_out = channels + b_iface
    Bq = _body_frf(mck_b, c_mic, freq, b_out, b_iface, size, path, threads, progress)
    t["B (direct solve)"] = time.perf_counter() - t1

    # --- connections
    connections = []
    for p in points:
        a_d = [f"{p}:{d}" for d in DIRS]
        b_d = [f"{attach[p]}:{d}" for d in DIRS]
        kind = _kind(p)
        if kind == "mount":
            k0 = 2.0e5 * (1 + 0.2 * rng.uniform(-1, 1))
            conn: Connector = Bushing(mount_stiffness_curve(freq, k0), freq=freq)
        else:
            conn = Spring(1e6 if kind == "parallel" else 1e5)
        connections.append(("A", a_d, "B", b_d, conn, p))

    # --- exact: the assembled model, solved directly
    t2 = time.perf_counter()
    outs_b = [MIC] + channels[:: max(1, len(channels) // 4)][:4]
    compared_out = [f"A/{x}" for x in a_out[:2]] + [f"A/{TYRE_INPUTS[0]}"] + [f"B/{x}" for x in outs_b]
    compared_in = [f"A/{x}" for x in TYRE_INPUTS]
    exact = _exact(Ma, Ka, modal_a, la, Mb, Kb, Cb, lb, c_mic, connections, freq, compared_out, compared_in, threads)
    t["exact assembly (direct solve)"] = time.perf_counter() - t2

    # the reciprocal measurement: body motion per volume velocity at the microphone
    B_volume = Bq["volume"]
    B = Bq["frf"]
    if noise > 0:
        A = _noisy(A, noise, rng)
        if size != "XL":
            B = _noisy(B, noise, rng)
    t["total"] = time.perf_counter() - t0
    return RoadNoise(size, freq, A, B, connections, exact, B_volume, t, channels,
                     {"A": mck_a, "A_modal": modal_a, "B": mck_b}, float(noise), _geometry(a_nodes, pos, attach))


def _attachments(points: list[str], tips: dict[str, np.ndarray], body_pos: dict) -> dict[str, str]:
    """Distinct body nodes for the connection points, in the rear-left corner region."""
    keys = sorted(body_pos, key=lambda ij: (ij[0] + ij[1], ij))
    used: dict[str, str] = {}
    taken: set = set()
    for p in points:
        tip = tips[p]
        best = None
        for ij in keys[: max(4 * len(points), 16)]:
            if ij in taken:
                continue
            d = np.linalg.norm(body_pos[ij][:2] - (tip[:2] + 0.5))
            if best is None or d < best[0]:
                best = (d, ij)
        taken.add(best[1])
        used[p] = f"BODY{best[1][0]}_{best[1][1]}"
    return used


def _body_frf(mck: MCKModel, c_mic: np.ndarray, freq: np.ndarray, outputs: list[str], inputs: list[str],
              size: str, path: Any, threads: int | None, progress: bool) -> dict:
    """B's FRFs by direct solve: the structural outputs and the microphone
    (``p = cᵀ x``) per unit force at the interface inputs, and — from the
    same factorisation, one more load column — the reciprocal measurement:
    body motion per volume velocity ``Q`` of a source at the microphone (it
    loads the panels with ``κ a V = −c V``, ``V = Q/(iω)``)."""
    from ..io import HDF5Writer, open_hdf5

    dof_pos = {x: k for k, x in enumerate(mck.dofs)}
    idx_out = [dof_pos[x] for x in outputs]
    rows = sorted(set(idx_out) | set(np.flatnonzero(c_mic).tolist()))
    pos = {r: k for k, r in enumerate(rows)}
    labels_out = outputs + [MIC]
    q = len(inputs)
    loads = np.zeros((mck.n, q + 1), dtype=complex)
    loads[[dof_pos[x] for x in inputs], np.arange(q)] = 1.0
    loads[:, q] = -c_mic

    def block(f: np.ndarray):
        H = mck.response(f, [mck.dofs[r] for r in rows], loads, threads=threads)  # (nf, rows, q + 1)
        mic = np.einsum("r,krq->kq", c_mic[rows], H[:, :, :q])[:, None, :]
        frf = np.concatenate([H[:, [pos[r] for r in idx_out], :q], mic], axis=1)
        volume = H[:, [pos[r] for r in idx_out], q:] / (2j * np.pi * f)[:, None, None]
        return frf, volume

    if size == "XL":
        out = Path(path) / "road_noise_XL_B.h5"
        chunk = 256  # bounded memory: a chunk of the solve is (chunk, rows, inputs + 1)
        iterator = range(0, freq.size, chunk)
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, desc="body FRFs (XL, HDF5)", unit="chunk")
        with HDF5Writer(out, freq, labels_out, inputs, dtype=np.complex64, overwrite=True) as w:
            for lo in iterator:
                sl = slice(lo, min(freq.size, lo + chunk))
                w.write(sl, block(freq[sl])[0])
        return {"frf": open_hdf5(out), "volume": None}
    # in chunks of lines: the solve's rows (outputs and every panel under the cavity) are
    # more than the outputs, so one block over all lines would double the peak memory
    data = np.empty((freq.size, len(labels_out), q), dtype=complex)
    vol = np.empty((freq.size, len(outputs), 1), dtype=complex)
    for lo in range(0, freq.size, 512):
        sl = slice(lo, min(freq.size, lo + 512))
        data[sl], vol[sl] = block(freq[sl])
    return {
        "frf": FRF.from_validated(freq, data, tuple(labels_out), tuple(inputs), "receptance"),
        "volume": FRF.from_validated(freq, vol, tuple(outputs), (MIC,), "receptance"),
    }


def _exact(Ma, Ka, modal_a: ModalModel, la, Mb, Kb, Cb, lb, c_mic, connections, freq, outputs, inputs, threads):
    """The assembled vehicle's FRFs by direct solve of its own matrices."""
    na, nb = len(la), len(lb)
    n = na + nb
    # A's damping matrix of 2.5 % modal damping on every mode: C = M Φ diag(2ζω) Φᵀ M
    phi = modal_a.shapes
    wr = 2 * np.pi * modal_a.freq_hz
    MaD = Ma.toarray()
    Ca = MaD @ phi @ np.diag(2 * ZETA_A * wr) @ phi.T @ MaD
    M = sp.block_diag([Ma, Mb]).tocsc()
    C = sp.block_diag([sp.csc_matrix(Ca), Cb]).tocsc()
    K = sp.block_diag([Ka, Kb]).tolil()
    terms = []
    ia = {x: i for i, x in enumerate(la)}
    ib = {x: na + i for i, x in enumerate(lb)}
    for _a, a_dofs, _b, b_dofs, conn, _name in connections:
        for x, y in zip(a_dofs, b_dofs):
            i, j = ia[x], ib[y]
            E = sp.csc_matrix(([1.0, -1.0, -1.0, 1.0], ([i, i, j, j], [i, j, i, j])), shape=(n, n))
            if isinstance(conn, Spring):
                k = conn.stiffness(freq[:1], [x])[0, 0]
                K[i, i] += k.real
                K[j, j] += k.real
                K[i, j] -= k.real
                K[j, i] -= k.real
            else:
                Kw = np.asarray(conn.K)
                terms.append((E, (lambda f, Kw=Kw: Kw)))
    labels = [f"A/{x}" for x in la] + [f"B/{x}" for x in lb]
    model = MCKModel(M, K.tocsc(), C=C, dofs=labels, frequency_terms=terms)
    struct_out = [x for x in outputs if not x.endswith(MIC)]
    need = list(dict.fromkeys(struct_out + [f"B/{lb[r]}" for r in np.flatnonzero(c_mic)]))
    H = model.frf(freq, need, inputs, threads=threads).data
    pos = {x: k for k, x in enumerate(need)}
    rows = []
    for x in outputs:
        if x.endswith(MIC):
            cm = np.flatnonzero(c_mic)
            rows.append(np.einsum("r,krq->kq", c_mic[cm], H[:, [pos[f"B/{lb[r]}"] for r in cm], :]))
        else:
            rows.append(H[:, pos[x], :])
    return FRF.from_validated(freq, np.stack(rows, axis=1), tuple(outputs), tuple(inputs), "receptance")


def _noisy(frf: FRF, level: float, rng: np.random.Generator) -> FRF:
    """Relative complex Gaussian noise and a reciprocity error on the square part."""
    d = frf.data * (1 + level * (rng.standard_normal(frf.data.shape) + 1j * rng.standard_normal(frf.data.shape))
                    / np.sqrt(2))
    o_pos = {x: k for k, x in enumerate(frf.outputs)}
    i_pos = {x: k for k, x in enumerate(frf.inputs)}
    common = [x for x in frf.outputs if x in i_pos]
    oi = [o_pos[x] for x in common]
    ii = [i_pos[x] for x in common]
    delta = np.triu(level * rng.standard_normal((len(common), len(common))), 1)
    scale = 1 + delta - delta.T
    d[:, np.ix_(oi, ii)[0], np.ix_(oi, ii)[1]] *= scale[None]
    return FRF.from_validated(frf.freq, d, frf.outputs, frf.inputs, frf.quantity)
