"""Time data: labelled, sampled time histories, channels first.

:class:`TimeData` is what a measurement system records before any spectrum
is estimated: ``n_channels`` signals of ``n_samples`` samples each, taken at
one sampling rate ``fs`` (Hz) from the time ``start`` (s). The channels carry
the ``NODE:DIR`` labels of :class:`~fbsfast.FRF` and :class:`~fbsfast.Operating`
(:mod:`.dofs`: canonical labels, a reversed sensor's samples negated once,
duplicates refused), a quantity each (force, displacement, velocity,
acceleration, pressure, voltage) and its SI unit: the samples are SI values
(the readers of :mod:`fbsfast.io` convert on reading and say so).

The samples are float32 or float64 (other real input becomes float64, as
the readers' 4- and 8-byte records keep their width) and read-only. A
``TimeData`` is either in memory or *file-backed* (:func:`fbsfast.io.open_timedata_hdf5`):
then only the labels and the sizes are in memory, and :meth:`TimeData.blocks`
reads the file block by block — a record larger than memory streams through
a spectral estimator in bounded memory. Selecting channels or a time span
(:meth:`TimeData.select`, :meth:`TimeData.between`, :meth:`TimeData.samples`)
reads nothing either; :attr:`TimeData.data` reads the span into memory,
refused first when it would not fit (:func:`._arrays.check_fits`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

import numpy as np

from . import dofs
from ._arrays import check_fits, numeric

__all__ = ["TimeData", "SampleStore", "QUANTITIES", "SI_UNITS", "si_unit"]

#: what a time channel measures
QUANTITIES = ("displacement", "velocity", "acceleration", "force", "pressure", "voltage")
#: the SI unit of each quantity (translations, forces, scalars)
SI_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2", "force": "N", "pressure": "Pa",
            "voltage": "V"}
#: the SI unit of each quantity on a rotational DoF (+RX … +RZ)
ROTATION_UNITS = {"displacement": "rad", "velocity": "rad/s", "acceleration": "rad/s^2", "force": "N m"}
DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def si_unit(quantity: str, label: str) -> str:
    """The SI unit of ``quantity`` measured at the DoF ``label``."""
    if dofs.parse(label, "channel").is_rotation:
        if quantity not in ROTATION_UNITS:
            raise ValueError(f"channel {label!r} is a rotation: its quantity cannot be {quantity!r}")
        return ROTATION_UNITS[quantity]
    return SI_UNITS[quantity]


class SampleStore(Protocol):
    """Where the samples of a file-backed :class:`TimeData` live (the HDF5
    reader of :mod:`fbsfast.io` makes one): ``shape`` ``(n_channels,
    n_samples)``, ``dtype``, and ``read(start, stop)`` — the stored
    channels' samples ``start:stop`` as a new array; a store may also have
    ``read_into(start, stop, out)`` (the same into ``out``, whose rows may be
    strided), which :meth:`TimeData.blocks` then uses."""

    shape: tuple[int, int]
    dtype: np.dtype
    where: str

    def read(self, start: int, stop: int) -> np.ndarray: ...

    def close(self) -> None: ...


def _per_channel(value: Any, n: int, name: str) -> list[str]:
    """One text per channel: a single text for all, or one per channel."""
    if isinstance(value, str):
        return [value] * n
    try:
        out = list(value)
    except TypeError:
        raise ValueError(f"{name} must be a string or one string per channel, got {value!r}") from None
    if len(out) != n:
        raise ValueError(f"{len(out)} {name} for {n} channels")
    for v in out:
        if not isinstance(v, str):
            raise ValueError(f"{name} must be strings, got {v!r}")
    return out


def _real(value: Any, name: str, unit: str, positive: bool = False) -> float:
    """A finite real number (and > 0 where ``positive``), else a ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        kind = "a positive number" if positive else "a real number"
        raise ValueError(f"{name} must be {kind} ({unit}), got {value!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{name} must be finite{' and > 0' if positive else ''}, got {value!r}")
    return v


