"""FRFs in the peers' own layouts: SDynPy and pyFBS.

SDynPy
------
A ``TransferFunctionArray`` is an array of functions, each with an
abscissa, an ordinate and a coordinate pair ``(response, reference)`` of
SDynPy coordinates ``(node, direction)``: node an unsigned integer,
direction ``1…6`` for ``X Y Z RX RY RZ``, negative for a reversed one, ``0``
for none. :func:`from_sdynpy` turns one into an :class:`~fbsfast.FRF`
(labels ``"<node>:<±DIR>"``, ``"<node>:S"`` for direction 0; outputs and
inputs in order of first appearance; a pair missing from the array makes a
partial FRF, a pair given twice is an error); :func:`to_sdynpy` builds the
``(n_outputs, n_inputs)`` array back with ``sdynpy.data_array`` (SDynPy must
be installed; node names must be integers). SDynPy does not record whether
a function is a receptance, mobility or accelerance: ``quantity`` is given.

SDynPy's ``.save(path)`` writes an npz archive with the members ``data``
(a structured array: ``abscissa``, ``ordinate``, ``comment1…5``,
``coordinate`` = ``(node u8, direction i1) × 2``) and ``function_type``
(4: FRF). :func:`read_sdynpy_npz` reads it with numpy alone (never
unpickling), :func:`write_sdynpy_npz` writes it (atomically) so that
``sdynpy.TransferFunctionArray.load`` reads it; :func:`fbsfast.io.read`
recognises such an archive by its members.

pyFBS
-----
pyFBS keeps FRFs as a plain ``(n_lines, n_outputs, n_inputs)`` array with
a channel table (the outputs) and an impact table (the inputs): pandas
DataFrames with the columns ``Name, Description, Quantity, Grouping,
Position_1..3, Direction_1..3``, one row per channel/impact, in the order
of the array's axes. :func:`from_pyfbs` labels each row: its ``Name`` if it
is already a label ``NODE:DIR``; else ``"<Name>:<±DIR>"`` when
``Direction_1..3`` is a global axis (``±X ±Y ±Z``; ``±RX…`` when
``Quantity`` says angular/moment); else ``"<Name>:S"`` (an oblique channel:
a scalar, as :class:`fbsfast.vpt.Channels` reads it — transform it with
:mod:`fbsfast.vpt` to couple it). :func:`to_pyfbs` writes the tables back
with ``Name`` = the fbsfast label (so a round trip is exact), the node in
``Description``, the quantity in ``Quantity``, one ``Grouping`` number per
node, positions from ``positions`` (``{node: (x, y, z)}``; 0 otherwise) and
the direction's unit vector (zeros for a scalar).
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..data import dofs
from ..data._tables import records
from ..data.frf import FRF, QUANTITIES
from ._atomic import atomic_path, refuse_existing
from ._common import CORRUPT_ZIP, as_frf, as_path, check_quantity

__all__ = ["from_sdynpy", "to_sdynpy", "read_sdynpy_npz", "write_sdynpy_npz", "is_sdynpy_npz",
           "from_pyfbs", "to_pyfbs"]

_DIRS = ("X", "Y", "Z", "RX", "RY", "RZ")
#: SDynPy's function type of an FRF (sdynpy.data.FunctionTypes.FREQUENCY_RESPONSE_FUNCTION)
SDYNPY_FRF = 4
_SDYNPY_COORD = np.dtype([("node", "<u8"), ("direction", "i1")])


# --------------------------------------------------------------------- SDynPy
def _sdynpy_label(node: Any, direction: Any, what: str) -> str:
    d = int(direction)
    if not -6 <= d <= 6:
        raise ValueError(f"{what}: SDynPy direction {d} is not one of -6…6")
    if d == 0:
        return f"{int(node)}:{dofs.SCALAR}"
    return f"{int(node)}:{'+' if d > 0 else '-'}{_DIRS[abs(d) - 1]}"


def _sdynpy_code(label: str, what: str) -> tuple[int, int]:
    d = dofs.parse(label, what)
    if not d.node.isdigit():
        raise ValueError(f"{what} {label!r}: SDynPy nodes are non-negative integers; relabel the node "
                         f"{d.node!r} first")
    return int(d.node), 0 if d.is_scalar else _DIRS.index(d.direction) + 1


def _from_pairs(abscissa: np.ndarray, ordinate: np.ndarray, resp: list[str], ref: list[str],
                quantity: str, where: str) -> FRF:
    """An FRF from flat lists of functions and their (response, reference) labels."""
    if abscissa.ndim != 2 or ordinate.shape != abscissa.shape or abscissa.shape[0] == 0:
        raise ValueError(f"{where}: expected one abscissa and one ordinate of equal length per function, got "
                         f"{abscissa.shape} and {ordinate.shape}")
    x0 = abscissa[0]
    bad = [k for k in range(1, abscissa.shape[0]) if not np.array_equal(abscissa[k], x0)]
    if bad:
        raise ValueError(f"{where}: function {bad[0]} ({resp[bad[0]]} / {ref[bad[0]]}) does not have the "
                         "abscissa of function 0")
    outs, so = dofs.canonical(list(dict.fromkeys(dofs.parse(x).label for x in resp)), "output")
    ins, si = dofs.canonical(list(dict.fromkeys(dofs.parse(x).label for x in ref)), "input")
    opos = {x: i for i, x in enumerate(outs)}
    ipos = {x: i for i, x in enumerate(ins)}
    data = np.zeros((x0.size, len(outs), len(ins)), dtype=np.complex128)
    present = np.zeros((len(outs), len(ins)), dtype=bool)
    for k, (r, f) in enumerate(zip(resp, ref)):
        dr, df = dofs.parse(r), dofs.parse(f)
        a, b = opos[dr.label], ipos[df.label]
        if present[a, b]:
            raise ValueError(f"{where}: response {dr.label} / reference {df.label} appears twice")
        present[a, b] = True
        data[:, a, b] = ordinate[k] * (dr.sign * df.sign)  # into the canonical frame
    try:
        return FRF(x0, data, outs, ins, quantity, layout="pyfbs", present=None if present.all() else present)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def from_sdynpy(tfa: Any, quantity: str) -> FRF:
    """An :class:`~fbsfast.FRF` from an SDynPy ``TransferFunctionArray``
    (any shape; see the module documentation). ``quantity``: what the
    functions are (SDynPy does not record it)."""
    where = "from_sdynpy"
    check_quantity(quantity, where)
    for attr in ("abscissa", "ordinate", "response_coordinate", "reference_coordinate"):
        if not hasattr(tfa, attr):
            raise TypeError(f"{where}: expected an SDynPy TransferFunctionArray, got {type(tfa).__name__} "
                            f"(no {attr!r})")
    n = int(np.prod(np.shape(tfa.ordinate)[:-1]))
    absc = np.asarray(tfa.abscissa, dtype=np.float64).reshape(n, -1)
    ordi = np.asarray(tfa.ordinate).reshape(n, -1)
    rc = np.asarray(tfa.response_coordinate).reshape(n)
    fc = np.asarray(tfa.reference_coordinate).reshape(n)
    resp = [_sdynpy_label(c["node"], c["direction"], f"{where}: response {k}") for k, c in enumerate(rc)]
    ref = [_sdynpy_label(c["node"], c["direction"], f"{where}: reference {k}") for k, c in enumerate(fc)]
    return _from_pairs(absc, ordi, resp, ref, quantity, where)


def _pairs(frf: FRF, what: str) -> tuple[np.ndarray, np.ndarray]:
    """SDynPy coordinates ``(n_out, n_in, 2)`` of an FRF's pairs (node, direction)."""
    outs = [_sdynpy_code(x, f"{what}: output") for x in frf.outputs]
    ins = [_sdynpy_code(x, f"{what}: input") for x in frf.inputs]
    coord = np.zeros((len(outs), len(ins), 2), dtype=_SDYNPY_COORD)
    for a, o in enumerate(outs):
        for b, i in enumerate(ins):
            coord[a, b, 0] = o
            coord[a, b, 1] = i
    return coord, np.moveaxis(frf.data, 0, -1)


