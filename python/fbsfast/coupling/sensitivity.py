"""Connector parameters: variant sweeps and analytic sensitivities of a
coupled FRF (Ch. 7.5; the stiffness/damping sensitivities of
the vehicle-sensitivity paper).

The coupled FRF in kernel form (eq. 4.12 with eq. 4.1's ``K⁻¹``) is, per line,
``Y_C = D − x (Cc + Γ)⁻¹ y`` with ``Γ = K⁻¹`` the connectors' flexibility.
Only ``Γ`` depends on the connectors, so

- a **sweep** gathers ``Cc``, ``x``, ``y``, ``D`` once and solves
  ``Cc + Γ_v`` for every (variant, line) in one Rust call;
- the **sensitivity** to a connector parameter ``θ`` reuses one
  factorisation per line: with ``Z = (Cc + Γ)⁻¹``, ``a = x Z`` and
  ``b = Z y``, ``∂Y_C/∂θ = a (∂Γ/∂θ) b`` and ``∂Γ/∂θ = −Γ (∂K/∂θ) Γ`` —
  no finite differences. A component parameter (the modal damping of a
  :class:`~fbsfast.ModalModel` component) changes the blocks instead:
  ``∂Y_C = ∂D − ∂x b − a ∂y + a ∂Cc b``, where the ``∂`` blocks are the
  (linear) blocks of the component's FRF derivative.

Parameters are named like the job file's variants:

- ``stiffness.C`` — the stiffness ``k`` of every pair of the
  :class:`~fbsfast.Spring` connection ``C``; ``stiffness.C.X`` of its
  ``X`` pair only (``K = k (1 + iη)``);
- ``loss_factor.C`` / ``loss_factor.C.X`` — the structural loss factor ``η``;
- ``damper.C`` / ``mass.C`` (``.X``) — the viscous damper ``c`` and the
  dynamic mass ``m`` of a Spring: ``K = k(1 + iη) + iωc − ω²m``, so
  ``∂K/∂c = iω`` and ``∂K/∂m = −ω²`` (the ``iω∂C`` and ``−ω²∂M`` terms of
  eq. 20 of the vehicle-sensitivity paper);
- ``scale.C`` — a factor ``s`` on the whole stiffness of any connection
  (a ``K(ω)`` bushing, a full matrix): ``K = s K₀``;
- ``damping.S`` — one modal viscous damping ratio for every mode of the
  component ``S`` (needs its :class:`~fbsfast.ModalModel`, ``models={"S": …}``).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import _core
from ..data import dofs
from ..data._arrays import readable
from ..data._scaled import mean_ratio
from ..data._scaled import rms as scaled_rms
from ..data.frf import FRF
from ..data.options import SolveOptions, solve_options
from ..models.connectors import Connector, Rigid, Spring
from ..models.damping import ModalViscous
from ..models.modal import ModalModel, quantity_factor

if TYPE_CHECKING:  # annotations only: Assembly's methods call this module
    from .assembly import Assembly

__all__ = ["Parameter", "parameters", "apply", "with_damping", "sweep", "grid", "Sweep", "sensitivity", "Sensitivity"]

KINDS = ("stiffness", "loss_factor", "damper", "mass", "scale", "damping")
#: the kinds that set one value per pair of a Spring
SPRING_KINDS = ("stiffness", "loss_factor", "damper", "mass")
DB = 20.0 / np.log(10.0)


@dataclass(frozen=True)
class Parameter:
    """A named parameter: ``kind`` (``stiffness``, ``loss_factor``,
    ``scale``, ``damping``), the ``target`` connection or substructure, the
    ``direction`` (or None: every pair) and the global ``pairs`` it acts on."""

    name: str
    kind: str
    target: str
    direction: str | None
    pairs: tuple[int, ...] = ()


def _connection_offsets(asm: Assembly) -> dict[str, tuple[int, Any]]:
    out, o = {}, 0
    for c in asm.connections:
        out[c.name] = (o, c)
        o += len(c.a_dofs)
    return out


def parameters(asm: Assembly, names: Sequence[str], models: Mapping[str, Any] | None = None) -> list[Parameter]:
    """Parse parameter names against the assembly; an unknown name is an
    error naming the closest connections/parameters."""
    offs = _connection_offsets(asm)
    out: list[Parameter] = []
    seen = set()
    for name in names:
        if not isinstance(name, str):
            raise ValueError(f"parameter name {name!r} is not a string")
        if name in seen:
            raise ValueError(f"parameter {name!r} is given twice")
        seen.add(name)
        kind, _, rest = name.partition(".")
        if kind not in KINDS or not rest:
            raise ValueError(f"parameter {name!r}: expected one of {', '.join(k + '.<name>' for k in KINDS)}"
                             f" (e.g. stiffness.{next(iter(offs), 'C')})")
        if kind == "damping":
            if rest not in asm.substructures:
                raise ValueError(f"parameter {name!r}: no substructure {rest!r}{dofs.closest(rest, asm.substructures)}")

            if not isinstance((models or {}).get(rest), ModalModel):
                raise ValueError(f"parameter {name!r}: give the component's ModalModel as models={{{rest!r}: model}}"
                                 " (its FRF is re-synthesised with the new damping)")
            out.append(Parameter(name, kind, rest, None))
            continue
        conn_name, direction = rest, None
        if conn_name not in offs:
            head, _, tail = rest.rpartition(".")
            if head in offs and tail.upper().lstrip("+") in dofs.DIRECTIONS + (dofs.SCALAR,):
                conn_name, direction = head, tail.upper().lstrip("+")
            else:
                known = [f"{kind}.{c}" for c in offs]
                raise ValueError(f"parameter {name!r} matches no connection{dofs.closest(f'{kind}.{rest}', known)}"
                                 f" (connections: {', '.join(offs)})")
        o, conn = offs[conn_name]
        if kind in SPRING_KINDS:
            if not isinstance(conn.connector, Spring) or np.ndim(conn.connector.k) == 2:
                raise ValueError(f"parameter {name!r}: connection {conn_name!r} is a "
                                 f"{type(conn.connector).__name__}"
                                 f"{' with a full matrix' if isinstance(conn.connector, Spring) else ''};"
                                 f" {kind} parameters need a Spring with one value per pair — use scale.{conn_name}")
        elif direction is not None:
            raise ValueError(f"parameter {name!r}: scale applies to the whole connection (scale.{conn_name})")
        idx = [o + i for i, lab in enumerate(conn.a_dofs)
               if direction is None or dofs.parse(lab).direction == direction]
        if not idx:
            raise ValueError(f"parameter {name!r}: connection {conn_name!r} has no {direction} pair "
                             f"(its pairs: {conn.a_dofs})")
        out.append(Parameter(name, kind, conn_name, direction, tuple(idx)))
    # one value per pair and kind: stiffness.C and stiffness.C.X together would fight
    claimed: dict[tuple[str, int], str] = {}
    for p in out:
        for j in p.pairs:
            key = (p.kind, j)
            if key in claimed:
                raise ValueError(f"parameters {claimed[key]!r} and {p.name!r} set the same pair")
            claimed[key] = p.name
    return out


@dataclass(frozen=True)
class _Scaled(Connector):
    """``s`` times another connector's stiffness (``scale.C``)."""

    base: Connector
    s: float

    def stiffness(self, freq, labels):
        K = self.base.stiffness(freq, labels)
        return None if K is None else K * self.s

    def flexibility(self, freq, labels):
        G = self.base.flexibility(freq, labels)
        return None if G is None else G / self.s

    def restrict(self, lines):
        return _Scaled(self.base.restrict(lines), self.s)


