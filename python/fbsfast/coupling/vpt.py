"""Virtual point transformation (VPT): rotational DoFs from translational
sensors and impacts (van der Seijs et al., COMPDYN 2013; not in the thesis, whose §4.4 asks for the 6 × 6
point FRFs of eq. 4.56 that it gives).

Rotations cannot be measured directly, yet dropping them loses up to 75 % of
an interface's 6 × 6 FRF block (eq. 4.56) and spoils the coupling. The VPT
assumes the interface moves rigidly around a *virtual point* (VP) and fits
that motion to triaxial sensors and impacts placed around it:

- displacements: ``u = R_u q + μ`` — each channel's row of the interface
  displacement mode (IDM) matrix ``R_u`` is ``[e'ᵀ, (d' × e')ᵀ]`` for a
  sensor at ``d'`` (relative to the VP, in its frame) measuring along
  ``e'`` (see ``fbsfast-core``'s ``vpt`` module); the VP motion is the
  weighted least-squares fit ``q = T_u u``,
  ``T_u = (R_uᵀ W_u R_u)⁻¹ R_uᵀ W_u``;
- forces: the VP loads ``m = R_fᵀ f`` of the impacts ``f``; the impacts that
  produce a given ``m`` with least (weighted) effort are ``f = T_f m``,
  ``T_f = W_f R_f (R_fᵀ W_f R_f)⁻¹``;
- the VP admittance is ``Y_qm = T_u Y T_f`` on every line (a Rust batched
  product, parallel over lines).

The weights may depend on the line (:mod:`fbsfast.weighting`: from
coherence, variance, a callable of frequency): ``T_u(ω) = (R_uᵀ W_u(ω)
R_u)⁻¹ R_uᵀ W_u(ω)`` and ``T_f(ω)`` per line, a channel of weight 0 left out
of the fit on that line; weights constant over the lines keep the static
path.

Consistency (how much of the measurement the rigid IDMs explain): the
filtered responses ``F_u Y`` with ``F_u = R_u T_u`` and the filtered loads
``Y T_f R_fᵀ``; their norms relative to the measured ones per line are the
*overall* sensor/impact consistency (1 for a perfectly rigid interface and
consistent geometry) and the coherence criterion of each channel over the
band the *specific* consistency — a wrongly oriented sensor stands out.

Tables follow pyFBS's column convention (``Name``, ``Description``,
``Quantity``, ``Grouping``, ``Position_1..3``, ``Direction_1..3``) so its
users can bring their channel/impact/VP tables (CSV, a pandas DataFrame, or
a list of dicts). Rotations follow the right-hand rule (``θ × d``); channels
whose group has no virtual point are passed through unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _core
from ..data import dofs, weighting
from ..data._arrays import readable, resolve_threads
from ..data._tables import records
from ..data.frf import FRF
from .conditioning import reciprocity

RIGID = ("X", "Y", "Z", "RX", "RY", "RZ")
#: pyFBS's Description names of VP DoFs
_PYFBS_DOF = {"ux": "X", "uy": "Y", "uz": "Z", "tx": "RX", "ty": "RY", "tz": "RZ",
              "fx": "X", "fy": "Y", "fz": "Z", "mx": "RX", "my": "RY", "mz": "RZ"}
UNIT_TOL = 1e-6


# --------------------------------------------------------------------- tables
def _vector(row: Mapping[str, Any], key: str, what: str, i: int) -> np.ndarray:
    try:
        v = np.array([float(row[f"{key}_{k}"]) for k in (1, 2, 3)])
    except KeyError as exc:
        raise ValueError(f"{what} row {i}: missing column {exc.args[0]!r}") from None
    except (TypeError, ValueError):
        raise ValueError(f"{what} row {i}: {key}_1..3 must be numbers") from None
    return v


def _group(value: Any) -> str | None:
    """A grouping key as text (``1`` and ``1.0`` and ``"1"`` are one group)."""
    if value is None:
        return None
    if isinstance(value, float):
        if np.isnan(value):
            return None
        if value.is_integer():
            value = int(value)
    text = str(value).strip()
    if text.endswith(".0") and text[:-2].lstrip("-").isdigit():
        text = text[:-2]
    return text or None


@dataclass(frozen=True)
class Channels:
    """Sensor channels (or impacts): FRF labels, positions, unit directions,
    the virtual point group each belongs to (None: not transformed) and
    whether it measures a rotation (an angular sensor, or an applied moment).

    ``labels`` are matched with the FRF's outputs (or inputs) in canonical
    form; a label given reversed (``S1:-X``) flips the direction, because the
    FRF stores that channel's data in the canonical frame.
    """

    labels: tuple[str, ...]
    positions: np.ndarray
    directions: np.ndarray
    groups: tuple[str | None, ...]
    rotational: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        canon, signs = dofs.canonical(self.labels, "channel")
        n = len(canon)
        pos = np.asarray(self.positions, dtype=float)
        dirs = np.asarray(self.directions, dtype=float)
        if pos.shape != (n, 3) or dirs.shape != (n, 3):
            raise ValueError(f"positions {pos.shape} and directions {dirs.shape} must both be ({n}, 3) "
                             f"for {n} channels")
        if len(self.groups) != n:
            raise ValueError(f"{len(self.groups)} groups for {n} channels")
        rot = np.zeros(n, bool) if self.rotational is None else np.asarray(self.rotational, dtype=bool)
        if rot.shape != (n,):
            raise ValueError(f"rotational must be ({n},), got {rot.shape}")
        for i in range(n):
            if not (np.all(np.isfinite(pos[i])) and np.all(np.isfinite(dirs[i]))):
                raise ValueError(f"channel {self.labels[i]!r}: position or direction is not finite")
            norm = float(np.linalg.norm(dirs[i]))
            if abs(norm - 1.0) > UNIT_TOL:
                raise ValueError(f"channel {self.labels[i]!r}: direction {dirs[i].tolist()} is not a unit "
                                 f"vector (norm {norm:.6g}); normalise it")
        object.__setattr__(self, "labels", tuple(canon))
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "directions", dirs * signs[:, None])
        object.__setattr__(self, "groups", tuple(_group(g) for g in self.groups))
        object.__setattr__(self, "rotational", rot)

    def __len__(self) -> int:
        return len(self.labels)

    @classmethod
    def from_table(cls, table: Any, *, label: str | None = None) -> Channels:
        """From a pyFBS-style table (DataFrame, CSV path, columns mapping or
        list of dicts): ``Position_1..3``, ``Direction_1..3``, ``Grouping``,
        ``Quantity`` (``Angular …`` marks a rotational sensor) and the label
        from the column ``label`` (default ``Label`` if present, else
        ``Name``; a name that is not ``NODE:DIR`` becomes ``NAME:S``)."""
        rows = records(table, "channel table")
        if not rows:
            raise ValueError("channel table is empty")
        key = label or ("Label" if "Label" in rows[0] else "Name")
        labels, pos, dirs, groups, rot = [], [], [], [], []
        for i, r in enumerate(rows):
            if key not in r:
                raise ValueError(f"channel table row {i}: no {key!r} column (have {sorted(r)})")
            name = str(r[key]).strip()
            try:
                dofs.parse(name)
            except ValueError:
                name = f"{name}:S"
            labels.append(name)
            pos.append(_vector(r, "Position", "channel table", i))
            dirs.append(_vector(r, "Direction", "channel table", i))
            groups.append(r.get("Grouping"))
            rot.append("angular" in str(r.get("Quantity", "")).lower())
        return cls(tuple(labels), np.array(pos), np.array(dirs), tuple(groups), np.array(rot))


@dataclass(frozen=True)
class VirtualPoint:
    """A virtual point: ``name`` (its DoFs are ``name:+X`` … ``name:+RZ``),
    ``position``, ``axes`` (rows: the VP's x, y, z in global coordinates,
    orthonormal and right-handed; default global), the channel ``group`` it
    collects (default its name), the rigid ``dofs`` kept (a subset of
    ``X Y Z RX RY RZ``) and optional ``flexible`` IDMs: ``"extension"``
    (uniform stretch along x, y, z) or a callable ``f(d) -> (n, 3, k)``
    giving ``k`` extra displacement fields at the relative positions
    ``d`` (n, 3) in the VP frame; they appear as ``name:IDM1:S`` … ."""

    name: str
    position: Any
    axes: Any = None
    group: Any = None
    dofs: tuple[str, ...] = RIGID
    flexible: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"virtual point name must be a non-empty string, got {self.name!r}")
        p = np.asarray(self.position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"virtual point {self.name!r}: position must be 3 finite numbers, got {self.position!r}")
        a = np.eye(3) if self.axes is None else np.asarray(self.axes, dtype=float)
        if a.shape != (3, 3):
            raise ValueError(f"virtual point {self.name!r}: axes must be 3 × 3 (rows x, y, z), got {a.shape}")
        d = tuple(str(x).upper().lstrip("+") for x in self.dofs)
        bad = [x for x in d if x not in RIGID]
        if bad or len(set(d)) != len(d) or not d:
            raise ValueError(f"virtual point {self.name!r}: dofs must be distinct names among {RIGID}, "
                             f"got {self.dofs!r}")
        if self.flexible is not None and self.flexible != "extension" and not callable(self.flexible):
            raise ValueError(f"virtual point {self.name!r}: flexible must be 'extension', a callable or None")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "axes", a)
        object.__setattr__(self, "dofs", tuple(x for x in RIGID if x in d))
        object.__setattr__(self, "group", _group(self.name if self.group is None else self.group))

    def idm(self, ch: Channels, index: np.ndarray) -> np.ndarray:
        """The IDM matrix ``R`` ``(len(index), n_dofs)`` of channels ``index``."""
        try:
            full = _core.rigid_idms(np.ascontiguousarray(ch.positions[index]),
                                    np.ascontiguousarray(ch.directions[index]),
                                    [bool(x) for x in ch.rotational[index]],
                                    [float(x) for x in self.position],
                                    [[float(x) for x in row] for row in self.axes])
        except ValueError as exc:
            raise ValueError(f"virtual point {self.name!r}: {exc}") from None
        R = full[:, [RIGID.index(x) for x in self.dofs]]
        if self.flexible is None:
            return R
        d = (ch.positions[index] - self.position) @ self.axes.T
        e = ch.directions[index] @ self.axes.T
        if self.flexible == "extension":
            fields = np.zeros((len(index), 3, 3))
            for k in range(3):
                fields[:, k, k] = d[:, k]
        else:
            fields = np.asarray(self.flexible(d), dtype=float)
            if fields.ndim != 3 or fields.shape[:2] != (len(index), 3):
                raise ValueError(f"virtual point {self.name!r}: flexible(d) must return (n, 3, k) "
                                 f"for n = {len(index)}, got {fields.shape}")
        extra = np.einsum("nc,nck->nk", e, fields)
        extra[ch.rotational[index]] = 0.0  # a flexible field has no defined rotation here
        return np.hstack([R, extra])

    @classmethod
    def from_table(cls, table: Any, *, flexible: Any = None) -> list[VirtualPoint]:
        """Virtual points from a pyFBS VP table: rows grouped by ``Grouping``;
        the position of the group's first row, its axes from the
        ``Direction_*`` of its first three rows (global axes if fewer), its
        DoFs from ``Description`` (``ux`` … ``tz`` or ``fx`` … ``mz``); the
        name from a ``Node`` column, else ``VP<Grouping>``."""
        rows = records(table, "virtual point table")
        groups: dict[str, list[dict[str, Any]]] = {}
        for i, r in enumerate(rows):
            g = _group(r.get("Grouping"))
            if g is None:
                raise ValueError(f"virtual point table row {i}: no Grouping")
            groups.setdefault(g, []).append(r)
        out = []
        for g, rs in groups.items():
            pos = _vector(rs[0], "Position", "virtual point table", 0)
            axes = None
            if len(rs) >= 3:
                axes = np.array([_vector(r, "Direction", "virtual point table", i) for i, r in enumerate(rs[:3])])
                if not np.allclose(axes @ axes.T, np.eye(3), atol=UNIT_TOL):
                    axes = None  # pyFBS tables often list DoF directions, not a frame
            desc = [str(r.get("Description", "")).strip().lower() for r in rs]
            d = tuple(dict.fromkeys(_PYFBS_DOF[x] for x in desc if x in _PYFBS_DOF)) or RIGID
            name = str(rs[0].get("Node") or f"VP{g}")
            out.append(cls(name, pos, axes, g, d, flexible))
        return out


# ----------------------------------------------------------------- transform
def _weights(W: Any, labels: Sequence[str], what: str) -> np.ndarray | None:
    """``W`` as an ``(n, n)`` matrix (None: identity). Accepts a vector of
    per-channel weights, a label → weight mapping or a full matrix."""
    n = len(labels)
    if W is None:
        return None
    if isinstance(W, Mapping):
        canon = {dofs.parse(k, f"{what} label").label: float(v) for k, v in W.items()}
        unknown = [k for k in canon if k not in labels]
        if unknown:
            raise ValueError(f"{what}: no channel {unknown[0]!r}{dofs.closest(unknown[0], labels)}")
        w = np.array([canon.get(x, 1.0) for x in labels])
        W = np.diag(w)
    W = np.asarray(W, dtype=float)
    if W.ndim == 1:
        W = np.diag(W)
    if W.shape != (n, n) or not np.all(np.isfinite(W)):
        raise ValueError(f"{what} must be ({n},) weights or an ({n}, {n}) matrix of finite values, got {W.shape}")
    if not np.allclose(W, W.T) or np.linalg.eigvalsh(W).min() < 0:
        raise ValueError(f"{what} must be symmetric positive semi-definite")
    return W


def _line_weights(W: Any, labels: Sequence[str], used: np.ndarray, what: str) -> tuple[Any, np.ndarray | None]:
    """Split ``W`` into a static weighting (for :func:`_weights`) or per-line
    channel weights ``(n_lines, n)``: a :class:`~fbsfast.weighting.LineWeights`
    (it must weigh the channels ``used`` by a virtual point; passed-through
    ones it lacks weigh 1) or a 2-D array that is not ``(n, n)`` (an
    ``(n, n)`` array is today's full matrix). Per-line weights equal on every
    line become the static vector of their first line — the fast path, with
    the same numbers."""
    if isinstance(W, weighting.LineWeights):
        have = [i for i, x in enumerate(labels) if x in set(W.labels)]
        need = [labels[i] for i in used]
        sub = weighting.for_channels(W, need, what=what)  # names a used channel without weights
        w = np.ones((W.n_lines, len(labels)))
        w[:, used] = sub
        rest = [i for i in have if i not in set(used.tolist())]
        if rest:
            w[:, rest] = W.sel([labels[i] for i in rest]).values
    elif W is not None and not isinstance(W, Mapping) and np.ndim(W) == 2 and np.shape(W) != (len(labels),) * 2:
        w = weighting.for_channels(W, labels, what=what)
    else:
        return W, None
    if np.all(w == w[:1]):
        return np.array(w[0]), None
    return None, np.asarray(w)


def _weighted_pinv_lines(R: np.ndarray, w: np.ndarray, rcond: float, vp: str, what: str,
                         labels: Sequence[str], freq: np.ndarray | None) -> np.ndarray:
    """``(Rᵀ W(ω) R)⁻¹ Rᵀ W(ω)`` on every line for diagonal weights ``w``
    ``(n_lines, n)``: ``(n_lines, k, n)``. The systems are k × k (k ≤ 6 plus
    flexible IDMs) per line: formed and solved by vectorised numpy over the
    stack (small glue, no Python loop over lines); the products with the FRFs
    run in Rust (``_core.predict``)."""
    n, k = R.shape
    G = np.einsum("ck,lc,cj->lkj", R, w, R)
    RW = R.T[None, :, :] * w[:, None, :]
    s = np.linalg.svd(G, compute_uv=False) if k else np.zeros((w.shape[0], 0))
    rank = np.sum(s > rcond * s[:, :1], axis=1) * (s[:, 0] > 0) if k else np.zeros(w.shape[0], int)
    low = np.flatnonzero(rank < k)
    if low.size:
        line = int(low[0])
        at = f"line {line}" + (f" ({freq[line]:g} Hz)" if freq is not None else "")
        kept = [labels[i] for i in np.flatnonzero(w[line] > 0)]
        raise ValueError(
            f"virtual point {vp!r}: on {at} the weights leave {len(kept)} {what} with weight > 0 "
            f"({', '.join(kept[:8])}{', …' if len(kept) > 8 else ''}), which determine only {int(rank[line])} "
            f"of its {k} IDMs ({low.size} such lines); at least {k} independent {what} must keep a weight > 0"
        )
    return np.linalg.solve(G, RW)


def _weighted_pinv(R: np.ndarray, W: np.ndarray | None, rcond: float, vp: str, what: str,
                   labels: Sequence[str]) -> np.ndarray:
    """``(Rᵀ W R)⁻¹ Rᵀ W`` with a rank check naming the virtual point."""
    n, k = R.shape
    G = R.T @ R if W is None else R.T @ W @ R
    s = np.linalg.svd(G, compute_uv=False) if k else np.zeros(0)
    rank = int(np.sum(s > rcond * s[0])) if k and s[0] > 0 else 0
    if rank < k:
        raise ValueError(
            f"virtual point {vp!r}: its {n} {what} ({', '.join(labels[:8])}{', …' if n > 8 else ''}) determine "
            f"only {rank} of its {k} IDMs — the geometry is rank-deficient (too few {what}, or all on one "
            f"line / in one direction); at least {k} independent {what} are needed"
        )
    RW = R.T if W is None else R.T @ W
    return np.linalg.solve(G, RW)


@dataclass(frozen=True)
class _Side:
    """One side (outputs or inputs) of a transformation."""

    vp_labels: list[str]          # transformed DoFs, VP by VP
    grouped: np.ndarray           # channel indices (table order) of every VP, concatenated
    T: np.ndarray                 # block-diagonal (n_vp_dofs, len(grouped)): T_u, or T_fᵀ
    F: np.ndarray                 # block-diagonal filter (len(grouped), len(grouped))
    blocks: dict[str, tuple[slice, slice]]  # VP name -> (rows of T, columns of T)
    passed: np.ndarray            # channel indices passed through
    R: dict[str, np.ndarray]
    freq: np.ndarray | None = None  # the lines of per-line weights (when known)
    n_lines: int | None = None      # the number of lines of per-line weights
    # per-line weights: VP name -> stacks T (n_lines, dofs, channels) and F (n_lines, channels, channels);
    # T and F above are then empty (a block-diagonal stack would hold mostly zeros)
    T_lines: dict[str, np.ndarray] | None = None
    F_lines: dict[str, np.ndarray] | None = None

    @property
    def per_line(self) -> bool:
        return self.T_lines is not None

    def T_of(self, name: str) -> np.ndarray:
        """``T`` of one virtual point: ``(dofs, channels)`` or, per line, ``(n_lines, dofs, channels)``."""
        if self.T_lines is not None:
            return self.T_lines[name]
        r, c = self.blocks[name]
        return self.T[r, c]

    def F_of(self, name: str) -> np.ndarray:
        """The filter ``R T`` of one virtual point (per line where the weights are)."""
        if self.F_lines is not None:
            return self.F_lines[name]
        _, c = self.blocks[name]
        return self.F[c, c]

    def check_lines(self, n_lines: int, freq: np.ndarray | None, what: str) -> None:
        """The data's lines are the weights' lines."""
        if not self.per_line:
            return
        if n_lines != self.n_lines:
            raise ValueError(f"{what}: the FRF has {n_lines} lines, its per-line weights {self.n_lines}")
        if freq is not None and self.freq is not None and not np.allclose(freq, self.freq, rtol=1e-9, atol=0):
            k = int(np.flatnonzero(~np.isclose(freq, self.freq, rtol=1e-9, atol=0))[0])
            raise ValueError(f"{what}: the FRF's line {k} is {freq[k]:g} Hz, the weights' {self.freq[k]:g} Hz")


def _side(ch: Channels, points: Sequence[VirtualPoint], W: Any, rcond: float, what: str,
          flip: bool = False) -> _Side:
    name = f"W{'u' if what == 'sensor channels' else 'f'}"
    by_group: dict[str, VirtualPoint] = {}
    for p in points:
        if p.group in by_group:
            raise ValueError(f"virtual points {by_group[p.group].name!r} and {p.name!r} share the group {p.group!r}")
        by_group[p.group] = p
    freq = W.freq if isinstance(W, weighting.LineWeights) else None
    used = np.array([i for i, g in enumerate(ch.groups) if g is not None and g in by_group], dtype=np.intp)
    W, lines = _line_weights(W, ch.labels, used, name)
    Wm = _weights(W, ch.labels, name)
    vp_labels: list[str] = []
    grouped: list[np.ndarray] = []
    Ts, Fs, Rs, blocks = [], [], {}, {}
    r0 = c0 = 0
    groups = np.array([g if g is not None else "" for g in ch.groups], dtype=object)
    for g, p in by_group.items():
        idx = np.flatnonzero(groups == g)
        if idx.size == 0:
            raise ValueError(f"virtual point {p.name!r}: no {what} in its group {g!r} "
                             f"(groups present: {sorted(set(x for x in ch.groups if x))})")
        R = p.idm(ch, idx)
        if flip:  # pyFBS's sign of the rotations (see VPT's `rotations`)
            R = R * np.array([-1.0 if x.startswith('R') else 1.0 for x in p.dofs] + [1.0] * (R.shape[1] - len(p.dofs)))
        if lines is None:
            Wg = None if Wm is None else Wm[np.ix_(idx, idx)]
            T = _weighted_pinv(R, Wg, rcond, p.name, what, [ch.labels[i] for i in idx])
        else:
            T = _weighted_pinv_lines(R, lines[:, idx], rcond, p.name, what, [ch.labels[i] for i in idx], freq)
        labels = ([f"{p.name}:+{x}" for x in p.dofs]
                  + [f"{p.name}:IDM{j + 1}:S" for j in range(R.shape[1] - len(p.dofs))])
        vp_labels += labels
        grouped.append(idx)
        Ts.append(T)
        Fs.append(R @ T)
        Rs[p.name] = R
        blocks[p.name] = (slice(r0, r0 + T.shape[-2]), slice(c0, c0 + T.shape[-1]))
        r0 += T.shape[-2]
        c0 += T.shape[-1]
    from scipy.linalg import block_diag

    g_idx = np.concatenate(grouped) if grouped else np.zeros(0, np.intp)
    passed = np.setdiff1d(np.arange(len(ch)), g_idx)
    if lines is None:
        return _Side(vp_labels, g_idx, block_diag(*Ts) if Ts else np.zeros((0, 0)),
                     block_diag(*Fs) if Fs else np.zeros((0, 0)), blocks, passed, Rs)
    # per-line weights: one stack per virtual point
    empty = np.zeros((0, 0))
    return _Side(vp_labels, g_idx, empty, empty, blocks, passed, Rs, freq, lines.shape[0],
                 dict(zip(blocks, Ts)), dict(zip(blocks, Fs)))


def _positions(frf_labels: Sequence[str], ch: Channels, what: str) -> np.ndarray:
    """Index of every table channel in the FRF's outputs/inputs."""
    pos = {x: i for i, x in enumerate(frf_labels)}
    out = []
    for lab in ch.labels:
        if lab not in pos:
            raise ValueError(f"the FRF has no {what} {lab!r}{dofs.closest(lab, list(frf_labels))}")
        out.append(pos[lab])
    return np.array(out, dtype=np.int64)


def _sandwich(y: np.ndarray, rows, left, cols, right, threads: int, rows_passed=None,
              cols_passed=None) -> np.ndarray:
    """``L · y[rows, cols] · R`` per line (Rust), with optional passed-through rows/columns."""
    c = lambda m: None if m is None else np.ascontiguousarray(m, dtype=complex)  # noqa: E731
    i = lambda v: None if v is None else np.asarray(v, np.int64)  # noqa: E731
    return _core.sandwich(y, i(rows), c(left), i(cols), c(right), threads, i(rows_passed), i(cols_passed))


def _left(y: np.ndarray, rows: np.ndarray, side: _Side, cols: np.ndarray, threads: int) -> np.ndarray:
    """``[T · y[rows[grouped], cols]; y[rows[passed], cols]]`` per line:
    one sandwich for a static ``T``; with per-line weights, per virtual point
    a gather and the batched product ``_core.predict`` (Rust, over lines)."""
    if not side.per_line:
        return _sandwich(y, rows[side.grouped], side.T, cols, None, threads, rows[side.passed], None)
    parts = [_core.predict(np.ascontiguousarray(side.T_lines[name], dtype=complex),
                           _sandwich(y, rows[side.grouped[c]], None, cols, None, threads), False, threads)
             for name, (_, c) in side.blocks.items()]
    if len(side.passed):
        parts.append(_sandwich(y, rows[side.passed], None, cols, None, threads))
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)