def _require_complete(frf: FRF, what: str) -> None:
    if frf.present is not None:
        o, i = frf.missing()[0]
        raise ValueError(f"{what}: the FRF is partial (no data for output {o} / input {i}); an SDynPy "
                         "array of (outputs, inputs) holds every pair: select the complete part with .sel()")


def to_sdynpy(frf: FRF) -> Any:
    """An SDynPy ``TransferFunctionArray`` of shape ``(n_outputs, n_inputs)``
    (``sdynpy.data_array``; SDynPy must be installed). Integer node names
    only; a partial FRF is refused."""
    frf = as_frf(frf)
    _require_complete(frf, "to_sdynpy")
    import sdynpy as sdpy

    coord, ordinate = _pairs(frf, "to_sdynpy")
    sd_coord = sdpy.coordinate_array(coord["node"], coord["direction"])
    return sdpy.data_array(sdpy.data.FunctionTypes.FREQUENCY_RESPONSE_FUNCTION, frf.freq.copy(),
                           np.ascontiguousarray(ordinate), sd_coord)


def is_sdynpy_npz(path: Any) -> bool:
    """Whether ``path`` is an archive as SDynPy's ``.save()`` writes it
    (exactly the members ``data`` and ``function_type``)."""
    try:
        with zipfile.ZipFile(as_path(path)) as z:
            return sorted(z.namelist()) == ["data.npy", "function_type.npy"]
    except (*CORRUPT_ZIP, ValueError):  # not a readable zip: the npz reader says why
        return False


