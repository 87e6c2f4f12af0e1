"""The UFF dataset 58 record codec, and the one walk over a file's records.

What this module holds: one dataset 58 (function at nodal DoF) read,
checked, labelled and written, whatever its function type; the scan of a
file's record headers without its data; and :func:`read_records`, the
single reader every UFF reader of :mod:`fbsfast.io.uff` goes through — it
walks the file's datasets, keeps the function types a :class:`Kind` takes
(4 FRF; 12, 2, 3, 9 spectra and CSDs; 1 time response next), turns each into
a :class:`Record` and hands them, with :func:`pairs` to group them by
(response, reference) and :meth:`Found.by_func` by function type, to the
kind's assembler. What a function type *means* (the quantity of an FRF or a
spectrum, which ordinate and denominator types are allowed, how the records
make a matrix) is the assemblers', in :mod:`fbsfast.io.uff`.

The record lines of a dataset 58 and what is read from each
-----------------------------------------------------------

===========  ==================================================================
line         fields
===========  ==================================================================
type line    ``    58`` (ASCII) or ``    58b`` with the byte order (1 little,
             2 big endian), the floating-point format (2 IEEE 754; 1 DEC VMS
             and 3 IBM are refused), the count of ASCII lines and of bytes of
             the binary block (pyuff writes 8 bytes per point:
             :func:`fix_58b_header` puts the true count for complex uneven data)
record 1     ID line 1: a readable description (written; never read)
records 2-5  ID lines 2-5: fbsfast's payload
             ``<tag>;<names…>;<quantity>;<k>/<N>;<crc>;``, percent-encoded
             names, 80 characters a line (:func:`pack_ids`, :func:`unpack_ids`)
record 6     function type (columns 1-5), function id, version, load case id;
             response entity name (32-41), node (42-51), direction (52-55);
             reference entity name (57-66), node (67-76), direction (77-80).
             Direction codes ``-6…6`` (:func:`direction`): 0 a scalar ``S``,
             1…6 ``+X +Y +Z +RX +RY +RZ``, negative a reversed sensor
record 7     ordinate data type (2 real single, 4 real double, 5 complex
             single, 6 complex double), number of points, abscissa spacing
             (1 even: minimum and increment here; 0 uneven: the abscissa with
             every value), z-axis value
records 8-11 abscissa, ordinate (numerator), ordinate denominator, z axis:
             specific data type (columns 1-10: 18 frequency, 17 time, 8
             displacement, 11 velocity, 12 acceleration, 13 excitation force,
             9 reaction force, 15 pressure, 0 unknown…), unit exponents
             (length, force, temperature), axis label, units label
data         ASCII: ``x re [im]`` per point (uneven; even: the ordinates
             only), abscissa ``E13.5``, ordinates ``E20.11`` as pyuff writes
             them; 58b: IEEE numbers in the byte order of the type line
===========  ==================================================================

:func:`read_records` reads a record through pyuff (every field above) and
checks what pyuff gives back (:func:`values`: the point count of record 7
against the data read, the floating-point format, numeric ordinates);
:func:`scan_records` reads the type line and records 1-11 itself, the data
block only for the abscissa of an uneven record (:class:`Header`). Besides
the datasets 58, a reader reads the units dataset 164 (the unit system of
the datasets that follow: each record's values are converted to SI from it
and its units labels, :mod:`._uff_units`) and its description
``<count> <N>``, the number of records of the kind a file fbsfast wrote
holds (:func:`check_complete`); other datasets are skipped. The file's
``    -1`` delimiters are checked first the way pyuff pairs them
(:func:`block_tags`): an unpaired one (a truncated file) or text outside
every dataset is refused.

Writing one record: :func:`dataset58` (the fields as pyuff's writer takes
them: uneven abscissa, complex double ordinates), :func:`pyuff_bytes` (the
record as pyuff writes it), :func:`write_file` (the units dataset and the
records, written atomically; function types pyuff's writer refuses are
written as 0 and patched in record 6, :func:`set_func_type`).
"""

from __future__ import annotations

import gc
import mmap
import os
import re
import tempfile
import warnings
import zlib
from collections.abc import Callable, Generator, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import quote, unquote

import numpy as np
import pyuff

from ..data import dofs
from ._atomic import atomic_path
from ._common import DATASET_NAMES, root_cause
from ._uff_units import SI, System, record_scale, say_converted, unit_system, units_text

T = TypeVar("T")

# ---------------------------------------------------------------------------
# the codes of the record lines
# ---------------------------------------------------------------------------

