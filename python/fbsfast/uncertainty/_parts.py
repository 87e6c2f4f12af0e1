"""The index sets of a query: each uncertain substructure's :class:`Part`
(the FRF rows and columns it reads, with their maps to the query and to the
constraints), and the uncertainty dict checked against the assembly."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..coupling.assembly import Assembly
from ..data import dofs
from ._frf_uncertainty import FRFUncertainty

SEP = "/"


@dataclass
class Part:
    """One substructure's part in a query: the FRF rows (outputs ∪
    interface) and columns (inputs ∪ interface) it reads, with their
    positions in its FRF, and the maps to the query and the constraints."""

    name: str
    rows: list[str]
    cols: list[str]
    row_pos: list[int]
    col_pos: list[int]
    E_o: np.ndarray   # (p, r): the requested outputs among the rows
    E_i: np.ndarray   # (c, q): the requested inputs among the columns
    B_r: np.ndarray   # (m, r): the signed Boolean on the rows
    B_c: np.ndarray   # (m, c): on the columns


def checked_uncertainty(asm: Assembly, uncertainty: Any) -> dict[str, FRFUncertainty]:
    """The uncertainty dict, validated against the assembly."""
    if not isinstance(uncertainty, Mapping) or not uncertainty:
        raise ValueError("uncertainty must be a non-empty dict {substructure: FRFUncertainty}, "
                         f"got {type(uncertainty).__name__}")
    out = {}
    for name, u in uncertainty.items():
        if name not in asm.substructures:
            raise ValueError(f"uncertainty: unknown substructure {name!r}{dofs.closest(str(name), asm.substructures)}")
        if not isinstance(u, FRFUncertainty):
            try:
                u = FRFUncertainty(u)
            except ValueError as e:
                raise ValueError(f"uncertainty of {name!r}: {e}") from None
        shape = asm.substructure(name).data.shape
        if u.shape != shape:
            raise ValueError(f"uncertainty of {name!r} has shape {u.shape}; its FRF has {shape} "
                             "(lines, outputs, inputs)")
        out[name] = u
    return out


def query_parts(asm: Assembly, out_names: Sequence[str], in_names: Sequence[str], which: Sequence[str]) -> list[Part]:
    m = asm.n_pairs
    parts = []
    for name in which:
        frf = asm.substructure(name)
        iface = asm.interface_dofs(name)
        outs = [x.partition(SEP)[2] for x in out_names if x.partition(SEP)[0] == name]
        ins = [x.partition(SEP)[2] for x in in_names if x.partition(SEP)[0] == name]
        rows = list(dict.fromkeys(outs + iface))
        cols = list(dict.fromkeys(ins + iface))
        op = {x: k for k, x in enumerate(frf.outputs)}
        ip = {x: k for k, x in enumerate(frf.inputs)}
        ri = {x: k for k, x in enumerate(rows)}
        ci = {x: k for k, x in enumerate(cols)}
        E_o = np.zeros((len(out_names), len(rows)))
        for o, x in enumerate(out_names):
            sub, _, lab = x.partition(SEP)
            if sub == name:
                E_o[o, ri[lab]] = 1.0
        E_i = np.zeros((len(cols), len(in_names)))
        for i, x in enumerate(in_names):
            sub, _, lab = x.partition(SEP)
            if sub == name:
                E_i[ci[lab], i] = 1.0
        B_r = np.zeros((m, len(rows)))
        B_c = np.zeros((m, len(cols)))
        j = 0
        for c in asm.connections:
            for k in range(len(c.a_dofs)):
                for sub, lab, w in ((c.a, c.a_dofs[k], 1.0), (c.b, None if c.b is None else c.b_dofs[k], -1.0)):
                    if sub == name:
                        B_r[j, ri[lab]] += w
                        B_c[j, ci[lab]] += w
                j += 1
        parts.append(Part(name, rows, cols, [op[x] for x in rows], [ip[x] for x in cols], E_o, E_i, B_r, B_c))
    return parts


def query_names(asm: Assembly, outputs, inputs) -> tuple[list[str], list[str]]:
    _, out_names = asm.dof_indices(outputs, "output")
    _, in_names = asm.dof_indices(inputs, "input")
    return out_names, in_names