def _positive(value: Any, name: str) -> float:
    return _real(value, name, "Hz", positive=True)


def _finite_time(value: Any, name: str) -> float:
    return _real(value, name, "s")


def _equal_lengths(data: Any, names: Sequence[str]) -> None:
    """Channels given one by one (a list of 1-D arrays) must have one length: name the first that differs."""
    if not isinstance(data, (list, tuple)) or not data:
        return
    lengths = [np.shape(c)[0] if np.ndim(c) == 1 else None for c in data]
    if None in lengths:
        return
    name = [f" ({x!r})" for x in names] + [""] * len(lengths)
    for i, n in enumerate(lengths):
        if n != lengths[0]:
            raise ValueError(f"channel {i}{name[i]} has {n} samples but channel 0{name[0]} has {lengths[0]}: the "
                             "channels of one TimeData share one sampling (the same fs and samples); resample "
                             "or cut them first")


def check_finite(block: np.ndarray, channels: Sequence[str], offset: int, where: str = "data") -> None:
    """Refuse NaN/Inf, naming the first channel that holds one and the sample
    index (counted from the record's first sample: ``offset`` is the block's)."""
    for i in range(block.shape[0]):  # one channel at a time: no mask of the whole block
        row = block[i]
        if not np.isfinite(row).all():
            j = int(np.flatnonzero(~np.isfinite(row))[0])
            raise ValueError(f"{where} is not finite ({row[j]}) at channel {channels[i]!r}, sample {offset + j}")


