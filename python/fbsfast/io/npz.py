"""FRFs in numpy ``.npz`` archives.

An archive written by :func:`write_npz` (``np.savez``, or
``np.savez_compressed`` with ``compressed=True``) holds the arrays

=================  ===========================================================
``freq``           ``(n_lines,)`` float64, Hz
``data``           ``(n_lines, n_outputs, n_inputs)`` complex128
``outputs``        ``(n_outputs,)`` unicode (``<U…``): canonical labels
``inputs``         ``(n_inputs,)`` unicode
``quantity``       0-d unicode: ``receptance``, ``mobility`` or ``accelerance``
``format``         0-d unicode ``fbsfast-frf-1``
``fbsfast_version`` 0-d unicode
``present``        ``(n_outputs, n_inputs)`` bool, only for a partial FRF
=================  ===========================================================

:func:`read_npz` needs ``freq``, ``outputs``, ``inputs`` and the data as
``data`` or ``frf`` (the minimal layout a user writes with ``np.savez``;
see ``docs/files.md``); ``quantity`` may be left out when ``quantity=`` is
passed; ``format``, if present, must match; labels may be unicode or byte
strings and may be reversed (``1:-X``: negated on reading); the data may be
real or complex. It loads with ``allow_pickle=False``: an archive holding
Python objects (object arrays) is refused with a ``ValueError``, never
unpickled. Each member is read to its end (the zip's CRC-32 is checked
there), and an archive with ``format`` holds no member fbsfast does not
write: a damaged file is an error, never other data.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..data.dofs import closest
from ..data.frf import FRF
from ..data.operating import Operating
from ._atomic import atomic_path, refuse_existing
from ._common import (
    CORRUPT_ZIP,
    FORMAT,
    OPERATING_FORMAT,
    FileScan,
    as_frf,
    as_operating,
    as_path,
    canonical_labels,
    check_storable,
    make_operating,
    version,
)

__all__ = ["read_npz", "write_npz", "scan_npz", "read_operating_npz", "write_operating_npz"]

_REQUIRED = ("freq", "outputs", "inputs")
_OPTIONAL = ("quantity", "format", "present")
#: members written and not read (``data``, or ``frf`` in a user's archive, is the data)
_WRITTEN = ("data", "frf", "fbsfast_version")


def write_npz(path: Any, frf: FRF, *, overwrite: bool = False, compressed: bool = False) -> None:
    """Write ``frf`` to an ``.npz`` archive, atomically (the name is used as
    given: numpy's habit of appending ``.npz`` does not apply)."""
    frf = as_frf(frf)
    final = refuse_existing(as_path(path), overwrite)
    check_storable(frf.outputs + frf.inputs, str(final))
    arrays = {} if frf.present is None else {"present": np.array(frf.present, dtype=bool)}
    arrays |= {
        "format": np.array(FORMAT),
        "fbsfast_version": np.array(version()),
        "quantity": np.array(frf.quantity),
        "outputs": np.array(frf.outputs, dtype=np.str_),
        "inputs": np.array(frf.inputs, dtype=np.str_),
        "freq": np.ascontiguousarray(frf.freq, dtype=np.float64),
        "data": np.ascontiguousarray(frf.data, dtype=np.complex128),
    }
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(final, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
        save(fh, **arrays)
        fh.flush()


def _unicode(arr: np.ndarray, key: str, where: str, ndim: int) -> Any:
    if arr.dtype.kind == "S" and arr.ndim == ndim:  # byte strings (np.array([b"1:+X"]), h5py habits)
        try:
            arr = np.char.decode(arr, "utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{where}: '{key}' is not UTF-8 text ({exc.reason})") from None
    if arr.dtype.kind != "U" or arr.ndim != ndim:
        shape = "a 0-d" if ndim == 0 else "a 1-D"
        raise ValueError(f"{where}: '{key}' must be {shape} unicode array, got dtype {arr.dtype}, "
                         f"shape {arr.shape}")
    return str(arr[()]) if ndim == 0 else tuple(str(x) for x in arr.tolist())


_CORRUPT = CORRUPT_ZIP


def _read_member(archive: Any, key: str, where: str) -> np.ndarray:
    """One member, read to its end: the zip checks its CRC-32 there, so a
    damaged header (a shape or dtype that reads fewer bytes) or damaged data
    is an error, never other numbers."""
    names = archive.zip.namelist()
    name = key + ".npy" if key + ".npy" in names else key
    try:
        with archive.zip.open(name) as fh:
            arr = np.lib.format.read_array(fh, allow_pickle=False)
            if fh.read(1):
                raise ValueError("its header does not describe its data: the archive is damaged")
        return arr
    except ValueError as exc:
        if "allow_pickle" in str(exc) or "Object arrays" in str(exc):
            raise ValueError(f"{where}: '{key}' is an object array (pickled Python objects), "
                             "which is never unpickled") from None
        raise ValueError(f"{where}: '{key}' cannot be read ({exc})") from None
    except _CORRUPT as exc:
        # NotImplementedError: a zip compression method (or version) zipfile cannot read
        raise ValueError(f"{where}: '{key}' cannot be read ({exc}): truncated, corrupt or an "
                         "unsupported zip compression") from None


def _known_members(archive: Any, known: tuple[str, ...], fmt: str, where: str) -> None:
    """An archive that says it was written by fbsfast (its ``format``) holds
    no member it does not know: a damaged member name (``cbses`` for
    ``cases``) would otherwise leave the member unread -- default case
    names, a complete FRF -- and give other data silently."""
    if "format" not in archive.files:
        return      # a user's minimal archive may hold arrays of its own
    names = archive.zip.namelist()
    for name in names:
        key = name[:-4] if name.endswith(".npy") else name
        if key not in known or names.count(name) > 1:
            raise ValueError(f"{where}: the archive holds a member {name!r} that no {fmt} archive holds"
                             f"{closest(key, known)}: it is damaged (or was changed after fbsfast wrote it)")


def _members(archive: Any, where: str, with_data: bool = True) -> dict[str, np.ndarray]:
    missing = [k for k in _REQUIRED if k not in archive.files]
    data_key = "data" if "data" in archive.files else "frf" if "frf" in archive.files else None
    if data_key is None:
        missing.append("data (or frf)")
    if missing:
        raise ValueError(f"{where}: the archive lacks {', '.join(repr(m) for m in missing)} (an FRF archive "
                         f"holds freq, data or frf, outputs, inputs and quantity; it holds "
                         f"{', '.join(archive.files) or 'nothing'}; see docs/files.md)"
                         + ("; it is operating data: use fbsfast.io.read_operating"
                            if "channels" in archive.files and "kind" in archive.files else ""))
    _known_members(archive, _REQUIRED + _OPTIONAL + _WRITTEN, FORMAT, where)
    arrays = {}
    for key in _REQUIRED + ((data_key,) if with_data else ()) + tuple(k for k in _OPTIONAL if k in archive.files):
        arrays[key] = _read_member(archive, key, where)
    if with_data:
        arrays["data"] = arrays.pop(data_key)
    return arrays


def _load(path: Any, with_data: bool = True, members: Any = None) -> tuple[str, dict[str, np.ndarray]]:
    path = as_path(path)
    where = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: no such file")
    if path.is_dir():
        raise ValueError(f"{where}: a directory, not an npz archive")
    with open(path, "rb") as fh:  # our handle: numpy leaks its own when the zip is bad
        try:
            archive = np.load(fh, allow_pickle=False)
        except ValueError as exc:  # a pickle, or a malformed .npy
            raise ValueError(f"{where}: not an npz archive of arrays ({exc}); pickled content is never "
                             "loaded") from None
        except _CORRUPT as exc:
            raise ValueError(f"{where}: not a readable npz archive ({exc}): truncated, corrupt or another "
                             "format") from None
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ValueError(f"{where}: a single .npy array, not an npz archive")
        with archive:
            arrays = (members or _members)(archive, where, with_data)
    return where, arrays


def _metadata(arrays: dict[str, np.ndarray], where: str, quantity: str | None):
    if "format" in arrays:
        fmt = _unicode(arrays["format"], "format", where, 0)
        if fmt != FORMAT:
            raise ValueError(f"{where}: 'format' is {fmt!r}, expected {FORMAT!r}")
    if "quantity" in arrays:
        q = _unicode(arrays["quantity"], "quantity", where, 0)
        if quantity is not None and quantity != q:
            raise ValueError(f"{where}: quantity={quantity!r} was given but the archive holds {q!r}")
        quantity = q
    elif quantity is None:
        raise ValueError(f"{where}: the archive does not record the quantity: add quantity='receptance' (or "
                         "mobility, accelerance) to it, or pass quantity= to read()")
    present = arrays.get("present")
    if present is not None and (present.dtype != np.bool_ or present.ndim != 2):
        raise ValueError(f"{where}: 'present' must be a 2-D bool array (outputs, inputs), got dtype "
                         f"{present.dtype}, shape {present.shape}")
    outputs = _unicode(arrays["outputs"], "outputs", where, 1)
    inputs = _unicode(arrays["inputs"], "inputs", where, 1)
    canonical_labels(outputs, "output", where)  # label errors as ValueError naming the file
    canonical_labels(inputs, "input", where)
    return quantity, outputs, inputs, present


def read_npz(path: Any, *, quantity: str | None = None) -> FRF:
    """Read an archive written by :func:`write_npz` or by a user in the
    minimal layout (never unpickling). ``quantity``: for an archive that
    does not record it (if it does, they must agree)."""
    where, arrays = _load(path)
    quantity, outputs, inputs, present = _metadata(arrays, where, quantity)
    try:
        return FRF(arrays["freq"], arrays["data"], outputs, inputs, quantity, layout="pyfbs", present=present)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def scan_npz(path: Any, *, quantity: str | None = None) -> FileScan:
    """The labels, frequencies and quantity of an npz archive, without
    loading its data (a :class:`~fbsfast.io.FileScan`)."""
    where, arrays = _load(path, with_data=False)
    quantity, outputs, inputs, present = _metadata(arrays, where, quantity)
    if arrays["freq"].dtype.kind not in "fiu":
        raise ValueError(f"{where}: 'freq' must hold numbers, got dtype {arrays['freq'].dtype}")
    outs, _ = canonical_labels(outputs, "output", where)
    ins, _ = canonical_labels(inputs, "input", where)
    mask = np.ones((len(outs), len(ins)), dtype=bool) if present is None else present.copy()
    return FileScan(where, "npz", outs, ins, np.asarray(arrays["freq"], dtype=np.float64), quantity, mask,
                    int(mask.sum()))


# ---------------------------------------------------------------------------
# operating data
# ---------------------------------------------------------------------------

_OP_REQUIRED = ("freq", "data", "channels", "kind", "quantity")
_OP_OPTIONAL = ("cases", "format")


def write_operating_npz(path: Any, op: Operating, *, overwrite: bool = False, compressed: bool = False) -> None:
    """Write operating spectra or a CSD to an ``.npz`` archive, atomically:
    ``freq`` float64, ``data`` complex128, ``channels`` (canonical labels)
    and, for spectra, ``cases`` as unicode arrays, ``kind``, ``quantity``,
    ``format = "fbsfast-operating-1"`` and ``fbsfast_version`` as 0-d unicode."""
    op = as_operating(op)
    final = refuse_existing(as_path(path), overwrite)
    check_storable(op.channels + op.cases, str(final))
    arrays = {
        "format": np.array(OPERATING_FORMAT),
        "fbsfast_version": np.array(version()),
        "kind": np.array(op.kind),
        "quantity": np.array(op.quantity),
        "channels": np.array(op.channels, dtype=np.str_),
        "freq": np.ascontiguousarray(op.freq, dtype=np.float64),
        "data": np.ascontiguousarray(op.data, dtype=np.complex128),
    }
    if not op.is_csd:
        arrays["cases"] = np.array(op.cases, dtype=np.str_)
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(final, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
        save(fh, **arrays)
        fh.flush()


def _op_members(archive: Any, where: str, with_data: bool = True) -> dict[str, np.ndarray]:
    missing = [k for k in _OP_REQUIRED if k not in archive.files]
    if missing:
        raise ValueError(f"{where}: the archive lacks {', '.join(repr(m) for m in missing)} (an operating-data "
                         f"archive holds freq, data, channels, kind, quantity and, for spectra, cases; it holds "
                         f"{', '.join(archive.files) or 'nothing'}; see docs/files.md)")
    _known_members(archive, _OP_REQUIRED + _OP_OPTIONAL + ("fbsfast_version",), OPERATING_FORMAT, where)
    return {key: _read_member(archive, key, where)
            for key in _OP_REQUIRED + tuple(k for k in _OP_OPTIONAL if k in archive.files)}


def read_operating_npz(path: Any) -> Operating:
    """Read an archive written by :func:`write_operating_npz`, or by a user
    with ``np.savez`` (``format`` and ``cases`` may be left out; labels
    unicode or byte strings, reversed ones negated; data real or complex),
    never unpickling. Malformed content raises ``ValueError`` naming the file."""
    where, arrays = _load(path, members=_op_members)
    if "format" in arrays:
        fmt = _unicode(arrays["format"], "format", where, 0)
        if fmt != OPERATING_FORMAT:
            raise ValueError(f"{where}: 'format' is {fmt!r}, expected {OPERATING_FORMAT!r}")
    kind = _unicode(arrays["kind"], "kind", where, 0)
    quantity = _unicode(arrays["quantity"], "quantity", where, 0)
    channels = _unicode(arrays["channels"], "channels", where, 1)
    canonical_labels(channels, "channel", where)
    cases = _unicode(arrays["cases"], "cases", where, 1) if "cases" in arrays else None
    if cases is None and kind == "spectra" and "format" in arrays:
        raise ValueError(f"{where}: spectra written by fbsfast hold 'cases', this archive has none: it is damaged")
    data = arrays["data"]
    if data.dtype.kind not in "fiuc":
        raise ValueError(f"{where}: 'data' must hold numbers, got dtype {data.dtype}")
    if arrays["freq"].dtype.kind not in "fiu":
        raise ValueError(f"{where}: 'freq' must hold numbers, got dtype {arrays['freq'].dtype}")
    return make_operating(where, arrays["freq"], data, channels, cases, kind, quantity)
