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
=================  ===========================================================

:func:`read_npz` needs the first five (``format``, if present, must match)
and loads with ``allow_pickle=False``: an archive holding Python objects
(object arrays) is refused with a ``ValueError``, never unpickled.
"""

from __future__ import annotations

import struct
import zipfile
import zlib
from typing import Any

import numpy as np

from ..frf import FRF
from ._atomic import atomic_path, refuse_existing
from ._common import FORMAT, as_frf, as_path, canonical_labels, check_storable, version

__all__ = ["read_npz", "write_npz"]

_REQUIRED = ("freq", "data", "outputs", "inputs", "quantity")


def write_npz(path: Any, frf: FRF, *, overwrite: bool = False, compressed: bool = False) -> None:
    """Write ``frf`` to an ``.npz`` archive, atomically (the name is used as
    given: numpy's habit of appending ``.npz`` does not apply)."""
    frf = as_frf(frf)
    final = refuse_existing(as_path(path), overwrite)
    check_storable(frf.outputs + frf.inputs, str(final))
    arrays = {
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
    if arr.dtype.kind != "U" or arr.ndim != ndim:
        shape = "a 0-d" if ndim == 0 else "a 1-D"
        raise ValueError(f"{where}: '{key}' must be {shape} unicode array, got dtype {arr.dtype}, "
                         f"shape {arr.shape}")
    return str(arr[()]) if ndim == 0 else tuple(str(x) for x in arr.tolist())


#: what zipfile, zlib and numpy's npy reader raise on a damaged archive
_CORRUPT = (OSError, EOFError, zipfile.BadZipFile, KeyError, NotImplementedError, RuntimeError, OverflowError,
            UnicodeDecodeError, struct.error, zlib.error, TypeError, IndexError)


def _members(archive: Any, where: str) -> dict[str, np.ndarray]:
    missing = [k for k in _REQUIRED if k not in archive.files]
    if missing:
        raise ValueError(f"{where}: the archive lacks {', '.join(repr(m) for m in missing)}")
    arrays = {}
    for key in _REQUIRED + (("format",) if "format" in archive.files else ()):
        try:
            arrays[key] = archive[key]
        except ValueError as exc:
            if "allow_pickle" in str(exc) or "Object arrays" in str(exc):
                raise ValueError(f"{where}: '{key}' is an object array (pickled Python objects), "
                                 "which is never unpickled") from None
            raise ValueError(f"{where}: '{key}' cannot be read ({exc})") from None
        except _CORRUPT as exc:
            # NotImplementedError: a zip compression method (or version) zipfile cannot read
            raise ValueError(f"{where}: '{key}' cannot be read ({exc}): truncated, corrupt or an "
                             "unsupported zip compression") from None
    return arrays


def read_npz(path: Any) -> FRF:
    """Read an archive written by :func:`write_npz` (never unpickling)."""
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
            arrays = _members(archive, where)
    if "format" in arrays:
        fmt = _unicode(arrays["format"], "format", where, 0)
        if fmt != FORMAT:
            raise ValueError(f"{where}: 'format' is {fmt!r}, expected {FORMAT!r}")
    quantity = _unicode(arrays["quantity"], "quantity", where, 0)
    outputs = _unicode(arrays["outputs"], "outputs", where, 1)
    inputs = _unicode(arrays["inputs"], "inputs", where, 1)
    canonical_labels(outputs, "output", where)  # label errors as ValueError naming the file
    canonical_labels(inputs, "input", where)
    try:
        return FRF(arrays["freq"], arrays["data"], outputs, inputs, quantity, layout="pyfbs")
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