def _spring_values(conn) -> dict[str, np.ndarray]:
    """Per-pair values of a Spring connection: ``stiffness`` ``k`` (complex
    allowed), ``loss_factor`` ``η``, ``damper`` ``c``, ``mass`` ``m``."""
    s = conn.connector
    return {"stiffness": s.per_pair(s.k, conn.a_dofs, "Spring k"),
            "loss_factor": s.per_pair(s.loss_factor, conn.a_dofs, "loss_factor").real,
            "damper": s.per_pair(s.damper, conn.a_dofs, "Spring damper").real,
            "mass": s.per_pair(s.mass, conn.a_dofs, "Spring mass").real}


def with_damping(model: Any, zeta: float) -> Any:
    """The modal model with one modal viscous ratio ``zeta`` on every mode."""

    return ModalModel(model.freq_hz, model.shapes, model.dofs, damping=float(zeta))


def _connectors(asm: Assembly, params: Sequence[Parameter], values: Mapping[str, Any]) -> dict[str, Connector]:
    """The connectors of the connections the (connector) parameters set."""
    by_conn: dict[str, list[tuple[Parameter, float]]] = {}
    for p in params:
        if p.kind != "damping":
            by_conn.setdefault(p.target, []).append((p, checked_value(p, values[p.name])))
    offs = _connection_offsets(asm)
    connectors: dict[str, Connector] = {}
    for cname, items in by_conn.items():
        o, conn = offs[cname]
        base = conn.connector
        if any(p.kind in SPRING_KINDS for p, _ in items):
            vals = _spring_values(conn)
            for p, v in items:
                if p.kind in SPRING_KINDS:
                    vals[p.kind][[j - o for j in p.pairs]] = v
            base = Spring(vals["stiffness"], loss_factor=vals["loss_factor"], damper=vals["damper"],
                          mass=vals["mass"])
        for p, v in items:
            if p.kind == "scale":  # sets the scale: an earlier one is replaced, not multiplied
                base = _Scaled(base.base if isinstance(base, _Scaled) else base, v)
        connectors[cname] = base
    return connectors