def read_sdynpy_npz(path: Any, *, quantity: str | None = None) -> FRF:
    """Read an FRF array saved by SDynPy (``TransferFunctionArray.save``)
    with numpy alone (``allow_pickle=False``). ``quantity`` must be given:
    SDynPy does not record it."""
    p = as_path(path)
    where = str(p)
    if quantity is None:
        raise ValueError(f"{where}: an SDynPy archive does not record the quantity: pass quantity="
                         "'receptance', 'mobility' or 'accelerance'")
    check_quantity(quantity, where)
    if not p.exists():
        raise FileNotFoundError(f"{where}: no such file")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "data" not in z.files or "function_type" not in z.files:
                raise ValueError(f"{where}: not an SDynPy archive (members data and function_type needed, "
                                 f"found {', '.join(z.files)})")
            data, ftype = z["data"], z["function_type"]
    except ValueError as exc:
        if where in str(exc):
            raise
        raise ValueError(f"{where}: not an SDynPy archive of arrays ({exc})") from None
    except CORRUPT_ZIP as exc:
        raise ValueError(f"{where}: not a readable npz archive ({exc}): truncated or corrupt") from None
    names = data.dtype.names or ()
    if not {"abscissa", "ordinate", "coordinate"} <= set(names):
        raise ValueError(f"{where}: 'data' lacks the SDynPy fields abscissa, ordinate, coordinate "
                         f"(has {', '.join(names) or 'no fields'})")
    if int(ftype) != SDYNPY_FRF:
        raise ValueError(f"{where}: SDynPy function type {int(ftype)}, not an FRF ({SDYNPY_FRF})")
    flat = data.reshape(-1)
    coord = flat["coordinate"]
    if coord.ndim != 2 or coord.shape[1] != 2:
        raise ValueError(f"{where}: SDynPy coordinates of shape {coord.shape[1:]}, expected (2,) per function")
    resp = [_sdynpy_label(c["node"], c["direction"], f"{where}: response {k}") for k, c in enumerate(coord[:, 0])]
    ref = [_sdynpy_label(c["node"], c["direction"], f"{where}: reference {k}") for k, c in enumerate(coord[:, 1])]
    absc = np.atleast_2d(np.asarray(flat["abscissa"], dtype=np.float64))
    ordi = np.atleast_2d(np.asarray(flat["ordinate"]))
    return _from_pairs(absc, ordi, resp, ref, quantity, where)


def write_sdynpy_npz(path: Any, frf: FRF, *, overwrite: bool = False) -> None:
    """Write ``frf`` as SDynPy's ``TransferFunctionArray.save`` does (an
    ``(n_outputs, n_inputs)`` array; SDynPy need not be installed),
    atomically. The quantity is not stored (SDynPy has no place for it)."""
    frf = as_frf(frf)
    final = refuse_existing(as_path(path), overwrite)
    _require_complete(frf, str(final))
    coord, ordinate = _pairs(frf, str(final))
    n = frf.n_lines
    dt = np.dtype([("abscissa", "<f8", (n,)), ("ordinate", "<c16", (n,))]
                  + [(f"comment{k}", "<U80") for k in range(1, 6)] + [("coordinate", _SDYNPY_COORD, (2,))])
    arr = np.zeros(coord.shape[:2], dtype=dt)
    arr["abscissa"] = frf.freq
    arr["ordinate"] = ordinate
    arr["coordinate"] = coord
    with atomic_path(final, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, data=arr, function_type=np.array(SDYNPY_FRF))
        fh.flush()


# --------------------------------------------------------------------- pyFBS
_PYFBS_COLUMNS = ("Name", "Description", "Quantity", "Grouping", "Position_1", "Position_2", "Position_3",
                  "Direction_1", "Direction_2", "Direction_3")
_AXES = np.eye(3)