def _right(m: np.ndarray, side: _Side, threads: int) -> np.ndarray:
    """``[m[:, :, :n] · Tᵀ, m[:, :, n:]]`` per line, the first ``n`` columns
    of ``m`` being the side's grouped channels (``Tᵀ``: the side's ``T_f``)."""
    n = len(side.grouped)
    if not side.per_line:
        rows = np.arange(m.shape[1])
        return _sandwich(m, rows, None, np.arange(n), side.T.T, threads, None, np.arange(n, m.shape[2]))
    parts = [_core.predict(m[:, :, c], np.ascontiguousarray(np.swapaxes(side.T_lines[name], 1, 2), dtype=complex),
                           False, threads)
             for name, (_, c) in side.blocks.items()]
    if n < m.shape[2]:
        parts.append(m[:, :, n:])
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=2)


def _operator(side: _Side, n_channels: int) -> np.ndarray:
    """``[T scattered on the grouped channels; a 1 per passed channel]`` (per line where ``T`` is)."""
    nv = len(side.vp_labels)
    shape = (nv + len(side.passed), n_channels)
    A = np.zeros(shape if not side.per_line else (side.n_lines,) + shape, dtype=complex)
    if side.per_line:
        for name, (r, c) in side.blocks.items():
            A[:, r, side.grouped[c]] = side.T_lines[name]
    else:
        A[:nv, side.grouped] = side.T
    for k, ch in enumerate(side.passed):
        A[..., nv + k, ch] = 1.0
    return A


