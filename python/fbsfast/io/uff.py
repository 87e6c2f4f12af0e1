"""Universal File Format, dataset 58 (function at nodal DoF), through pyuff.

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
without parsing the data. The quantity comes from the
ordinate specific data type of the motion outputs: 8 receptance, 11 mobility,
12 acceleration. Scalar outputs (direction 0: pressure 15 or any other
non-motion type) do not vote — a file with pressure *and* displacement
outputs is a receptance; a scalar output with a motion ordinate, a motion
output with a pressure (or other non-motion) ordinate, or a denominator
that is not a force (13, 9, or 0 unknown), is refused. Mixed quantities
are refused. When the file does not say (ordinate type 0 "unknown", or only
scalar outputs of a foreign file), pass ``quantity=``. A dataset 164 with
other than SI length and force units is refused (no unit conversion is
done).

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

import gc
import mmap
import os
import re
import tempfile
import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote

import numpy as np
import pyuff

from ..data import dofs
from ..data.frf import FRF, QUANTITIES
from ..data.operating import QUANTITIES as OPERATING_QUANTITIES
from ..data.operating import Operating
from ._atomic import atomic_path, refuse_existing
from ._common import (
    FileScan,
    as_frf,
    as_operating,
    as_path,
    check_quantity,
    first_nonfinite,
    make_operating,
    root_cause,
)

__all__ = ["read_uff", "write_uff", "scan_uff", "snap_to_grid", "read_operating_uff", "write_operating_uff"]

#: marker at the start of ID line 2 of the datasets written by fbsfast
TAG = "fbsfast-uff-1"

_DIR_CODE = {"X": 1, "Y": 2, "Z": 3, "RX": 4, "RY": 5, "RZ": 6, dofs.SCALAR: 0}
_CODE_DIR = {v: k for k, v in _DIR_CODE.items()}

# specific data types (records 8-11)
_FREQUENCY, _FORCE, _REACTION_FORCE, _PRESSURE, _UNKNOWN = 18, 13, 9, 15, 0
_MOTION_TYPE = {"receptance": 8, "mobility": 11, "accelerance": 12}
_TYPE_QUANTITY = {v: k for k, v in _MOTION_TYPE.items()}
_TYPE_NAMES = {0: "unknown", 1: "general", 2: "stress", 3: "strain", 5: "temperature", 6: "heat flux",
               8: "displacement", 9: "reaction force", 11: "velocity", 12: "acceleration",
               13: "excitation force", 15: "pressure", 16: "mass", 17: "time", 18: "frequency",
               19: "rpm", 20: "order"}
_FUNC_NAMES = {0: "general", 1: "time response", 2: "auto spectrum", 3: "cross spectrum", 4: "FRF",
               5: "transmissibility", 6: "coherence", 9: "PSD", 12: "spectrum"}

# axis label, units label, (length, force, temperature) exponents: translation / rotation
_MOTION_AXIS = {
    "receptance": (("Displacement", "m", (1, 0, 0)), ("Rotation", "rad", (0, 0, 0))),
    "mobility": (("Velocity", "m/s", (1, 0, 0)), ("Angular velocity", "rad/s", (0, 0, 0))),
    "accelerance": (("Acceleration", "m/s^2", (1, 0, 0)), ("Angular acceleration", "rad/s^2", (0, 0, 0))),
}
_PRESSURE_AXIS = ("Pressure", "Pa", (-2, 1, 0))
_FORCE_AXIS = (("Force", "N", (0, 1, 0)), ("Moment", "N m", (1, 1, 0)))

#: a node name that is its own UFF node number
_INT_NODE = re.compile(r"(?:0|[1-9][0-9]{0,8})\Z")
#: kept literal in the ID-line encoding of node names (besides [A-Za-z0-9_.~-])
_SAFE = "!#$&'()*+,/:<=>?@[]^`{|}\"\\"
_ID_LINES = ("id2", "id3", "id4", "id5")


# ---------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------


def _node_numbers(names: list[str]) -> dict[str, int]:
    used = {int(n) for n in names if _INT_NODE.match(n)}
    out: dict[str, int] = {}
    nxt = 1
    for n in names:
        if n in out:
            continue
        if _INT_NODE.match(n):
            out[n] = int(n)
        else:
            while nxt in used:
                nxt += 1
            out[n] = nxt
            used.add(nxt)
    return out


def _entity_name(node: str) -> str:
    if _INT_NODE.match(node):
        return "NONE"
    return "".join(c if 33 <= ord(c) < 127 else "_" for c in node)[:10]


def _description(text: str) -> str:
    s = " ".join("".join(c if 32 <= ord(c) < 127 else "?" for c in text).split())
    return s[:80] or "NONE"


#: the place of the checksum in a payload before it is known (same width)
_CRC_PLACEHOLDER = "crc-tbd-"


def _id_lines(rsp: str, ref: str, quantity: str, where: str, k: int = 0, n: int = 0,
              crc: str = _CRC_PLACEHOLDER) -> list[str]:
    return _pack_ids(TAG, (rsp, ref), (quantity, f"{k}/{n}", crc), f"node names {rsp!r} and {ref!r}", where)


def _pack_ids(tag: str, names: tuple[str, ...], fields: tuple[str, ...], what: str, where: str) -> list[str]:
    """``tag;<names percent-encoded>;<fields>;`` cut into the 4 ID lines 2-5
    (80 characters each, ``NONE`` for the unused ones)."""
    try:
        payload = ";".join((tag,) + tuple(quote(x, safe=_SAFE) for x in names) + fields) + ";"
    except UnicodeEncodeError as exc:
        raise ValueError(f"{where}: {what}: not valid Unicode text ({exc.reason})") from None
    chunks = [payload[i:i + 80] for i in range(0, len(payload), 80)]
    if len(chunks) > len(_ID_LINES):
        raise ValueError(
            f"{where}: {what} are too long for the 4 UFF ID lines (320 characters "
            f"once encoded, {len(payload)} needed); shorten them or write HDF5")
    return chunks + ["NONE"] * (len(_ID_LINES) - len(chunks))


def _axis(prefix: str, spec: int, axis: tuple[str, str, tuple[int, int, int]]) -> dict[str, Any]:
    lab, units, (le, fe, te) = axis
    return {f"{prefix}_spec_data_type": spec, f"{prefix}_len_unit_exp": le, f"{prefix}_force_unit_exp": fe,
            f"{prefix}_temp_unit_exp": te, f"{prefix}_axis_lab": lab, f"{prefix}_axis_units_lab": units}


def _stored(freq: np.ndarray, column: np.ndarray, binary: bool) -> tuple[np.ndarray, np.ndarray]:
    """The abscissa and ordinate values a reader gets back: the doubles
    themselves in 58b, pyuff's ASCII formats (``%13.5e``, ``%20.11e``) parsed."""
    if binary:
        return freq, column
    x = np.array([float(f"{v:13.5e}") for v in freq])
    re = np.array([float(f"{v:20.11e}") for v in column.real])
    im = np.array([float(f"{v:20.11e}") for v in column.imag])
    return x, re + 1j * im


