"""Reading and writing time data (:class:`~fbsfast.data.timedata.TimeData`).

==========================  ===========================================  ==============================
format                      read                                         write
==========================  ===========================================  ==============================
UFF 58 / 58b, function      :func:`read_timedata_uff`                    :func:`write_timedata_uff`
type 1 (time response)
HDF5 (group ``/time``)      :func:`open_timedata_hdf5` (file-backed,     :func:`write_timedata_hdf5`
                            streams), :func:`read_timedata_hdf5`
npz                         :func:`read_timedata_npz`                    :func:`write_timedata_npz`
WAV (PCM 8/16/24/32-bit;    :func:`read_wav`, :func:`read_wav_scaling`   :func:`write_wav`
write: also float 32/64)
TDMS (NI LabVIEW; needs     :func:`read_tdms`                            —
the extra ``nptdms``)
MDF 3/4 (ASAM; needs the    :func:`read_mdf`                             —
extra ``asammdf``)
==========================  ===========================================  ==============================

HDF5 layout (``format = "fbsfast-time-1"``)::

    /time                     group
        data                  (n_channels, n_samples) float32 or float64, SI values,
                              chunked along time: chunks = (n_channels, chunk_samples),
                              about 1 MiB each; Fletcher-32 checksum per chunk
        channels              (n_channels,) fixed-length UTF-8: canonical NODE:DIR labels
        quantities, units     (n_channels,) fixed-length UTF-8: quantity and SI unit per channel
        attributes            format "fbsfast-time-1", fs (Hz, float64), start (s, float64),
                              fbsfast_version

The per-channel texts are datasets, not attributes, as ``/frf``'s labels
are: thousands of channels would overflow an object header, and datasets
carry the checksum filter. :func:`open_timedata_hdf5` reads the labels and
attributes only; :meth:`TimeData.blocks` then reads the file sample range by
sample range, so a file larger than memory streams. In this layout (and
little-endian samples, every chunk written, a plain file without user
block) the chunks are read straight from the file, one ``preadv`` each, and
their Fletcher-32 checksums verified as HDF5 verifies them
(:func:`fbsfast._core.fletcher32_matches`; a chunk that fails is named);
any other storage (compression, shuffle, other chunks) is read through h5py
(whole chunks through a 4 MiB chunk cache).

UFF time records: every dataset 58 with function type 1 (others skipped);
ASCII and 58b, 4- and 8-byte real ordinates (kept as float32 / float64).
The units are converted to SI as :func:`~fbsfast.io.read_uff` converts
FRFs (a :class:`~fbsfast.io.UnitsWarning` says each conversion: a record in
``g`` is read as m/s²). The sampling interval is the abscissa's: even
spacing (record 7's increment) or an uneven abscissa that is even to its
rounding (every abscissa within 10⁻⁵ × the largest |abscissa| of the grid
through the first and last: the 6 significant digits of the E13.5 format); an
abscissa that is not is refused, naming the first sample off the grid —
resampling would change the data, so it is left to the user. Because record
7 writes the increment to 6 digits, ``fs = 1/dt`` is put back on the
whole rate within that rounding where there is one (``snap_fs=True``);
an abscissa whose rounding leaves fs uncertain by more than 10⁻⁴ (an uneven
ASCII abscissa far from 0 s) is refused unless ``fs=`` says it. Channels are
grouped by equal (fs, samples, start): one group is one ``TimeData``.
"""

from __future__ import annotations

import json
import os
import struct
import sys
import threading
import warnings
import wave
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from h5py import h5z

from .. import _core
from ..data import dofs
from ..data._arrays import check_fits
from ..data.timedata import QUANTITIES, TimeData
from ._atomic import atomic_path, refuse_existing
from ._common import CORRUPT_ZIP, FunctionScan, as_path, check_storable, version
from ._uff58 import (
    CRC_PLACEHOLDER,
    DIR_CODE,
    ENTITY_MODES,
    FORCE,
    ID_LINES,
    PRESSURE,
    TIME,
    Axis,
    Found,
    Kind,
    Record,
    axis,
    check_abscissa,
    check_choice,
    check_crc,
    crc,
    description,
    direction,
    dof_fields,
    foreign_node,
    node_numbers,
    pack_ids,
    read_records,
    type_name,
    unpack_ids,
    values,
    write_file,
)
from ._uff_units import UNDECLARED, UnitsWarning, label_response, units_text
from ._uff_units import parse as parse_unit
from ._uff_units import quantities as uff_quantities

__all__ = ["read_timedata_uff", "open_timedata_hdf5", "read_timedata_hdf5", "write_timedata_hdf5",
           "scan_timedata_hdf5", "is_timedata_hdf5", "read_timedata_npz", "write_timedata_npz", "read_wav",
           "write_wav", "read_wav_scaling", "WavWritten", "WAV_SCALING_FORMAT",
           "read_tdms", "TIME_FORMAT", "read_timedata", "TIME_FORMATS", "write_timedata_uff",
           "read_mdf"]

#: the ``format`` tag of the HDF5 group ``/time`` and of the npz layout
TIME_FORMAT = "fbsfast-time-1"
#: target size of one chunk of /time/data
CHUNK_BYTES = 1 << 20
#: the chunk cache a file-backed TimeData opens its file with (holds a few chunks: a block edge in a chunk
#: is then not read twice)
CACHE_BYTES = 4 << 20
_TIME_FUNC = 1
#: the E13.5 abscissa of a UFF record holds 6 significant digits: the tolerance of the even-grid check
_ABSCISSA_RTOL = 1e-5
#: half a unit of the 6th significant digit, relative (at most)
_HALF_DIGIT = 5e-6
#: the largest relative uncertainty of fs a reader accepts without ``fs=``
_FS_RTOL = 1e-4


def _check_timedata(td: Any) -> None:
    if not isinstance(td, TimeData):
        raise ValueError(f"expected a TimeData, got {type(td).__name__}")


def _fixed_array(texts: Sequence[str]) -> np.ndarray:
    raw = [t.encode("utf-8") for t in texts]
    return np.array(raw, dtype=f"S{max(1, max(len(b) for b in raw))}")


def _texts(arr: Any, name: str, n: int, where: str) -> list[str]:
    a = np.asarray(arr)
    if a.ndim != 1 or a.size != n or a.dtype.kind not in "SU":
        raise ValueError(f"{where}: {name} must be {n} strings, got shape {a.shape} dtype {a.dtype}")
    try:
        return [x.decode("utf-8") if isinstance(x, bytes) else str(x) for x in a.tolist()]
    except UnicodeDecodeError:
        raise ValueError(f"{where}: {name} is not UTF-8 text") from None


# ---------------------------------------------------------------------------
# HDF5
# ---------------------------------------------------------------------------


