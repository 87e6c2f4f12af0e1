"""Welch-averaged auto and cross spectra of time histories (in Rust).

One pass over the segments gives every product a MIMO FRF estimate needs
(references ``x``, responses ``y``; each segment of each channel transformed
once):

- ``G_xx[l, j, k] = scipy.signal.csd(x_k, x_j)[l]`` — ``E[x xᴴ]``, Hermitian;
- ``G_yx[l, i, j] = scipy.signal.csd(x_j, y_i)[l]`` — ``E[y xᴴ]``;
- ``G_yy[l, i] = scipy.signal.csd(y_i, y_i)[l]`` (real) and, with
  ``full_csd=True``, ``G_yy_full[l, i, k] = csd(y_k, y_i)[l]`` — ``E[y yᴴ]``,
  the operating CSD ``S = U Uᴴ`` of :class:`~fbsfast.Operating`.

scipy's convention: ``csd(u, v) = mean(conj(U) · V)`` (the first argument
conjugated), one-sided (DC and, for even ``nperseg``, Nyquist not doubled),
``average="mean"``; samples past the last whole segment are not used. With
``y = H x`` it gives ``G_yx = H G_xx``, hence H1 = ``G_yx G_xx⁻¹``
(:func:`fbsfast.measure.h1`). The estimates are computed in float64 also
from float32 data (scipy would compute in float32 there).

A file-backed :class:`~fbsfast.TimeData` (the HDF5 and npz readers) is
streamed: read in chunks of whole segments of about ``chunk_bytes``, each
chunk starting at a segment start and overlapping the next by ``noverlap``
samples (kept from the chunk before, not read again), so the segments are
exactly those of the record in memory; the core adds each chunk's unscaled
sums and scales them once at the end (``_core.WelchAccumulator``). A reader
thread reads the next chunk while the core adds this one (both release the
GIL: the disk and the cores work at once); the chunks take turns in two
buffers. Memory: the outputs and about two chunks.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from .. import _core
from ..data import dofs
from ..data._arrays import scalar
from ..data._scaled import POWER_UNDERFLOW
from ..data.timedata import TimeData
from .averages import effective_averages, window_values
from .options import WelchOptions

__all__ = ["Spectra", "spectra", "CHUNK_BYTES"]

#: the default bytes of samples a file-backed record is read in at a time
CHUNK_BYTES = 32 << 20


@dataclass(frozen=True)
class Spectra:
    """The averaged spectra of one record (see the module docstring).

    Attributes
    ----------
    frequencies : (n_lines,) float — Hz, ``rfftfreq(nperseg, 1/fs)``.
    G_xx : (n_lines, n_ref, n_ref) complex
    G_yx : (n_lines, n_resp, n_ref) complex
    G_yy : (n_lines, n_resp) float
    G_yy_full : (n_lines, n_resp, n_resp) complex, or None
    n_averages : int — segments averaged.
    effective_averages : float — the independent averages they are worth
        with overlap (:func:`fbsfast.measure.effective_averages`; ``n_averages``
        without overlap).
    references, responses : tuple of int — the channels, in the order of the axes.
    options : WelchOptions
    reference_labels, response_labels : tuple of str, or None — their
        ``NODE:DIR`` labels when the record was a :class:`~fbsfast.TimeData`.
    reference_units, response_units : tuple of str, or None — their SI units, likewise.
    """

    frequencies: np.ndarray
    G_xx: np.ndarray
    G_yx: np.ndarray
    G_yy: np.ndarray
    G_yy_full: np.ndarray | None
    n_averages: int
    references: tuple[int, ...]
    responses: tuple[int, ...]
    options: WelchOptions
    reference_labels: tuple[str, ...] | None = None
    response_labels: tuple[str, ...] | None = None
    reference_units: tuple[str, ...] | None = None
    response_units: tuple[str, ...] | None = None

    @property
    def effective_averages(self) -> float:
        """``n_averages`` corrected for the overlap of the segments (Welch 1967):
        what the random error of every estimate from these spectra reads."""
        return effective_averages(self.options, self.n_averages, self.fs)

    @property
    def fs(self) -> float | None:
        """The sampling rate (Hz) the spectra were estimated at (from the line
        spacing; None for a one-sample segment, which has no spacing)."""
        f = self.frequencies
        return float(f[1] * self.options.nperseg) if f.size > 1 else None

    @property
    def degrees_of_freedom(self) -> float:
        """``n = n_eff − n_ref + 1``: the independent averages left to the random
        error of an H1 estimate on ``n_ref`` references (Bendat & Piersol, 4th ed.,
        §9.3), what both :func:`fbsfast.measure.line_weights` and
        :meth:`fbsfast.uncertainty.FRFUncertainty.from_spectra` read.

        Raises
        ------
        ValueError
            No degrees of freedom left (``n ≤ 0``).
        """
        n_ref = len(self.references)
        n = self.effective_averages - n_ref + 1
        if not n > 0:
            raise ValueError(f"spectra: {self.n_averages} overlapped averages are worth "
                             f"{self.effective_averages:.3g} independent ones, no more than n_ref − 1 = "
                             f"{n_ref - 1} (no degrees of freedom n_eff − n_ref + 1 left): the random error "
                             "of H1 is undetermined; use a longer record, less overlap or shorter segments")
        return n


def _channels(value: Any, name: str, n_channels: int, labels: tuple[str, ...] | None = None) -> np.ndarray:
    if labels is not None and (isinstance(value, str) or (
            isinstance(value, Sequence) and any(isinstance(v, str) for v in value))):
        wanted = [value] if isinstance(value, str) else list(value)
        if not all(isinstance(v, str) for v in wanted):
            raise ValueError(f"{name} mixes labels and indices: {wanted!r}")
        for w in wanted:
            if dofs.parse(w, "channel").sign < 0:
                raise ValueError(f"{name}: channel {w!r} is reversed; name the stored direction "
                                 f"{dofs.parse(w, 'channel').label!r} (spectra are not negated silently)")
        value = dofs.index_of(labels, wanted, name.rstrip("s"))
    arr = np.asarray(value)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must be a sequence of channel indices, got {value!r}")
    arr = arr.astype(np.int64)
    bad = (arr < -n_channels) | (arr >= n_channels)
    if bad.any():
        raise ValueError(f"{name} names channel {int(arr[bad][0])} but x has {n_channels} channels")
    arr = arr % n_channels
    if len(set(arr.tolist())) != arr.size:
        raise ValueError(f"{name} names a channel twice: {arr.tolist()}")
    return arr


_DEFAULTS = WelchOptions()


def _is_default(name: str, value: Any) -> bool:
    default = _DEFAULTS.window if name == "window" else getattr(_DEFAULTS, name)
    return isinstance(value, str | bool | int | type(None)) and value == default and type(value) is type(default)


def spectra(
    x: Any,
    fs: float | None = None,
    references: Sequence[int] | Sequence[str] | int | str = (0,),
    responses: Sequence[int] | Sequence[str] | None = None,
    *,
    window: Any = "hann",
    nperseg: int = 256,
    noverlap: int | None = None,
    detrend: str | None = "constant",
    scaling: str = "density",
    full_csd: bool = False,
    threads: int | None = None,
    options: WelchOptions | None = None,
    chunk_bytes: int = CHUNK_BYTES,
) -> Spectra:
    """Welch estimates of ``G_xx``, ``G_yx``, ``G_yy`` of a MIMO record.

    Parameters
    ----------
    x : TimeData or (n_channels, n_samples) array_like
        Time data, channels first; float32 and float64 are read in place
        (any strides), other real types are converted to float64. A
        :class:`~fbsfast.TimeData` brings its sampling rate and labels.
    fs : float
        Sampling rate, Hz (taken from a TimeData; given as well, it must agree).
    references : sequence of int, or of ``NODE:DIR`` labels of a TimeData
        The reference (input, force) channels ``x``.
    responses : sequence of int or labels, optional
        The response channels ``y``; default every channel that is not a
        reference. A channel may be both.
    window, nperseg, noverlap, detrend, scaling, full_csd, threads
        As ``scipy.signal.csd`` (see :class:`WelchOptions`).
    options : WelchOptions, optional
        All of the above as one object (then the keyword arguments must be
        left at their defaults).
    chunk_bytes : int
        For a file-backed TimeData: the bytes of samples read at a time
        (whole segments, at least one; module docstring).

    Returns
    -------
    Spectra
        ``G_yx[l, i, j] = scipy.signal.csd(x[references[j]], x[responses[i]])``
        and so on (module docstring), with ``n_averages``.

    Raises
    ------
    ValueError
        ``nperseg`` longer than the record, ``noverlap >= nperseg``, an
        unknown window, channels out of range; :class:`~fbsfast.NonFiniteError`
        for a NaN/Inf sample (its channel and sample index named).
    """
    given = dict(window=window, nperseg=nperseg, noverlap=noverlap, detrend=detrend, scaling=scaling,
                 full_csd=full_csd, threads=threads)
    if options is None:
        options = WelchOptions(**given)
    elif not isinstance(options, WelchOptions):
        raise ValueError(f"options must be a fbsfast.measure.WelchOptions, got {type(options).__name__}")
    else:
        changed = [k for k, v in given.items() if not _is_default(k, v)]
        if changed:
            raise ValueError(f"give options or the keyword arguments, not both (options and {', '.join(changed)} "
                             "were given); dataclasses.replace(options, ...) changes a field")
    if isinstance(chunk_bytes, bool) or not isinstance(chunk_bytes, int | np.integer) or chunk_bytes < 1:
        raise ValueError(f"chunk_bytes must be a positive int, got {chunk_bytes!r}")
    labels: tuple[str, ...] | None = None
    units: tuple[str, ...] | None = None
    stream: TimeData | None = None
    if isinstance(x, TimeData):
        if fs is not None and scalar(fs, "fs") != x.fs:
            raise ValueError(f"fs = {fs!r} but the TimeData is sampled at {x.fs!r} Hz")
        fs, labels, units = x.fs, x.channels, x.units
        if x.is_file_backed:
            stream = x
        else:
            x = x.data
    elif fs is None:
        raise ValueError("fs (the sampling rate, Hz) is needed for array data")
    fs = scalar(fs, "fs")
    if not fs > 0:
        raise ValueError(f"fs must be a positive sampling rate, got {fs!r}")
    if stream is None:
        arr = _samples(x)
        n_channels, n_samples = arr.shape
    else:
        n_channels, n_samples = stream.shape
    if options.nperseg > n_samples:
        raise ValueError(f"nperseg = {options.nperseg} is longer than the record ({n_samples} samples "
                         "per channel)")
    refs = _channels(references, "references", n_channels, labels)
    if responses is None:
        resp = np.array([c for c in range(n_channels) if c not in set(refs.tolist())], dtype=np.int64)
    else:
        resp = _channels(responses, "responses", n_channels, labels)
    if stream is None:
        gxx, gyx, gyy, full, k = _core.welch(arr, fs, refs, resp, options)
    else:
        gxx, gyx, gyy, full, k = _streamed(stream, fs, refs, resp, options, int(chunk_bytes))

    def named(names: tuple[str, ...] | None, idx: np.ndarray) -> tuple[str, ...] | None:
        return None if names is None else tuple(names[i] for i in idx)

    # the first segment, detrended and windowed as the core does, tells a channel whose spectra underflowed to 0
    # from one that is 0 (by Parseval its spectrum is 0 only if it is)
    head = np.asarray(arr[:, :options.nperseg] if stream is None else stream.read(0, options.nperseg), dtype=float)
    if options.detrend is not None:
        head = signal.detrend(head, axis=1, type=options.detrend)
    head = head * window_values(options, fs)
    _check_range(np.diagonal(gxx, axis1=1, axis2=2).real, head[refs], named(labels, refs) or refs.tolist(),
                 "reference")
    _check_range(gyy, head[resp], named(labels, resp) or resp.tolist(), "response")

    return Spectra(
        frequencies=np.fft.rfftfreq(options.nperseg, 1.0 / fs),
        G_xx=gxx, G_yx=gyx, G_yy=gyy, G_yy_full=full, n_averages=int(k),
        references=tuple(refs.tolist()), responses=tuple(resp.tolist()), options=options,
        reference_labels=named(labels, refs), response_labels=named(labels, resp),
        reference_units=named(units, refs), response_units=named(units, resp),
    )


def _check_range(autos: np.ndarray, head: np.ndarray, channels: Any, kind: str) -> None:
    """Refuse auto-spectra ``(n_lines, n)`` that over- or underflowed float64
    (samples beyond about 1e150 or below 1e-150 in the units given), naming
    the first such channel: a silent ``inf``, or a result rounded to the
    subnormals or to 0, is no estimate. ``head`` ``(n, nperseg)``: the first
    segment's samples; a channel that is zero there and in its spectra is
    left to the estimators, which name it."""
    if autos.size == 0:
        return
    peak = autos.max(axis=0)
    peak = np.where((peak == 0) & (np.abs(head).max(axis=1) > 0), POWER_UNDERFLOW / 2, peak)
    bad = ~np.isfinite(peak)
    if bad.any():
        c = int(np.argmax(bad))
        raise ValueError(f"the auto-spectrum of {kind} channel {channels[c]!r} overflows float64: its samples "
                         "are too large to square (beyond about 1e150); give the data in other units")
    low = (peak > 0) & (peak < POWER_UNDERFLOW)
    if low.any():
        c = int(np.argmax(low))
        raise ValueError(f"the auto-spectrum of {kind} channel {channels[c]!r} underflows float64 (its largest "
                         f"line is {float(autos[:, c].max()):.3g}): its samples are too small to square without "
                         "losing digits (below about 1e-150); give the data in other units")


def _samples(x: Any) -> np.ndarray:
    """``x`` as a 2-D float32/float64 array in native byte order (read in place when it is one)."""
    arr = np.asarray(x)
    if arr.ndim != 2:
        raise ValueError(f"x must be 2-D (n_channels, n_samples), got shape {arr.shape}")
    if arr.dtype not in (np.float32, np.float64):
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
                or arr.dtype == np.bool_):
            raise ValueError(f"x must be real time data, got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
    if arr.dtype.byteorder not in ("=", "|"):
        arr = arr.astype(arr.dtype.newbyteorder("="))
    return arr


def _streamed(td: TimeData, fs: float, refs: np.ndarray, resp: np.ndarray, options: WelchOptions,
              chunk_bytes: int) -> tuple[Any, ...]:
    """The core's estimates of a file-backed record read in chunks of ``m`` whole segments
    (module docstring)."""
    n, overlap = options.nperseg, options.resolved_noverlap
    step = n - overlap
    k_total = (td.n_samples - overlap) // step
    column = td.stored_channels * td.dtype.itemsize          # bytes read per sample (whole rows of the file)
    m = int(min(k_total, max(1, (chunk_bytes // column - overlap) // step)))
    length = (m - 1) * step + n                              # the chunk's samples; it starts m * step later
    acc = _core.WelchAccumulator(td.n_channels, fs, refs, resp, options)
    # the rest: its whole segments, if any; two buffers in turn (each block is added before the next but one)
    blocks = td.blocks(length, overlap, partial=True, reuse=True)
    first = 0
    # double-buffered: a reader thread reads the next chunk (the file read, its checksum and copy release the
    # GIL) while the core adds this one (it releases the GIL too); two chunks in memory at most
    with ThreadPoolExecutor(1, thread_name_prefix="fbsfast-read") as reader:
        ahead = reader.submit(next, blocks, None)
        while (block := ahead.result()) is not None:
            ahead = reader.submit(next, blocks, None)
            acc.add(block, first)
            del block
            first += m * step
    return acc.finish()
