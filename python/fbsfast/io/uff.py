"""Universal File Format, dataset 58 (function at nodal DoF): FRFs and operating data.

What this file holds: the FRF reader and writer (function type 4), the
operating-data reader and writer (spectra, function type 12; CSDs, 2, 3 and
9) and the header scan of an FRF file, each an assembler on the record codec
of :mod:`fbsfast.io._uff58`. The codec reads, checks and writes one dataset
58 (the record lines: ID lines 2-5, record 6 nodes and directions, record 7
the abscissa spacing and point count, records 8-11 the specific data types,
the ASCII or 58b data) and walks a file's records once for every reader;
here is what a function type means: which records a reader takes, the
quantity of each (ordinate and denominator specific data types of records
9-10, fbsfast's ID lines), the checks on them, and how the records make an
:class:`~fbsfast.FRF` (output × input) or an
:class:`~fbsfast.data.operating.Operating` (channel × case, or channel ×
channel). Written through pyuff, read through pyuff (the scan reads the
headers itself).

Writing — :func:`write_uff`
---------------------------
One dataset 58 per (output, input) pair, outputs outer, inputs inner (so a
reader sees the labels in the FRF's order), preceded by one dataset 164
declaring SI units. Every dataset is

* function type 4 (FRF), complex double precision (ordinate data type 6),
  uneven abscissa: the frequencies (Hz) are stored with every value, never
  as a minimum + increment;
* record 6 (DoF identification): node and direction of the response and of
  the reference. Directions ``+X +Y +Z +RX +RY +RZ`` are codes 1…6, a scalar
  ``S`` is 0 (labels are canonical, so negative codes are never written).
  UFF nodes are integers: a ``NODE`` text that is a plain decimal integer
  (``"0"`` or no leading zero, at most 9 digits) *is* the node number and its
  entity name is ``NONE``; every other node name gets the smallest unused
  positive integer, in order of first appearance (outputs, then inputs; one
  number per name on both sides), and its first 10 characters (printable
  ASCII, anything else and blanks replaced by ``_``) as the entity name — the
  field holds 10 characters, so that is for other programs' display only;
* the exact node names are stored in ID lines 2–5, which are concatenated
  (80 characters each, 320 in all) and hold ::

      fbsfast-uff-1;<response node>;<reference node>;<quantity>;<k>/<N>;<crc>;

  with both names percent-encoded (UTF-8; ``%``, ``;``, blanks, control and
  non-ASCII characters are escaped, so each ID line is plain ASCII without
  blanks), followed by ``NONE`` lines. ``k/N`` numbers the dataset among
  the file's ``N`` FRF datasets and ``crc`` is the CRC-32 (8 hex digits) of
  what the reader takes from it — the two node names, the two direction
  codes, the quantity, the ordinate type and the abscissa and ordinate
  values as stored — so that a truncated file (fewer than ``N`` datasets)
  or a changed byte is refused on reading. A pair of names too long for
  320 characters is refused (use HDF5). ID line 1 is a readable
  description, ``"<output> / <input>"``;
* records 8–10: abscissa frequency (specific data type 18, ``Hz``);
  ordinate displacement (8, ``m`` or ``rad``), velocity (11, ``m/s``,
  ``rad/s``) or acceleration (12, ``m/s^2``, ``rad/s^2``) for receptance,
  mobility and accelerance — pressure (15, ``Pa``) for a scalar output; the
  denominator is the excitation force (13, ``N``, or ``N m`` for a rotation
  input). The unit exponents (length, force, temperature) are those of the
  dataset 58 units table.

Precision (what the format can hold): **ASCII** stores the abscissa as
``E13.5`` (6 significant digits: relative error ≤ 5e-6) and pyuff writes the
ordinate as ``E20.11`` (12 significant digits: relative error ≤ 5e-12 per real
and imaginary part). Writing refuses frequency lines that would coincide once
rounded. **Binary** (58b) stores IEEE doubles: exact. pyuff replaces NaN and
Inf by numbers when writing, so non-finite data is refused.

Reading — :func:`read_uff`
--------------------------
Every dataset 58 with function type 4 (ASCII or binary 58b) becomes one FRF
column; other datasets (151 header, 164 units, 15/2411 nodes…) and other
function types (coherence, spectra…) are skipped. Labels:

* a dataset written by fbsfast (ID lines 2–5 as above) gets back its exact
  node names and the direction of record 6;
* any other dataset, with ``entity="keep"`` (the default): ``"<node>:<dir>"``
  when the entity name is empty or ``NONE``, else ``"<entity>:<node>:<dir>"``
  (the node number is kept: many programs use one entity name, e.g. the test
  name, for every node); with ``entity="drop"``: always ``"<node>:<dir>"``. A
  negative direction code (a reversed sensor) gives ``NODE:-DIR``, which
  :class:`fbsfast.FRF` canonicalises by negating the data.

Outputs are the distinct response labels in file order, inputs the distinct
reference labels; every output × input pair may be present once (a pair
given twice is an error); missing pairs make a partial FRF (``present``
mask, zeros in the missing entries; ``missing="error"`` refuses them), and
every dataset must have the same abscissa. An ASCII abscissa is put back on
its uniform grid when the E13.5 rounding explains the difference
(:func:`snap_to_grid`; ``snap_freq=False`` keeps it as read).
:func:`scan_uff` reads the labels and the axis from the dataset headers
without parsing the data, and lists every function type the file holds.

The quantity comes from what the file says (:mod:`._uff_units`): the ID
lines of a file fbsfast wrote; record 9's specific data type of the motion
outputs (8 receptance, 11 mobility, 12 accelerance; 0 unknown and 1 general
say nothing); the dimension of the units labels (``m/s^2`` over ``N``, or
the whole unit in the ordinate label: ``(1/N)*(m/s^2)``, ``g/N``). A type
and a label that disagree are refused, naming the dataset and both, unless
``quantity=`` decides. Scalar outputs (direction 0: pressure 15 or any
other non-motion type) do not vote — a file with pressure *and*
displacement outputs is a receptance; a scalar output with a motion
ordinate, a motion output with a pressure (or other non-motion) ordinate,
or a denominator that is not a force (13, 9; 0 and 1 say nothing; a units
label that is not a force or a moment), is refused. Mixed quantities are
refused. When the file does not say, pass ``quantity=``.

Units: the values are converted to SI from the units labels of records
8-10 and the unit system of the last dataset 164 with the records' unit
exponents, where the factor is exact (``g``, ``mm``, ``mN``, ``in``,
``lbf``…; ``g^2/Hz`` takes 9.80665²), and the conversion is said in a
:class:`~fbsfast.io.UnitsWarning`; a unit fbsfast cannot read, or a label
and a unit system that disagree, is refused naming it.

Operating data — :func:`write_operating_uff`, :func:`read_operating_uff`
-------------------------------------------------------------------------
Spectra as function type 12 (one dataset per channel and case), CSDs as
their upper triangle of auto-spectra (2) and cross-spectra (3); the same
node mapping, ID-line names (tag ``fbsfast-uff-op-1``), count and CRC-32 as
FRFs (see the two functions). :func:`read_uff` skips these datasets and
:func:`read_operating_uff` skips FRFs.

Malformed, truncated or inconsistent files raise ``ValueError`` naming the
file (pyuff's own exceptions are wrapped). A file fbsfast wrote is checked
whole: the count ``N`` (also in the units dataset's description,
``fbsfast N``) and every dataset's checksum must agree. Foreign files carry
no such record: a truncation at a dataset boundary or a changed digit there
cannot be detected. Reading only parses numbers and
text: nothing in the file is executed, and the file is opened read-only.
"""