def _checksum(rsp: str, ref: str, rdir: int, fdir: int, quantity: str, ordinate: int, x: np.ndarray,
              y: np.ndarray) -> str:
    """CRC-32 of what a reader takes from one dataset (see the module docstring)."""
    return _crc((rsp, ref, rdir, fdir, quantity, ordinate), x, y)


def _crc(head_fields: tuple[Any, ...], x: np.ndarray, y: np.ndarray) -> str:
    """CRC-32 (8 hex digits) of ``head_fields`` (NUL-terminated text) and the stored values."""
    head = "".join(f"{v}\0" for v in head_fields).encode("utf-8", "surrogatepass")
    crc = zlib.crc32(head)
    crc = zlib.crc32(np.ascontiguousarray(x, dtype="<f8").tobytes(), crc)
    crc = zlib.crc32(np.ascontiguousarray(y, dtype="<c16").tobytes(), crc)
    return f"{crc:08x}"


def _dataset58(k: int, n_sets: int, out: dofs.DoF, inp: dofs.DoF, numbers: dict[str, int], quantity: str,
               freq: np.ndarray, column: np.ndarray, binary: bool, where: str) -> dict[str, Any]:
    ordinate = _PRESSURE if out.is_scalar else _MOTION_TYPE[quantity]
    x, y = _stored(freq, column, binary)
    crc = _checksum(out.node, inp.node, _DIR_CODE[out.direction], _DIR_CODE[inp.direction], quantity,
                    ordinate, x, y)
    ids = _id_lines(out.node, inp.node, quantity, where, k, n_sets, crc)
    ds: dict[str, Any] = {
        "type": 58, "binary": int(binary),
        "id1": _description(f"{out.label} / {inp.label}"),
        **dict(zip(_ID_LINES, ids)),
        "func_type": 4, "func_id": k, "ver_num": 0, "load_case_id": 0,
        "rsp_ent_name": _entity_name(out.node), "rsp_node": numbers[out.node], "rsp_dir": _DIR_CODE[out.direction],
        "ref_ent_name": _entity_name(inp.node), "ref_node": numbers[inp.node], "ref_dir": _DIR_CODE[inp.direction],
        "ord_data_type": 6, "abscissa_spacing": 0, "z_axis_value": 0.0,
        **_axis("abscissa", _FREQUENCY, ("Frequency", "Hz", (0, 0, 0))),
        **(_axis("ordinate", _PRESSURE, _PRESSURE_AXIS) if out.is_scalar else
           _axis("ordinate", _MOTION_TYPE[quantity], _MOTION_AXIS[quantity][out.is_rotation])),
        **_axis("orddenom", _FORCE, _FORCE_AXIS[inp.is_rotation]),
        **_axis("z_axis", _UNKNOWN, ("NONE", "NONE", (0, 0, 0))),
        "x": freq, "data": column,
    }
    return ds


def _pyuff_bytes(ds: dict[str, Any], scratch: str, what: str) -> bytes:
    """One dataset as written by pyuff (to a scratch file: pyuff writes by name)."""
    if os.path.exists(scratch):
        os.unlink(scratch)
    try:
        with warnings.catch_warnings():
            # pyuff's 58b writer leaves its last file handle to the garbage
            # collector (a ResourceWarning, an error under -W error)
            warnings.simplefilter("ignore", ResourceWarning)
            # mode="add" on a fresh file: pyuff's "overwrite" mode truncates the
            # header of a binary dataset when it reopens the file for the data.
            pyuff.UFF(scratch).write_sets([ds], mode="add")
            with open(scratch, "rb") as fh:
                raw = fh.read()
            if not _complete(raw):  # that handle not yet flushed and closed
                gc.collect()
                with open(scratch, "rb") as fh:
                    raw = fh.read()
    except Exception as exc:
        raise ValueError(f"pyuff could not write {what}: {root_cause(exc)}") from exc
    if not _complete(raw):
        raise ValueError(f"pyuff wrote an incomplete dataset for {what}")
    if ds.get("binary"):
        raw = _fix_58b_header(raw, 24 * len(ds["data"]))
    return raw


def _complete(raw: bytes) -> bool:
    return raw.rstrip(b"\r\n").endswith(b"    -1")


def _fix_58b_header(raw: bytes, n_bytes: int) -> bytes:
    """pyuff writes ``n_bytes`` = 8 × points in the 58b identifier record,
    but complex uneven data holds 3 doubles per point: put the true count."""
    first, ident, rest = raw.split(b"\n", 2)
    fields = ident[7:].split()
    if not ident.startswith(b"    58b") or len(fields) != 8:
        raise ValueError(f"unexpected 58b identifier record from pyuff: {ident!r}")
    bo, fp, n_ascii = (int(x) for x in fields[:3])
    eol = b"\r" if ident.endswith(b"\r") else b""  # text mode on Windows
    ident = b"%6ib%6i%6i%12i%12i%6i%6i%12i%12i" % (58, bo, fp, n_ascii, n_bytes, 0, 0, 0, 0) + eol
    return b"\n".join((first, ident, rest))