def _transposed(T: np.ndarray) -> np.ndarray:
    """``Tᵀ`` of a matrix, or of every matrix of a stack."""
    return T.T if T.ndim == 2 else np.swapaxes(T, 1, 2)


class VPT:
    """The virtual point transformation of sensor ``channels`` and ``impacts``.

    Parameters
    ----------
    channels, impacts : Channels or a table (see :meth:`Channels.from_table`)
        The FRF's outputs (sensors) and inputs (impacts) with their geometry;
        each belongs to the virtual point of its group, or to none (passed
        through unchanged).
    points : VirtualPoint, a sequence of them, or a pyFBS VP table
        The virtual points of the sensors.
    impact_points : as ``points``, optional
        The virtual points of the impacts (default: the same points).
    Wu, Wf : optional
        Weights of the sensor / impact channels: per-channel weights, a
        ``label -> weight`` mapping, or a full matrix (default identity) —
        the same on every line; or **per-line** channel weights: a
        :class:`~fbsfast.weighting.LineWeights` (its channels picked by
        label, its lines checked against the FRF's) or an ``(n_lines,
        n_channels)`` array in table order (an ``(n, n)`` array stays a full
        matrix: wrap per-line weights with as many lines as channels in
        ``LineWeights``). Per-line weights give ``T_u(ω) = (R_uᵀ W(ω)
        R_u)⁻¹ R_uᵀ W(ω)`` (and ``T_f(ω)``) on every line, the consistency
        indicators filtered with them; a weight of 0 drops the channel on
        that line. Per-line weights equal on every line are the static
        weights of their first line (same code, same numbers).
    rcond : float
        Relative threshold of the rank check of ``Rᵀ W R``.
    rotations : {"right-hand", "pyfbs"}
        ``"right-hand"`` (default): rotations and moments by the right-hand
        rule (``u = t + θ × d``), as an FE model's rotational DoFs (tested).
        ``"pyfbs"``: the sign pyFBS's ``VPT.py`` uses (its IDMs take the
        relative position as VP − channel, which negates rotations and
        moments), to reproduce a pyFBS user's numbers; couplings through
        virtual points are the same either way.

    Attributes
    ----------
    Ru, Rf : dict
        VP name -> IDM matrix.
    Tu, Tf : dict
        VP name -> ``T_u`` ``(dofs, channels)`` and ``T_f`` ``(impacts, dofs)``
        (with per-line weights, stacks ``(n_lines, dofs, channels)`` and
        ``(n_lines, impacts, dofs)``).
    output_labels, input_labels : list of str
        The labels of :meth:`transform`'s result.
    """

    def __init__(self, channels: Any, impacts: Any, points: Any, impact_points: Any = None, *,
                 Wu: Any = None, Wf: Any = None, rcond: float = 1e-10, rotations: str = "right-hand"):
        self.channels = channels if isinstance(channels, Channels) else Channels.from_table(channels)
        self.impacts = impacts if isinstance(impacts, Channels) else Channels.from_table(impacts)
        self.points = _points(points)
        self.impact_points = self.points if impact_points is None else _points(impact_points)
        if rotations not in ("right-hand", "pyfbs"):
            raise ValueError(f"rotations must be 'right-hand' or 'pyfbs', got {rotations!r}")
        flip = rotations == "pyfbs"
        self._u = _side(self.channels, self.points, Wu, rcond, "sensor channels", flip)
        self._f = _side(self.impacts, self.impact_points, Wf, rcond, "impacts", flip)
        self.output_labels = self._u.vp_labels + [self.channels.labels[i] for i in self._u.passed]
        self.input_labels = self._f.vp_labels + [self.impacts.labels[i] for i in self._f.passed]

    # matrices per VP, for inspection and for pyFBS users
    @property
    def Ru(self) -> dict[str, np.ndarray]:
        return dict(self._u.R)

    @property
    def Rf(self) -> dict[str, np.ndarray]:
        return dict(self._f.R)

    @property
    def Tu(self) -> dict[str, np.ndarray]:
        return {k: self._u.T_of(k).copy() for k in self._u.blocks}

    @property
    def Tf(self) -> dict[str, np.ndarray]:
        return {k: _transposed(self._f.T_of(k)).copy() for k in self._f.blocks}

    @property
    def per_line(self) -> bool:
        """Whether the weights (``Wu`` or ``Wf``) depend on the line."""
        return self._u.per_line or self._f.per_line

    def __repr__(self) -> str:
        return (f"VPT({len(self.points)} sensor VPs, {len(self.impact_points)} impact VPs; "
                f"{len(self.channels)} channels -> {len(self.output_labels)} outputs, "
                f"{len(self.impacts)} impacts -> {len(self.input_labels)} inputs"
                f"{'; per-line weights' if self.per_line else ''})")

    def _data(self, frf: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, FRF | None]:
        """The stack, and where the table's channels / impacts are in it."""
        if isinstance(frf, FRF):
            rows = _positions(frf.outputs, self.channels, "output")
            cols = _positions(frf.inputs, self.impacts, "input")
            self._u.check_lines(frf.n_lines, frf.freq, "Wu")
            self._f.check_lines(frf.n_lines, frf.freq, "Wf")
            return readable(frf.data), rows, cols, frf
        y = np.asarray(frf)
        if y.ndim != 3 or y.shape[1:] != (len(self.channels), len(self.impacts)):
            raise ValueError(f"FRF array must be (n_lines, {len(self.channels)} channels, {len(self.impacts)} "
                             f"impacts) in table order, got {y.shape}")
        self._u.check_lines(y.shape[0], None, "Wu")
        self._f.check_lines(y.shape[0], None, "Wf")
        y = readable(y.astype(complex, copy=False))
        return y, np.arange(y.shape[1]), np.arange(y.shape[2]), None

    def operators(self) -> tuple[np.ndarray, np.ndarray]:
        """The transformation as two matrices in table order, ``(A_u, A_f)``
        with ``transform(Y) = A_u Y A_fᵀ`` for ``Y`` ``(channels, impacts)``:
        ``A_u`` ``(len(output_labels), len(channels))`` holds ``T_u`` of
        every virtual point and a 1 per passed-through channel (``A_f`` the
        same with ``T_fᵀ``); with per-line weights, stacks ``(n_lines, ·, ·)``
        (for a linear propagation, :func:`fbsfast.uncertainty.propagate_vpt`)."""
        return _operator(self._u, len(self.channels)), _operator(self._f, len(self.impacts))

    def transform(self, frf: Any, *, threads: int | None = None) -> FRF | np.ndarray:
        """``Y_qm = T_u Y T_f`` on every line: the FRF at the virtual points'
        DoFs (channels without a VP passed through). An :class:`FRF` gives a
        labelled FRF (outputs :attr:`output_labels`, inputs
        :attr:`input_labels`); an array ``(n_lines, channels, impacts)`` in
        table order gives an array."""
        y, rows, cols, src = self._data(frf)
        th = resolve_threads(threads)
        u, f = self._u, self._f
        ru, rp = rows[u.grouped], rows[u.passed]
        cf, cp = cols[f.grouped], cols[f.passed]
        if not (u.per_line or f.per_line):
            # one Rust pass: [[T_u Y T_f, T_u Y], [Y T_f, Y]] over the VP / passed blocks
            out = _sandwich(y, ru, u.T, cf, f.T.T, th, rp, cp)
        else:
            # per-line T_u(ω) and/or T_f(ω): the rows, then the columns, each in Rust
            m = _left(y, rows, u, np.concatenate([cf, cp]), th)
            out = _right(m, f, th)
        if src is None:
            return out
        return FRF.from_validated(src.freq, out, tuple(self.output_labels), tuple(self.input_labels), src.quantity)

    def transform_inputs(self, frf: FRF, *, threads: int | None = None) -> FRF:
        """``Y T_f`` on every line: only the inputs (impacts, or the forces of
        an inversion) at the virtual points' DoFs, every output passed
        through — the transfer paths from VP loads, e.g. for blocked forces
        identified at virtual points (:func:`fbsfast.tpa.blocked_forces`)."""
        if not isinstance(frf, FRF):
            raise ValueError(f"transform_inputs needs a labelled FRF, got {type(frf).__name__}")
        cols = _positions(frf.inputs, self.impacts, "input")
        f = self._f
        f.check_lines(frf.n_lines, frf.freq, "Wf")
        rows = np.arange(len(frf.outputs))
        th = resolve_threads(threads)
        if f.per_line:
            m = _sandwich(readable(frf.data), rows, None, np.concatenate([cols[f.grouped], cols[f.passed]]), None, th)
            out = _right(m, f, th)
        else:
            empty = np.zeros((0, 0), dtype=complex)
            out = _sandwich(readable(frf.data), rows[:0], empty, cols[f.grouped], f.T.T, th, rows, cols[f.passed])
        return FRF.from_validated(frf.freq, out, tuple(frf.outputs), tuple(self.input_labels), frf.quantity)

    def consistency(self, frf: Any, *, threads: int | None = None) -> dict[str, VPConsistency]:
        """Sensor and impact consistency per virtual point (and the
        reciprocity of each transformed driving-point block); see
        :class:`VPConsistency`."""

        y, rows, cols, _ = self._data(frf)
        th = resolve_threads(threads)
        out: dict[str, VPConsistency] = {}
        names = list(dict.fromkeys([p.name for p in self.points] + [p.name for p in self.impact_points]))
        Yvp = None
        for name in names:
            s_all = s_one = i_all = i_one = None
            if name in self._u.blocks:
                _, cs = self._u.blocks[name]
                sel = rows[self._u.grouped[cs]]
                F = self._u.F_of(name)  # R_u T_u, per line with per-line weights
                meas = _sandwich(y, sel, None, cols, None, th)
                filt = _sandwich(y, sel, F, cols, None, th) if F.ndim == 2 else \
                    _core.predict(np.ascontiguousarray(F, dtype=complex), meas, False, th)
                s_all, s_one = _ratio(filt, meas, axis=(1, 2)), _coherence(filt, meas, axis=(0, 2))
            if name in self._f.blocks:
                _, cs = self._f.blocks[name]
                sel = cols[self._f.grouped[cs]]
                F = self._f.F_of(name)  # R_f T_f   (impacts × impacts); the filtered loads are Y (R_f T_f)ᵀ
                meas = _sandwich(y, rows, None, sel, None, th)
                filt = _sandwich(y, rows, None, sel, F.T, th) if F.ndim == 2 else \
                    _core.predict(meas, np.ascontiguousarray(_transposed(F), dtype=complex), False, th)
                i_all, i_one = _ratio(filt, meas, axis=(1, 2)), _coherence(filt, meas, axis=(0, 1))
            recip = rel = None
            if name in self._u.blocks and name in self._f.blocks:
                if Yvp is None:
                    Yvp = self.transform(frf, threads=th)
                    Yvp = Yvp.data if isinstance(Yvp, FRF) else Yvp
                ro, _ = self._u.blocks[name]
                ri, _ = self._f.blocks[name]
                D = Yvp[:, ro, ri]
                if D.shape[1] == D.shape[2] and D.shape[1] > 1:
                    recip = reciprocity(np.ascontiguousarray(D), threads=th)
                    rel = _ratio(D - np.swapaxes(D, 1, 2), D, axis=(1, 2))
            chans = [self.channels.labels[i] for i in self._u.grouped[self._u.blocks[name][1]]] \
                if name in self._u.blocks else []
            imps = [self.impacts.labels[i] for i in self._f.grouped[self._f.blocks[name][1]]] \
                if name in self._f.blocks else []
            out[name] = VPConsistency(name, s_all, s_one, chans, i_all, i_one, imps, recip, rel)
        return out