from __future__ import annotations

import contextlib
from dataclasses import replace
from functools import partial
from typing import Any
from urllib.parse import quote

import numpy as np

from ..data import dofs
from ..data.frf import FRF, QUANTITIES
from ..data.operating import QUANTITIES as OPERATING_QUANTITIES
from ..data.operating import Operating
from ._atomic import refuse_existing
from ._common import (
    DATASET_NAMES,
    FileScan,
    FunctionScan,
    as_frf,
    as_operating,
    as_path,
    check_quantity,
    first_nonfinite,
    make_operating,
)
from ._uff58 import (
    CRC_PLACEHOLDER,
    DIR_CODE,
    ENTITY_MODES,
    FORCE,
    FUNC_NAMES,
    NO_AXIS,
    PRESSURE,
    REACTION_FORCE,
    SAFE,
    UNKNOWN,
    Axis,
    Found,
    Header,
    Ids,
    Kind,
    Record,
    canonical,
    check_abscissa,
    check_ascii_abscissa,
    check_choice,
    check_crc,
    crc,
    dataset58,
    direction,
    dof_fields,
    foreign_node,
    node_numbers,
    pack_ids,
    pairs,
    read_records,
    scan_blocks,
    snap_to_grid,
    stored,
    type_name,
    unpack_ids,
    values,
    write_file,
)
from ._uff_units import (
    GENERAL,
    SI,
    UNIT_CODES,
    System,
    holds_excitation,
    is_excitation,
    parse_or_none,
    quantities,
    record_scale,
    silence,
    units_label,
    units_text,
)

__all__ = ["read_uff", "write_uff", "scan_uff", "snap_to_grid", "read_operating_uff", "write_operating_uff"]

#: marker at the start of ID line 2 of the datasets written by fbsfast
TAG = "fbsfast-uff-1"
#: marker at the start of ID line 2 of the operating datasets written by fbsfast
OPERATING_TAG = "fbsfast-uff-op-1"

_FRF = 4
_SPECTRUM, _AUTO_SPECTRUM, _CROSS_SPECTRUM, _PSD = 12, 2, 3, 9
_TIME = 1
_OP_FUNCS = (_SPECTRUM, _AUTO_SPECTRUM, _CROSS_SPECTRUM, _PSD)

# the ordinate specific data type (record 9) of each FRF quantity, and back
_MOTION_TYPE = {"receptance": 8, "mobility": 11, "accelerance": 12}
#: the FRF quantity of a motion response
_RESPONSE_QUANTITY = {"displacement": "receptance", "velocity": "mobility", "acceleration": "accelerance"}
#: ordinate specific data type of each operating quantity ("mixed": 0, unknown)
_OP_ORDINATE = {"displacement": 8, "velocity": 11, "acceleration": 12, "force": FORCE, "pressure": PRESSURE,
                "mixed": UNKNOWN}

# axis label, units label, (length, force, temperature) exponents: translation / rotation
_MOTION_AXIS = {
    "receptance": (("Displacement", "m", (1, 0, 0)), ("Rotation", "rad", (0, 0, 0))),
    "mobility": (("Velocity", "m/s", (1, 0, 0)), ("Angular velocity", "rad/s", (0, 0, 0))),
    "accelerance": (("Acceleration", "m/s^2", (1, 0, 0)), ("Angular acceleration", "rad/s^2", (0, 0, 0))),
}
_MOTION_AXIS_OF = {"displacement": "receptance", "velocity": "mobility", "acceleration": "accelerance"}
_PRESSURE_AXIS: Axis = ("Pressure", "Pa", (-2, 1, 0))
_FORCE_AXIS: tuple[Axis, Axis] = (("Force", "N", (0, 1, 0)), ("Moment", "N m", (1, 1, 0)))


def _longest(names: Any) -> str:
    """The name that takes the most room in the ID lines once encoded."""
    return max(names, key=lambda n: len(quote(n, safe=SAFE)))


# ---------------------------------------------------------------------------
# FRFs: writing
# ---------------------------------------------------------------------------


def _id_lines(rsp: str, ref: str, quantity: str, where: str, k: int = 0, n: int = 0,
              crc_: str = CRC_PLACEHOLDER) -> list[str]:
    return pack_ids(TAG, (rsp, ref), (quantity, f"{k}/{n}", crc_), f"node names {rsp!r} and {ref!r}", where)