def _check_ascii_abscissa(freq: np.ndarray, where: str) -> None:
    rounded = np.array([float(f"{f:13.5e}") for f in freq])
    same = np.flatnonzero(np.diff(rounded) <= 0)
    if same.size:
        k = int(same[0])
        raise ValueError(
            f"{where}: frequency lines {k} and {k + 1} ({freq[k]!r} and {freq[k + 1]!r} Hz) coincide once "
            "rounded to the 6 significant digits of the UFF ASCII abscissa (E13.5); write binary=True "
            "(exact doubles) or HDF5")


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
        _check_ascii_abscissa(freq, where)
    outs = [dofs.parse(x) for x in frf.outputs]
    ins = [dofs.parse(x) for x in frf.inputs]
    numbers = _node_numbers([d.node for d in outs + ins])
    # refuse names too long for the ID lines before writing anything: the
    # longest encoded output node with the longest encoded input node
    longest = [max(nodes, key=lambda n: len(quote(n, safe=_SAFE))) for nodes in
               ({d.node for d in outs}, {d.node for d in ins})]
    present = np.ones((len(outs), len(ins)), dtype=bool) if frf.present is None else frf.present
    n_sets = int(present.sum())  # a partial FRF: only its measured entries are written
    _id_lines(longest[0], longest[1], frf.quantity, where, n_sets, n_sets)
    units = pyuff.prepare_164(units_code=1, units_description=f"fbsfast {n_sets}", temp_mode=1, length=1.0,
                              force=1.0, temp=1.0, temp_offset=273.15)
    with tempfile.TemporaryDirectory(prefix="fbsfast-uff-") as scratch_dir:
        scratch = os.path.join(scratch_dir, "set.uff")
        with atomic_path(final, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
            fh.write(_pyuff_bytes(units, scratch, "the units dataset 164"))
            k = 0
            for a, o in enumerate(outs):
                for b, i in enumerate(ins):
                    if not present[a, b]:
                        continue
                    k += 1
                    column = np.ascontiguousarray(frf.data[:, a, b], dtype=np.complex128)
                    ds = _dataset58(k, n_sets, o, i, numbers, frf.quantity, freq, column, binary, where)
                    fh.write(_pyuff_bytes(ds, scratch, f"the dataset of {o.label} / {i.label}"))
            fh.flush()


# ---------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------

_TAG_BYTES = b"    -1"
_FILLER = b" \t\r\n\x00\x1a"


def _scan_blocks(path: Path) -> int:
    """Check the dataset delimiters the way pyuff finds them; return the count.

    pyuff pairs the ``    -1`` records two by two and silently drops an
    unpaired last one — the dataset a truncated file ends in. Here an
    unpaired record, or text outside every dataset, is an error.
    """
    size = path.stat().st_size
    if size == 0:
        raise ValueError(f"{path}: empty file, not a UFF file")
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        return len(_block_tags(mm, size, path)) // 2


def _block_tags(mm: Any, size: int, path: Path) -> list[int]:
    """The byte offsets of the ``    -1`` delimiters, checked as pyuff pairs them."""
    tags = []
    i = mm.find(_TAG_BYTES)
    while i != -1:
        j = i + 6
        if j == size or mm[j] in (10, 13) or (i + 80 < size and mm[j:i + 80] == b" " * 74):
            tags.append(i)
        i = mm.find(_TAG_BYTES, i + 1)
    if not tags:
        raise ValueError(f"{path}: no UFF dataset found (no '    -1' delimiter records): not a UFF file")
    if len(tags) % 2:
        raise ValueError(f"{path}: the file ends inside the dataset that starts at byte {tags[-1]} "
                         "(no closing '    -1' record): truncated or malformed UFF file")
    gaps = [(0, tags[0])] + [(tags[k] + 6, tags[k + 1]) for k in range(1, len(tags) - 1, 2)]
    gaps.append((tags[-1] + 6, size))
    for a, b in gaps:
        if mm[a:b].strip(_FILLER):
            raise ValueError(f"{path}: unexpected text outside any dataset at byte {a}: malformed UFF file")
    return tags


def _open_sets(path: Path, where: str) -> tuple[Any, list[int]]:
    """pyuff's reader of a regular file whose dataset delimiters were checked, and its dataset types."""
    if not path.is_file():
        if not path.exists():
            raise FileNotFoundError(f"{where}: no such file")
        raise ValueError(f"{where}: not a regular file")
    n_blocks = _scan_blocks(path)
    try:
        uff = pyuff.UFF(where)
        n_sets = int(uff.get_n_sets())
        types = [int(t) for t in uff.get_set_types()]
    except Exception as exc:
        raise ValueError(f"{where}: not a readable UFF file ({root_cause(exc)})") from None
    if n_sets != n_blocks or len(types) != n_sets:
        raise ValueError(f"{where}: malformed UFF file ({n_blocks} datasets delimited, pyuff found {n_sets})")
    return uff, types


def _read_set(uff: Any, n: int, t: int, where: str) -> dict[str, Any]:
    try:
        return uff.read_sets(n)
    except Exception as exc:
        raise ValueError(f"{where}: dataset {n + 1} ({t}) cannot be read: {root_cause(exc)} — malformed or "
                         "truncated UFF file") from None


def _same_abscissa(records: list[Any], where: str) -> np.ndarray:
    """The abscissa every record shares (records with ``x``, ``k``, ``output``, ``input``)."""
    x0 = records[0].x
    for r in records[1:]:
        if r.x.shape != x0.shape or not np.array_equal(r.x, x0):
            if r.x.shape != x0.shape:
                diff = f"{r.x.size} values instead of {x0.size}"
            else:
                j = int(np.flatnonzero(r.x != x0)[0])
                diff = f"first difference at line {j}: {r.x[j]!r} vs {x0[j]!r} Hz"
            raise ValueError(f"{where}: dataset {r.k} ({r.output} / {r.input}) does not have the abscissa of "
                             f"dataset {records[0].k}: {diff}")
    return x0


@dataclass
class _Record:
    k: int  # 1-based dataset number in the file
    output: str
    input: str
    x: np.ndarray
    y: np.ndarray
    ids: Any = None  # fbsfast's ID lines (an _Ids), or None for a foreign dataset
    binary: bool = False


def _direction(code: Any, k: int, side: str, where: str) -> str:
    try:
        c = int(code)
    except (TypeError, ValueError):
        c = None
    if c is None or not -6 <= c <= 6:
        raise ValueError(f"{where}: dataset {k}: {side} direction {code!r} is not a UFF direction code (-6…6)")
    if c == 0:
        return dofs.SCALAR
    return ("+" if c > 0 else "-") + _CODE_DIR[abs(c)]


@dataclass
class _Ids:
    """What fbsfast's ID lines say: the node names, the quantity and, in
    files written since 0.2, the dataset number ``k`` of ``n`` and the checksum."""

    rsp: str
    ref: str
    quantity: str
    k: int | None = None
    n: int | None = None
    crc: str | None = None


def _fbsfast_ids(ds: dict[str, Any]) -> _Ids | None:
    """fbsfast's ID lines of a dataset, or None (a foreign dataset)."""
    text = "".join(str(ds.get(key, "")).strip() for key in _ID_LINES)
    if not text.startswith(TAG + ";"):
        return None
    parts = text.split(";")
    if len(parts) < 5:
        return None
    try:
        rsp = unquote(parts[1], errors="strict")
        ref = unquote(parts[2], errors="strict")
    except UnicodeDecodeError:
        return None
    if not rsp or not ref:
        return None
    ids = _Ids(rsp, ref, parts[3])
    if len(parts) >= 7:
        k, _, n = parts[4].partition("/")
        ids.k, ids.n, ids.crc = (int(k), int(n), parts[5]) if k.isdigit() and n.isdigit() else (-1, -1, "")
    return ids


#: what read_uff(entity=...) does with a foreign dataset's entity name
ENTITY_MODES = ("keep", "drop")


def _check_choice(value: Any, name: str, choices: tuple[str, ...], where: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{where}: {name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")


def _foreign_node(entity: Any, node: Any, mode: str = "keep") -> str:
    ent = str(entity if entity is not None else "").strip()
    if mode == "drop" or not ent or ent.upper() == "NONE":
        return str(node)
    return f"{ent}:{node}"


def _type_name(t: Any) -> str:
    return f"{t} ({_TYPE_NAMES[t]})" if t in _TYPE_NAMES else str(t)


def _check_units(ds: dict[str, Any], k: int, where: str) -> None:
    length, force = ds.get("length", 1.0), ds.get("force", 1.0)
    if length != 1.0 or force != 1.0:
        raise ValueError(
            f"{where}: dataset {k} (164, units) declares non-SI units {ds.get('units_description', '')!r} "
            f"(length factor {length}, force factor {force}); fbsfast does not convert units: convert the "
            "file to SI (m, N)")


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
    _check_choice(entity, "entity", ENTITY_MODES, where)
    _check_choice(missing, "missing", ("mask", "error"), where)
    uff, types = _open_sets(path, where)

    records: list[_Record] = []
    promised: int | None = None  # the count of FRF datasets a file fbsfast wrote announces
    votes: dict[str, int] = {}
    skipped: dict[int, int] = {}
    for n, t in enumerate(types):
        k = n + 1
        if t == 0:
            raise ValueError(f"{where}: dataset {k} has no valid dataset number in its first record: "
                             "malformed UFF file")
        if t not in (58, 164):
            continue
        ds = _read_set(uff, n, t, where)
        if t == 164:
            _check_units(ds, k, where)
            m = re.fullmatch(r"fbsfast (\d+)", str(ds.get("units_description", "")).strip())
            if m:
                promised = int(m.group(1))
            continue
        rec = _record(ds, k, where, votes, entity)
        if rec is None:
            ft = ds.get("func_type")
            skipped[ft] = skipped.get(ft, 0) + 1
            continue
        records.append(rec)

    _check_complete(records, promised, where)
    if not records:
        found = ", ".join(f"{c} × function type {_FUNC_NAMES.get(f, f)}" for f, c in skipped.items())
        raise ValueError(f"{where}: no FRF (dataset 58 with function type 4) in the file"
                         + (f"; found {found}" if found else ""))
    q = _quantity(votes, quantity, where)

    x0 = _same_abscissa(records, where)  # the abscissa, shared by every dataset

    # the output x input matrix: complete, each pair once
    out_pos: dict[str, int] = {}
    in_pos: dict[str, int] = {}
    seen: dict[tuple[int, int], int] = {}
    for r in records:
        a = out_pos.setdefault(r.output, len(out_pos))
        b = in_pos.setdefault(r.input, len(in_pos))
        if (a, b) in seen:
            raise ValueError(f"{where}: output {r.output} / input {r.input} appears twice (datasets "
                             f"{seen[(a, b)]} and {r.k})"
                             + (" — with entity='drop' two entity names may give one label; use entity='keep'"
                                if entity == "drop" else ""))
        seen[(a, b)] = r.k
    outputs, inputs = list(out_pos), list(in_pos)
    present = np.zeros((len(outputs), len(inputs)), dtype=bool)
    for a, b in seen:
        present[a, b] = True
    if missing == "error" and not present.all():
        a, b = np.argwhere(~present)[0]
        raise ValueError(
            f"{where}: incomplete FRF matrix: no dataset for output {outputs[a]} / input {inputs[b]} "
            f"({len(seen)} of the {present.size} pairs of {len(outputs)} outputs × {len(inputs)} inputs "
            "present; missing='mask' reads it as a partial FRF)")
    data = np.zeros((x0.size, len(outputs), len(inputs)), dtype=np.complex128)
    for r in records:
        data[:, out_pos[r.output], in_pos[r.input]] = r.y
    binary = bool(records[0].binary)
    records.clear()
    if snap_freq and not binary:
        x0 = snap_to_grid(x0, 6)
    try:
        return FRF(x0, data, outputs, inputs, q, layout="pyfbs", present=None if present.all() else present)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def snap_to_grid(x: np.ndarray, digits: int = 6) -> np.ndarray:
    """``x`` put back on its uniform grid when the file's rounding explains
    the difference, else ``x`` unchanged.

    ``digits`` is the number of significant digits the abscissa was written
    with (UFF ASCII: ``E13.5``, 6 digits). A grid ``x0 + k·step`` explains
    ``x`` when every value is within half a unit of its last written digit
    (``0.5·10^(e−digits+1)`` for a value ``d.ddddd·10^e``) of the grid. The
    step tried first is the least-squares one rounded to the fewest
    significant digits (1 … 15) that still explains every value — so an axis
    written from ``0.25·k`` reads back as exactly that — and ``x0`` is the
    first value as written (a grid origin has few digits), else the
    least-squares one.
    """
    n = x.size
    if n < 3:
        return x
    with np.errstate(divide="ignore"):
        expo = np.floor(np.log10(np.abs(x)))
    half = np.where(x == 0, 0.0, 0.5 * 10.0 ** (np.where(np.isfinite(expo), expo, 0) - digits + 1))
    tol = half * (1 + 1e-9) + 1e-300
    k = np.arange(n, dtype=np.float64)
    step, origin = np.polyfit(k, x, 1)
    if not step > 0:
        return x

    def explains(x0: float, dx: float) -> np.ndarray | None:
        g = x0 + dx * k
        return g if np.all(np.abs(g - x) <= tol) else None

    for x0 in (float(x[0]), float(origin)):
        for d in range(1, 16):
            g = explains(x0, float(f"{step:.{d - 1}e}"))
            if g is not None:
                return g
    g = explains(float(origin), float(step))
    return x if g is None else g


def _record(ds: dict[str, Any], k: int, where: str, votes: dict[str, int], entity: str = "keep") -> _Record | None:
    """One FRF dataset 58, checked; None for another function type."""
    if ds.get("func_type") != 4:
        return None
    x, y = _values(ds, k, where)
    payload = _fbsfast_ids(ds)
    if payload is not None:
        rnode, fnode, pq = payload.rsp, payload.ref, payload.quantity
        if pq in QUANTITIES:
            votes.setdefault(pq, k)
        if payload.crc is not None:
            got = _checksum(rnode, fnode, int(ds.get("rsp_dir", 0)), int(ds.get("ref_dir", 0)), pq,
                            ds.get("ordinate_spec_data_type", 0), x, y.astype(np.complex128, copy=False))
            if got != payload.crc:
                raise ValueError(f"{where}: dataset {k}: its checksum does not match its content "
                                 f"({got}, recorded {payload.crc}): corrupt UFF file")
    else:
        rnode = _foreign_node(ds.get("rsp_ent_name"), ds.get("rsp_node"), entity)
        fnode = _foreign_node(ds.get("ref_ent_name"), ds.get("ref_node"), entity)
    rdir = _direction(ds.get("rsp_dir"), k, "response", where)
    fdir = _direction(ds.get("ref_dir"), k, "reference", where)
    output, inp = f"{rnode}:{rdir}", f"{fnode}:{fdir}"

    ab = ds.get("abscissa_spec_data_type", 0)
    if ab not in (_UNKNOWN, _FREQUENCY):
        raise ValueError(f"{where}: dataset {k} ({output} / {inp}): the abscissa is {_type_name(ab)}, "
                         "not frequency (18)")
    den = ds.get("orddenom_spec_data_type", 0)
    if den not in (_UNKNOWN, _FORCE, _REACTION_FORCE):
        raise ValueError(f"{where}: dataset {k} ({output} / {inp}): the ordinate denominator is "
                         f"{_type_name(den)}, not a force (13): not a receptance, mobility or accelerance")
    ot = ds.get("ordinate_spec_data_type", 0)
    if rdir == dofs.SCALAR:
        if ot in _TYPE_QUANTITY:
            raise ValueError(
                f"{where}: dataset {k} ({output} / {inp}): a scalar response (direction 0) with a motion "
                f"ordinate, {_type_name(ot)}; fbsfast keeps scalar outputs (NODE:S) for non-motion "
                "quantities such as pressure — give the response a direction")
    elif ot in _TYPE_QUANTITY:
        votes.setdefault(_TYPE_QUANTITY[ot], k)
    elif ot != _UNKNOWN:
        raise ValueError(f"{where}: dataset {k} ({output} / {inp}): the ordinate of a motion response is "
                         f"{_type_name(ot)}, not displacement (8), velocity (11) or acceleration (12)")
    return _Record(k, output, inp, x, y.astype(np.complex128, copy=False), payload, bool(ds.get("binary")))


def _values(ds: dict[str, Any], k: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The abscissa and ordinates of one dataset 58, checked against its header."""
    if ds.get("binary") and ds.get("fp_format") in (1, 3):
        raise ValueError(f"{where}: dataset {k}: binary floating-point format {ds.get('fp_format')} "
                         "(1 DEC VMS, 3 IBM) is not supported, only IEEE 754 (2)")
    x = np.asarray(ds.get("x"), dtype=np.float64)
    y = np.asarray(ds.get("data"))
    n = ds.get("num_pts")
    if x.ndim != 1 or y.ndim != 1 or x.size != y.size or (n is not None and n != y.size) or y.size == 0:
        raise ValueError(f"{where}: dataset {k}: its header announces {n} values but {y.size} ordinates and "
                         f"{x.size} abscissae were read — malformed or truncated UFF file")
    if not np.issubdtype(y.dtype, np.number):
        raise ValueError(f"{where}: dataset {k}: the ordinates are not numbers")
    return x, y


def _check_complete(records: list[Any], promised: int | None, where: str, what: str = "FRF") -> None:
    """A file fbsfast wrote holds every dataset it announces, each once."""
    counts = {r.ids.n for r in records if r.ids is not None and r.ids.n is not None}
    if promised is not None:
        counts.add(promised)
    if not counts:
        return  # a foreign file (or one written before 0.2): nothing announced
    if len(counts) > 1:
        raise ValueError(f"{where}: its datasets announce different counts {sorted(counts)}: corrupt UFF file")
    n = counts.pop()
    numbered = sorted(r.ids.k for r in records if r.ids is not None and r.ids.k is not None)
    foreign = [r.k for r in records if r.ids is None or r.ids.k is None]
    if foreign:
        raise ValueError(f"{where}: dataset {foreign[0]} lacks the fbsfast ID lines the file's other datasets "
                         "carry: corrupt UFF file")
    if numbered != list(range(1, n + 1)):
        raise ValueError(f"{where}: the file announces {n} {what} datasets but holds {len(numbered)}"
                         f"{' (numbers repeated or out of range)' if len(numbered) >= n else ''}: "
                         "truncated or corrupt UFF file")


def _quantity(votes: dict[str, int], quantity: str | None, where: str) -> str:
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
        raise ValueError(f"{where}: the file does not record the quantity (ordinate specific data type 0, "
                         "unknown): pass quantity='receptance', 'mobility' or 'accelerance'")
    return quantity


# ---------------------------------------------------------------------------
# scanning: the metadata only
# ---------------------------------------------------------------------------

#: ASCII header records of a dataset 58 (the type line, records 1-11)
_HEADER_LINES = 12


def _int(field: bytes, what: str, k: int, where: str) -> int:
    try:
        return int(field)
    except ValueError:
        raise ValueError(f"{where}: dataset {k}: {what} {field.decode('latin-1').strip()!r} is not an integer "
                         "— malformed UFF file") from None


def _float(field: bytes, what: str, k: int, where: str) -> float:
    try:
        return float(field.replace(b"D", b"E").replace(b"d", b"e"))
    except ValueError:
        raise ValueError(f"{where}: dataset {k}: {what} {field.decode('latin-1').strip()!r} is not a number "
                         "— malformed UFF file") from None


def _header(mm: Any, start: int, end: int) -> tuple[list[bytes], int]:
    """The type line and records 1-11 of the dataset at ``start`` (its
    ``    -1`` record), and the offset where its data begins."""
    pos = mm.find(b"\n", start, end) + 1  # past the opening '    -1'
    lines = []
    for _ in range(_HEADER_LINES):
        nl = mm.find(b"\n", pos, end)
        if nl == -1:
            break
        lines.append(bytes(mm[pos:nl]).rstrip(b"\r"))
        pos = nl + 1
    return lines, pos


def _abscissa_values(mm: Any, lines: list[bytes], data_start: int, end: int, k: int, where: str) -> np.ndarray:
    """The abscissa of one dataset 58: from record 7 (even spacing) or its data block."""
    r7 = lines[7]
    ord_type = _int(r7[0:10], "ordinate data type", k, where)
    n = _int(r7[10:20], "number of points", k, where)
    even = _int(r7[20:30], "abscissa spacing", k, where)
    if n < 1:
        raise ValueError(f"{where}: dataset {k}: {n} points — malformed UFF file")
    if even:
        x0 = _float(r7[30:43], "abscissa minimum", k, where)
        dx = _float(r7[43:56], "abscissa increment", k, where)
        return x0 + dx * np.arange(n)
    per = 2 + (ord_type in (5, 6))  # x, re[, im]
    if lines[0][6:7] == b"b":  # 58b: IEEE numbers, byte order in the type line
        fields = lines[0][7:].split()
        little = not fields or fields[0] != b"2"
        size = 4 if ord_type in (2, 5) else 8
        dt = np.dtype(("<" if little else ">") + ("f4" if size == 4 else "f8"))
        raw = mm[data_start:data_start + n * per * size]
        if len(raw) != n * per * size:
            raise ValueError(f"{where}: dataset {k}: the binary data block is truncated")
        vals = np.frombuffer(raw, dtype=dt)
    else:
        text = bytes(mm[data_start:end]).replace(b"D", b"E")
        vals = np.array(text.split()[:n * per + 1][:n * per], dtype=np.float64)
        if vals.size != n * per:
            raise ValueError(f"{where}: dataset {k}: {vals.size // per} of {n} points in the data block — "
                             "truncated UFF file")
    return vals[0::per].astype(np.float64)


def scan_uff(path: Any, *, entity: str = "keep", snap_freq: bool = True) -> FileScan:
    """The labels, frequency axis, quantity and dataset count of a UFF file
    from the dataset headers alone (records 1-11), without parsing the FRF
    data: the abscissa comes from record 7 (even spacing) or from the first
    FRF dataset's data block (uneven). Labels, ``entity`` and ``snap_freq``
    follow :func:`read_uff`; nothing is checked beyond the headers (no
    checksums: :func:`read_uff` does that)."""
    path = as_path(path)
    where = str(path)
    _check_choice(entity, "entity", ENTITY_MODES, where)
    if not path.is_file():
        if not path.exists():
            raise FileNotFoundError(f"{where}: no such file")
        raise ValueError(f"{where}: not a regular file")
    size = path.stat().st_size
    if size == 0:
        raise ValueError(f"{where}: empty file, not a UFF file")
    out_pos: dict[str, int] = {}
    in_pos: dict[str, int] = {}
    seen: set[tuple[int, int]] = set()
    votes: dict[str, int] = {}
    freq = None
    binary = False
    n_frf = 0
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        tags = _block_tags(mm, size, path)
        for n in range(0, len(tags), 2):
            k = n // 2 + 1
            start, end = tags[n], tags[n + 1]
            lines, data_start = _header(mm, start, end)
            if not lines or lines[0][:6].strip() != b"58":
                continue
            if len(lines) < _HEADER_LINES:
                raise ValueError(f"{where}: dataset {k} (58) has fewer than 11 header records — malformed UFF file")
            r6 = lines[6].ljust(80)
            if _int(r6[0:5], "function type", k, where) != 4:
                continue
            n_frf += 1
            ids = _fbsfast_ids({key: lines[1 + i].decode("latin-1") for i, key in enumerate(_ID_LINES)})
            rdir = _direction(_int(r6[51:55], "response direction", k, where), k, "response", where)
            fdir = _direction(_int(r6[76:80], "reference direction", k, where), k, "reference", where)
            if ids is not None:
                rnode, fnode = ids.rsp, ids.ref
                if ids.quantity in QUANTITIES:
                    votes.setdefault(ids.quantity, k)
            else:
                rnode = _foreign_node(r6[31:41].decode("latin-1"), _int(r6[41:51], "response node", k, where),
                                      entity)
                fnode = _foreign_node(r6[56:66].decode("latin-1"), _int(r6[66:76], "reference node", k, where),
                                      entity)
            ot = _int(lines[9][0:10], "ordinate data type", k, where)
            if rdir != dofs.SCALAR and ot in _TYPE_QUANTITY:
                votes.setdefault(_TYPE_QUANTITY[ot], k)
            a = out_pos.setdefault(dofs.parse(f"{rnode}:{rdir}").label, len(out_pos))
            b = in_pos.setdefault(dofs.parse(f"{fnode}:{fdir}").label, len(in_pos))
            seen.add((a, b))
            if freq is None:
                binary = lines[0][6:7] == b"b"
                freq = _abscissa_values(mm, lines, data_start, end, k, where)
    if freq is None:
        raise ValueError(f"{where}: no FRF (dataset 58 with function type 4) in the file")
    present = np.zeros((len(out_pos), len(in_pos)), dtype=bool)
    for a, b in seen:
        present[a, b] = True
    if snap_freq and not binary:
        freq = snap_to_grid(freq, 6)
    quantity = next(iter(votes)) if len(votes) == 1 else None
    return FileScan(where, "uff", tuple(out_pos), tuple(in_pos), freq, quantity, present, n_frf)


# ---------------------------------------------------------------------------
# operating data: spectra (function type 12) and CSDs (2 auto, 3 cross)
# ---------------------------------------------------------------------------

#: marker at the start of ID line 2 of the operating datasets written by fbsfast
OPERATING_TAG = "fbsfast-uff-op-1"
_SPECTRUM, _AUTO_SPECTRUM, _CROSS_SPECTRUM, _PSD = 12, 2, 3, 9
_OP_FUNCS = (_SPECTRUM, _AUTO_SPECTRUM, _CROSS_SPECTRUM, _PSD)
#: function types pyuff's writer takes (others are written as 0 and patched)
_PYUFF_FUNCS = (0, 1, 2, 3, 4, 6, 9)
#: ordinate specific data type of each operating quantity ("mixed": 0, unknown)
_OP_ORDINATE = {"displacement": 8, "velocity": 11, "acceleration": 12, "force": _FORCE, "pressure": _PRESSURE,
                "mixed": _UNKNOWN}
_ORDINATE_OP = {8: "displacement", 11: "velocity", 12: "acceleration", _FORCE: "force", _REACTION_FORCE: "force",
                _PRESSURE: "pressure"}
_NO_AXIS = ("NONE", "NONE", (0, 0, 0))


def _op_axis(quantity: str, d: dofs.DoF) -> tuple[str, str, tuple[int, int, int]]:
    if quantity in _MOTION_AXIS_OF:
        return _MOTION_AXIS[_MOTION_AXIS_OF[quantity]][d.is_rotation]
    if quantity == "force":
        return _FORCE_AXIS[d.is_rotation]
    if quantity == "pressure":
        return _PRESSURE_AXIS
    return _NO_AXIS


_MOTION_AXIS_OF = {"displacement": "receptance", "velocity": "mobility", "acceleration": "accelerance"}


def _op_ordinate(quantity: str, a: dofs.DoF, b: dofs.DoF | None) -> dict[str, Any]:
    """Records 9-10 of a spectrum of ``a`` (``b`` None) or a cross-spectrum
    of ``a`` and ``b``: the units of ``a`` (times those of ``b``)."""
    lab, units, exps = _op_axis(quantity, a)
    if b is not None:
        lab2, units2, exps2 = _op_axis(quantity, b)
        if units != "NONE":
            units = f"{units}*{units2}"
        exps = tuple(x + y for x, y in zip(exps, exps2))
    return _axis("ordinate", _OP_ORDINATE[quantity], (lab, units, exps))


def _op_checksum(kind: str, node: str, other: str, rdir: int, fdir: int, quantity: str, func: int, ordinate: int,
                 x: np.ndarray, y: np.ndarray) -> str:
    return _crc((OPERATING_TAG, kind, node, other, rdir, fdir, quantity, func, ordinate), x, y)


def _op_id_lines(kind: str, node: str, other: str, quantity: str, where: str, k: int, n: int,
                 crc: str = _CRC_PLACEHOLDER) -> list[str]:
    what = f"node names {node!r} and {other!r}" if kind == "csd" else f"node name {node!r} and case name {other!r}"
    return _pack_ids(OPERATING_TAG, (kind, node, other), (quantity, f"{k}/{n}", crc), what, where)


def _set_func_type(raw: bytes, func: int) -> bytes:
    """Put ``func`` into field 1 of record 6 (pyuff's writer refuses some
    function types, e.g. 12 spectrum: those datasets are written as 0)."""
    lines = raw.split(b"\n")
    if len(lines) < 8 or lines[0].strip() != b"-1" or not lines[1].lstrip().startswith(b"58"):
        raise ValueError("unexpected dataset 58 layout from pyuff")
    lines[7] = b"%5i" % func + lines[7][5:]
    return b"\n".join(lines)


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
        _check_ascii_abscissa(freq, where)
    chans = [dofs.parse(c) for c in op.channels]
    numbers = _node_numbers([d.node for d in chans])
    if op.is_csd:
        entries = [(i, j) for i in range(op.n_channels) for j in range(i, op.n_channels)]
    else:
        entries = [(i, j) for i in range(op.n_channels) for j in range(op.n_cases)]
    n_sets = len(entries)
    # names too long for the ID lines are refused before anything is written
    longest = max((d.node for d in chans), key=lambda n: len(quote(n, safe=_SAFE)))
    other = longest if op.is_csd else max(op.cases, key=lambda n: len(quote(n, safe=_SAFE)))
    _op_id_lines(op.kind, longest, other, op.quantity, where, n_sets, n_sets)
    units = pyuff.prepare_164(units_code=1, units_description=f"fbsfast-operating {n_sets}", temp_mode=1,
                              length=1.0, force=1.0, temp=1.0, temp_offset=273.15)
    with tempfile.TemporaryDirectory(prefix="fbsfast-uff-") as scratch_dir:
        scratch = os.path.join(scratch_dir, "set.uff")
        with atomic_path(final, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
            fh.write(_pyuff_bytes(units, scratch, "the units dataset 164"))
            for k, (i, j) in enumerate(entries, start=1):
                column = np.ascontiguousarray(op.data[:, i, j], dtype=np.complex128)
                ds, what = _op_dataset58(k, n_sets, op, chans, numbers, i, j, freq, column, binary, where)
                raw = _pyuff_bytes(ds, scratch, what)
                func = _SPECTRUM if not op.is_csd else (_AUTO_SPECTRUM if i == j else _CROSS_SPECTRUM)
                if func not in _PYUFF_FUNCS:
                    raw = _set_func_type(raw, func)
                fh.write(raw)
            fh.flush()


def _op_dataset58(k: int, n_sets: int, op: Operating, chans: list[dofs.DoF], numbers: dict[str, int], i: int,
                  j: int, freq: np.ndarray, column: np.ndarray, binary: bool,
                  where: str) -> tuple[dict[str, Any], str]:
    a = chans[i]
    b = chans[j] if op.is_csd else None
    if op.is_csd:
        func = _AUTO_SPECTRUM if i == j else _CROSS_SPECTRUM
        other, what, case_id = b.node, f"the CSD entry {a.label} / {b.label}", 0
        desc = f"CSD {a.label} / {b.label}"
        ref = {"ref_ent_name": _entity_name(b.node), "ref_node": numbers[b.node], "ref_dir": _DIR_CODE[b.direction]}
    else:
        func = _SPECTRUM
        other, what, case_id = op.cases[j], f"the spectrum of {a.label}, case {op.cases[j]!r}", j
        desc = f"{a.label} spectrum, case {op.cases[j]}"
        ref = {"ref_ent_name": "NONE", "ref_node": 0, "ref_dir": 0}
    ordinate = _op_ordinate(op.quantity, a, b)
    x, y = _stored(freq, column, binary)
    rdir, fdir = _DIR_CODE[a.direction], ref["ref_dir"]
    crc = _op_checksum(op.kind, a.node, other, rdir, fdir, op.quantity, func,
                       ordinate["ordinate_spec_data_type"], x, y)
    ids = _op_id_lines(op.kind, a.node, other, op.quantity, where, k, n_sets, crc)
    ds: dict[str, Any] = {
        "type": 58, "binary": int(binary), "id1": _description(desc), **dict(zip(_ID_LINES, ids)),
        "func_type": func if func in _PYUFF_FUNCS else 0, "func_id": k, "ver_num": 0, "load_case_id": case_id,
        "rsp_ent_name": _entity_name(a.node), "rsp_node": numbers[a.node], "rsp_dir": rdir, **ref,
        "ord_data_type": 6, "abscissa_spacing": 0, "z_axis_value": 0.0,
        **_axis("abscissa", _FREQUENCY, ("Frequency", "Hz", (0, 0, 0))),
        **ordinate,
        **_axis("orddenom", _UNKNOWN, _NO_AXIS),
        **_axis("z_axis", _UNKNOWN, _NO_AXIS),
        "x": freq, "data": column,
    }
    return ds, what


@dataclass
class _OpRecord:
    k: int  # 1-based dataset number in the file
    func: int
    output: str  # the channel (the response)
    input: str  # the reference channel (CSD) or the case name (spectra)
    x: np.ndarray
    y: np.ndarray
    ids: Any = None  # an _Ids (node names in rsp/ref), or None for a foreign dataset
    binary: bool = False


def _op_ids(ds: dict[str, Any]) -> tuple[str, _Ids] | None:
    """The kind and fbsfast's operating ID lines of a dataset, or None (foreign)."""
    text = "".join(str(ds.get(key, "")).strip() for key in _ID_LINES)
    if not text.startswith(OPERATING_TAG + ";"):
        return None
    parts = text.split(";")
    if len(parts) < 8:
        return None
    try:
        kind, node, other = (unquote(x, errors="strict") for x in parts[1:4])
    except UnicodeDecodeError:
        return None
    k, _, n = parts[5].partition("/")
    ids = _Ids(node, other, parts[4], *((int(k), int(n), parts[6]) if k.isdigit() and n.isdigit() else (-1, -1, "")))
    return kind, ids


def _op_record(ds: dict[str, Any], k: int, where: str, votes: dict[str, int], entity: str) -> _OpRecord:
    func = int(ds.get("func_type", 0))
    x, y = _values(ds, k, where)
    y = y.astype(np.complex128, copy=False)
    rdir = _direction(ds.get("rsp_dir"), k, "response", where)
    found = _op_ids(ds)
    if found is not None:
        kind, ids = found
        if kind != ("spectra" if func == _SPECTRUM else "csd"):
            raise ValueError(f"{where}: dataset {k}: function type {_FUNC_NAMES.get(func, func)} but its ID lines "
                             f"say {kind!r}: corrupt UFF file")
        got = _op_checksum(kind, ids.rsp, ids.ref, int(ds.get("rsp_dir", 0)), int(ds.get("ref_dir", 0)),
                           ids.quantity, func, ds.get("ordinate_spec_data_type", 0), x, y)
        if got != ids.crc:
            raise ValueError(f"{where}: dataset {k}: its checksum does not match its content ({got}, recorded "
                             f"{ids.crc}): corrupt UFF file")
        votes.setdefault(ids.quantity, k)
        output = f"{ids.rsp}:{rdir}"
        other = ids.ref
    else:
        ids = None
        output = f"{_foreign_node(ds.get('rsp_ent_name'), ds.get('rsp_node'), entity)}:{rdir}"
        other = None
        ot = ds.get("ordinate_spec_data_type", 0)
        if ot in _ORDINATE_OP:
            votes.setdefault(_ORDINATE_OP[ot], k)
    ab = ds.get("abscissa_spec_data_type", 0)
    if ab not in (_UNKNOWN, _FREQUENCY):
        raise ValueError(f"{where}: dataset {k} ({output}): the abscissa is {_type_name(ab)}, not frequency (18)")
    if func == _SPECTRUM:
        case = other if other is not None else f"case{int(ds.get('load_case_id', 0))}"
        return _OpRecord(k, func, output, case, x, y, ids, bool(ds.get("binary")))
    fdir = _direction(ds.get("ref_dir"), k, "reference", where)
    ref_node = other if other is not None else _foreign_node(ds.get("ref_ent_name"), ds.get("ref_node"), entity)
    return _OpRecord(k, func, output, f"{ref_node}:{fdir}", x, y, ids, bool(ds.get("binary")))


def _op_quantity(votes: dict[str, int], quantity: str | None, where: str) -> str:
    if quantity is not None and quantity not in OPERATING_QUANTITIES:
        raise ValueError(f"{where}: quantity must be one of {OPERATING_QUANTITIES}, got {quantity!r}")
    if not votes:
        if quantity is None:
            raise ValueError(f"{where}: the file does not record the quantity (ordinate specific data type 0, "
                             f"unknown): pass quantity= (one of {', '.join(OPERATING_QUANTITIES)})")
        return quantity
    q = next(iter(votes)) if len(votes) == 1 else "mixed"
    if quantity is not None and quantity != q:
        raise ValueError(f"{where}: quantity={quantity!r} was given but the file holds {q}")
    return q


def _canonical(label: str, where: str, k: int) -> tuple[str, float]:
    try:
        d = dofs.parse(label)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{where}: dataset {k}: label {label!r}: {exc}") from None
    return d.label, float(d.sign)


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
    _check_choice(entity, "entity", ENTITY_MODES, where)
    uff, types = _open_sets(path, where)
    records: list[_OpRecord] = []
    promised: int | None = None
    votes: dict[str, int] = {}
    skipped: dict[Any, int] = {}
    for n, t in enumerate(types):
        k = n + 1
        if t == 0:
            raise ValueError(f"{where}: dataset {k} has no valid dataset number in its first record: "
                             "malformed UFF file")
        if t not in (58, 164):
            continue
        ds = _read_set(uff, n, t, where)
        if t == 164:
            _check_units(ds, k, where)
            m = re.fullmatch(r"fbsfast-operating (\d+)", str(ds.get("units_description", "")).strip())
            if m:
                promised = int(m.group(1))
            continue
        if ds.get("func_type") not in _OP_FUNCS:
            skipped[ds.get("func_type")] = skipped.get(ds.get("func_type"), 0) + 1
            continue
        records.append(_op_record(ds, k, where, votes, entity))
    _check_complete(records, promised, where, "operating")
    if not records:
        found = ", ".join(f"{c} × function type {_FUNC_NAMES.get(f, f)}" for f, c in skipped.items())
        raise ValueError(f"{where}: no operating data (dataset 58 with function type 12 spectrum, 2 auto-spectrum, "
                         "3 cross-spectrum or 9 PSD) in the file" + (f"; found {found}" if found else ""))
    spectra = [r for r in records if r.func == _SPECTRUM]
    if spectra and len(spectra) != len(records):
        other = next(r for r in records if r.func != _SPECTRUM)
        raise ValueError(f"{where}: the file holds both spectra (dataset {spectra[0].k}) and CSD entries (dataset "
                         f"{other.k}, {_FUNC_NAMES[other.func]}); write them to separate files")
    kind = "spectra" if spectra else "csd"
    q = _op_quantity(votes, quantity, where)
    x0 = _same_abscissa(records, where)
    binary = records[0].binary
    data = _op_spectra(records, where, x0.size) if kind == "spectra" else _op_csd(records, where, x0.size)
    channels, cases, values = data
    records.clear()
    if snap_freq and not binary:
        x0 = snap_to_grid(x0, 6)
    return make_operating(where, x0, values, channels, None if kind == "csd" else cases, kind, q)


def _op_spectra(records: list[_OpRecord], where: str, n_lines: int) -> tuple[list[str], list[str], np.ndarray]:
    ch_pos: dict[str, int] = {}
    case_pos: dict[str, int] = {}
    seen: dict[tuple[int, int], int] = {}
    placed = []
    for r in records:
        label, sign = _canonical(r.output, where, r.k)
        a = ch_pos.setdefault(label, len(ch_pos))
        b = case_pos.setdefault(r.input, len(case_pos))
        if (a, b) in seen:
            raise ValueError(f"{where}: the spectrum of channel {label}, case {r.input!r} appears twice (datasets "
                             f"{seen[(a, b)]} and {r.k})")
        seen[(a, b)] = r.k
        placed.append((a, b, sign, r.y))
    channels, cases = list(ch_pos), list(case_pos)
    if len(seen) != len(channels) * len(cases):
        a, b = next((a, b) for a in range(len(channels)) for b in range(len(cases)) if (a, b) not in seen)
        raise ValueError(f"{where}: incomplete spectra: no dataset for channel {channels[a]}, case {cases[b]!r} "
                         f"({len(seen)} of {len(channels)} channels × {len(cases)} cases present)")
    data = np.zeros((n_lines, len(channels), len(cases)), dtype=np.complex128)
    for a, b, sign, y in placed:
        data[:, a, b] = sign * y
    return channels, cases, data


def _op_csd(records: list[_OpRecord], where: str, n_lines: int) -> tuple[list[str], list[str], np.ndarray]:
    pos: dict[str, int] = {}
    seen: dict[tuple[int, int], int] = {}
    placed = []
    for r in records:
        (a_lab, sa), (b_lab, sb) = _canonical(r.output, where, r.k), _canonical(r.input, where, r.k)
        a = pos.setdefault(a_lab, len(pos))
        b = pos.setdefault(b_lab, len(pos))
        if r.func in (_AUTO_SPECTRUM, _PSD) and a != b:
            raise ValueError(f"{where}: dataset {r.k}: an {_FUNC_NAMES[r.func]} of response {a_lab} with another "
                             f"reference, {b_lab}")
        if (a, b) in seen:
            raise ValueError(f"{where}: the CSD entry {a_lab} / {b_lab} appears twice (datasets {seen[(a, b)]} and "
                             f"{r.k})")
        seen[(a, b)] = r.k
        placed.append((a, b, sa * sb, r.y))
    channels = list(pos)
    n = len(channels)
    data = np.zeros((n_lines, n, n), dtype=np.complex128)
    for a, b, sign, y in placed:
        data[:, a, b] = sign * y
    for a in range(n):
        for b in range(n):
            if (a, b) in seen:
                continue
            if (b, a) not in seen:
                raise ValueError(f"{where}: incomplete CSD: no dataset for the entry {channels[a]} / {channels[b]} "
                                 f"nor for {channels[b]} / {channels[a]} ({len(seen)} datasets for {n} channels)")
            data[:, a, b] = data[:, b, a].conj()
    return channels, [], data