def apply(asm: Assembly, values: Mapping[str, float], *, models: Mapping[str, Any] | None = None,
          params: Sequence[Parameter] | None = None) -> Assembly:
    """A copy of the assembly with the parameters set to ``values``
    (``{name: value}``); the FRFs are shared, not copied."""
    params = params if params is not None else parameters(asm, list(values), models)
    subs: dict[str, FRF] = {}
    for p in params:
        if p.kind == "damping":
            frf = asm.substructure(p.target)
            subs[p.target] = with_damping(models[p.target], checked_value(p, values[p.name])).frf(
                asm.freq, list(frf.outputs), list(frf.inputs), frf.quantity)
    return asm.replace(connectors=_connectors(asm, params, values), substructures=subs)


def checked_value(p: Parameter, v: Any) -> float:
    """``v`` as the value of parameter ``p``: a finite real number in its
    domain (stiffness and scale > 0; loss factor, damper, mass and damping
    >= 0; a damping ratio >= 1 is an overdamped mode, allowed)."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"parameter {p.name!r}: value {v!r} is not a real number") from None
    if not np.isfinite(x):
        raise ValueError(f"parameter {p.name!r}: value {v!r} is not finite")
    if p.kind in ("stiffness", "scale") and x <= 0:
        raise ValueError(f"parameter {p.name!r} must be > 0, got {x:g}")
    if p.kind in ("loss_factor", "damper", "mass", "damping") and x < 0:
        raise ValueError(f"parameter {p.name!r} must be >= 0, got {x:g}")
    return x


# ------------------------------------------------------------------ sweeps
def grid(axes: Mapping[str, Sequence[float]]) -> list[dict[str, float]]:
    """Every combination of the given values: ``grid({"stiffness.A": [1e5, 1e6],
    "loss_factor.A": [0, 0.1]})`` gives 4 variants (the last name varies fastest)."""
    names = list(axes)
    if not names:
        raise ValueError("grid needs at least one parameter")
    vals = [list(np.atleast_1d(np.asarray(axes[n], dtype=float))) for n in names]
    for n, v in zip(names, vals):
        if not v:
            raise ValueError(f"grid: no value for {n!r}")
    return [dict(zip(names, combo)) for combo in itertools.product(*vals)]


@dataclass(frozen=True)
class Sweep:
    """The coupled FRFs of every variant: ``data`` ``(P, n_lines, p, q)``."""

    freq: np.ndarray
    data: np.ndarray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    variants: list[Any]
    quantity: str = "receptance"

    def __len__(self) -> int:
        return self.data.shape[0]

    def __repr__(self) -> str:
        f = self.freq
        band = f"{f[0]:g}–{f[-1]:g} Hz" if f.size else "no lines"
        return (f"Sweep({len(self)} variants, {f.size} lines {band}, {len(self.outputs)} outputs × "
                f"{len(self.inputs)} inputs, {self.quantity})")

    def frf(self, v: int) -> FRF:
        """Variant ``v`` as a labelled FRF."""
        return FRF.from_validated(self.freq, self.data[v], self.outputs, self.inputs, self.quantity)

    def level_db(self, band: tuple[float, float] | None = None) -> np.ndarray:
        """Band RMS level of every FRF in dB (``20 log10``), ``(P, p, q)``."""
        sel = _band_mask(self.freq, band)
        return DB * np.log(scaled_rms(self.data[:, sel], axis=1))


def _band_mask(freq: np.ndarray, band: Any) -> np.ndarray:
    if band is None:
        return np.ones(freq.size, bool)
    lo, hi = (float(b) for b in band)
    sel = (freq >= lo) & (freq <= hi)
    if not sel.any():
        raise ValueError(f"band {band} holds none of the lines ({freq[0]:g}–{freq[-1]:g} Hz)")
    return sel


def study_options(options: SolveOptions | None, method: str | None, **given: Any) -> SolveOptions:
    """The solve options of a sweep or sensitivity: as every solver, except
    that without an ``options`` object ``method`` defaults to ``"lu"`` (see
    :func:`sweep`)."""
    if options is None and method is None:
        method = "lu"
    return solve_options(options, method=method, **given)


def sweep(asm: Assembly, outputs, inputs, variants: Any, *, method: str | None = None, rcond: Any = None,
          rtol: Any = None, atol: Any = None, rank: int | None = None, trunc: int | None = None,
          mode: str | None = None, cond_limit: float | None = None, threads: int | None = None,
          options: SolveOptions | None = None) -> Sweep:
    """Couple the same components for ``P`` connector variants in one Rust
    call, parallel over (variant, line).

    ``variants`` is either an ``interface_flexibility`` array for every pair
    — ``(P, n_lines, m)`` / ``(P, m)`` (one value per pair; ``(P, m)`` is
    constant over the lines) or ``(P, n_lines, m, m)`` / ``(P, m, m)`` —
    or a list of ``{parameter: value}`` dicts (see the module docstring;
    :func:`grid` builds one) or of ``{connection: Connector}`` dicts. The
    connections no variant touches keep their connectors; what does not
    change (the gathered blocks, their flexibility) is computed once.
    Options as :meth:`Assembly.couple` (:class:`~fbsfast.SolveOptions`),
    except that ``method`` defaults to ``"lu"``: a plain LU per (variant,
    line) — the SVD only where a pivot is exactly zero or a result
    overflows — since at tens of interface DoFs the condition estimate that
    certifies an LU for ``"svd"`` costs more than the factorisation
    (BENCHMARKS.md, case 12); ``method="svd"`` gives the coupling's
    truncated pseudo-inverse semantics. The result equals coupling each
    variant separately.
    """
    m = asm.n_pairs
    opts = study_options(options, method, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc, mode=mode,
                    cond_limit=cond_limit, threads=threads).check(m)
    if isinstance(variants, (list, tuple)):
        variants = list(variants)
        if not variants:
            raise ValueError("no variant given")
        flex_diag, flex_full, per_line, base = variant_flexibility(asm, variants)
        labels = variants
    else:
        flex_diag, flex_full, per_line = _flex_array(np.asarray(variants), asm.freq.size, m)
        base = asm.replace(connectors={c.name: Rigid() for c in asm.connections})
        labels = None
    data = base.coupled_variants(outputs, inputs, flex_diag, flex_full, per_line, opts)   # blocks read in place
    _, out_names = asm.dof_indices(outputs, "output")
    _, in_names = asm.dof_indices(inputs, "input")
    return Sweep(asm.freq, data, tuple(out_names), tuple(in_names),
                 labels if labels is not None else list(range(data.shape[0])), asm.quantity)


def _flex_array(G: np.ndarray, nf: int, m: int):
    """``(flex_diag, flex_full, per_line)`` core arguments from a user's
    ``interface_flexibility`` array (see :func:`sweep`)."""
    G = np.asarray(G, dtype=complex)
    if not np.all(np.isfinite(G)):
        where = tuple(int(i) for i in np.argwhere(~np.isfinite(G))[0])
        raise ValueError(f"interface_flexibility is not finite at index {where} (variant, …)")
    if G.ndim == 3 and nf == m and G.shape[1:] == (m, m):
        raise ValueError(f"interface_flexibility of shape {G.shape} is ambiguous with {nf} lines and {m} pairs: "
                         f"give (P, 1, {m}) values per pair or (P, 1, {m}, {m}) matrices")
    if G.ndim == 2 and G.shape[1] == m:
        return _flex_core(G[:, None, :], nf, full=False)
    if G.ndim == 3 and G.shape[1:] in ((nf, m), (1, m)):
        return _flex_core(G, nf, full=False)
    if G.ndim == 3 and G.shape[1:] == (m, m):
        return _flex_core(G[:, None], nf, full=True)
    if G.ndim == 4 and G.shape[1:] in ((nf, m, m), (1, m, m)):
        return _flex_core(G, nf, full=True)
    raise ValueError(f"interface_flexibility has shape {G.shape}; expected (P, {nf}, {m}), (P, {m}), "
                     f"(P, {nf}, {m}, {m}) or (P, {m}, {m}) for {m} pairs and {nf} lines")


def _flex_core(G: np.ndarray, nf: int, full: bool):
    """``G`` ``(P, n_l, m[, m])`` with ``n_l`` 1 or ``nf``, as the core's
    arguments: a constant one is broadcast over the lines (a view)."""
    P, nl, m = G.shape[:3]
    if not full:
        return readable(np.broadcast_to(G, (P, nf, m))), None, False
    if nl == 1:
        return None, readable(G[:, 0]), False
    return None, np.ascontiguousarray(G).reshape(-1, m, m), True


def variant_flexibility(asm: Assembly, variants: list):
    """``(flex_diag, flex_full, per_line, base)``: Γ of the connections the
    ``variants`` (dicts of parameter values or connectors, as :func:`sweep`
    takes them) vary, per variant, as the core's sweep takes it, and the
    base assembly with those connections rigid (the others keep their
    connectors and stay in the shared blocks)."""
    m = asm.n_pairs
    offs = _connection_offsets(asm)
    per_variant: list[dict[str, Connector]] = []
    for i, v in enumerate(variants):
        if not isinstance(v, Mapping) or not v:
            raise ValueError(f"variant {i} must be a non-empty dict of parameter values or connectors, got {v!r}")
        conns = {k: c for k, c in v.items() if isinstance(c, Connector)}
        for k in conns:
            if k not in offs:
                raise ValueError(f"variant {i}: no connection {k!r}{dofs.closest(k, list(offs))}")
        values = {k: x for k, x in v.items() if not isinstance(x, Connector)}
        if any(str(k).startswith("damping.") for k in values):
            raise ValueError(f"variant {i}: a sweep varies connectors only; couple damping variants one by one "
                             "(apply(..., models=...))")
        try:
            conns.update(_connectors(asm, parameters(asm, list(values)), values))
        except ValueError as e:
            raise ValueError(f"variant {i}: {e}") from None
        per_variant.append(conns)
    varied = [c.name for c in asm.connections if any(c.name in pv for pv in per_variant)]
    base = asm.replace(connectors={n: Rigid() for n in varied})
    nf, P = asm.freq.size, len(variants)
    freq = asm.freq
    # Γ of every varied connection and variant; a frequency-independent one
    # is kept as one line (P × thousands of lines would not fit otherwise)
    parts: list[list[np.ndarray | None]] = []
    full, constant = False, True
    for pv in per_variant:
        row = []
        for n in varied:
            o, conn = offs[n]
            g = pv.get(n, conn.connector).flexibility(freq, conn.a_dofs)
            if g is not None:
                g = np.asarray(g)
                full |= g.ndim == 3
                if np.all(g == g[:1]):
                    g = g[:1].copy()  # a view would keep the (n_lines, d) array alive
                else:
                    constant = False
            row.append(g)
        parts.append(row)
    nl = 1 if constant else nf
    G = np.zeros((P, nl, m, m) if full else (P, nl, m), complex)
    for v, row in enumerate(parts):
        for n, g in zip(varied, row):
            if g is None:
                continue
            o, conn = offs[n]
            d = len(conn.a_dofs)
            if full:
                if g.ndim == 2:
                    G[v, :, np.arange(o, o + d), np.arange(o, o + d)] = g.T
                else:
                    G[v, :, o:o + d, o:o + d] = g
            else:
                G[v, :, o:o + d] = g
    dg, fg, per_line = _flex_core(G, nf, full)
    return dg, fg, per_line, base


# ------------------------------------------------------------------ sensitivities
@dataclass(frozen=True)
class Sensitivity:
    """The coupled FRF and its derivatives with respect to ``parameters``:
    ``derivatives`` ``(n_par, n_lines, p, q)`` = ``∂Y_C/∂θ`` (or
    ``∂Y_C/∂ln θ = θ ∂Y_C/∂θ`` with ``log=True``)."""

    frf: FRF
    parameters: list[str]
    values: np.ndarray
    derivatives: np.ndarray
    log: bool = False

    def d_log_magnitude(self) -> np.ndarray:
        """``∂ ln|Y_C| / ∂θ = Re(∂Y_C / Y_C)``, ``(n_par, n_lines, p, q)``
        (a zero FRF gives NaN: its level has no derivative)."""
        Y = self.frf.data
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.real(self.derivatives / np.where(Y == 0, np.nan, Y)[None])

    def d_db(self) -> np.ndarray:
        """``∂ (20 log10 |Y_C|) / ∂θ`` in dB per unit θ (per neper with ``log``)."""
        return DB * self.d_log_magnitude()

    def band_level_db(self, band: tuple[float, float] | None = None) -> np.ndarray:
        """The band RMS ``L = √(mean |Y_C|²)`` in dB, ``(p, q)``."""
        sel = _band_mask(self.frf.freq, band)
        return DB * np.log(scaled_rms(self.frf.data[sel], axis=0))

    def d_band_level_db(self, band: tuple[float, float] | None = None) -> np.ndarray:
        """``∂L_dB/∂θ`` of the band RMS level, ``(n_par, p, q)``:
        ``20/ln10 · mean Re(Ȳ ∂Y) / mean |Y|²``."""
        sel = _band_mask(self.frf.freq, band)
        # Y and ∂Y each in units of a power of two: |Y|² leaves float64 beyond 1e±154
        return DB * mean_ratio(self.derivatives[:, sel], self.frf.data[sel][None], axis=1)


def _flexibility_derivative(asm: Assembly, p: Parameter, offs) -> tuple[list[int], np.ndarray]:
    """``(pairs, ∂Γ/∂θ)``: ``(n_lines, d)`` for diagonal parameters or
    ``(n_lines, d, d)`` for a scaled full connector (on the connection's pairs)."""
    o, conn = offs[p.target]
    freq = asm.freq
    if p.kind in SPRING_KINDS:
        v = _spring_values(conn)
        sel = [j - o for j in p.pairs]
        k, eta, c, m = (v[x][sel] for x in SPRING_KINDS)
        w = 2 * np.pi * freq[:, None]
        K = k * (1 + 1j * eta) + 1j * w * c - w**2 * m  # (n_lines, d)
        dK = {"stiffness": np.broadcast_to(1 + 1j * eta, K.shape), "loss_factor": np.broadcast_to(1j * k, K.shape),
              "damper": np.broadcast_to(1j * w, K.shape), "mass": np.broadcast_to(-(w**2), K.shape)}[p.kind]
        return list(p.pairs), -(dK / K) / K  # ∂Γ = −Γ ∂K Γ (not K², which overflows first)
    # scale: Γ = Γ₀ / s  ⇒  ∂Γ/∂s = −Γ / s
    s = conn.connector.s if isinstance(conn.connector, _Scaled) else 1.0
    G = conn.connector.flexibility(freq, conn.a_dofs)
    if G is None:
        raise ValueError(f"parameter {p.name!r}: connection {p.target!r} is rigid; it has no stiffness to scale")
    return list(range(o, o + len(conn.a_dofs))), -np.asarray(G) / s


def _component_derivative(asm: Assembly, p: Parameter, models, outputs, inputs, th, a, b) -> np.ndarray:
    """``∂Y_C/∂ζ`` of a modal component: the blocks of ``∂H/∂ζ``."""

    model = models[p.target]
    frf = asm.substructure(p.target)
    zeta = _current_damping(model)
    w = 2 * np.pi * asm.freq
    wr = 2 * np.pi * model.freq_hz
    d = 1.0 / (wr[None] ** 2 - w[:, None] ** 2 + 2j * zeta * wr[None] * w[:, None])
    dd = -2j * wr[None] * w[:, None] * d**2 * quantity_factor(w, frf.quantity)[:, None]
    oi = model.index(list(frf.outputs), "output")[0]
    ii = model.index(list(frf.inputs), "input")[0]
    dH = _core.modal_sum(np.ascontiguousarray(model.shapes[oi]), np.ascontiguousarray(model.shapes[ii].T),
                         np.ascontiguousarray(dd), th)
    subs = {}
    for name in asm.substructures:
        f = asm.substructure(name)
        data = dH if name == p.target else np.broadcast_to(np.complex128(0), f.data.shape)
        subs[name] = FRF.from_validated(asm.freq, data, f.outputs, f.inputs, f.quantity)
    twin = asm.replace(connectors={c.name: Rigid() for c in asm.connections}, substructures=subs)
    dC, dX, dY, dD = twin.blocks(outputs, inputs, threads=th)
    return dD - dX @ b - a @ dY + a @ dC @ b


def _current_damping(model) -> float:

    dmp = model.damping
    z = getattr(dmp, "zeta", None)
    if not isinstance(dmp, ModalViscous) or np.ndim(z) != 0:
        raise ValueError("damping parameters need a ModalModel with one modal viscous ratio for every mode")
    return float(z)


def sensitivity(asm: Assembly, outputs, inputs, parameters_: Sequence[str], *, models: Mapping[str, Any] | None = None,
                log: bool = False, method: str | None = None, threads: int | None = None,
                options: SolveOptions | None = None, **solve: Any) -> Sensitivity:
    """The coupled FRF and its analytic derivatives with respect to connector
    (and component damping) parameters at their current values.

    One factorisation of ``Cc + Γ`` per line serves every parameter
    (``∂Y_C/∂θ = a ∂Γ/∂θ b``, see the module docstring). The interface
    matrix must be invertible: a truncated pseudo-inverse has no such
    derivative (use ``method="lu"``, the default, or ``"svd"`` untruncated).
    ``log=True`` gives ``∂/∂ln θ``. Solve options as :func:`sweep` (a
    truncating option is refused on the default ``method="lu"``).
    """
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    th = opts.resolved_threads
    params = parameters(asm, list(parameters_), models)
    Yc, a, b = asm.adjoints(outputs, inputs, options=opts)   # the problem's blocks read in place
    offs = _connection_offsets(asm)
    derivs = np.empty((len(params),) + Yc.shape, complex)
    values = []
    for n, p in enumerate(params):
        if p.kind == "damping":
            derivs[n] = _component_derivative(asm, p, models, outputs, inputs, th, a, b)
            values.append(_current_damping(models[p.target]))
            continue
        pairs, dG = _flexibility_derivative(asm, p, offs)
        A, B = a[:, :, pairs], b[:, pairs, :]
        derivs[n] = (A * dG[:, None, :]) @ B if dG.ndim == 2 else A @ dG @ B
        values.append(_parameter_value(p, offs))
    vals = np.array(values)
    if log:
        derivs *= vals[:, None, None, None]
    _, out_names = asm.dof_indices(outputs, "output")
    _, in_names = asm.dof_indices(inputs, "input")
    frf = FRF.from_validated(asm.freq, Yc, tuple(out_names), tuple(in_names), asm.quantity)
    return Sensitivity(frf, [p.name for p in params], vals, derivs, log)


def parameter_value(asm: Assembly, p: Parameter) -> float:
    """The current value of parameter ``p`` in the assembly (a connector's)."""
    return _parameter_value(p, _connection_offsets(asm))


def _parameter_value(p: Parameter, offs) -> float:
    o, conn = offs[p.target]
    if p.kind == "scale":
        return conn.connector.s if isinstance(conn.connector, _Scaled) else 1.0
    v = _spring_values(conn)[p.kind][[j - o for j in p.pairs]]
    if not np.allclose(v, v[0]):
        raise ValueError(f"parameter {p.name!r}: the pairs of {p.target!r} have different values {v}; "
                         f"give one parameter per direction ({p.kind}.{p.target}.X …)")
    return float(np.real(v[0]))