def _checksum(rsp: str, ref: str, rdir: int, fdir: int, quantity: str, ordinate: int, x: np.ndarray,
              y: np.ndarray) -> str:
    """CRC-32 of what a reader takes from one dataset (see the module docstring)."""
    return crc((rsp, ref, rdir, fdir, quantity, ordinate), x, y)


def _dataset58(k: int, n_sets: int, out: dofs.DoF, inp: dofs.DoF, numbers: dict[str, int], quantity: str,
               freq: np.ndarray, column: np.ndarray, binary: bool, where: str) -> dict[str, Any]:
    ordinate = PRESSURE if out.is_scalar else _MOTION_TYPE[quantity]
    x, y = stored(freq, column, binary)
    crc_ = _checksum(out.node, inp.node, DIR_CODE[out.direction], DIR_CODE[inp.direction], quantity,
                     ordinate, x, y)
    return dataset58(
        k=k, func=_FRF, binary=binary, text=f"{out.label} / {inp.label}",
        ids=_id_lines(out.node, inp.node, quantity, where, k, n_sets, crc_), load_case=0,
        rsp=dof_fields(out, numbers), ref=dof_fields(inp, numbers),
        ordinate=(ordinate, _PRESSURE_AXIS if out.is_scalar else _MOTION_AXIS[quantity][out.is_rotation]),
        denominator=(FORCE, _FORCE_AXIS[inp.is_rotation]), x=freq, y=column)


def write_uff(path: Any, frf: FRF, *, binary: bool = False, overwrite: bool = False) -> None:
    """Write ``frf`` as UFF datasets 58 (``binary=True``: 58b), atomically.

    See the module documentation for the layout, the label ↔ node mapping
    and the precision of the ASCII form. An existing ``path`` raises
    ``FileExistsError`` unless ``overwrite=True``. A partial FRF (``present``
    mask) is written without its missing entries.
    """
    frf = as_frf(frf)
    final = refuse_existing(as_path(path), overwrite)
    where = str(final)
    freq = np.ascontiguousarray(frf.freq, dtype=np.float64)
    bad = first_nonfinite(frf.data)
    if bad is not None:
        k, i, j = bad
        raise ValueError(f"{where}: non-finite FRF value at line {k}, output {frf.outputs[i]!r}, input "
                         f"{frf.inputs[j]!r}; UFF writing (pyuff) would silently replace it by a number")
    if not binary:
        check_ascii_abscissa(freq, where)
    outs = [dofs.parse(x) for x in frf.outputs]
    ins = [dofs.parse(x) for x in frf.inputs]
    numbers = node_numbers([d.node for d in outs + ins])
    present = np.ones((len(outs), len(ins)), dtype=bool) if frf.present is None else frf.present
    n_sets = int(present.sum())  # a partial FRF: only its measured entries are written
    # refuse names too long for the ID lines before writing anything: the
    # longest encoded output node with the longest encoded input node
    _id_lines(_longest({d.node for d in outs}), _longest({d.node for d in ins}), frf.quantity, where, n_sets,
              n_sets)
    entries = [(a, b) for a in range(len(outs)) for b in range(len(ins)) if present[a, b]]

    def datasets() -> Any:
        for k, (a, b) in enumerate(entries, start=1):
            o, i = outs[a], ins[b]
            column = np.ascontiguousarray(frf.data[:, a, b], dtype=np.complex128)
            ds = _dataset58(k, n_sets, o, i, numbers, frf.quantity, freq, column, binary, where)
            yield ds, f"the dataset of {o.label} / {i.label}"

    write_file(final, overwrite, _FRF_KIND.count, n_sets, datasets())


# ---------------------------------------------------------------------------
# FRFs: reading
# ---------------------------------------------------------------------------


def _frf_ids(ds: Any) -> Ids | None:
    """fbsfast's ID lines of an FRF dataset (names: response, reference node), or None (a foreign dataset)."""
    ids = unpack_ids(ds, TAG, 2)
    return ids if ids is not None and all(ids.names) else None