class TimeData:
    """Sampled time histories, channels first, labelled.

    Parameters
    ----------
    data : (n_channels, n_samples) array_like
        Real samples in SI units; float32 and float64 are kept (not copied
        unless a reversed channel is negated), other real types become
        float64; a 1-D array is one channel. Read-only once wrapped.
    channels : sequence of str
        ``NODE:DIR`` labels, unique (a reversed ``NODE:-DIR`` is stored as
        ``NODE:+DIR`` with its samples negated).
    fs : float
        Sampling rate in Hz, > 0.
    quantities : str or sequence of str
        One of :data:`QUANTITIES` for all channels, or one per channel.
    units : str or sequence of str, optional
        The SI unit of each channel (``m/s^2``, ``N``, ``Pa``, ``V``; ``rad…``
        on a rotational DoF); by default the quantity's. A unit that is not
        the quantity's SI unit is refused: convert the samples first (the
        readers do).
    start : float
        Time of the first sample, s.
    """

    def __init__(self, data: Any, channels: Sequence[str], fs: Any, *, quantities: Any = "acceleration",
                 units: Any = None, start: Any = 0.0) -> None:
        if isinstance(channels, str):
            channels = [channels]
        names, sign = dofs.canonical(channels, "channel")
        fs_ = _positive(fs, "fs")
        t0 = _finite_time(start, "start")
        _equal_lengths(data, names)
        d = numeric(data, "data")
        if np.iscomplexobj(d):
            raise ValueError(f"data must be real samples, got dtype {d.dtype}")
        if d.ndim == 1:
            d = d[None, :]
        if d.ndim != 2:
            raise ValueError(f"data must be (n_channels, n_samples), got shape {d.shape}")
        if d.shape[0] != len(names):
            raise ValueError(f"{len(names)} channel labels for {d.shape[0]} channels in data (shape {d.shape}: "
                             "channels first, (n_channels, n_samples))")
        if d.shape[1] == 0:
            raise ValueError("data has no samples")
        q, u = _meta(names, quantities, units)
        dtype = d.dtype if d.dtype in DTYPES else np.dtype(np.float64)
        check_fits(d.shape, dtype, "data")  # before a conversion (or a broadcast view's finite check) starts
        d = d.astype(dtype, copy=False)
        if np.any(sign < 0):  # a reversed sensor: negate its samples into the canonical direction
            d = d * sign[:, None].astype(dtype)
        check_finite(d, names, 0)
        view = d.view()
        view.flags.writeable = False
        self._init(_ArrayStore(view), None, 0, d.shape[1], tuple(names), fs_, t0, q, u)

    def _init(self, store: Any, rows: np.ndarray | None, i0: int, n: int, channels: tuple[str, ...], fs: float,
              start: float, quantities: tuple[str, ...], units: tuple[str, ...]) -> None:
        self._store = store
        self._rows = rows  # the store's channels this object shows (None: all, in order)
        self._i0 = i0  # its first sample in the store
        self._n = n
        self.channels = channels
        self.fs = fs
        self.start = start
        self.quantities = quantities
        self.units = units

    @classmethod
    def from_store(cls, store: SampleStore, channels: Sequence[str], fs: float, *, quantities: Any,
                   units: Any = None, start: float = 0.0) -> TimeData:
        """A file-backed TimeData over ``store`` (canonical channels; the
        samples are checked for NaN/Inf block by block as they are read).
        Errors do not name the file: the reader that calls this does."""
        names, sign = dofs.canonical(channels, "channel")
        if np.any(sign < 0):
            raise ValueError(f"stored channels must be canonical (+DIR), got "
                             f"{[c for c, s in zip(channels, sign) if s < 0]}")
        n_ch, n = store.shape
        if n_ch != len(names):
            raise ValueError(f"{len(names)} channel labels for {n_ch} channels of samples")
        if n == 0:
            raise ValueError("no samples")
        if store.dtype not in DTYPES:
            raise ValueError(f"samples of dtype {store.dtype}, expected float32 or float64")
        q, u = _meta(names, quantities, units)
        obj = cls.__new__(cls)
        obj._init(store, None, 0, n, tuple(names), _positive(fs, "fs"), _finite_time(start, "start"), q, u)
        return obj

    # ------------------------------------------------------------------ sizes and axes

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def n_samples(self) -> int:
        return self._n

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n_channels, self._n)

    @property
    def dtype(self) -> np.dtype:
        return self._store.dtype

    @property
    def dt(self) -> float:
        """Sampling interval, s."""
        return 1.0 / self.fs

    @property
    def duration(self) -> float:
        """``n_samples / fs``, s: the span the samples cover (each one interval)."""
        return self._n / self.fs

    @property
    def time(self) -> np.ndarray:
        """The time of each sample, ``start + k / fs``, s (float64)."""
        return self.start + np.arange(self._n, dtype=np.float64) / self.fs

    @property
    def is_file_backed(self) -> bool:
        return not isinstance(self._store, _ArrayStore)

    @property
    def stored_channels(self) -> int:
        """The channels a read takes from the store: every one of the file's
        rows when this is a selection of a file-backed record (the selection
        is cut from them after), else :attr:`n_channels`. What a reader's
        chunk size counts."""
        if self._rows is not None and self.is_file_backed:
            return int(self._store.shape[0])
        return self.n_channels

    @property
    def data(self) -> np.ndarray:
        """The samples ``(n_channels, n_samples)``, read-only: a view in
        memory; read from the file when file-backed (refused first when it
        would not fit in memory: use :meth:`blocks`)."""
        return self.read(0, self._n)

    def read(self, start: int, stop: int) -> np.ndarray:
        """Samples ``start:stop`` (indices into this object) of every channel, read-only."""
        if not (0 <= start <= stop <= self._n):
            raise ValueError(f"sample range {start}:{stop} is outside 0:{self._n}")
        a, b = self._i0 + start, self._i0 + stop
        if isinstance(self._store, _ArrayStore):
            block = self._store.array[:, a:b] if self._rows is None else self._store.array[self._rows, a:b]
        else:
            check_fits((self.stored_channels, b - a), self.dtype,
                       f"samples {start}:{stop}")
            block = self._store.read(a, b)
            if self._rows is not None:
                block = block[self._rows]
            check_finite(block, self.channels, start, f"{self._store.where}: data")
        block.flags.writeable = False
        return block

    # ------------------------------------------------------------------ selection

    def _derive(self, rows: np.ndarray | None, i0: int, n: int, channels: tuple[str, ...],
                quantities: tuple[str, ...], units: tuple[str, ...], start: float) -> TimeData:
        obj = TimeData.__new__(TimeData)
        obj._init(self._store, rows, i0, n, channels, self.fs, start, quantities, units)
        return obj

    def select(self, channels: Sequence[str] | str) -> TimeData:
        """The channels ``channels`` (labels, in the order given; a reversed
        label is refused rather than silently negated): nothing is copied or read."""
        wanted = [channels] if isinstance(channels, str) else list(channels)
        if not wanted:
            raise ValueError("select needs at least one channel")
        idx = dofs.index_of(self.channels, wanted, "channel")
        for w in wanted:
            if dofs.parse(w, "channel").sign < 0:
                raise ValueError(f"channel {w!r} is reversed: select the stored direction "
                                 f"{dofs.parse(w, 'channel').label!r} and negate it yourself")
        if len(set(idx.tolist())) != idx.size:
            raise ValueError(f"channels {wanted} name one channel twice")
        base = np.arange(self.n_channels) if self._rows is None else self._rows
        rows = base[idx]
        return self._derive(rows, self._i0, self._n, tuple(self.channels[i] for i in idx),
                            tuple(self.quantities[i] for i in idx), tuple(self.units[i] for i in idx), self.start)

    def samples(self, start: int, stop: int) -> TimeData:
        """Samples ``start:stop`` (indices, stop excluded): nothing is copied or read."""
        for v, nm in ((start, "start"), (stop, "stop")):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"{nm} must be a sample index (int), got {v!r}")
        if not (0 <= start < stop <= self._n):
            raise ValueError(f"sample range {start}:{stop} must be non-empty and within 0:{self._n}")
        return self._derive(self._rows, self._i0 + int(start), int(stop - start), self.channels, self.quantities,
                            self.units, self.start + int(start) / self.fs)

    def between(self, t_start: float, t_stop: float) -> TimeData:
        """The samples with ``t_start <= time < t_stop`` (s)."""
        a, b = _finite_time(t_start, "t_start"), _finite_time(t_stop, "t_stop")
        # the sample times are start + k/fs: the first k at or after a, the first at or after b (1e-9 of a
        # sample absorbs the rounding of a time computed from an index)
        i0 = max(0, math.ceil((a - self.start) * self.fs - 1e-9))
        i1 = min(self._n, math.ceil((b - self.start) * self.fs - 1e-9))
        if i1 <= i0:
            raise ValueError(f"no sample between {a} s and {b} s (the record spans {self.start} s to "
                             f"{self.start + (self._n - 1) / self.fs} s)")
        return self.samples(i0, i1)

    def load(self) -> TimeData:
        """This span in memory (a file-backed object read once; in memory: itself)."""
        if not self.is_file_backed:
            return self
        return TimeData(self.data, self.channels, self.fs, quantities=self.quantities, units=self.units,
                        start=self.start)

    # ------------------------------------------------------------------ streaming

    def n_blocks(self, n_samples: int, overlap: int = 0) -> int:
        """The number of whole blocks :meth:`blocks` yields."""
        n, ov = _block_args(n_samples, overlap, self._n)
        return (self._n - n) // (n - ov) + 1

    def blocks(self, n_samples: int, overlap: int = 0, *, partial: bool = False,
               reuse: bool = False) -> Iterator[np.ndarray]:
        """Blocks of ``n_samples`` samples, ``(n_channels, n_samples)``, read-only,
        the next starting ``n_samples - overlap`` later (Welch's segments);
        ``partial=True`` also yields the shorter rest. A file-backed object
        reads each sample once (the overlap is kept from the block before),
        so memory stays at two blocks whatever the file's size; NaN/Inf is
        refused in the block that holds it, naming channel and sample.
        ``reuse=True`` (file-backed): the blocks take turns in two buffers, so
        a block is overwritten when the one two after it is made (no fresh
        pages a block: for a consumer that is done with each block by then)."""
        n, ov = _block_args(n_samples, overlap, self._n)
        step = n - ov
        if not self.is_file_backed:
            a = 0
            while a + n <= self._n:
                yield self.read(a, a + n)
                a += step
            if partial and a < self._n:
                yield self.read(a, self._n)
            return
        prev: np.ndarray | None = None
        a = 0
        # a store that reads into place: the overlap copied from the block before, the new samples read after it
        into = self._rows is None and hasattr(self._store, "read_into")
        spare = None
        if into:
            check_fits((self.stored_channels, n), self.dtype, f"blocks of {n} samples")
            if reuse:
                spare = [np.empty((self.n_channels, n), dtype=self.dtype) for _ in range(2)]
        while a + n <= self._n:
            keep = 0 if prev is None else ov
            if not into:
                block = self.read(a, a + n) if keep == 0 else np.concatenate(
                    [prev[:, step:], self.read(a + ov, a + n)], axis=1)
            else:
                if spare is None:
                    buf = np.empty((self.n_channels, n), dtype=self.dtype)
                else:
                    buf = spare[0]
                    spare.reverse()
                if keep:
                    buf[:, :keep] = prev[:, step:]
                fresh = buf[:, keep:]
                self._store.read_into(self._i0 + a + keep, self._i0 + a + n, fresh)
                check_finite(fresh, self.channels, a + keep, f"{self._store.where}: data")
                block = buf.view()
            block.flags.writeable = False
            yield block
            prev = block
            a += step
        if partial and a < self._n:
            yield self.read(a, self._n)

    # ------------------------------------------------------------------ files

    def close(self) -> None:
        """Close the file behind a file-backed object (and every selection of it)."""
        if self.is_file_backed:
            self._store.close()

    def __enter__(self) -> TimeData:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        where = f", file {self._store.where!r}" if self.is_file_backed else ""
        return (f"TimeData({self.n_channels} channels × {self._n} samples, fs {self.fs:g} Hz, "
                f"{self.duration:g} s from {self.start:g} s, {self.dtype}{where})")