def default_chunk_samples(n_channels: int, itemsize: int) -> int:
    return max(1, CHUNK_BYTES // (n_channels * itemsize))


def write_timedata_hdf5(path: Any, td: TimeData, *, overwrite: bool = False, chunk_samples: int | None = None,
                        dtype: Any = None) -> None:
    """Write ``td`` to the group ``/time`` of a new HDF5 file, atomically
    (a hidden temporary renamed on success). A file-backed ``td`` is copied
    block by block (never whole in memory). ``dtype``: float32 or float64
    (default: ``td``'s); ``chunk_samples``: samples per chunk (default about
    1 MiB a chunk)."""
    _check_timedata(td)
    path = as_path(path)
    where = str(path)
    dt = np.dtype(td.dtype if dtype is None else dtype)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"{where}: dtype must be float32 or float64, got {dt}")
    cs = default_chunk_samples(td.n_channels, dt.itemsize) if chunk_samples is None else chunk_samples
    if isinstance(cs, bool) or not isinstance(cs, (int, np.integer)) or cs < 1:
        raise ValueError(f"{where}: chunk_samples must be a positive int, got {chunk_samples!r}")
    cs = min(int(cs), td.n_samples)
    for texts in (td.channels, td.quantities, td.units):
        check_storable(texts, where)
    with atomic_path(path, overwrite=overwrite) as tmp, h5py.File(tmp, "w", libver=("v110", "v110")) as h:
        g = h.create_group("time")
        g.attrs["format"] = np.bytes_(TIME_FORMAT)
        g.attrs["fs"] = np.float64(td.fs)
        g.attrs["start"] = np.float64(td.start)
        g.attrs["fbsfast_version"] = np.bytes_(version())
        ds = g.create_dataset("data", shape=td.shape, dtype=dt, chunks=(td.n_channels, cs), fletcher32=True)
        for name, texts in (("channels", td.channels), ("quantities", td.quantities), ("units", td.units)):
            g.create_dataset(name, data=_fixed_array(texts), fletcher32=True)
        # whole chunks, about 4 MiB a write: a file-backed td is copied in that much memory
        step = cs * max(1, (4 << 20) // (cs * td.n_channels * dt.itemsize))
        for a in range(0, td.n_samples, step):
            b = min(a + step, td.n_samples)
            ds[:, a:b] = td.read(a, b)


class _H5Store:
    """The samples of a file-backed TimeData: ``/time/data`` of an open file.

    In the documented layout (chunks ``(n_channels, chunk_samples)``,
    little-endian float32/float64, no filter but Fletcher-32, every chunk
    written, a plain file without user block) the chunks are read straight
    from the file (:class:`_ChunkReader`: one ``preadv`` a chunk, the
    checksum verified as HDF5 verifies it); any other dataset is read
    through h5py."""

    def __init__(self, handle: h5py.File, data: h5py.Dataset, where: str) -> None:
        self._h, self._d, self.where = handle, data, where
        self.shape = (int(data.shape[0]), int(data.shape[1]))
        self.dtype = np.dtype(data.dtype)
        self.bytes_read = 0  # samples' bytes handed out (what a test weighs the streaming by)
        self._fast = _ChunkReader.of(handle, data, where)

    def read(self, start: int, stop: int) -> np.ndarray:
        out = np.empty((self.shape[0], stop - start), dtype=self.dtype)
        self.read_into(start, stop, out)
        return out

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        """Samples ``start:stop`` of every stored channel into ``out`` (rows may be strided)."""
        if not self._h.id.valid:
            raise ValueError(f"{self.where}: the file is closed")
        if self._fast is not None:
            self._fast.read_into(start, stop, out)
        else:
            try:
                if out.flags.c_contiguous:
                    self._d.read_direct(out, np.s_[:, start:stop])
                else:
                    out[...] = self._d[:, start:stop]
            except (OSError, RuntimeError) as exc:
                raise ValueError(f"{self.where}: /time/data samples {start}:{stop} cannot be read ({exc}): "
                                 "truncated or corrupt file") from None
        self.bytes_read += out.nbytes

    def close(self) -> None:
        if self._fast is not None:
            self._fast.close()
        if self._h.id.valid:
            self._h.close()


class _ChunkReader:
    """``/time/data`` read chunk by chunk with ``os.preadv`` (no HDF5 call a
    read; the GIL is free while the disk works), each chunk's Fletcher-32
    verified by :func:`_core.fletcher32_matches` unless its filter mask says
    the filter was skipped. Only for the layout of :meth:`of`."""

    def __init__(self, path: str, where: str, dtype: np.dtype, n_channels: int, chunk: int, n_samples: int,
                 offsets: np.ndarray, checked: np.ndarray) -> None:
        self._fd = os.open(path, os.O_RDONLY)
        self.where, self.dtype, self._nc, self._cs, self._n = where, dtype, n_channels, chunk, n_samples
        self._offsets, self._checked = offsets, checked
        self._bytes = n_channels * chunk * dtype.itemsize
        self._buf = np.empty(self._bytes + 4, dtype=np.uint8)
        self._held = -1  # the chunk in _buf (a block's last chunk is the next block's first)
        self._lock = threading.Lock()

    @classmethod
    def of(cls, h: h5py.File, d: h5py.Dataset, where: str) -> _ChunkReader | None:
        """The reader of ``d``, or None where its layout is not the documented one (h5py reads it then)."""
        try:
            if os.name != "posix" or h.driver != "sec2" or h.userblock_size != 0 or d.ndim != 2:
                return None
            dt = np.dtype(d.dtype)
            if dt.str not in ("<f4", "<f8") or sys.byteorder != "little" or d.chunks is None:
                return None
            nc, n = (int(v) for v in d.shape)
            if d.chunks[0] != nc or n == 0:
                return None
            plist = d.id.get_create_plist()
            filters = [plist.get_filter(i)[0] for i in range(plist.get_nfilters())]
            if filters not in ([], [h5z.FILTER_FLETCHER32]):
                return None
            cs = int(d.chunks[1])
            count = -(-n // cs)
            nbytes = nc * cs * dt.itemsize
            if d.id.get_num_chunks() != count:  # a chunk never written: HDF5 gives the fill value
                return None
            offsets = np.full(count, -1, dtype=np.int64)
            checked = np.zeros(count, dtype=bool)
            ok = [True]

            def one(info: Any) -> None:
                j = int(info.chunk_offset[1]) // cs
                skipped = bool(info.filter_mask & 1) or not filters
                if (info.chunk_offset[0] != 0 or info.chunk_offset[1] % cs or info.byte_offset is None
                        or info.size != nbytes + (0 if skipped else 4) or offsets[j] >= 0):
                    ok[0] = False
                offsets[j] = info.byte_offset
                checked[j] = not skipped

            d.id.chunk_iter(one)
            if not ok[0] or (offsets < 0).any():
                return None
            return cls(h.filename, where, dt, nc, cs, n, offsets, checked)
        except (AttributeError, OSError, RuntimeError, ValueError, TypeError):
            return None  # an older h5py or HDF5, or something unusual: h5py reads it

    def read_into(self, start: int, stop: int, out: np.ndarray) -> None:
        cs = self._cs
        with self._lock:
            for j in range(start // cs, -(-stop // cs)):
                c0 = j * cs
                a, b = max(start, c0), min(stop, c0 + cs)
                chunk = self._chunk(j)
                out[:, a - start:b - start] = chunk[:, a - c0:b - c0]

    def _chunk(self, j: int) -> np.ndarray:
        """Chunk ``j`` as ``(n_channels, chunk_samples)``, verified."""
        if j != self._held:
            self._held = -1
            size = self._bytes + (4 if self._checked[j] else 0)
            view = self._buf[:size]
            try:
                got = os.preadv(self._fd, [view], int(self._offsets[j]))
            except OSError as exc:
                raise ValueError(f"{self.where}: /time/data chunk {j} cannot be read ({exc})") from None
            if got != size:
                raise ValueError(f"{self.where}: /time/data chunk {j} (samples {j * self._cs}:"
                                 f"{min(self._n, (j + 1) * self._cs)}) is cut short: truncated file")
            if self._checked[j]:
                stored = int(view[self._bytes:].view("<u4")[0])
                if not _core.fletcher32_matches(view[:self._bytes], stored):
                    raise ValueError(f"{self.where}: /time/data chunk {j} (samples {j * self._cs}:"
                                     f"{min(self._n, (j + 1) * self._cs)}) fails its Fletcher-32 checksum: "
                                     "corrupt file")
            self._held = j
        return self._buf[:self._bytes].view(self.dtype).reshape(self._nc, self._cs)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _time_group(h: h5py.File, where: str) -> h5py.Group:
    g = h.get("time")
    if not isinstance(g, h5py.Group):
        raise ValueError(f"{where}: no group /time (the time-data layout {TIME_FORMAT}, see docs/files.md)")
    fmt = g.attrs.get("format")
    fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
    if fmt != TIME_FORMAT:
        raise ValueError(f"{where}: /time has format {fmt!r}, expected {TIME_FORMAT!r}")
    for name in ("data", "channels", "quantities", "units"):
        if not isinstance(g.get(name), h5py.Dataset):
            raise ValueError(f"{where}: /time/{name} is missing (layout {TIME_FORMAT}, see docs/files.md)")
    for name in ("fs", "start"):
        if name not in g.attrs:
            raise ValueError(f"{where}: /time has no attribute {name!r}")
    return g


def _time_meta(g: h5py.Group, where: str) -> dict[str, Any]:
    d = g["data"]
    if d.ndim != 2:
        raise ValueError(f"{where}: /time/data must be (n_channels, n_samples), got shape {d.shape}")
    n = int(d.shape[0])
    return {"channels": _texts(g["channels"][()], "/time/channels", n, where),
            "quantities": _texts(g["quantities"][()], "/time/quantities", n, where),
            "units": _texts(g["units"][()], "/time/units", n, where),
            "fs": g.attrs["fs"], "start": g.attrs["start"]}


def _open(path: Any) -> tuple[h5py.File, str]:
    path = as_path(path)
    where = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: no such file")
    try:
        return h5py.File(path, "r", rdcc_nbytes=CACHE_BYTES), where
    except OSError as exc:
        raise ValueError(f"{where}: not a readable HDF5 file ({exc}): truncated, corrupt or not HDF5") from None


def open_timedata_hdf5(path: Any) -> TimeData:
    """A file-backed :class:`TimeData` over ``/time`` of ``path``: the labels
    and sizes are read, the samples only by :meth:`TimeData.blocks`,
    :meth:`TimeData.read` or :attr:`TimeData.data`. Close it (or use it in
    a ``with`` block) to close the file."""
    h, where = _open(path)
    try:
        g = _time_group(h, where)
        meta = _time_meta(g, where)
        store = _H5Store(h, g["data"], where)
        try:
            return TimeData.from_store(store, meta["channels"], meta["fs"], quantities=meta["quantities"],
                                       units=meta["units"], start=meta["start"])
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    except (OSError, RuntimeError, KeyError) as exc:
        h.close()
        raise ValueError(f"{where}: corrupt HDF5 file ({exc})") from None
    except BaseException:
        h.close()
        raise


def read_timedata_hdf5(path: Any) -> TimeData:
    """``/time`` of ``path`` in memory (refused first when it would not fit: use :func:`open_timedata_hdf5`)."""
    with open_timedata_hdf5(path) as lazy:
        return lazy.load()


def scan_timedata_hdf5(path: Any) -> FunctionScan | None:
    """What ``/time`` of an HDF5 file holds (channels, fs, samples, units),
    from its metadata; None when the file has no ``/time``."""
    h, where = _open(path)
    try:
        if "time" not in h:
            return None
        g = _time_group(h, where)
        meta = _time_meta(g, where)
        n = int(g["data"].shape[1])
        fs, t0 = float(meta["fs"]), float(meta["start"])
        if not (np.isfinite(fs) and fs > 0 and np.isfinite(t0)):
            raise ValueError(f"{where}: /time has fs {fs!r} and start {t0!r}: fs must be finite and > 0, start finite")
        qs = list(dict.fromkeys(meta["quantities"]))
        return FunctionScan(_TIME_FUNC, "time response", 1, tuple(meta["channels"]), (), n, t0,
                            t0 + (n - 1) / fs, "s", " | ".join(dict.fromkeys(meta["units"])),
                            qs[0] if len(qs) == 1 else "mixed",
                            f"fs {fs:g} Hz, {n / fs:g} s, {np.dtype(g['data'].dtype)}")
    finally:
        h.close()


# ---------------------------------------------------------------------------
# npz
# ---------------------------------------------------------------------------

_NPZ_MEMBERS = ("format", "data", "channels", "fs", "start", "quantities", "units")


def write_timedata_npz(path: Any, td: TimeData, *, overwrite: bool = False, compressed: bool = False) -> None:
    """Write ``td`` to an npz archive (members ``data``, ``channels``, ``fs``,
    ``start``, ``quantities``, ``units``, ``format``), atomically."""
    _check_timedata(td)
    path = as_path(path)
    members: dict[str, Any] = {"format": np.array(TIME_FORMAT), "data": td.data, "channels": np.array(td.channels),
               "fs": np.float64(td.fs), "start": np.float64(td.start), "quantities": np.array(td.quantities),
               "units": np.array(td.units)}
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
        save(fh, **members)


def read_timedata_npz(path: Any) -> TimeData:
    """Read an npz archive :func:`write_timedata_npz` wrote (never unpickles)."""
    path = as_path(path)
    where = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [m for m in _NPZ_MEMBERS if m not in z.files]
            if missing:
                raise ValueError(f"{where}: not an fbsfast time-data npz: missing {missing}")
            m = {k: z[k] for k in _NPZ_MEMBERS}
    except ValueError as exc:
        if str(exc).startswith(where):
            raise
        raise ValueError(f"{where}: cannot be read ({exc})") from None
    except CORRUPT_ZIP as exc:
        raise ValueError(f"{where}: cannot be read ({exc}): truncated or corrupt npz") from None
    if str(m["format"]) != TIME_FORMAT:
        raise ValueError(f"{where}: format {str(m['format'])!r}, expected {TIME_FORMAT!r}")
    d = m["data"]
    n = d.shape[0] if d.ndim == 2 else -1
    try:
        return TimeData(d, _texts(m["channels"], "channels", n, where), float(m["fs"]),
                        quantities=_texts(m["quantities"], "quantities", n, where),
                        units=_texts(m["units"], "units", n, where), start=float(m["start"]))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}" if not str(exc).startswith(where) else str(exc)) from None


# ---------------------------------------------------------------------------
# WAV (stdlib wave: PCM only)
# ---------------------------------------------------------------------------


def _per_channel_number(value: Any, n: int, name: str, where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be a number or one per channel, got {value!r}") from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{where}: {name} has shape {a.shape}, expected a number or ({n},)")
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{where}: {name} must be finite and > 0, got {value!r}")
    return a


def read_wav(path: Any, channels: Sequence[str], *, full_scale: Any = 1.0, sensitivity: Any = None,
             quantity: str | None = None, start: float = 0.0) -> TimeData:
    """Read a PCM WAV file (8-bit unsigned, 16/24/32-bit signed) through stdlib ``wave``.

    A sample code ``c`` of ``b`` bits is scaled to ``c / 2**(b-1)`` in
    [-1, 1) (8-bit: ``(c - 128) / 128``), then × ``full_scale`` (volts at
    full scale, one or per channel; default 1 V): the channels are voltages
    (``V``). With ``sensitivity`` (V per SI unit of ``quantity``, e.g.
    0.05 V/Pa for a microphone, 0.0102 V/(m/s²) for a 100 mV/g
    accelerometer; one or per channel) the volts are divided by it and the
    channels hold ``quantity`` (required then). ``channels``: one label per
    WAV channel, in the file's order.
    """
    path = as_path(path)
    where = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: no such file")
    try:
        with wave.open(str(path), "rb") as w:
            n_ch, width, fs, n = w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes()
            check_fits((n_ch, n), np.float64, f"{where}: samples")
            raw = w.readframes(n)
    except (wave.Error, EOFError) as exc:
        raise ValueError(f"{where}: not a PCM WAV file stdlib wave reads ({exc}); floating-point or compressed "
                         "WAV is not read: convert it to PCM") from None
    labels = [channels] if isinstance(channels, str) else list(channels)
    if len(labels) != n_ch:
        raise ValueError(f"{where}: {len(labels)} channel labels for the file's {n_ch} channels")
    if len(raw) != n * n_ch * width:
        raise ValueError(f"{where}: {len(raw)} bytes of samples for {n} frames × {n_ch} channels × {width} bytes: "
                         "truncated file")
    bits = 8 * width
    if width == 1:
        codes = np.frombuffer(raw, dtype=np.uint8).astype(np.float64) - 128.0
    elif width == 3:  # 24-bit little-endian: sign-extend into int32
        b = np.frombuffer(raw, dtype=np.uint8).reshape(-1, 3).astype(np.int32)
        codes = ((b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)) << 8 >> 8).astype(np.float64)
    elif width in (2, 4):
        codes = np.frombuffer(raw, dtype=f"<i{width}").astype(np.float64)
    else:
        raise ValueError(f"{where}: {bits}-bit samples; PCM WAV of 8, 16, 24 or 32 bits is read")
    x = codes.reshape(n, n_ch).T / float(1 << (bits - 1))  # [-1, 1)
    x = x * _per_channel_number(full_scale, n_ch, "full_scale", where)[:, None]
    if sensitivity is None:
        if quantity not in (None, "voltage"):
            raise ValueError(f"{where}: quantity={quantity!r} needs sensitivity= (V per SI unit) to turn the "
                             "volts into it")
        q = "voltage"
    else:
        if quantity is None or quantity == "voltage" or quantity not in QUANTITIES:
            raise ValueError(f"{where}: with sensitivity=, quantity must be what it converts to (one of "
                             f"{', '.join(x for x in QUANTITIES if x != 'voltage')}), got {quantity!r}")
        x = x / _per_channel_number(sensitivity, n_ch, "sensitivity", where)[:, None]
        q = quantity
    try:
        return TimeData(np.ascontiguousarray(x), labels, fs, quantities=q, start=start)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


#: the tag of the scaling written in a WAV file's LIST/INFO ICMT (a JSON object)
WAV_SCALING_FORMAT = "fbsfast-wav-1"
_CLIP = ("error", "scale", "clip")


def _riff_chunk(tag: bytes, payload: bytes) -> bytes:
    """A RIFF chunk: tag, little-endian size, payload padded to an even length."""
    return tag + len(payload).to_bytes(4, "little") + payload + (b"\0" if len(payload) % 2 else b"")


def _info_chunk(scaling: dict[str, Any]) -> bytes:
    """``LIST``/``INFO`` with the scaling as JSON in ``ICMT`` and the writer in ``ISFT``."""
    icmt = json.dumps(scaling, separators=(",", ":")).encode("ascii") + b"\0"
    isft = f"fbsfast {version()}".encode("ascii") + b"\0"
    return _riff_chunk(b"LIST", b"INFO" + _riff_chunk(b"ICMT", icmt) + _riff_chunk(b"ISFT", isft))


def read_wav_scaling(path: Any) -> dict[str, Any] | None:
    """The scaling :func:`write_wav` wrote in a WAV file's ``LIST``/``INFO``
    ``ICMT`` (a dict: ``format``, ``sample_format``, ``bits``, ``full_scale``
    per channel, ``channels``, ``quantities``, ``units``, ``clipped``,
    ``rule``), or None for a file without it."""
    path = as_path(path)
    raw = path.read_bytes()
    if raw[:4] != b"RIFF" or raw[8:12] != b"WAVE":
        raise ValueError(f"{path}: not a RIFF/WAVE file")
    i = 12
    while i + 8 <= len(raw):
        tag, size = raw[i:i + 4], int.from_bytes(raw[i + 4:i + 8], "little")
        body = raw[i + 8:i + 8 + size]
        if tag == b"LIST" and body[:4] == b"INFO":
            j = 4
            while j + 8 <= len(body):
                sub, n = body[j:j + 4], int.from_bytes(body[j + 4:j + 8], "little")
                if sub == b"ICMT":
                    text = body[j + 8:j + 8 + n].rstrip(b"\0").decode("ascii", "replace")
                    try:
                        meta = json.loads(text)
                    except ValueError:
                        return None
                    return meta if isinstance(meta, dict) and meta.get("format") == WAV_SCALING_FORMAT else None
                j += 8 + n + (n % 2)
        i += 8 + size + (size % 2)
    return None


@dataclass(frozen=True)
class WavWritten:
    """What :func:`write_wav` wrote: ``full_scale`` per channel (the value of
    the largest code, SI units), ``clipped`` samples per channel (``clip="clip"``),
    ``scaled`` (whether ``clip="scale"`` raised the full scale), and the
    ``scaling`` dict written in the file."""

    full_scale: np.ndarray
    clipped: np.ndarray
    scaled: bool
    scaling: dict[str, Any]


def write_wav(path: Any, td: TimeData, *, bits: int = 16, full_scale: Any = None, overwrite: bool = False,
              sample_format: str = "pcm", clip: str = "error") -> WavWritten:
    """Write ``td`` as a WAV file: PCM (``bits`` 8, 16, 24, 32; stdlib
    ``wave``) or IEEE float (``sample_format="float"``, ``bits`` 32 or 64).

    Each channel is divided by ``full_scale`` (one or per channel; default
    the peak of all channels, so that it maps to the largest code) and, for
    PCM, quantised to ``bits`` — a step of ``full_scale / 2**(bits-1)``;
    float samples hold ``value / full_scale`` (full scale ±1). A value at or
    beyond ±full_scale is, by ``clip``: ``"error"`` refused (naming channel
    and sample), ``"scale"`` — the full scale of every channel raised by one
    factor until the peak fits (their ratios kept, so relative levels stay
    audible), or ``"clip"`` — saturated at the extreme code, the number of
    clipped samples per channel returned. ``fs`` must be a whole number of
    Hz (what the WAV header holds).

    The scaling is written in the file: a ``LIST``/``INFO`` chunk after the
    samples whose ``ICMT`` is a JSON object (``format`` "fbsfast-wav-1",
    ``full_scale`` per channel, ``channels``, ``quantities``, ``units``,
    ``bits``, ``sample_format``, ``clipped``, and the rule ``value = code /
    2**(bits-1) * full_scale``, for float ``value = sample * full_scale``);
    players skip the chunk, :func:`read_wav_scaling` reads it, and
    :func:`read_wav` with the same ``full_scale`` gives the samples back to
    half a step."""
    _check_timedata(td)
    path = as_path(path)
    where = str(path)
    if sample_format not in ("pcm", "float"):
        raise ValueError(f"{where}: sample_format must be 'pcm' or 'float', got {sample_format!r}")
    if sample_format == "pcm" and bits not in (8, 16, 24, 32):
        raise ValueError(f"{where}: bits must be 8, 16, 24 or 32 for PCM, got {bits!r}")
    if sample_format == "float" and bits not in (32, 64):
        raise ValueError(f"{where}: bits must be 32 or 64 for float samples, got {bits!r}")
    if clip not in _CLIP:
        raise ValueError(f"{where}: clip must be one of {', '.join(map(repr, _CLIP))}, got {clip!r}")
    if td.fs != round(td.fs):
        raise ValueError(f"{where}: fs {td.fs} Hz is not a whole number of Hz, which a WAV header cannot hold")
    x = np.asarray(td.data, dtype=np.float64)
    top = float(1 << (bits - 1)) if sample_format == "pcm" else 1.0
    peak = np.abs(x).max(axis=1)
    if full_scale is None:
        p = float(peak.max())
        fsc = np.full(td.n_channels, (p if p > 0 else 1.0) * (top / (top - 1) if sample_format == "pcm" else 1.0))
    else:
        fsc = _per_channel_number(full_scale, td.n_channels, "full_scale", where)
    # PCM: the codes -top … top - 1; float: |value| <= 1 (what players take as full scale)
    limit = (top - 1) / top if sample_format == "pcm" else 1.0
    scaled = False
    if clip == "scale" and np.any(peak / fsc > limit):
        fsc = fsc * float(np.max(peak / fsc)) / limit
        scaled = True
    clipped = np.zeros(td.n_channels, dtype=np.int64)
    if sample_format == "pcm":
        codes = np.rint(x / fsc[:, None] * top)
        out = (codes >= top) | (codes < -top)
    else:
        codes = x / fsc[:, None]
        out = np.abs(codes) > 1.0
    if out.any():
        if clip == "clip":
            clipped = out.sum(axis=1)
            codes = np.clip(codes, -top, top - 1) if sample_format == "pcm" else np.clip(codes, -1.0, 1.0)
        else:  # "error" (and "scale" never gets here)
            i, j = (int(v) for v in np.argwhere(out)[0])
            raise ValueError(f"{where}: channel {td.channels[i]!r}, sample {j}: {x[i, j]} is beyond the full scale "
                             f"±{fsc[i]:g}: pass a larger full_scale, clip='scale' or clip='clip'")
    rule = ("value = code / 2**(bits-1) * full_scale" if sample_format == "pcm"
            else "value = sample * full_scale")
    scaling = {"format": WAV_SCALING_FORMAT, "sample_format": sample_format, "bits": bits,
               "full_scale": [float(v) for v in fsc], "channels": list(td.channels),
               "quantities": list(td.quantities), "units": list(td.units), "clipped": [int(c) for c in clipped],
               "rule": rule}
    info = _info_chunk(scaling)
    if sample_format == "pcm":
        frames = codes.T.astype(np.int64)
        if bits == 8:
            raw = (frames + 128).astype(np.uint8).tobytes()
        elif bits == 24:
            v = frames.astype("<i4").reshape(-1).view(np.uint8).reshape(-1, 4)[:, :3]
            raw = np.ascontiguousarray(v).tobytes()
        else:
            raw = frames.astype(f"<i{bits // 8}").tobytes()
        with atomic_path(path, overwrite=overwrite) as tmp:
            with wave.open(str(tmp), "wb") as w:
                w.setnchannels(td.n_channels)
                w.setsampwidth(bits // 8)
                w.setframerate(int(round(td.fs)))
                w.writeframes(raw)
            _append_chunk(tmp, info)
    else:  # IEEE float (format tag 3): stdlib wave writes PCM only, so the RIFF is written here
        raw = codes.T.astype(f"<f{bits // 8}").tobytes()
        nch, rate, width = td.n_channels, int(round(td.fs)), bits // 8
        fmt = (struct.pack("<HHIIHH", 3, nch, rate, rate * nch * width, nch * width, bits) + struct.pack("<H", 0))
        body = (b"WAVE" + _riff_chunk(b"fmt ", fmt) + _riff_chunk(b"fact", struct.pack("<I", td.n_samples))
                + _riff_chunk(b"data", raw) + info)
        with atomic_path(path, overwrite=overwrite) as tmp:
            Path(tmp).write_bytes(b"RIFF" + len(body).to_bytes(4, "little") + body)
    return WavWritten(fsc, clipped, scaled, scaling)


def _append_chunk(path: Any, chunk: bytes) -> None:
    """Append a chunk to a RIFF file and update the RIFF size."""
    with open(path, "r+b") as fh:
        fh.seek(0, 2)
        if fh.tell() % 2:
            fh.write(b"\0")
        fh.write(chunk)
        size = fh.tell() - 8
        fh.seek(4)
        fh.write(size.to_bytes(4, "little"))


# ---------------------------------------------------------------------------
# UFF 58, function type 1
# ---------------------------------------------------------------------------


def _time_record(ds: dict[str, Any], k: int, where: str, votes: dict[str, int], entity: str, *,
                 info: dict[int, tuple[Any, str | None, str, bool]]) -> Record:
    """One time-response dataset 58, checked; its sample width, the quantity
    it says (or None) and why it says none go into ``info``."""
    x, y = values(ds, k, where)
    rdir = direction(ds.get("rsp_dir"), k, "response", where)
    ids = unpack_ids(ds, TIME_TAG, 1)
    if ids is not None and ids.names[0]:       # written by fbsfast: the exact node name, the checksum
        node = ids.names[0]
        if ids.crc is not None:
            check_crc(_time_checksum(node, int(ds.get("rsp_dir", 0)), ids.quantity, y.real), ids, k, where)
    else:
        ids, node = None, foreign_node(ds.get("rsp_ent_name"), ds.get("rsp_node"), entity)
    output = f"{node}:{rdir}"
    check_abscissa(ds, k, output, where, spec=TIME)
    if np.any(y.imag != 0):
        raise ValueError(f"{where}: dataset {k} ({output}): a time response with complex ordinates "
                         f"(ordinate data type {ds.get('ord_data_type')}): time data is real")
    if x.size < 2:
        raise ValueError(f"{where}: dataset {k} ({output}): {x.size} sample: the sampling rate needs two")
    by_type, by_label = uff_quantities(ds, _TIME_FUNC)
    if by_type is not None and by_type.startswith("<"):
        raise ValueError(f"{where}: dataset {k} ({output}): record 9's specific data type "
                         f"{type_name(ds.get('ordinate_spec_data_type'))} is not a quantity of time data "
                         f"({', '.join(QUANTITIES)})")
    why = ""
    if by_type is not None and by_label is not None and by_type != by_label:
        q = None
        why = f"record 9's type says {by_type} but its units {units_text(ds)!r} say {by_label}"
    else:
        q = by_label or by_type
        if q is None:
            why = f"record 9's type {ds.get('ordinate_spec_data_type')} and units {units_text(ds)!r} say none"
    info[k] = (np.float32 if ds.get("ord_data_type") == 2 else np.float64, q, why, bool(ds.get("abscissa_spacing")))
    return Record(k, _TIME_FUNC, output, f"case{int(ds.get('load_case_id', 0) or 0)}", x, y, ids,
                  bool(ds.get("binary")))


def _sampling(r: Record, even: bool, where: str, snap_fs: bool, fs_given: float | None) -> tuple[float, float]:
    """(fs, start) of a record from its abscissa (in s), refused where it is
    not even to its rounding or leaves fs uncertain by more than 10⁻⁴."""
    x = r.x
    n = x.size
    span = x[-1] - x[0]
    if not span > 0:
        raise ValueError(f"{where}: dataset {r.k} ({r.output}): the time abscissa does not increase "
                         f"({x[0]} s … {x[-1]} s)")
    dt = span / (n - 1)
    grid = x[0] + dt * np.arange(n)
    off = np.abs(x - grid)
    tol = _ABSCISSA_RTOL * np.abs(x).max() + 4 * np.finfo(float).eps * np.abs(x).max()
    if off.max() > tol:
        j = int(np.argmax(off > tol))
        raise ValueError(f"{where}: dataset {r.k} ({r.output}): uneven time abscissa: sample {j} at {x[j]!r} s is "
                         f"{off[j]:.3g} s off the even grid of step {dt:.6g} s (more than the abscissa's "
                         "rounding); fbsfast does not resample: resample the record to an even rate first")
    fs = 1.0 / dt
    # how well the file knows fs: record 7's increment to 6 digits (even), or the first and last abscissae
    # to their rounding (uneven)
    unc = fs * (_HALF_DIGIT if even else max(_HALF_DIGIT, tol / span))
    if fs_given is not None:
        if abs(fs_given - fs) > 2 * unc:
            raise ValueError(f"{where}: dataset {r.k} ({r.output}): fs={fs_given:g} Hz was given but its abscissa "
                             f"says {fs:.7g} Hz (± {unc:.2g})")
        return fs_given, float(x[0])
    if snap_fs and unc < 0.5 and abs(round(fs) - fs) <= unc:
        fs = float(round(fs))  # the one whole rate within the rounding
    elif unc > _FS_RTOL * fs:
        raise ValueError(f"{where}: dataset {r.k} ({r.output}): the rounding of its abscissa ({x[0]:g} … {x[-1]:g} s "
                         f"to 6 digits) leaves fs between {fs - unc:.6g} and {fs + unc:.6g} Hz: pass fs=")
    return fs, float(x[0])


#: marker at the start of ID line 2 of the time records fbsfast writes
TIME_TAG = "fbsfast-uff-time-1"
#: the units dataset's description of a time-data file fbsfast wrote: "<count> <N>"
_TIME_COUNT = "fbsfast-time"
#: record 9's specific data type of each time quantity (voltage has none UFF readers agree on)
_TIME_ORDINATE = {"displacement": 8, "velocity": 11, "acceleration": 12, "force": FORCE, "pressure": PRESSURE}
#: the ordinate axis (label, SI units label, length/force/temperature exponents): translation / rotation
_TIME_AXIS: dict[str, tuple[Axis, Axis | None]] = {
    "displacement": (("Displacement", "m", (1, 0, 0)), ("Rotation", "rad", (0, 0, 0))),
    "velocity": (("Velocity", "m/s", (1, 0, 0)), ("Angular velocity", "rad/s", (0, 0, 0))),
    "acceleration": (("Acceleration", "m/s^2", (1, 0, 0)), ("Angular acceleration", "rad/s^2", (0, 0, 0))),
    "force": (("Force", "N", (0, 1, 0)), ("Moment", "N m", (1, 1, 0))),
    "pressure": (("Pressure", "Pa", (-2, 1, 0)), None),
}
_TIME_ABSCISSA: Axis = ("Time", "s", (0, 0, 0))


def _time_checksum(node: str, rdir: int, quantity: str, y: np.ndarray) -> str:
    """CRC-32 of what a reader takes from one time record: its name, direction, quantity and samples."""
    return crc((TIME_TAG, node, rdir, quantity), np.empty(0), np.asarray(y, dtype=np.float64))


def write_timedata_uff(path: Any, td: TimeData, *, binary: bool = True, overwrite: bool = False) -> None:
    """Write ``td`` as UFF datasets 58, function type 1 (time response), one per
    channel (``binary=True``: 58b, exact doubles; ASCII: 12 significant digits,
    pyuff's E20.11), atomically.

    Record 6 holds the channel's node and direction (as :func:`~fbsfast.io.write_uff`
    maps them), the reference empty; record 7 the even abscissa (start and
    ``1/fs``, 6 digits: :func:`read_timedata_uff` puts ``fs`` back on the whole
    number of Hz); record 9 the quantity's specific data type and SI units
    label (a units dataset 164 says SI). ID lines 2–5 hold
    ``fbsfast-uff-time-1;<node>;<quantity>;<k>/<N>;<crc>;`` — the exact node
    name, the dataset count and a CRC-32 of the samples, which the reader
    checks. The samples are written as doubles (float32 data is read back
    as float64). Voltage channels are refused (UFF has no voltage type
    readers agree on: write HDF5 or npz).
    """
    _check_timedata(td)
    final = refuse_existing(as_path(path), overwrite)
    where = str(final)
    volts = [c for c, q in zip(td.channels, td.quantities) if q == "voltage"]
    if volts:
        raise ValueError(f"{where}: channel {volts[0]!r} is a voltage, which UFF 58 time records do not "
                         "hold; write HDF5 or npz (or convert it with its sensitivity first)")
    if td.n_samples < 2:
        raise ValueError(f"{where}: {td.n_samples} sample per channel: a UFF time record needs two")
    chans = [dofs.parse(c) for c in td.channels]
    numbers = node_numbers([d.node for d in chans])
    n_sets = td.n_channels
    for d, q in zip(chans, td.quantities):      # names too long for the ID lines: refused before writing
        pack_ids(TIME_TAG, (d.node,), (q, f"{n_sets}/{n_sets}", CRC_PLACEHOLDER), f"node name {d.node!r}", where)
    t = td.start + np.arange(2) / td.fs           # pyuff reads the start and the step from x[0], x[1]

    def datasets() -> Any:
        for k, (lab, d, q) in enumerate(zip(td.channels, chans, td.quantities), start=1):
            y = np.ascontiguousarray(td.select([lab]).data[0], dtype=np.float64)
            # what a reader gets back: the doubles in 58b, pyuff's E20.11 parsed in ASCII
            kept = y if binary else np.array([float(f"{v:20.11e}") for v in y])
            ids = pack_ids(TIME_TAG, (d.node,), (q, f"{k}/{n_sets}",
                                                 _time_checksum(d.node, DIR_CODE[d.direction], q, kept)),
                           f"node name {d.node!r}", where)
            ordinate = _TIME_AXIS[q][1 if d.is_rotation else 0]
            if ordinate is None:
                raise ValueError(f"{where}: channel {lab!r}: a pressure on a rotation")
            ds = {"type": 58, "binary": int(binary), "id1": description(f"{lab} time response"),
                  **dict(zip(ID_LINES, ids)), "func_type": _TIME_FUNC, "func_id": k, "ver_num": 0,
                  "load_case_id": 0, "rsp_ent_name": dof_fields(d, numbers)[0], "rsp_node": numbers[d.node],
                  "rsp_dir": DIR_CODE[d.direction], "ref_ent_name": "NONE", "ref_node": 0, "ref_dir": 0,
                  "ord_data_type": 4, "abscissa_spacing": 1, "z_axis_value": 0.0,
                  **axis("abscissa", TIME, _TIME_ABSCISSA), **axis("ordinate", _TIME_ORDINATE[q], ordinate),
                  **axis("orddenom", 0, ("NONE", "NONE", (0, 0, 0))), **axis("z_axis", 0, ("NONE", "NONE", (0, 0, 0))),
                  "x": t, "data": y}
            yield ds, f"the time record of {lab}"

    write_file(final, overwrite, _TIME_COUNT, n_sets, datasets())


def read_timedata_uff(path: Any, *, quantity: str | Mapping[str, str] | None = None, entity: str = "keep",
                      groups: bool = False, snap_fs: bool = True, fs: float | None = None
                      ) -> TimeData | list[TimeData]:
    """Read the time responses (dataset 58, function type 1) of a UFF file.

    One dataset is one channel, labelled ``NODE:DIR`` from record 6 (a
    reversed direction negated; ``entity`` as in :func:`~fbsfast.io.read_uff`),
    converted to SI from the units the file declares (said in a
    :class:`~fbsfast.io.UnitsWarning`), float32 where every record of the
    group is 4-byte real, else float64. The quantity of a channel is what
    record 9's type and the units labels say; ``quantity`` (one name, or a
    mapping label → name) gives it where they say none, and must agree
    where they do. Records are grouped by (fs, samples, start): one group is
    returned as one :class:`TimeData`; several are refused unless
    ``groups=True`` (a list, in order of first appearance). The abscissa
    rules (even to rounding, ``snap_fs``) are in this module's docs; ``fs``
    gives the sampling rate where the abscissa's rounding leaves it
    uncertain (checked against it).
    """
    path = as_path(path)
    where = str(path)
    check_choice(entity, "entity", ENTITY_MODES, where)
    if quantity is not None and not isinstance(quantity, Mapping) and quantity not in QUANTITIES:
        raise ValueError(f"{where}: quantity must be one of {QUANTITIES} or a mapping label -> quantity, "
                         f"got {quantity!r}")
    fs_given = None if fs is None else _fs_arg(fs, where)
    info: dict[int, tuple[Any, str | None, str, bool]] = {}
    kind = Kind("time response", (_TIME_FUNC,), _TIME_COUNT,
                "time data (dataset 58 with function type 1, time response)", partial(_time_record, info=info))
    return read_records(path, kind, lambda found: _assemble_time(found, info, quantity, groups, snap_fs, fs_given),
                        entity=entity, snap=False)


def _fs_arg(fs: Any, where: str) -> float:
    try:
        v = float(fs)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: fs must be a positive number (Hz), got {fs!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{where}: fs must be finite and > 0, got {fs!r}")
    return v


def _channel_quantity(r: Record, said: str | None, why: str, quantity: Any, where: str) -> str:
    label = dofs.parse(r.output, "channel").label
    given = quantity.get(label, quantity.get(r.output)) if isinstance(quantity, Mapping) else quantity
    if given is not None and given not in QUANTITIES:
        raise ValueError(f"{where}: quantity for {label!r} must be one of {QUANTITIES}, got {given!r}")
    if said is None:
        if given is None:
            raise ValueError(f"{where}: dataset {r.k} ({r.output}) does not say its quantity ({why}): pass "
                             f"quantity= (one of {', '.join(QUANTITIES)}, or a mapping label -> quantity)")
        return given
    if given is not None and given != said:
        raise ValueError(f"{where}: quantity {given!r} was given for {label!r} but dataset {r.k} holds {said}")
    return said


def _assemble_time(found: Found, info: dict[int, tuple[Any, str | None, str, bool]], quantity: Any, groups: bool,
                   snap_fs: bool, fs_given: float | None) -> TimeData | list[TimeData]:
    where = found.where
    by_key: dict[tuple[float, int, float], list[Record]] = {}
    for r in found.records:
        fs, t0 = _sampling(r, info[r.k][3], where, snap_fs, fs_given)
        by_key.setdefault((fs, r.x.size, t0), []).append(r)
    if len(by_key) > 1 and not groups:
        said = "; ".join(f"{len(rs)} channel{'s' * (len(rs) > 1)} at {fs:g} Hz × {n} samples from {t0:g} s "
                         f"(dataset {rs[0].k}…)" for (fs, n, t0), rs in by_key.items())
        raise ValueError(f"{where}: the time records do not share one sampling: {said}; pass groups=True for one "
                         "TimeData per group")
    out = []
    for (fs, n, t0), rs in by_key.items():
        seen: dict[str, int] = {}
        for r in rs:
            lab = dofs.parse(r.output, "channel").label
            if lab in seen:
                raise ValueError(f"{where}: channel {lab!r} is given twice (datasets {seen[lab]} and {r.k})")
            seen[lab] = r.k
        dtype = np.float32 if all(info[r.k][0] is np.float32 for r in rs) else np.float64
        check_fits((len(rs), n), dtype, f"{where}: time data")
        data = np.empty((len(rs), n), dtype=dtype)
        qs = []
        for i, r in enumerate(rs):
            data[i] = r.y.real
            qs.append(_channel_quantity(r, info[r.k][1], info[r.k][2], quantity, where))
            r.y = r.y[:0]  # let the record's copy go
        try:
            out.append(TimeData(data, [r.output for r in rs], fs, quantities=qs, start=t0))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    found.records.clear()
    return out if groups else out[0]


#: the time-data format of each suffix :func:`read_timedata` chooses by
TIME_FORMATS = {".uff": "uff", ".unv": "uff", ".58": "uff", ".h5": "hdf5", ".hdf5": "hdf5", ".npz": "npz",
                ".wav": "wav", ".tdms": "tdms", ".mf4": "mdf", ".mdf": "mdf"}


def read_timedata(path: Any, *, channels: Sequence[str] | None = None, quantity: str | None = None) -> TimeData:
    """Read the time data of a file, choosing the reader by the suffix
    (:data:`TIME_FORMATS`): UFF 58 type 1 (:func:`read_timedata_uff`, one
    group of equal sampling), HDF5 ``/time`` (:func:`read_timedata_hdf5`),
    npz (:func:`read_timedata_npz`), WAV (:func:`read_wav`: volts) and TDMS
    (:func:`read_tdms`). ``channels``: the labels of a WAV or TDMS file's
    channels, in its order (those formats carry none; the others refuse
    it: their labels are in the file). ``quantity``: where a UFF or TDMS
    channel says none (the readers' argument)."""
    p = as_path(path)
    kind = TIME_FORMATS.get(p.suffix.lower())
    if kind is None:
        raise ValueError(f"{p}: unknown time-data file type {p.suffix!r}; the suffix must be one of "
                         f"{', '.join(TIME_FORMATS)}")
    if kind in ("wav", "tdms", "mdf"):
        if channels is None:
            raise ValueError(f"{p}: a {kind.upper()} file names no channels: give their NODE:DIR labels "
                             "(channels=, --channels), in the file's order")
    elif channels is not None:
        raise ValueError(f"{p}: the file names its own channels; channels= is for WAV, TDMS and MDF files")
    if quantity is not None and kind not in ("uff", "tdms", "mdf"):
        raise ValueError(f"{p}: quantity= is for UFF, TDMS and MDF files (a {kind} file says each channel's)")
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    if kind == "uff":
        return read_timedata_uff(p, quantity=quantity)  # type: ignore[return-value]  # groups=False: one
    if kind == "hdf5":
        return read_timedata_hdf5(p)
    if kind == "npz":
        return read_timedata_npz(p)
    if kind == "wav":
        return read_wav(p, list(channels or ()))
    if kind == "mdf":
        return read_mdf(p, list(channels or ()), quantity=quantity)
    return read_tdms(p, list(channels or ()), quantity=quantity)


def is_timedata_hdf5(path: Path) -> bool:
    """The HDF5 file holds a ``/time`` group (and so time data)."""
    try:
        with h5py.File(path, "r") as h:
            return "time" in h
    except (OSError, RuntimeError):   # not HDF5, or damaged: the FRF reader names what is wrong
        return False



# ---------------------------------------------------------------------------
# TDMS (optional: nptdms)
# ---------------------------------------------------------------------------

#: voltage units a TDMS channel may name (the UFF units parser reads none: a UFF file has no voltage type)
_VOLTS = {"V": 1.0, "mV": 1e-3}


def _unit_quantity(unit: str, where: str, name: str) -> tuple[float, str | None]:
    """(factor to SI, quantity) of a channel's units text; (1, None) where it names none."""
    u = unit.strip()
    if u.lower() in UNDECLARED:
        return 1.0, None
    if u in _VOLTS:
        return _VOLTS[u], "voltage"
    try:
        parsed = parse_unit(u)
    except ValueError as exc:
        raise ValueError(f"{where}: channel {name!r}: unit {u!r} is not one fbsfast reads ({exc})") from None
    q = label_response({"ordinate_axis_units_lab": u}, _TIME_FUNC)
    if parsed is None or q is None:
        raise ValueError(f"{where}: channel {name!r}: unit {u!r} is not a unit of {', '.join(QUANTITIES)}")
    return parsed.factor, q


def read_tdms(path: Any, channels: Sequence[str] | Mapping[str, str], *, group: str | None = None,
              quantity: str | Mapping[str, str] | None = None) -> TimeData:
    """Read the channels of one group of an NI TDMS file (through the
    optional ``nptdms``: ``pip install "fbsfast[tdms]"``).

    ``channels``: one ``NODE:DIR`` label per channel of the group, in the
    file's order, or a mapping TDMS channel name → label (only those are
    read). ``group``: the TDMS group (needed where the file holds several).
    Every channel must have the waveform properties ``wf_increment`` (s)
    and the same length; ``wf_start_offset`` is the start (0 s without).
    ``unit_string`` is converted to SI (``g`` → m/s², ``mm/s``, ``lbf``,
    ``kPa``, ``mV`` → V …; said in a :class:`~fbsfast.io.UnitsWarning`) and
    says the quantity; ``quantity`` (one name or label → name) gives it
    where the unit is blank and must agree where it is not.
    """
    try:
        from nptdms import TdmsFile  # noqa: PLC0415  (the optional extra)
    except ImportError:
        raise ImportError("read_tdms needs the optional package nptdms: pip install \"fbsfast[tdms]\" "
                          "(or pip install nptdms)") from None
    path = as_path(path)
    where = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: no such file")
    try:
        tdms = TdmsFile.open(path)
    except Exception as exc:  # nptdms raises ValueError, KeyError, struct.error… on a damaged file
        raise ValueError(f"{where}: not a readable TDMS file ({exc})") from None
    with tdms:
        groups_ = tdms.groups()
        names = [g.name for g in groups_]
        if not groups_:
            raise ValueError(f"{where}: holds no TDMS group: not a TDMS file, or an empty one")
        if group is None:
            if len(groups_) != 1:
                raise ValueError(f"{where}: the file holds groups {names}: pass group=")
            grp = groups_[0]
        elif group in names:
            grp = tdms[group]
        else:
            raise ValueError(f"{where}: no group {group!r} (the file holds {names})")
        chans = grp.channels()
        if isinstance(channels, Mapping):
            known = [c.name for c in chans]
            missing = [c for c in channels if c not in known]
            if missing:
                raise ValueError(f"{where}: group {grp.name!r} has no channel {missing[0]!r} (it holds {known})")
            chans = [grp[c] for c in channels]
            labels = [channels[c.name] for c in chans]
        else:
            labels = [channels] if isinstance(channels, str) else list(channels)
            if len(labels) != len(chans):
                raise ValueError(f"{where}: {len(labels)} channel labels for the {len(chans)} channels of group "
                                 f"{grp.name!r} ({[c.name for c in chans]})")
        if not chans:
            raise ValueError(f"{where}: group {grp.name!r} has no channel")
        dts, starts, lengths = [], [], []
        for c in chans:
            if "wf_increment" not in c.properties:
                raise ValueError(f"{where}: channel {c.name!r} has no wf_increment (not a waveform): its "
                                 "sampling interval is unknown")
            dts.append(float(c.properties["wf_increment"]))
            starts.append(float(c.properties.get("wf_start_offset", 0.0)))
            lengths.append(len(c))
        for c, dt, t0, n in zip(chans, dts, starts, lengths):
            if (dt, t0, n) != (dts[0], starts[0], lengths[0]):
                raise ValueError(f"{where}: channel {c.name!r} ({n} samples every {dt:g} s from {t0:g} s) does not "
                                 f"share the sampling of {chans[0].name!r} ({lengths[0]} every {dts[0]:g} s from "
                                 f"{starts[0]:g} s)")
        if not dts[0] > 0:
            raise ValueError(f"{where}: wf_increment {dts[0]!r} of channel {chans[0].name!r} must be > 0")
        single = all(np.dtype(c.dtype) == np.float32 for c in chans)
        dtype = np.float32 if single else np.float64
        check_fits((len(chans), lengths[0]), dtype, f"{where}: time data")
        data = np.empty((len(chans), lengths[0]), dtype=dtype)
        qs, converted = [], []
        for i, (c, lab) in enumerate(zip(chans, labels)):
            unit = str(c.properties.get("unit_string", ""))
            factor, said = _unit_quantity(unit, where, c.name)
            given = quantity.get(lab) if isinstance(quantity, Mapping) else quantity
            if said is None and given is None:
                raise ValueError(f"{where}: channel {c.name!r} ({lab}) has no unit_string: pass quantity= (one of "
                                 f"{', '.join(QUANTITIES)}, or a mapping label -> quantity)")
            if said is not None and given is not None and said != given:
                raise ValueError(f"{where}: quantity {given!r} was given for {lab!r} but its unit {unit!r} is "
                                 f"{said}")
            qs.append(said or given)
            data[i] = c[:]
            if factor != 1.0:
                data[i] *= factor
                converted.append(f"{c.name} [{unit}] ×{factor:.10g}")
    if converted:
        warnings.warn(f"{where}: values converted to SI from the units the file declares: {'; '.join(converted)}",
                      UnitsWarning, stacklevel=2)
    try:
        return TimeData(data, labels, 1.0 / dts[0], quantities=qs, start=starts[0])
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


# ---------------------------------------------------------------------------
# MDF (ASAM MDF 3/4; optional: asammdf)

def _mdf_header_problem(path: Path) -> str | None:
    """What is wrong with the identification and header blocks of an MDF file
    (ASAM MDF 4.1 §5.4-5.5, MDF 3.3: the 64-byte ID block ``"MDF     "`` or
    ``"UnFinMF "``, then the HD block at byte 64), or None."""
    with open(path, "rb") as fh:
        head = fh.read(68)
    if len(head) < 68:
        return f"{len(head)} bytes: shorter than the identification and header blocks"
    if head[:8] not in (b"MDF     ", b"UnFinMF "):
        return f"the file identifier is {head[:8]!r}, not 'MDF     '"
    version = head[8:16].decode("latin-1").strip()
    expected = b"##HD" if version.startswith("4") else b"HD"
    if not head[64:].startswith(expected):
        return f"version {version!r}: no header block at byte 64 ({head[64:68]!r}, expected {expected!r})"
    return None

# ---------------------------------------------------------------------------

#: how far a timestamp may be off the even grid through the first and last, in sampling intervals
_MDF_GRID_RTOL = 1e-6


def read_mdf(path: Any, channels: Sequence[str] | Mapping[str, str], *,
             quantity: str | Mapping[str, str] | None = None) -> TimeData:
    """Read channels of an ASAM MDF file (``.mf4``, ``.mdf``; through the
    optional ``asammdf``: ``pip install "fbsfast[mdf]"``).

    ``channels``: one ``NODE:DIR`` label per channel of the file that is not
    a master (time) channel, in the file's order (group by group), or a
    mapping MDF channel name → label (only those are read; a name held by
    several groups is refused). The samples are asammdf's physical values
    (its conversions applied). Every channel read must share one sampling:
    the same number of samples and timestamps even to ``10⁻⁶`` of an
    interval on the grid through the first and last (fbsfast does not
    resample), ``fs = (n − 1)/(t_last − t_first)`` put on the whole number
    of Hz within that tolerance, the first timestamp the start. The unit
    says the quantity and is converted to SI (``g`` → m/s², ``mm/s``,
    ``kPa``, ``mV`` → V …, said in a :class:`~fbsfast.io.UnitsWarning`) as
    for TDMS; ``quantity`` (one name or label → name) gives it where the
    unit is blank and must agree where it is not.
    """
    try:
        from asammdf import MDF  # noqa: PLC0415  (the optional extra)
    except ImportError:
        raise ImportError("read_mdf needs the optional package asammdf: pip install \"fbsfast[mdf]\" "
                          "(or pip install asammdf)") from None
    path = as_path(path)
    where = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: no such file")
    problem = _mdf_header_problem(path)
    if problem:
        # checked before asammdf: its MDF4 fails half-built on these and then warns from __del__
        raise ValueError(f"{where}: not a readable MDF file ({problem})")
    try:
        mdf = MDF(path)
    except Exception as exc:  # asammdf raises MdfException, struct.error, ValueError… on a damaged file
        raise ValueError(f"{where}: not a readable MDF file ({exc})") from None
    try:
        plain = [(ch.name, g, i) for g, grp in enumerate(mdf.groups) for i, ch in enumerate(grp.channels)
                 if mdf.masters_db.get(g) != i]
        if isinstance(channels, Mapping):
            where_of: dict[str, list[tuple[int, int]]] = {}
            for name, g, i in plain:
                where_of.setdefault(name, []).append((g, i))
            picked = []
            for name in channels:
                if name not in where_of:
                    raise ValueError(f"{where}: no channel {name!r} (the file holds "
                                     f"{[n for n, _, _ in plain]})")
                if len(where_of[name]) > 1:
                    raise ValueError(f"{where}: channel name {name!r} is held by groups "
                                     f"{[g for g, _ in where_of[name]]}: name the channels in file order instead")
                picked.append((name,) + where_of[name][0])
            labels = [channels[n] for n, _, _ in picked]
        else:
            labels = [channels] if isinstance(channels, str) else list(channels)
            if len(labels) != len(plain):
                raise ValueError(f"{where}: {len(labels)} channel labels for the file's {len(plain)} channels "
                                 f"({[n for n, _, _ in plain]})")
            picked = plain
        if not picked:
            raise ValueError(f"{where}: no channel to read")
        sigs = []
        for name, g, i in picked:
            try:
                sig = mdf.get(group=g, index=i)
            except Exception as exc:
                raise ValueError(f"{where}: channel {name!r} cannot be read ({exc})") from None
            samples = np.asarray(sig.samples)
            if samples.ndim != 1 or samples.dtype.kind not in "fiub":
                raise ValueError(f"{where}: channel {name!r} holds {samples.dtype} samples of shape "
                                 f"{samples.shape}, not one real number per time")
            sigs.append((name, samples, np.asarray(sig.timestamps, dtype=np.float64), str(sig.unit or "")))
    finally:
        mdf.close()
    name0, _, t0, _ = sigs[0]
    for name, _y, t, _ in sigs:
        if t.size != t0.size or (t.size and (t[0] != t0[0] or t[-1] != t0[-1])):
            raise ValueError(f"{where}: channel {name!r} ({t.size} samples from {t[0] if t.size else 0:g} s) does "
                             f"not share the sampling of {name0!r} ({t0.size} from {t0[0] if t0.size else 0:g} s): "
                             "fbsfast does not resample")
    n = t0.size
    if n < 2 or not t0[-1] > t0[0]:
        raise ValueError(f"{where}: channel {name0!r} has {n} samples over {t0[-1] - t0[0] if n else 0:g} s: "
                         "the sampling rate needs two distinct times")
    dt = (t0[-1] - t0[0]) / (n - 1)
    for name, _, t, _ in sigs:
        off = np.abs(t - (t0[0] + dt * np.arange(n))) > _MDF_GRID_RTOL * dt
        if off.any():
            k = int(np.argmax(off))
            raise ValueError(f"{where}: channel {name!r}: timestamp {k} ({t[k]!r} s) is off the even grid of "
                             f"{1 / dt:.9g} Hz from {t0[0]:g} s: fbsfast does not resample")
    fs = 1.0 / dt
    if round(fs) > 0 and abs(fs - round(fs)) <= _MDF_GRID_RTOL * fs:
        fs = float(round(fs))
    single = all(y.dtype == np.float32 for _, y, _, _ in sigs)
    dtype = np.float32 if single else np.float64
    check_fits((len(sigs), n), dtype, f"{where}: time data")
    data = np.empty((len(sigs), n), dtype=dtype)
    qs, converted = [], []
    for k, ((name, y, _, unit), lab) in enumerate(zip(sigs, labels)):
        factor, said = _unit_quantity(unit, where, name)
        given = quantity.get(lab) if isinstance(quantity, Mapping) else quantity
        if said is None and given is None:
            raise ValueError(f"{where}: channel {name!r} ({lab}) has no unit: pass quantity= (one of "
                             f"{', '.join(QUANTITIES)}, or a mapping label -> quantity)")
        if said is not None and given is not None and said != given:
            raise ValueError(f"{where}: quantity {given!r} was given for {lab!r} but its unit {unit!r} is {said}")
        qs.append(said or given)
        data[k] = y
        if factor != 1.0:
            data[k] *= factor
            converted.append(f"{name} [{unit}] ×{factor:.10g}")
    if converted:
        warnings.warn(f"{where}: values converted to SI from the units the file declares: {'; '.join(converted)}",
                      UnitsWarning, stacklevel=2)
    try:
        return TimeData(data, labels, fs, quantities=qs, start=float(t0[0]))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