def _frf_record(ds: dict[str, Any], k: int, where: str, votes: dict[str, int], entity: str = "keep", *,
                quantity: str | None = None, silent: dict[str, str] | None = None) -> Record:
    """One FRF dataset 58, checked; its quantity (the vote of ID lines, its
    record 9 type and its units labels, which must agree unless ``quantity``
    is given) goes into ``votes``, and the first record that says none into
    ``silent``."""
    silent = {} if silent is None else silent
    x, y = values(ds, k, where)
    payload = _frf_ids(ds)
    if payload is not None:
        (rnode, fnode), pq = payload.names, payload.quantity
        if pq in QUANTITIES:
            votes.setdefault(pq, k)
        if payload.crc is not None:
            check_crc(_checksum(rnode, fnode, int(ds.get("rsp_dir", 0)), int(ds.get("ref_dir", 0)), pq,
                                ds.get("ordinate_spec_data_type", 0), x, y), payload, k, where)
    else:
        rnode = foreign_node(ds.get("rsp_ent_name"), ds.get("rsp_node"), entity)
        fnode = foreign_node(ds.get("ref_ent_name"), ds.get("ref_node"), entity)
    rdir = direction(ds.get("rsp_dir"), k, "response", where)
    fdir = direction(ds.get("ref_dir"), k, "reference", where)
    output, inp = f"{rnode}:{rdir}", f"{fnode}:{fdir}"

    check_abscissa(ds, k, f"{output} / {inp}", where)
    what = f"dataset {k} ({output} / {inp})"
    den = ds.get("orddenom_spec_data_type", 0)
    den_unit = parse_or_none(units_label(ds, "orddenom"))
    if den not in (UNKNOWN, GENERAL, FORCE, REACTION_FORCE):
        raise ValueError(f"{where}: {what}: the ordinate denominator is "
                         f"{type_name(den)}, not a force (13): not a receptance, mobility or accelerance")
    if den_unit is not None and not is_excitation(den_unit):
        raise ValueError(f"{where}: {what}: the ordinate denominator units label "
                         f"{units_label(ds, 'orddenom')!r} is not a force or a moment: not a receptance, mobility "
                         "or accelerance")
    num_unit = parse_or_none(units_label(ds, "ordinate"))
    if den_unit is not None and num_unit is not None and holds_excitation(num_unit):
        raise ValueError(f"{where}: {what}: the ordinate units label {units_label(ds, 'ordinate')!r} already "
                         f"holds the excitation and record 10 gives it again ({units_label(ds, 'orddenom')!r}): "
                         "cannot tell the unit of the values — correct one of the labels")
    by_type, by_label = quantities(ds, _FRF)
    lab = units_text(ds)
    if rdir == dofs.SCALAR:
        motion = next((q for q in (by_type, by_label) if q in _RESPONSE_QUANTITY), None)
        if motion is not None:
            said = (f"ordinate, {type_name(ds.get('ordinate_spec_data_type'))}" if motion == by_type else
                    f"units label, {lab!r} ({motion})")
            raise ValueError(
                f"{where}: {what}: a scalar response (direction 0) with a motion {said}; fbsfast keeps scalar "
                "outputs (NODE:S) for non-motion quantities such as pressure — give the response a direction")
        return Record(k, _FRF, output, inp, x, y, payload, bool(ds.get("binary")))
    for q, said in ((by_type, f"{type_name(ds.get('ordinate_spec_data_type'))}"), (by_label, f"units {lab!r}")):
        if q is not None and q not in _RESPONSE_QUANTITY:
            raise ValueError(f"{where}: {what}: the ordinate of a motion response is {said}"
                             f"{'' if q.startswith('<') else f' ({q})'}, not displacement (8), velocity (11) or "
                             "acceleration (12)")
    if by_type is not None and by_label is not None and by_type != by_label:
        if quantity is None:
            raise ValueError(
                f"{where}: {what}: record 9's specific data type {type_name(ds.get('ordinate_spec_data_type'))} "
                f"says {_RESPONSE_QUANTITY[by_type]} but its units {lab!r} say {_RESPONSE_QUANTITY[by_label]}: "
                "pass quantity='receptance', 'mobility' or 'accelerance' to say which")
        return Record(k, _FRF, output, inp, x, y, payload, bool(ds.get("binary")))  # quantity= decides
    said_q = by_label or by_type
    if said_q is not None:
        votes.setdefault(_RESPONSE_QUANTITY[said_q], k)
    elif payload is None:
        silent.setdefault("first", f"dataset {k}: {silence(ds)}")
    return Record(k, _FRF, output, inp, x, y, payload, bool(ds.get("binary")))


_FRF_KIND = Kind("FRF", (_FRF,), "fbsfast", "FRF (dataset 58 with function type 4)", _frf_record)


def _quantity(votes: dict[str, int], quantity: str | None, where: str, silent: dict[str, str] | None = None) -> str:
    if len(votes) > 1:
        (qa, ka), (qb, kb) = sorted(votes.items(), key=lambda kv: kv[1])[:2]
        raise ValueError(f"{where}: mixed quantities: dataset {ka} is {qa}, dataset {kb} is {qb}")
    if votes:
        (q, k), = votes.items()
        if quantity is not None and quantity != q:
            raise ValueError(f"{where}: quantity={quantity!r} was given but the file holds {q} "
                             f"(dataset {k})")
        return q
    if quantity is None:
        why = (silent or {}).get("first", "no dataset says it")
        raise ValueError(f"{where}: the file does not say the quantity ({why}): pass quantity='receptance', "
                         "'mobility' or 'accelerance'")
    return quantity


def read_uff(path: Any, *, quantity: str | None = None, entity: str = "keep", missing: str = "mask",
             snap_freq: bool = True) -> FRF:
    """Read every FRF dataset 58 (ASCII or 58b) of a UFF file into one FRF.

    Parameters
    ----------
    path : the file.
    quantity : the quantity when the file does not record it (ordinate data
        type 0); if the file records one, they must agree.
    entity : ``"keep"`` (default) or ``"drop"``: what a foreign dataset's
        entity name (record 6) becomes. ``"keep"``: part of the node name,
        ``"<entity>:<node>:<dir>"`` (``NONE`` and blank names are left out:
        ``"<node>:<dir>"``); ``"drop"``: always ``"<node>:<dir>"`` — two
        datasets that then name the same DoF pair are an error naming both.
        Datasets fbsfast wrote carry their exact node names and ignore it.
    missing : ``"mask"`` (default) or ``"error"``: an incomplete output ×
        input matrix becomes a partial FRF (``present`` mask, 0 in the
        missing entries), or is refused naming the first missing pair.
    snap_freq : put the abscissa back on its uniform grid when every value
        is within the rounding of the file's written precision (see
        :func:`snap_to_grid`); ``False`` keeps the values as read.

    See the module documentation for the label rules and the checks.
    """
    path = as_path(path)
    where = str(path)
    if quantity is not None:
        check_quantity(quantity, where)
    check_choice(entity, "entity", ENTITY_MODES, where)
    check_choice(missing, "missing", ("mask", "error"), where)
    silent: dict[str, str] = {}
    kind = replace(_FRF_KIND, record=partial(_frf_record, quantity=quantity, silent=silent))
    return read_records(path, kind, lambda found: _assemble_frf(found, quantity, entity, missing, silent),
                        entity=entity, snap=snap_freq)