class _ArrayStore:
    """The samples of an in-memory TimeData."""

    where = "data"

    def __init__(self, array: np.ndarray) -> None:
        self.array = array
        self.shape = array.shape
        self.dtype = array.dtype

    def read(self, start: int, stop: int) -> np.ndarray:
        return self.array[:, start:stop]

    def close(self) -> None:
        pass


def _meta(names: Sequence[str], quantities: Any, units: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Checked quantities and SI units per channel."""
    q = _per_channel(quantities, len(names), "quantities")
    for lab, x in zip(names, q):
        if x not in QUANTITIES:
            raise ValueError(f"channel {lab!r}: unknown quantity {x!r}; one of {', '.join(QUANTITIES)}")
    expected = [si_unit(x, lab) for lab, x in zip(names, q)]
    if units is None:
        return tuple(q), tuple(expected)
    u = _per_channel(units, len(names), "units")
    for lab, x, want, got in zip(names, q, expected, u):
        if got != want:
            raise ValueError(f"channel {lab!r} ({x}): unit {got!r} is not the SI unit {want!r}; the samples must "
                             f"be SI values (convert them, or read the file with fbsfast.io, which converts)")
    return tuple(q), tuple(u)


def _block_args(n_samples: Any, overlap: Any, total: int) -> tuple[int, int]:
    for v, nm in ((n_samples, "n_samples"), (overlap, "overlap")):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{nm} must be an int, got {v!r}")
    n, ov = int(n_samples), int(overlap)
    if n < 1:
        raise ValueError(f"n_samples must be >= 1, got {n}")
    if not 0 <= ov < n:
        raise ValueError(f"overlap must be in 0 … n_samples - 1 ({n - 1}), got {ov}")
    if n > total:
        raise ValueError(f"n_samples {n} is longer than the record ({total} samples)")
    return n, ov