def _points(points: Any) -> list[VirtualPoint]:
    if isinstance(points, VirtualPoint):
        return [points]
    if isinstance(points, (list, tuple)) and all(isinstance(p, VirtualPoint) for p in points):
        if not points:
            raise ValueError("no virtual point given")
        names = [p.name for p in points]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicated virtual point names: {sorted({n for n in names if names.count(n) > 1})}")
        return list(points)
    return VirtualPoint.from_table(points)


def _ratio(a: np.ndarray, b: np.ndarray, axis) -> np.ndarray:
    num = np.sqrt(np.sum(np.abs(a) ** 2, axis=axis))
    den = np.sqrt(np.sum(np.abs(b) ** 2, axis=axis))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.where(num > 0, np.inf, 1.0))


def _coherence(a: np.ndarray, b: np.ndarray, axis) -> np.ndarray:
    """pyFBS's coherence criterion ``Σ|a + b|² / (2 Σ(|a|² + |b|²))``."""
    s = np.sum(np.abs(a + b) ** 2, axis=axis)
    t = 2 * np.sum(np.abs(a) ** 2 + np.abs(b) ** 2, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(t > 0, s / np.where(t > 0, t, 1.0), 1.0)


@dataclass(frozen=True)
class VPConsistency:
    """How well the rigid IDMs of one virtual point explain the measurement.

    - ``sensor_overall`` ``(n_lines,)``: ``‖F_u Y‖ / ‖Y‖`` over the VP's
      channels and every input (1: the channels move as a rigid body);
    - ``sensor_specific`` ``(n_channels,)``: per channel, the coherence
      criterion of filtered and measured responses over all lines and inputs
      (a wrongly placed or oriented sensor drops well below 1);
    - ``impact_overall`` / ``impact_specific``: the same for the impacts,
      from the filtered loads ``Y T_f R_fᵀ``;
    - ``reciprocity``: :class:`~fbsfast.Reciprocity` of the transformed
      driving-point block ``Y_qm`` of this VP, and ``asymmetry``
      ``(n_lines,)`` ``‖Y_qm − Y_qmᵀ‖ / ‖Y_qm‖`` (None without both sides).
    """

    name: str
    sensor_overall: np.ndarray | None
    sensor_specific: np.ndarray | None
    channels: list[str]
    impact_overall: np.ndarray | None
    impact_specific: np.ndarray | None
    impacts: list[str]
    reciprocity: Any
    asymmetry: np.ndarray | None

    def worst_channels(self, n: int = 3) -> list[tuple[str, float]]:
        """The ``n`` channels (then impacts) with the lowest specific consistency."""
        items = list(zip(self.channels, [] if self.sensor_specific is None else self.sensor_specific.tolist()))
        items += list(zip(self.impacts, [] if self.impact_specific is None else self.impact_specific.tolist()))
        return sorted(items, key=lambda t: t[1])[:n]


def rigid_frf(vpt: VPT, Q: Any) -> np.ndarray:
    """Channel FRFs of a perfectly rigid interface: ``R_u Q R_fᵀ`` per line
    for VP admittances ``Q`` ``(n_lines, vp outputs, vp inputs)`` (the VP
    blocks only; for tests and for checking a measurement set-up)."""
    Q = np.asarray(Q, dtype=complex)
    from scipy.linalg import block_diag

    Ru = block_diag(*[vpt._u.R[p] for p in vpt._u.blocks])
    Rf = block_diag(*[vpt._f.R[p] for p in vpt._f.blocks])
    if Q.ndim != 3 or Q.shape[1:] != (Ru.shape[1], Rf.shape[1]):
        raise ValueError(f"Q must be (n_lines, {Ru.shape[1]}, {Rf.shape[1]}), got {Q.shape}")
    y = np.zeros((Q.shape[0], len(vpt.channels), len(vpt.impacts)), complex)
    r, c = np.ix_(vpt._u.grouped, vpt._f.grouped)
    y[:, r, c] = Ru @ Q @ Rf.T
    return y


@dataclass(frozen=True)
class ForceCells:
    """Force cells under a contact patch and the resultant load they give
    at a point (§7.4: three cells in a triangle under the tyre give ``Fz``
    and the moment ``RX`` at the patch).

    ``cells``: the cells as :class:`Channels` (FRF labels of the measured
    forces, positions, unit directions); ``point``: a :class:`VirtualPoint`
    whose ``dofs`` are the resultant components wanted (e.g. ``("Z",
    "RX")``). The resultant is the transpose of the rigid IDMs — the load
    power-conjugate to the point's rigid motion,

    ``F = Σ_c e_c f_c``,  ``M = Σ_c (r_c − r₀) × e_c f_c``  (in the point's axes),

    the same transformation the VPT applies to forces, here to *measured*
    forces. Only measured components contribute: ask for resultant DoFs
    the cells determine (Z forces give ``Z``, ``RX``, ``RY``; ``X`` forces
    ``X``, ``RY``, ``RZ``). :meth:`transform` applies it to an FRF whose
    outputs (or, with reciprocity, eq. 4.37, inputs) are the cell forces.
    """

    cells: Channels
    point: VirtualPoint

    def matrix(self) -> np.ndarray:
        """``Rᵀ`` ``(len(point.dofs), n_cells)``: resultant = ``Rᵀ f``."""
        R = self.point.idm(self.cells, np.arange(len(self.cells)))
        if np.any(self.cells.rotational):
            raise ValueError("force cells measure forces: no channel may be rotational")
        zero = np.flatnonzero(np.all(np.abs(R) < 1e-12, axis=0))
        if zero.size:
            raise ValueError(f"no cell contributes to {self.point.name}:+{self.point.dofs[zero[0]]} "
                             "(a component the cells do not measure)")
        return R.T

    @property
    def labels(self) -> list[str]:
        """The resultant's labels ``point:+Z`` …"""
        return [f"{self.point.name}:+{d}" for d in self.point.dofs]

    def transform(self, frf: FRF, side: str = "outputs") -> FRF:
        """The FRF with the cell forces on ``side`` replaced by the resultant."""
        if side not in ("outputs", "inputs"):
            raise ValueError(f"side must be 'outputs' or 'inputs', got {side!r}")
        if not isinstance(frf, FRF):
            raise ValueError("transform needs an fbsfast.FRF labelled with the cells")
        labels = frf.outputs if side == "outputs" else frf.inputs
        idx = dofs.index_of(list(labels), list(self.cells.labels), "force cell")
        T = self.matrix()
        if side == "outputs":
            data = np.einsum("dc,kcq->kdq", T, frf.data[:, idx, :])
            return FRF.from_validated(frf.freq, data, tuple(self.labels), frf.inputs, frf.quantity)
        data = np.einsum("kpc,dc->kpd", frf.data[:, :, idx], T)
        return FRF.from_validated(frf.freq, data, frf.outputs, tuple(self.labels), frf.quantity)


__all__ = ["Channels", "VirtualPoint", "VPT", "VPConsistency", "rigid_frf", "ForceCells"]