def _assemble_frf(found: Found, quantity: str | None, entity: str, missing: str,
                  silent: dict[str, str] | None = None) -> FRF:
    """The output × input FRF of the records: each pair once, a missing pair masked (or refused)."""
    where = found.where
    q = _quantity(found.votes, quantity, where, silent)
    x0 = found.abscissa()  # the abscissa, shared by every dataset
    hint = " — with entity='drop' two entity names may give one label; use entity='keep'" if entity == "drop" else ""
    m = pairs(found.records, lambda r: ((r.output, 1.0), (r.input, 1.0)),
              lambda first, r, a, b: f"{where}: output {a} / input {b} appears twice (datasets {first} and "
                                     f"{r.k})" + hint)
    outputs, inputs = m.rows, m.cols
    present = m.present()
    if missing == "error" and not present.all():
        a, b = np.argwhere(~present)[0]
        raise ValueError(
            f"{where}: incomplete FRF matrix: no dataset for output {outputs[a]} / input {inputs[b]} "
            f"({len(m.seen)} of the {present.size} pairs of {len(outputs)} outputs × {len(inputs)} inputs "
            "present; missing='mask' reads it as a partial FRF)")
    data = m.take(x0.size)
    found.records.clear()
    try:
        return FRF(x0, data, outputs, inputs, q, layout="pyfbs", present=None if present.all() else present)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


# ---------------------------------------------------------------------------
# FRFs: scanning the headers
# ---------------------------------------------------------------------------


def _scan_labels(h: Header, func: int, entity: str) -> tuple[str, str, str | None]:
    """(response label, reference label or case name, the quantity fbsfast's ID lines say) of a header."""
    rdir = h.direction("rsp")
    if func == _FRF:
        ids = _frf_ids(h.id_lines())
        rnode, fnode = ids.names if ids is not None else (h.node("rsp", entity), h.node("ref", entity))
        return dofs.parse(f"{rnode}:{rdir}").label, dofs.parse(f"{fnode}:{h.direction('ref')}").label, (
            ids.quantity if ids is not None and ids.quantity in QUANTITIES else None)
    ids = _op_ids(h.id_lines()) if func in _OP_FUNCS else None
    node = ids.names[1] if ids is not None else h.node("rsp", entity)
    out = dofs.parse(f"{node}:{rdir}").label
    q = ids.quantity if ids is not None else None
    if func in (_SPECTRUM, _TIME):
        return out, ids.names[2] if ids is not None else f"case{h.load_case()}", q
    other = ids.names[2] if ids is not None else h.node("ref", entity)
    return out, dofs.parse(f"{other}:{h.direction('ref')}").label, q


class _Group:
    """What the scan gathers of the datasets of one function type."""

    def __init__(self, func: int, h: Header, axes: dict[str, Any], system: System) -> None:
        self.func, self.n = func, 0
        self.channels: dict[str, None] = {}
        self.references: dict[str, None] = {}
        self.quantities: dict[str, None] = {}
        self.units_texts: dict[str, None] = {}
        x = h.abscissa()
        self.n_points, self.first, self.last = x.size, float(x[0]), float(x[-1])
        self.abscissa = units_label(axes, "abscissa") or "NONE"
        try:
            fx, fy = record_scale(axes, system, h.k, h.where)
            self.fx = fx
            self.note = "" if fx == fy == 1.0 else (
                f"to SI ×{fy:.10g}" + (f", abscissa ×{fx:.10g}" if fx != 1.0 else ""))
        except ValueError as exc:
            self.fx = 1.0
            self.note = f"not readable: {str(exc).split(': ', 2)[-1]}"
        self.x, self.binary = x, h.binary

    def add(self, out: str, ref: str, said: str | None, text: str) -> None:
        self.n += 1
        self.channels.setdefault(out, None)
        self.references.setdefault(ref, None)
        self.units_texts.setdefault(text, None)
        if said is not None:
            self.quantities.setdefault(said, None)

    def result(self) -> FunctionScan:
        q = next(iter(self.quantities)) if len(self.quantities) == 1 else "mixed" if self.quantities else None
        return FunctionScan(self.func, FUNC_NAMES.get(self.func, f"function type {self.func}"), self.n,
                            tuple(self.channels), tuple(self.references), self.n_points, self.first, self.last,
                            self.abscissa, " | ".join(self.units_texts), q, self.note)


def _said(axes: dict[str, Any], func: int, rdir: str, ids_quantity: str | None) -> str | None:
    """The quantity one header says (its ID lines, else its type and labels where they agree)."""
    if ids_quantity is not None:
        return ids_quantity
    by_type, by_label = quantities(axes, func)
    by_type = None if by_type is not None and by_type.startswith("<") else by_type
    if by_type is not None and by_label is not None and by_type != by_label:
        return None
    q = by_label or by_type
    if func == _FRF:
        return None if rdir == dofs.SCALAR else _RESPONSE_QUANTITY.get(q or "")
    return q