def _row_label(row: Mapping[str, Any], i: int, what: str) -> str:
    if "Name" not in row:
        raise ValueError(f"{what} row {i}: no 'Name' column (have {sorted(row)})")
    name = str(row["Name"]).strip()
    if not name:
        raise ValueError(f"{what} row {i}: empty Name")
    try:
        return dofs.parse(name).label if dofs.parse(name).sign > 0 else name
    except ValueError:
        pass
    try:
        d = np.array([float(row[f"Direction_{k}"]) for k in (1, 2, 3)])
    except KeyError as exc:
        raise ValueError(f"{what} row {i} ({name!r}): no column {exc.args[0]!r} and Name is not NODE:DIR") from None
    except (TypeError, ValueError):
        raise ValueError(f"{what} row {i} ({name!r}): Direction_1..3 must be numbers") from None
    quantity = str(row.get("Quantity", "") or "").lower()
    rot = "angular" in quantity or "moment" in quantity or "rotation" in quantity
    for k in range(3):
        for sign in (1, -1):
            if np.allclose(d, sign * _AXES[k], atol=1e-9):
                return f"{name}:{'+' if sign > 0 else '-'}{'R' if rot else ''}{'XYZ'[k]}"
    return f"{name}:{dofs.SCALAR}"


def from_pyfbs(freq: Any, Y: Any, channels: Any, impacts: Any, *, quantity: str) -> FRF:
    """An :class:`~fbsfast.FRF` from pyFBS's ``(n_lines, n_outputs,
    n_inputs)`` array and its channel (outputs) and impact (inputs) tables
    (pandas DataFrames, mappings of columns or lists of dicts; labels as in
    the module documentation). ``quantity``: what ``Y`` is (pyFBS's
    measured FRFs are usually accelerances)."""
    where = "from_pyfbs"
    check_quantity(quantity, where)
    outs = [_row_label(r, i, f"{where}: channel table") for i, r in enumerate(records(channels, "channel table"))]
    ins = [_row_label(r, i, f"{where}: impact table") for i, r in enumerate(records(impacts, "impact table"))]
    arr = np.asarray(Y)
    f = np.asarray(freq)
    if arr.ndim != 3 or arr.shape != (f.size, len(outs), len(ins)):
        raise ValueError(f"{where}: Y has shape {arr.shape}, expected (lines, channels, impacts) = "
                         f"({f.size}, {len(outs)}, {len(ins)}) from freq and the two tables")
    try:
        return FRF(f, arr, outs, ins, quantity, layout="pyfbs")
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


_PYFBS_QUANTITY = {"receptance": ("Displacement", "Angular displacement"),
                   "mobility": ("Velocity", "Angular velocity"),
                   "accelerance": ("Acceleration", "Angular acceleration")}


def _table(labels: tuple[str, ...], side: str, quantity: str, positions: Mapping[str, Any] | None) -> Any:
    import pandas as pd

    groups: dict[str, int] = {}
    rows = []
    for lab in labels:
        d = dofs.parse(lab)
        g = groups.setdefault(d.node, len(groups))
        if d.is_scalar:
            q, vec = ("Pressure" if side == "output" else "Scalar"), np.zeros(3)
        else:
            q = (_PYFBS_QUANTITY[quantity][d.is_rotation] if side == "output"
                 else ("Moment" if d.is_rotation else "Force"))
            vec = _AXES["XYZ".index(d.direction[-1])]
        pos = np.zeros(3) if positions is None or d.node not in positions else np.asarray(positions[d.node], float)
        if pos.shape != (3,):
            raise ValueError(f"to_pyfbs: position of node {d.node!r} must be 3 numbers, got {positions[d.node]!r}")
        rows.append([lab, d.node, q, g, *pos.tolist(), *vec.tolist()])
    return pd.DataFrame(rows, columns=list(_PYFBS_COLUMNS))


def to_pyfbs(frf: FRF, *, positions: Mapping[str, Any] | None = None) -> tuple[np.ndarray, np.ndarray, Any, Any]:
    """``(freq, Y, channels, impacts)`` in pyFBS's layout: ``Y`` the
    ``(n_lines, n_outputs, n_inputs)`` array (a copy) and the two tables
    as pandas DataFrames (pandas must be installed; see the module
    documentation). A partial FRF is refused (pyFBS has no mask)."""
    frf = as_frf(frf)
    if frf.present is not None:
        o, i = frf.missing()[0]
        raise ValueError(f"to_pyfbs: the FRF is partial (no data for output {o} / input {i}); select the "
                         "complete part with .sel()")
    if frf.quantity not in QUANTITIES:  # pragma: no cover - an FRF always has one
        raise ValueError(f"to_pyfbs: unknown quantity {frf.quantity!r}")
    return (frf.freq.copy(), frf.data.copy(), _table(frf.outputs, "output", frf.quantity, positions),
            _table(frf.inputs, "input", frf.quantity, positions))