DIR_CODE = {"X": 1, "Y": 2, "Z": 3, "RX": 4, "RY": 5, "RZ": 6, dofs.SCALAR: 0}
CODE_DIR = {v: k for k, v in DIR_CODE.items()}

# specific data types (records 8-11)
FREQUENCY = 18
TIME = 17
FORCE = 13
REACTION_FORCE = 9
PRESSURE = 15
UNKNOWN = 0
TYPE_NAMES = {0: "unknown", 1: "general", 2: "stress", 3: "strain", 5: "temperature", 6: "heat flux",
              8: "displacement", 9: "reaction force", 11: "velocity", 12: "acceleration",
              13: "excitation force", 15: "pressure", 16: "mass", 17: "time", 18: "frequency",
              19: "rpm", 20: "order"}
# function types (record 6, field 1)
FUNC_NAMES = {0: "general", 1: "time response", 2: "auto spectrum", 3: "cross spectrum", 4: "FRF",
              5: "transmissibility", 6: "coherence", 9: "PSD", 12: "spectrum"}
#: function types pyuff's writer takes (others are written as 0 and patched)
PYUFF_FUNCS = (0, 1, 2, 3, 4, 6, 9)

#: (axis label, units label, (length, force, temperature) exponents) of records 8-11
Axis = tuple[str, str, tuple[int, int, int]]
FREQUENCY_AXIS: Axis = ("Frequency", "Hz", (0, 0, 0))
NO_AXIS: Axis = ("NONE", "NONE", (0, 0, 0))

#: a node name that is its own UFF node number
INT_NODE = re.compile(r"(?:0|[1-9][0-9]{0,8})\Z")
#: kept literal in the ID-line encoding of node names (besides [A-Za-z0-9_.~-])
SAFE = "!#$&'()*+,/:<=>?@[]^`{|}\"\\"
ID_LINES = ("id2", "id3", "id4", "id5")
#: the place of the checksum in a payload before it is known (same width)
CRC_PLACEHOLDER = "crc-tbd-"
#: what a reader does with a foreign dataset's entity name (``entity=``)
ENTITY_MODES = ("keep", "drop")


def type_name(t: Any) -> str:
    return f"{t} ({TYPE_NAMES[t]})" if t in TYPE_NAMES else str(t)