def scan_uff(path: Any, *, entity: str = "keep", snap_freq: bool = True, quantity: str | None = None) -> FileScan:
    """What a UFF file holds, from the dataset headers alone (records 1-11),
    without parsing the data: every function type (:attr:`FileScan.contents`:
    time responses, spectra, auto- and cross-spectra, PSDs, coherence,
    FRFs…) with its channels, references or cases, points, abscissa range,
    units and quantity; and of the FRFs (function type 4) the labels, the
    frequency axis, the quantity and the dataset count :func:`read_uff`
    would give. The abscissa comes from record 7 (even spacing) or from the
    first dataset's data block (uneven). Labels, ``entity`` and
    ``snap_freq`` follow :func:`read_uff`; ``quantity`` too: the FRFs'
    quantity when the file does not say it, refused when it says another.
    Nothing is checked beyond the headers (no checksums: the readers do
    that)."""
    path = as_path(path)
    where = str(path)
    check_choice(entity, "entity", ENTITY_MODES, where)
    if quantity is not None:
        check_quantity(quantity, where)
    out_pos: dict[str, int] = {}
    in_pos: dict[str, int] = {}
    seen: set[tuple[int, int]] = set()
    votes: dict[str, int] = {}
    groups: dict[int, _Group] = {}
    counts: dict[int, int] = {}
    system = SI
    systems: dict[str, None] = {}
    with contextlib.closing(scan_blocks(path, where)) as blocks:
        for k, t, what in blocks:
            counts[t] = counts.get(t, 0) + 1
            if t == 164:
                system = what
                systems.setdefault(UNIT_CODES.get(system.code, str(system.code)), None)
                continue
            if t != 58:
                continue
            h: Header = what
            func = h.func()
            axes = h.axes()
            out, ref, ids_q = _scan_labels(h, func, entity)
            said = _said(axes, func, h.direction("rsp"), ids_q)
            g = groups.get(func)
            if g is None:
                g = groups[func] = _Group(func, h, axes, system)
            g.add(out, ref, said, units_text(axes, system))
            if func != _FRF:
                continue
            if said is not None:
                votes.setdefault(said, k)
            seen.add((out_pos.setdefault(out, len(out_pos)), in_pos.setdefault(ref, len(in_pos))))
    if 58 not in counts:
        held = ", ".join(f"{t} ({DATASET_NAMES[t]})" if t in DATASET_NAMES else str(t) for t in counts)
        raise ValueError(f"{where}: no dataset 58 in the file (it holds datasets {held})")
    present = np.zeros((len(out_pos), len(in_pos)), dtype=bool)
    for a, b in seen:
        present[a, b] = True
    frf = groups.get(_FRF)
    freq = np.zeros(0)
    q = None
    if frf is not None:
        freq = frf.x * frf.fx  # in Hz, as read_uff gives it
        if snap_freq and not frf.binary:
            freq = snap_to_grid(freq, 6)
        if (len(votes) == 1 or quantity is not None) and (votes or quantity):
            q = _quantity(votes, quantity, where)  # a mix with quantity= given is refused, as read_uff does
    contents = tuple(g.result() for g in groups.values())
    n_frf = frf.n if frf is not None else 0
    return FileScan(where, "uff", tuple(out_pos), tuple(in_pos), freq, q, present, n_frf, contents,
                    {t: counts[t] for t in counts}, " then ".join(systems) or "SI")


# ---------------------------------------------------------------------------
# operating data: spectra (function type 12) and CSDs (2 auto, 3 cross, 9 PSD)
# ---------------------------------------------------------------------------


def _op_axis(quantity: str, d: dofs.DoF) -> Axis:
    if quantity in _MOTION_AXIS_OF:
        return _MOTION_AXIS[_MOTION_AXIS_OF[quantity]][d.is_rotation]
    if quantity == "force":
        return _FORCE_AXIS[d.is_rotation]
    if quantity == "pressure":
        return _PRESSURE_AXIS
    return NO_AXIS


def _op_ordinate(quantity: str, a: dofs.DoF, b: dofs.DoF | None) -> tuple[int, Axis]:
    """Record 9 of a spectrum of ``a`` (``b`` None) or a cross-spectrum
    of ``a`` and ``b``: the units of ``a`` (times those of ``b``)."""
    lab, units, exps = _op_axis(quantity, a)
    if b is not None:
        lab2, units2, exps2 = _op_axis(quantity, b)
        if units != "NONE":
            units = f"{units}*{units2}"
        exps = (exps[0] + exps2[0], exps[1] + exps2[1], exps[2] + exps2[2])
    return _OP_ORDINATE[quantity], (lab, units, exps)


def _op_checksum(kind: str, node: str, other: str, rdir: int, fdir: int, quantity: str, func: int, ordinate: int,
                 x: np.ndarray, y: np.ndarray) -> str:
    return crc((OPERATING_TAG, kind, node, other, rdir, fdir, quantity, func, ordinate), x, y)


def _op_id_lines(kind: str, node: str, other: str, quantity: str, where: str, k: int, n: int,
                 crc_: str = CRC_PLACEHOLDER) -> list[str]:
    what = f"node names {node!r} and {other!r}" if kind == "csd" else f"node name {node!r} and case name {other!r}"
    return pack_ids(OPERATING_TAG, (kind, node, other), (quantity, f"{k}/{n}", crc_), what, where)


def write_operating_uff(path: Any, op: Operating, *, binary: bool = False, overwrite: bool = False) -> None:
    """Write operating spectra or a CSD as UFF datasets 58 (``binary=True``:
    58b), atomically.

    Spectra: one dataset of function type 12 (spectrum) per channel and case
    (channels outer, cases inner), the channel as the response (record 6,
    node and direction as :func:`write_uff` maps them), the reference empty
    (node 0, direction 0), the case index in the load case field and the case
    name in the ID lines. CSD: the upper triangle, ``S[i, j]`` for ``i <= j``,
    channel ``i`` the response and ``j`` the reference: function type 2
    (auto-spectrum) on the diagonal, 3 (cross-spectrum) above it. ID lines
    2–5 hold ``fbsfast-uff-op-1;<kind>;<node>;<reference node or case
    name>;<quantity>;<k>/<N>;<crc>;`` (as for FRFs: the exact names, the
    dataset count and a CRC-32 of what the reader takes). The ordinate
    specific data type is the quantity's (displacement 8, velocity 11,
    acceleration 12, force 13, pressure 15; mixed 0). Precision: as
    :func:`write_uff`.
    """
    op = as_operating(op)
    final = refuse_existing(as_path(path), overwrite)
    where = str(final)
    if op.n_channels == 0 or op.data.shape[2] == 0:
        raise ValueError(f"{where}: operating data needs at least one channel"
                         + (" and one case" if not op.is_csd else ""))
    freq = np.ascontiguousarray(op.freq, dtype=np.float64)
    bad = first_nonfinite(op.data)
    if bad is not None:
        k, i, j = bad
        raise ValueError(f"{where}: non-finite value at line {k}, channel {op.channels[i]!r}; UFF writing "
                         "(pyuff) would silently replace it by a number")
    if not binary:
        check_ascii_abscissa(freq, where)
    chans = [dofs.parse(c) for c in op.channels]
    numbers = node_numbers([d.node for d in chans])
    if op.is_csd:
        entries = [(i, j) for i in range(op.n_channels) for j in range(i, op.n_channels)]
    else:
        entries = [(i, j) for i in range(op.n_channels) for j in range(op.n_cases)]
    n_sets = len(entries)
    # names too long for the ID lines are refused before anything is written
    longest = _longest(d.node for d in chans)
    _op_id_lines(op.kind, longest, longest if op.is_csd else _longest(op.cases), op.quantity, where, n_sets, n_sets)

    def datasets() -> Any:
        for k, (i, j) in enumerate(entries, start=1):
            column = np.ascontiguousarray(op.data[:, i, j], dtype=np.complex128)
            yield _op_dataset58(k, n_sets, op, chans, numbers, i, j, freq, column, binary, where)

    write_file(final, overwrite, _OP_KIND.count, n_sets, datasets())


def _op_dataset58(k: int, n_sets: int, op: Operating, chans: list[dofs.DoF], numbers: dict[str, int], i: int,
                  j: int, freq: np.ndarray, column: np.ndarray, binary: bool,
                  where: str) -> tuple[dict[str, Any], str]:
    a = chans[i]
    b = chans[j] if op.is_csd else None
    if b is not None:
        func = _AUTO_SPECTRUM if i == j else _CROSS_SPECTRUM
        other, what, case_id = b.node, f"the CSD entry {a.label} / {b.label}", 0
        text = f"CSD {a.label} / {b.label}"
        ref = dof_fields(b, numbers)
    else:
        func = _SPECTRUM
        other, what, case_id = op.cases[j], f"the spectrum of {a.label}, case {op.cases[j]!r}", j
        text = f"{a.label} spectrum, case {op.cases[j]}"
        ref = ("NONE", 0, 0)
    ordinate = _op_ordinate(op.quantity, a, b)
    x, y = stored(freq, column, binary)
    rdir = DIR_CODE[a.direction]
    crc_ = _op_checksum(op.kind, a.node, other, rdir, ref[2], op.quantity, func, ordinate[0], x, y)
    ds = dataset58(k=k, func=func, binary=binary, text=text,
                   ids=_op_id_lines(op.kind, a.node, other, op.quantity, where, k, n_sets, crc_),
                   load_case=case_id, rsp=dof_fields(a, numbers), ref=ref, ordinate=ordinate,
                   denominator=(UNKNOWN, NO_AXIS), x=freq, y=column)
    return ds, what


def _op_ids(ds: dict[str, Any]) -> Ids | None:
    """fbsfast's operating ID lines of a dataset (names: kind, node, the
    reference node or case), or None (foreign)."""
    ids = unpack_ids(ds, OPERATING_TAG, 3)
    return ids if ids is not None and ids.crc is not None else None


def _op_record(ds: dict[str, Any], k: int, where: str, votes: dict[str, int], entity: str, *,
               quantity: str | None = None, silent: dict[str, str] | None = None) -> Record:
    """One operating dataset 58 (spectrum, auto- or cross-spectrum, PSD),
    checked: a spectrum's input is its case, a CSD entry's its reference
    DoF. Its quantity, from the ID lines or from record 9's type and the
    units labels (which must agree unless ``quantity`` is given), goes into
    ``votes``; the first record that says none into ``silent``."""
    silent = {} if silent is None else silent
    func = int(ds.get("func_type", 0))
    x, y = values(ds, k, where)
    rdir = direction(ds.get("rsp_dir"), k, "response", where)
    ids = _op_ids(ds)
    if ids is not None:
        kind, node, other = ids.names
        if kind != ("spectra" if func == _SPECTRUM else "csd"):
            raise ValueError(f"{where}: dataset {k}: function type {FUNC_NAMES.get(func, func)} but its ID lines "
                             f"say {kind!r}: corrupt UFF file")
        check_crc(_op_checksum(kind, node, other, int(ds.get("rsp_dir", 0)), int(ds.get("ref_dir", 0)),
                               ids.quantity, func, ds.get("ordinate_spec_data_type", 0), x, y), ids, k, where)
        votes.setdefault(ids.quantity, k)
        output = f"{node}:{rdir}"
    else:
        other = None
        output = f"{foreign_node(ds.get('rsp_ent_name'), ds.get('rsp_node'), entity)}:{rdir}"
        by_type, by_label = quantities(ds, func)
        by_type = None if by_type is not None and by_type.startswith("<") else by_type
        if by_type is not None and by_label is not None and by_type != by_label:
            if quantity is None:
                raise ValueError(
                    f"{where}: dataset {k} ({output}, {FUNC_NAMES.get(func, func)}): record 9's specific data type "
                    f"{type_name(ds.get('ordinate_spec_data_type'))} says {by_type} but its units "
                    f"{units_text(ds)!r} say {by_label}: pass quantity= (one of "
                    f"{', '.join(OPERATING_QUANTITIES)}) to say which")
        elif by_label or by_type:
            votes.setdefault(by_label or by_type or "", k)
        else:
            silent.setdefault("first", f"dataset {k}: {silence(ds)}")
    check_abscissa(ds, k, output, where)
    if func == _SPECTRUM:
        case = other if other is not None else f"case{int(ds.get('load_case_id', 0))}"
        return Record(k, func, output, case, x, y, ids, bool(ds.get("binary")))
    fdir = direction(ds.get("ref_dir"), k, "reference", where)
    ref_node = other if other is not None else foreign_node(ds.get("ref_ent_name"), ds.get("ref_node"), entity)
    return Record(k, func, output, f"{ref_node}:{fdir}", x, y, ids, bool(ds.get("binary")))


_OP_KIND = Kind("operating", _OP_FUNCS, "fbsfast-operating",
                "operating data (dataset 58 with function type 12 spectrum, 2 auto-spectrum, 3 cross-spectrum or "
                "9 PSD)", _op_record)