def check_choice(value: Any, name: str, choices: tuple[str, ...], where: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{where}: {name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")


# ---------------------------------------------------------------------------
# labels: nodes, directions, DoFs (record 6)
# ---------------------------------------------------------------------------


def node_numbers(names: list[str]) -> dict[str, int]:
    """The UFF node number of each node name: a plain decimal integer is its
    own number, every other name the smallest unused positive integer, in
    order of first appearance."""
    used = {int(n) for n in names if INT_NODE.match(n)}
    out: dict[str, int] = {}
    nxt = 1
    for n in names:
        if n in out:
            continue
        if INT_NODE.match(n):
            out[n] = int(n)
        else:
            while nxt in used:
                nxt += 1
            out[n] = nxt
            used.add(nxt)
    return out


def entity_name(node: str) -> str:
    """Record 6's entity name (10 printable ASCII characters) of a node name."""
    if INT_NODE.match(node):
        return "NONE"
    return "".join(c if 33 <= ord(c) < 127 else "_" for c in node)[:10]


def dof_fields(d: dofs.DoF, numbers: dict[str, int]) -> tuple[str, int, int]:
    """Record 6's (entity name, node, direction code) of a DoF."""
    return entity_name(d.node), numbers[d.node], DIR_CODE[d.direction]


def description(text: str) -> str:
    """ID line 1: printable ASCII, blanks folded, at most 80 characters."""
    s = " ".join("".join(c if 32 <= ord(c) < 127 else "?" for c in text).split())
    return s[:80] or "NONE"


def direction(code: Any, k: int, side: str, where: str) -> str:
    """The direction of a record 6 direction code (``S``, ``+X``, ``-RZ``…)."""
    try:
        c = int(code)
    except (TypeError, ValueError):
        c = None
    if c is None or not -6 <= c <= 6:
        raise ValueError(f"{where}: dataset {k}: {side} direction {code!r} is not a UFF direction code (-6…6)")
    if c == 0:
        return dofs.SCALAR
    return ("+" if c > 0 else "-") + CODE_DIR[abs(c)]


def foreign_node(entity: Any, node: Any, mode: str = "keep") -> str:
    """The node name of a dataset fbsfast did not write: ``<entity>:<node>``,
    or ``<node>`` (a blank or ``NONE`` entity name, or ``mode="drop"``)."""
    ent = str(entity if entity is not None else "").strip()
    if mode == "drop" or not ent or ent.upper() == "NONE":
        return str(node)
    return f"{ent}:{node}"


def canonical(label: str, where: str, k: int) -> tuple[str, float]:
    """The canonical label of a record's DoF and its sign (``-1`` for a
    reversed direction), the error naming the record."""
    try:
        d = dofs.parse(label)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{where}: dataset {k}: label {label!r}: {exc}") from None
    return d.label, float(d.sign)


# ---------------------------------------------------------------------------
# ID lines 2-5 and the checksum
# ---------------------------------------------------------------------------


@dataclass
class Ids:
    """What fbsfast's ID lines say: the names after the tag, the quantity
    and, in files written since 0.2, the dataset number ``k`` of ``n`` and
    the checksum."""

    names: tuple[str, ...]
    quantity: str
    k: int | None = None
    n: int | None = None
    crc: str | None = None


def pack_ids(tag: str, names: tuple[str, ...], fields: tuple[str, ...], what: str, where: str) -> list[str]:
    """``tag;<names percent-encoded>;<fields>;`` cut into the 4 ID lines 2-5
    (80 characters each, ``NONE`` for the unused ones)."""
    try:
        payload = ";".join((tag,) + tuple(quote(x, safe=SAFE) for x in names) + fields) + ";"
    except UnicodeEncodeError as exc:
        raise ValueError(f"{where}: {what}: not valid Unicode text ({exc.reason})") from None
    chunks = [payload[i:i + 80] for i in range(0, len(payload), 80)]
    if len(chunks) > len(ID_LINES):
        raise ValueError(
            f"{where}: {what} are too long for the 4 UFF ID lines (320 characters "
            f"once encoded, {len(payload)} needed); shorten them or write HDF5")
    return chunks + ["NONE"] * (len(ID_LINES) - len(chunks))


def unpack_ids(ds: Mapping[str, Any], tag: str, n_names: int) -> Ids | None:
    """The payload of ID lines 2-5 (``ds["id2"]``…``ds["id5"]``) that starts
    with ``tag`` and holds ``n_names`` names, or None (a foreign dataset, or
    names that are not percent-encoded UTF-8). ``k``, ``n`` and ``crc`` are
    None when the payload has no count ((-1, -1, "") when it is not one)."""
    text = "".join(str(ds.get(key, "")).strip() for key in ID_LINES)
    if not text.startswith(tag + ";"):
        return None
    parts = text.split(";")
    if len(parts) < n_names + 3:  # the tag, the names, the quantity and what follows the last ';'
        return None
    try:
        names = tuple(unquote(x, errors="strict") for x in parts[1:1 + n_names])
    except UnicodeDecodeError:
        return None
    ids = Ids(names, parts[1 + n_names])
    if len(parts) >= n_names + 5:
        k, _, n = parts[2 + n_names].partition("/")
        ids.k, ids.n, ids.crc = (int(k), int(n), parts[3 + n_names]) if k.isdigit() and n.isdigit() else (-1, -1, "")
    return ids


def crc(head_fields: tuple[Any, ...], x: np.ndarray, y: np.ndarray) -> str:
    """CRC-32 (8 hex digits) of ``head_fields`` (NUL-terminated text) and the stored values."""
    head = "".join(f"{v}\0" for v in head_fields).encode("utf-8", "surrogatepass")
    c = zlib.crc32(head)
    c = zlib.crc32(np.ascontiguousarray(x, dtype="<f8").tobytes(), c)
    c = zlib.crc32(np.ascontiguousarray(y, dtype="<c16").tobytes(), c)
    return f"{c:08x}"


def check_crc(got: str, ids: Ids, k: int, where: str) -> None:
    if got != ids.crc:
        raise ValueError(f"{where}: dataset {k}: its checksum does not match its content "
                         f"({got}, recorded {ids.crc}): corrupt UFF file")


def stored(freq: np.ndarray, column: np.ndarray, binary: bool) -> tuple[np.ndarray, np.ndarray]:
    """The abscissa and ordinate values a reader gets back: the doubles
    themselves in 58b, pyuff's ASCII formats (``%13.5e``, ``%20.11e``) parsed."""
    if binary:
        return freq, column
    x = np.array([float(f"{v:13.5e}") for v in freq])
    re_ = np.array([float(f"{v:20.11e}") for v in column.real])
    im = np.array([float(f"{v:20.11e}") for v in column.imag])
    return x, re_ + 1j * im


# ---------------------------------------------------------------------------
# writing one record, and a file of them
# ---------------------------------------------------------------------------


def axis(prefix: str, spec: int, ax: Axis) -> dict[str, Any]:
    """The fields of one of records 8-11 (``prefix``: abscissa, ordinate, orddenom, z_axis)."""
    lab, units, (le, fe, te) = ax
    return {f"{prefix}_spec_data_type": spec, f"{prefix}_len_unit_exp": le, f"{prefix}_force_unit_exp": fe,
            f"{prefix}_temp_unit_exp": te, f"{prefix}_axis_lab": lab, f"{prefix}_axis_units_lab": units}


def dataset58(*, k: int, func: int, binary: bool, text: str, ids: list[str], load_case: int,
              rsp: tuple[str, int, int], ref: tuple[str, int, int], ordinate: tuple[int, Axis],
              denominator: tuple[int, Axis], x: np.ndarray, y: np.ndarray,
              abscissa: tuple[int, Axis] = (FREQUENCY, FREQUENCY_AXIS)) -> dict[str, Any]:
    """One dataset 58 as pyuff's writer takes it: ``text`` in ID line 1,
    ``ids`` in ID lines 2-5, function type ``func`` and id ``k`` (record 6,
    with the response and reference (entity name, node, direction code)),
    complex double ordinates on an uneven abscissa (record 7), the specific
    data type and axis of the abscissa, ordinate and denominator (records
    8-10; the z axis unknown)."""
    return {
        "type": 58, "binary": int(binary), "id1": description(text), **dict(zip(ID_LINES, ids)),
        "func_type": func, "func_id": k, "ver_num": 0, "load_case_id": load_case,
        "rsp_ent_name": rsp[0], "rsp_node": rsp[1], "rsp_dir": rsp[2],
        "ref_ent_name": ref[0], "ref_node": ref[1], "ref_dir": ref[2],
        "ord_data_type": 6, "abscissa_spacing": 0, "z_axis_value": 0.0,
        **axis("abscissa", *abscissa),
        **axis("ordinate", *ordinate),
        **axis("orddenom", *denominator),
        **axis("z_axis", UNKNOWN, NO_AXIS),
        "x": x, "data": y,
    }


def pyuff_bytes(ds: dict[str, Any], scratch: str, what: str) -> bytes:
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
        raw = fix_58b_header(raw, 24 * len(ds["data"]))
    return raw


def _complete(raw: bytes) -> bool:
    return raw.rstrip(b"\r\n").endswith(b"    -1")


def fix_58b_header(raw: bytes, n_bytes: int) -> bytes:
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


def set_func_type(raw: bytes, func: int) -> bytes:
    """Put ``func`` into field 1 of record 6 (pyuff's writer refuses some
    function types, e.g. 12 spectrum: those datasets are written as 0)."""
    lines = raw.split(b"\n")
    if len(lines) < 8 or lines[0].strip() != b"-1" or not lines[1].lstrip().startswith(b"58"):
        raise ValueError("unexpected dataset 58 layout from pyuff")
    lines[7] = b"%5i" % func + lines[7][5:]
    return b"\n".join(lines)


def check_ascii_abscissa(freq: np.ndarray, where: str) -> None:
    """Refuse frequency lines that coincide once rounded to E13.5."""
    rounded = np.array([float(f"{f:13.5e}") for f in freq])
    same = np.flatnonzero(np.diff(rounded) <= 0)
    if same.size:
        k = int(same[0])
        raise ValueError(
            f"{where}: frequency lines {k} and {k + 1} ({freq[k]!r} and {freq[k + 1]!r} Hz) coincide once "
            "rounded to the 6 significant digits of the UFF ASCII abscissa (E13.5); write binary=True "
            "(exact doubles) or HDF5")


def write_file(final: Path, overwrite: bool, count: str, n_sets: int,
               datasets: Iterable[tuple[dict[str, Any], str]]) -> None:
    """Write a units dataset 164 (SI, described ``<count> <n_sets>``) and the
    datasets 58 ``datasets`` yields (each with a description of it for the
    error messages), atomically: nothing appears under ``final`` unless all
    of it was written."""
    units = pyuff.prepare_164(units_code=1, units_description=f"{count} {n_sets}", temp_mode=1, length=1.0,
                              force=1.0, temp=1.0, temp_offset=273.15)
    with tempfile.TemporaryDirectory(prefix="fbsfast-uff-") as scratch_dir:
        scratch = os.path.join(scratch_dir, "set.uff")
        with atomic_path(final, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
            fh.write(pyuff_bytes(units, scratch, "the units dataset 164"))
            for ds, what in datasets:
                func = ds["func_type"]
                if func in PYUFF_FUNCS:
                    fh.write(pyuff_bytes(ds, scratch, what))
                else:
                    fh.write(set_func_type(pyuff_bytes({**ds, "func_type": 0}, scratch, what), func))
            fh.flush()


# ---------------------------------------------------------------------------
# the file: delimiters, pyuff's reader, one record's values
# ---------------------------------------------------------------------------

_TAG_BYTES = b"    -1"
_FILLER = b" \t\r\n\x00\x1a"


def check_file(path: Path, where: str) -> int:
    """The size of ``path``, a regular non-empty file."""
    if not path.is_file():
        if not path.exists():
            raise FileNotFoundError(f"{where}: no such file")
        raise ValueError(f"{where}: not a regular file")
    size = path.stat().st_size
    if size == 0:
        raise ValueError(f"{path}: empty file, not a UFF file")
    return size


def block_tags(mm: Any, size: int, path: Path) -> list[int]:
    """The byte offsets of the ``    -1`` delimiters, checked as pyuff pairs them.

    pyuff pairs the ``    -1`` records two by two and silently drops an
    unpaired last one — the dataset a truncated file ends in. Here an
    unpaired record, or text outside every dataset, is an error.
    """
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


def open_sets(path: Path, where: str) -> tuple[Any, list[int]]:
    """pyuff's reader of a regular file whose dataset delimiters were checked, and its dataset types."""
    size = check_file(path, where)
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        n_blocks = len(block_tags(mm, size, path)) // 2
    try:
        uff = pyuff.UFF(where)
        n_sets = int(uff.get_n_sets())
        types = [int(t) for t in uff.get_set_types()]
    except Exception as exc:
        raise ValueError(f"{where}: not a readable UFF file ({root_cause(exc)})") from None
    if n_sets != n_blocks or len(types) != n_sets:
        raise ValueError(f"{where}: malformed UFF file ({n_blocks} datasets delimited, pyuff found {n_sets})")
    return uff, types


def read_set(uff: Any, n: int, t: int, where: str) -> dict[str, Any]:
    try:
        return uff.read_sets(n)
    except Exception as exc:
        raise ValueError(f"{where}: dataset {n + 1} ({t}) cannot be read: {root_cause(exc)} — malformed or "
                         "truncated UFF file") from None


def values(ds: dict[str, Any], k: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The abscissa and the (complex) ordinates of one dataset 58, checked against its header."""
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
    return x, y.astype(np.complex128, copy=False)


def check_abscissa(ds: dict[str, Any], k: int, what: str, where: str, spec: int = FREQUENCY) -> None:
    """Record 8's specific data type is ``spec`` (or 0, unknown)."""
    ab = ds.get("abscissa_spec_data_type", 0)
    if ab not in (UNKNOWN, spec):
        raise ValueError(f"{where}: dataset {k} ({what}): the abscissa is {type_name(ab)}, "
                         f"not {TYPE_NAMES[spec]} ({spec})")


# ---------------------------------------------------------------------------
# the one walk over a file's records, and their grouping
# ---------------------------------------------------------------------------


@dataclass
class Record:
    """One dataset 58 as a reader keeps it."""

    k: int  # 1-based dataset number in the file
    func: int  # function type (record 6)
    output: str  # the response label (``NODE:DIR``)
    input: str  # the reference label, or a case name
    x: np.ndarray
    y: np.ndarray  # complex128
    ids: Ids | None = None  # fbsfast's ID lines, or None for a foreign dataset
    binary: bool = False


#: turns one dataset 58 into a record: (dataset, k, where, votes, entity) -> Record
RecordFn = Callable[[dict[str, Any], int, str, dict[str, int], str], Record]


@dataclass(frozen=True)
class Kind:
    """What one reader takes from a file."""

    what: str  # the records' name in the count message ("FRF", "operating")
    funcs: tuple[int, ...]  # the function types it reads; the others are skipped
    count: str  # the units description of a file fbsfast wrote: "<count> <N>"
    none: str  # what the file lacks when it holds none of them
    record: RecordFn  # one dataset → a checked Record (raises naming the dataset)


@dataclass
class Found:
    """The records of one kind a file holds, in file order, handed to the kind's assembler."""

    where: str
    records: list[Record]
    votes: dict[str, int]  # quantity -> the first dataset that says it
    snap: bool = True

    @property
    def binary(self) -> bool:
        return bool(self.records[0].binary)

    def by_func(self) -> dict[int, list[Record]]:
        """The records by function type, in order of first appearance."""
        out: dict[int, list[Record]] = {}
        for r in self.records:
            out.setdefault(r.func, []).append(r)
        return out

    def abscissa(self) -> np.ndarray:
        """The abscissa every record shares (refused naming the first that
        differs), put back on its grid (:func:`snap_to_grid`) for ASCII
        records unless ``snap`` is False."""
        x0 = same_abscissa(self.records, self.where)
        return snap_to_grid(x0, 6) if self.snap and not self.binary else x0


def read_records(path: Path, kind: Kind, assemble: Callable[[Found], T], *, entity: str = "keep",
                 snap: bool = True) -> T:
    """Walk the datasets of ``path``: keep the unit system of the last
    dataset 164 (:func:`~fbsfast.io._uff_units.unit_system`), read the count a
    file fbsfast wrote announces, turn every dataset 58 with one of
    ``kind.funcs`` into a :class:`Record` (``kind.record``) in SI units
    (:func:`~fbsfast.io._uff_units.record_scale`: a conversion is said in a
    :class:`~fbsfast.io._uff_units.UnitsWarning` and the log), check that
    none announced is missing, and return ``assemble(found)``. A file with
    no such record is refused, naming the function types it holds (or that
    it holds no dataset 58)."""
    where = str(path)
    uff, types = open_sets(path, where)
    records: list[Record] = []
    promised: int | None = None  # the count of records of the kind a file fbsfast wrote announces
    votes: dict[str, int] = {}
    skipped: dict[Any, int] = {}
    system = SI
    converted: dict[tuple[str, float, float], list[int]] = {}  # (units, x factor, y factor) -> datasets
    for n, t in enumerate(types):
        k = n + 1
        if t == 0:
            raise ValueError(f"{where}: dataset {k} has no valid dataset number in its first record: "
                             "malformed UFF file")
        if t not in (58, 164):
            continue
        ds = read_set(uff, n, t, where)
        if t == 164:
            system = unit_system(ds, k, where)  # the units of the datasets that follow
            m = re.fullmatch(re.escape(kind.count) + r" (\d+)", str(ds.get("units_description", "")).strip())
            if m:
                promised = int(m.group(1))
            continue
        func = ds.get("func_type")
        if func not in kind.funcs:
            skipped[func] = skipped.get(func, 0) + 1
            continue
        r = kind.record(ds, k, where, votes, entity)
        fx, fy = record_scale(ds, system, k, where)
        if fx != 1.0 or fy != 1.0:
            r.x, r.y = r.x * fx, r.y * fy
            converted.setdefault((units_text(ds, system), fx, fy), []).append(k)
        records.append(r)
    check_complete(records, promised, where, kind.what)
    if not records:
        if 58 not in types:
            held = ", ".join(f"{t} ({DATASET_NAMES[t]})" if t in DATASET_NAMES else str(t)
                             for t in dict.fromkeys(types))
            raise ValueError(f"{where}: no dataset 58 in the file (it holds datasets {held}): no {kind.none}")
        found = ", ".join(f"{c} × function type {FUNC_NAMES.get(f, f)}" for f, c in skipped.items())
        raise ValueError(f"{where}: no {kind.none} in the file" + (f"; found {found}" if found else ""))
    if converted:
        say_converted(where, converted)
    return assemble(Found(where, records, votes, snap))


def check_complete(records: list[Record], promised: int | None, where: str, what: str = "FRF") -> None:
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


def same_abscissa(records: list[Record], where: str) -> np.ndarray:
    """The abscissa every record shares."""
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
class Pairs:
    """Records placed in a matrix by their (response, reference) labels."""

    rows: list[str]
    cols: list[str]
    seen: dict[tuple[int, int], int]  # (row, column) -> dataset number
    cells: list[tuple[int, int, float, np.ndarray]] = field(default_factory=list)  # row, column, sign, values

    def present(self) -> np.ndarray:
        mask = np.zeros((len(self.rows), len(self.cols)), dtype=bool)
        for a, b in self.seen:
            mask[a, b] = True
        return mask

    def take(self, n_lines: int) -> np.ndarray:
        """The (lines, rows, columns) values, zeros in the missing cells; the
        cells are handed over (emptied), so that the records' arrays can go."""
        data = np.zeros((n_lines, len(self.rows), len(self.cols)), dtype=np.complex128)
        for a, b, sign, y in self.cells:
            data[:, a, b] = y if sign == 1.0 else sign * y
        self.cells.clear()
        return data


#: a record's (response label, sign) and (reference label, sign)
LabelFn = Callable[[Record], tuple[tuple[str, float], tuple[str, float]]]


def pairs(records: list[Record], labels: LabelFn, twice: Callable[[int, Record, str, str], str], *,
          square: bool = False) -> Pairs:
    """Group ``records`` by their (response, reference) labels (``labels``;
    ``square``: rows and columns share one list of labels, as a CSD's),
    rows and columns in order of first appearance; a pair given twice is
    refused with ``twice(first k, record, row label, column label)``."""
    rows: dict[str, int] = {}
    cols = rows if square else {}
    seen: dict[tuple[int, int], int] = {}
    cells = []
    for r in records:
        (a_lab, sa), (b_lab, sb) = labels(r)
        a = rows.setdefault(a_lab, len(rows))
        b = cols.setdefault(b_lab, len(cols))
        if (a, b) in seen:
            raise ValueError(twice(seen[(a, b)], r, a_lab, b_lab))
        seen[(a, b)] = r.k
        cells.append((a, b, sa * sb, r.y))
    return Pairs(list(rows), list(cols), seen, cells)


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


# ---------------------------------------------------------------------------
# scanning: the header lines only
# ---------------------------------------------------------------------------

#: ASCII header records of a dataset 58 (the type line, records 1-11)
HEADER_LINES = 12
# record 6: (entity name, node, direction) columns and the side's name, of the response and the reference
_RECORD6 = {"rsp": (slice(31, 41), slice(41, 51), slice(51, 55), "response"),
            "ref": (slice(56, 66), slice(66, 76), slice(76, 80), "reference")}


def _int(f: bytes, what: str, k: int, where: str) -> int:
    try:
        return int(f)
    except ValueError:
        raise ValueError(f"{where}: dataset {k}: {what} {f.decode('latin-1').strip()!r} is not an integer "
                         "— malformed UFF file") from None


def _float(f: bytes, what: str, k: int, where: str) -> float:
    try:
        return float(f.replace(b"D", b"E").replace(b"d", b"e"))
    except ValueError:
        raise ValueError(f"{where}: dataset {k}: {what} {f.decode('latin-1').strip()!r} is not a number "
                         "— malformed UFF file") from None


def _header(mm: Any, start: int, end: int) -> tuple[list[bytes], int]:
    """The type line and records 1-11 of the dataset at ``start`` (its
    ``    -1`` record), and the offset where its data begins."""
    pos = mm.find(b"\n", start, end) + 1  # past the opening '    -1'
    lines = []
    for _ in range(HEADER_LINES):
        nl = mm.find(b"\n", pos, end)
        if nl == -1:
            break
        lines.append(bytes(mm[pos:nl]).rstrip(b"\r"))
        pos = nl + 1
    return lines, pos


class Header:
    """The header lines of one dataset 58 (``lines[0]`` the type line,
    ``lines[r]`` record ``r``), read from the file's bytes; each field is
    parsed when asked for, its error naming the dataset."""

    def __init__(self, k: int, lines: list[bytes], mm: Any, data_start: int, end: int, where: str) -> None:
        self.k, self.lines, self.where = k, lines, where
        self._mm, self._data, self._end = mm, data_start, end
        self._r6 = lines[6].ljust(80)

    @property
    def binary(self) -> bool:
        return self.lines[0][6:7] == b"b"

    def func(self) -> int:
        return _int(self._r6[0:5], "function type", self.k, self.where)

    def id_lines(self) -> dict[str, str]:
        """ID lines 2-5 (records 2-5), as :func:`unpack_ids` takes them."""
        return {key: self.lines[2 + i].decode("latin-1") for i, key in enumerate(ID_LINES)}

    def direction(self, side: str) -> str:
        """The direction of the response (``side="rsp"``) or the reference (``"ref"``)."""
        name = _RECORD6[side][3]
        code = _int(self._r6[_RECORD6[side][2]], f"{name} direction", self.k, self.where)
        return direction(code, self.k, name, self.where)

    def node(self, side: str, entity: str) -> str:
        """The node name of a foreign dataset's response or reference (:func:`foreign_node`)."""
        ent, node, _, name = _RECORD6[side]
        return foreign_node(self._r6[ent].decode("latin-1"), _int(self._r6[node], f"{name} node", self.k,
                                                                   self.where), entity)

    def load_case(self) -> int:
        return _int(self._r6[20:30], "load case", self.k, self.where)

    def axes(self) -> dict[str, Any]:
        """Records 8-10 as pyuff names their fields (specific data type,
        unit exponents, axis and units labels), for :mod:`._uff_units`."""
        out: dict[str, Any] = {}
        for r, prefix in ((8, "abscissa"), (9, "ordinate"), (10, "orddenom")):
            # columns of characters, as pyuff reads them (UTF-8: a label's '²' is one column)
            line = self.lines[r].decode("utf-8", errors="replace").ljust(67)
            out[f"{prefix}_spec_data_type"] = _int(line[0:10].encode(), f"{prefix} specific data type", self.k,
                                                   self.where)
            for key, cols in (("len", slice(10, 15)), ("force", slice(15, 20)), ("temp", slice(20, 25))):
                f = line[cols].strip()
                out[f"{prefix}_{key}_unit_exp"] = int(f) if f.lstrip("-").isdigit() else 0
            out[f"{prefix}_axis_lab"] = line[25:46].strip()
            out[f"{prefix}_axis_units_lab"] = line[46:67].strip()
        return out

    def ordinate_type(self) -> int:
        """Record 9's specific data type."""
        return _int(self.lines[9][0:10], "ordinate data type", self.k, self.where)

    def abscissa(self) -> np.ndarray:
        """The abscissa: from record 7 (even spacing) or the data block (only valid while scanning)."""
        k, where, lines = self.k, self.where, self.lines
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
        if self.binary:  # 58b: IEEE numbers, byte order in the type line
            fields = lines[0][7:].split()
            little = not fields or fields[0] != b"2"
            size = 4 if ord_type in (2, 5) else 8
            dt = np.dtype(("<" if little else ">") + ("f4" if size == 4 else "f8"))
            raw = self._mm[self._data:self._data + n * per * size]
            if len(raw) != n * per * size:
                raise ValueError(f"{where}: dataset {k}: the binary data block is truncated")
            vals = np.frombuffer(raw, dtype=dt)
        else:
            text = bytes(self._mm[self._data:self._end]).replace(b"D", b"E")
            vals = np.array(text.split()[:n * per + 1][:n * per], dtype=np.float64)
            if vals.size != n * per:
                raise ValueError(f"{where}: dataset {k}: {vals.size // per} of {n} points in the data block — "
                                 "truncated UFF file")
        return vals[0::per].astype(np.float64)


def _system(lines: list[bytes], k: int, where: str) -> System:
    """The unit system of a dataset 164 from its lines (the type line, records 1-3)."""
    if len(lines) < 3:
        raise ValueError(f"{where}: dataset {k} (164, units) is incomplete — malformed UFF file")
    r1 = lines[1].ljust(40)
    code = _int(r1[0:10], "units code", k, where)
    text = r1[10:30].decode("latin-1")
    factors = b" ".join(lines[2:4]).split()
    vals = [_float(f, "unit factor", k, where) for f in factors[:2]]
    if len(vals) < 2:
        raise ValueError(f"{where}: dataset {k} (164, units) lacks its unit factors — malformed UFF file")
    return unit_system({"units_code": code, "units_description": text, "length": vals[0], "force": vals[1]}, k,
                        where)


def scan_blocks(path: Path, where: str) -> Generator[tuple[int, int, Any], None, None]:
    """``(k, dataset type, what)`` of every dataset of ``path``, in file
    order, without parsing the data: ``what`` is the :class:`Header` of a
    dataset 58, the :class:`~fbsfast.io._uff_units.System` of a 164, None
    for the others (the delimiters are checked as :func:`block_tags` does)."""
    size = check_file(path, where)
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        tags = block_tags(mm, size, path)
        for n in range(0, len(tags), 2):
            k = n // 2 + 1
            start, end = tags[n], tags[n + 1]
            lines, data_start = _header(mm, start, end)
            head = lines[0].split() if lines else []
            t = head[0].rstrip(b"b") if head else b""
            if not t.isdigit():
                raise ValueError(f"{where}: dataset {k} has no valid dataset number in its first record: "
                                 "malformed UFF file")
            if t == b"58":
                if len(lines) < HEADER_LINES:
                    raise ValueError(f"{where}: dataset {k} (58) has fewer than 11 header records — malformed "
                                     "UFF file")
                yield k, 58, Header(k, lines, mm, data_start, end, where)
            elif t == b"164":
                yield k, 164, _system(lines, k, where)
            else:
                yield k, int(t), None


def scan_records(path: Path, where: str) -> Generator[Header, None, None]:
    """The header of every dataset 58 of ``path``, in file order, without
    parsing the data (other datasets are skipped; the delimiters are checked
    as :func:`block_tags` does)."""
    for _, t, h in scan_blocks(path, where):
        if t == 58:
            yield h