def _op_quantity(votes: dict[str, int], quantity: str | None, where: str, silent: dict[str, str] | None = None) -> str:
    if quantity is not None and quantity not in OPERATING_QUANTITIES:
        raise ValueError(f"{where}: quantity must be one of {OPERATING_QUANTITIES}, got {quantity!r}")
    if not votes:
        if quantity is None:
            why = (silent or {}).get("first", "no dataset says it")
            raise ValueError(f"{where}: the file does not say the quantity ({why}): pass quantity= (one of "
                             f"{', '.join(OPERATING_QUANTITIES)})")
        return quantity
    q = next(iter(votes)) if len(votes) == 1 else "mixed"
    if quantity is not None and quantity != q:
        raise ValueError(f"{where}: quantity={quantity!r} was given but the file holds {q}")
    return q


def read_operating_uff(path: Any, *, quantity: str | None = None, entity: str = "keep",
                       snap_freq: bool = True) -> Operating:
    """Read the operating spectra (function type 12) or the CSD (function
    types 2 auto-spectrum, 9 PSD, 3 cross-spectrum) of a UFF file.

    Spectra: one dataset per channel and case (the case from fbsfast's ID
    lines, else ``"case<load case id>"``); every channel × case once. CSD:
    the entry ``S[response, reference]``; a matrix given by its upper or its
    lower triangle is completed by conjugate symmetry, and an entry missing
    from both is refused, naming it. Other datasets and function types (FRFs,
    coherence…) are skipped; a file with both spectra and CSD entries is
    refused. Labels, ``entity``, ``snap_freq``, the units and the checks of a
    file fbsfast wrote (count and CRC of every dataset) follow
    :func:`read_uff`. ``quantity``: for a file that does not record it
    (ordinate type 0); the quantity is taken from fbsfast's ID lines, else
    from the ordinate type (8 displacement, 11 velocity, 12 acceleration,
    13/9 force, 15 pressure; several: ``"mixed"``).
    """
    path = as_path(path)
    where = str(path)
    check_choice(entity, "entity", ENTITY_MODES, where)
    if quantity is not None and quantity not in OPERATING_QUANTITIES:
        raise ValueError(f"{where}: quantity must be one of {OPERATING_QUANTITIES}, got {quantity!r}")
    silent: dict[str, str] = {}
    kind = replace(_OP_KIND, record=partial(_op_record, quantity=quantity, silent=silent))
    return read_records(path, kind, lambda found: _assemble_operating(found, quantity, entity, silent),
                        entity=entity, snap=snap_freq)


def _assemble_operating(found: Found, quantity: str | None, entity: str = "keep",
                        silent: dict[str, str] | None = None) -> Operating:
    """Spectra (channel × case) or a CSD (channel × channel) of the records: never both."""
    where, groups = found.where, found.by_func()
    spectra = groups.get(_SPECTRUM, [])
    if spectra and len(groups) > 1:
        other = next(r for r in found.records if r.func != _SPECTRUM)
        raise ValueError(f"{where}: the file holds both spectra (dataset {spectra[0].k}) and CSD entries (dataset "
                         f"{other.k}, {FUNC_NAMES[other.func]}); write them to separate files")
    kind = "spectra" if spectra else "csd"
    q = _op_quantity(found.votes, quantity, where, silent)
    x0 = found.abscissa()
    if spectra:
        channels, cases, data = _op_spectra(found.records, where, x0.size)
    else:
        channels, cases, data = _op_csd(found.records, where, x0.size, entity)
    found.records.clear()
    return make_operating(where, x0, data, channels, None if kind == "csd" else cases, kind, q)


def _op_spectra(records: list[Record], where: str, n_lines: int) -> tuple[list[str], list[str], np.ndarray]:
    m = pairs(records, lambda r: (canonical(r.output, where, r.k), (r.input, 1.0)),
              lambda first, r, a, b: f"{where}: the spectrum of channel {a}, case {b!r} appears twice (datasets "
                                     f"{first} and {r.k})")
    channels, cases = m.rows, m.cols
    if len(m.seen) != len(channels) * len(cases):
        a, b = next((a, b) for a in range(len(channels)) for b in range(len(cases)) if (a, b) not in m.seen)
        raise ValueError(f"{where}: incomplete spectra: no dataset for channel {channels[a]}, case {cases[b]!r} "
                         f"({len(m.seen)} of {len(channels)} channels × {len(cases)} cases present)")
    return channels, cases, m.take(n_lines)


def _csd_labels(r: Record, where: str, entity: str = "keep") -> tuple[tuple[str, float], tuple[str, float]]:
    a, b = canonical(r.output, where, r.k), canonical(r.input, where, r.k)
    if r.func in (_AUTO_SPECTRUM, _PSD) and a[0] != b[0]:
        # a foreign file's response and reference of one channel may differ only by their entity names
        same_dof = r.ids is None and entity == "keep" and a[0].split(":")[-2:] == b[0].split(":")[-2:]
        hint = (f"; they name the same node and direction under different entity names: entity='drop' reads "
                f"them as one DoF, {':'.join(a[0].split(':')[-2:])}" if same_dof else "")
        raise ValueError(f"{where}: dataset {r.k}: a {FUNC_NAMES[r.func]} (function type {r.func}) is of one "
                         f"channel, but its response is {a[0]} and its reference another, {b[0]}{hint}")
    return a, b


def _op_csd(records: list[Record], where: str, n_lines: int,
            entity: str = "keep") -> tuple[list[str], list[str], np.ndarray]:
    m = pairs(records, lambda r: _csd_labels(r, where, entity),
              lambda first, r, a, b: f"{where}: the CSD entry {a} / {b} appears twice (datasets {first} and "
                                     f"{r.k})", square=True)
    channels, n = m.rows, len(m.rows)
    data = m.take(n_lines)
    for a in range(n):
        for b in range(n):
            if (a, b) in m.seen:
                continue
            if (b, a) not in m.seen:
                raise ValueError(f"{where}: incomplete CSD: no dataset for the entry {channels[a]} / {channels[b]} "
                                 f"nor for {channels[b]} / {channels[a]} ({len(m.seen)} datasets for {n} channels)")
            data[:, a, b] = data[:, b, a].conj()
    return channels, [], data
