"""Helpers shared by the readers and writers of :mod:`fbsfast.io`."""

from __future__ import annotations

import os
import struct
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._core import __version__
from ..data import dofs
from ..data.frf import FRF, QUANTITIES
from ..data.operating import KINDS as OPERATING_KINDS
from ..data.operating import QUANTITIES as OPERATING_QUANTITIES
from ..data.operating import Operating

#: what zipfile, zlib and numpy's npy reader raise on a damaged archive
#: (NotImplementedError: a zip compression method or version zipfile cannot read)
CORRUPT_ZIP = (OSError, EOFError, zipfile.BadZipFile, KeyError, NotImplementedError, RuntimeError, OverflowError,
               UnicodeDecodeError, struct.error, zlib.error, TypeError, IndexError)

#: the ``format`` tag of the HDF5 and npz layouts
FORMAT = "fbsfast-frf-1"
#: the ``format`` tag of the operating-data layouts (HDF5 group ``/operating``, npz)
OPERATING_FORMAT = "fbsfast-operating-1"


def version() -> str:
    return str(__version__)


def as_path(path: Any) -> Path:
    return Path(os.fspath(path))


def as_frf(frf: Any) -> FRF:
    if not isinstance(frf, FRF):
        raise TypeError(f"expected an fbsfast.FRF, got {type(frf).__name__}")
    return frf


def as_operating(op: Any) -> Operating:
    if not isinstance(op, Operating):
        raise TypeError(f"expected an fbsfast.data.operating.Operating, got {type(op).__name__}")
    return op


def check_operating_meta(kind: Any, quantity: Any, where: str) -> tuple[str, str]:
    """The ``kind`` and ``quantity`` a file records, checked; errors name ``where``."""
    if kind not in OPERATING_KINDS:
        raise ValueError(f"{where}: kind must be one of {OPERATING_KINDS}, got {kind!r}")
    if quantity not in OPERATING_QUANTITIES:
        raise ValueError(f"{where}: quantity must be one of {OPERATING_QUANTITIES}, got {quantity!r}")
    return str(kind), str(quantity)


def make_operating(where: str, freq: Any, data: Any, channels: Sequence[str], cases: Sequence[str] | None,
                   kind: str, quantity: str) -> Operating:
    """An :class:`~fbsfast.data.operating.Operating` from what a file holds; its
    validation errors (shape, NaN, not Hermitian, labels) name the file."""
    kind, quantity = check_operating_meta(kind, quantity, where)
    try:
        return Operating(freq, data, list(channels), cases, kind=kind, quantity=quantity)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def root_cause(exc: BaseException) -> str:
    """The innermost message of an exception chain (pyuff re-raises bare
    ``Exception`` objects that hide the original error)."""
    seen = set()
    while True:
        nxt = exc.__cause__ or exc.__context__
        if nxt is None or id(nxt) in seen:
            break
        seen.add(id(exc))
        exc = nxt
    msg = str(exc)
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def check_quantity(quantity: Any, where: str) -> str:
    if quantity not in QUANTITIES:
        raise ValueError(f"{where}: quantity must be one of {sorted(QUANTITIES)}, got {quantity!r}")
    return str(quantity)


def check_freq(freq: Any, where: str) -> np.ndarray:
    """The same rules as :class:`fbsfast.FRF`: a non-empty, finite,
    non-negative, strictly increasing float64 vector."""
    try:
        f = np.asarray(freq, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: freq is not an array of numbers ({exc})") from None
    if f.ndim != 1 or f.size == 0:
        raise ValueError(f"{where}: freq must be a non-empty 1-D array, got shape {f.shape}")
    if not np.all(np.isfinite(f)) or f[0] < 0 or np.any(np.diff(f) <= 0):
        raise ValueError(f"{where}: freq must be finite, non-negative and strictly increasing")
    return f


def canonical_labels(labels: Any, what: str, where: str) -> tuple[tuple[str, ...], np.ndarray]:
    """Canonical labels and signs; a ``ValueError`` names ``where``."""
    if isinstance(labels, str):
        raise ValueError(f"{where}: {what}s must be a sequence of labels, not one string")
    labels = list(labels)
    try:
        names, signs = dofs.canonical(labels, what)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    except IndexError:  # dofs.parse("NODE:") indexes an empty direction
        bad = next((x for x in labels if isinstance(x, str) and not x.strip().rpartition(":")[2].strip()), None)
        raise ValueError(f"{where}: {what} {bad!r} has no direction (expected NODE:DIR)") from None
    return tuple(names), signs


def check_storable(labels: Sequence[str], where: str) -> None:
    """Labels must survive a UTF-8 string round trip (no NUL, no lone surrogate)."""
    for lab in labels:
        if "\x00" in lab:
            raise ValueError(f"{where}: label {lab!r} contains a NUL character, which cannot be stored")
        try:
            lab.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise ValueError(f"{where}: label {lab!r} is not valid Unicode text ({exc.reason})") from None


def first_nonfinite(data: np.ndarray) -> tuple[int, int, int] | None:
    """(line, output, input) of the first NaN/Inf of a (lines, outputs, inputs) stack."""
    bad = ~np.isfinite(data)
    if not bad.any():
        return None
    k, i, j = np.argwhere(bad)[0]
    return int(k), int(i), int(j)


#: UFF dataset numbers a file may hold besides 58, for the messages and summaries
DATASET_NAMES = {15: "nodes", 18: "coordinate systems", 55: "data at nodes", 58: "functions", 82: "trace lines",
                 151: "header", 164: "units", 1858: "qualifiers of 58", 2400: "model header", 2411: "nodes",
                 2412: "elements", 2414: "analysis data", 2420: "coordinate systems"}


def _show(labels: Sequence[str], n: int = 8) -> str:
    return ", ".join(labels[:n]) + (f", … ({len(labels)} in all)" if len(labels) > n else "")


@dataclass(frozen=True)
class FunctionScan:
    """The datasets of one function type a UFF file holds (:attr:`FileScan.contents`).

    Attributes
    ----------
    func : int
        The function type (record 6): 1 time response, 2 auto-spectrum,
        3 cross-spectrum, 4 FRF, 6 coherence, 9 PSD, 12 spectrum…
    name : str
    datasets : int
    channels : tuple of str
        The response labels, in file order.
    references : tuple of str
        The reference labels (FRFs, cross-spectra, coherence), or the case
        names (spectra, time responses).
    n_points : int
        The points of the first dataset.
    first, last : float
        Its abscissa range, in ``abscissa`` units.
    abscissa : str
        The abscissa units label (``Hz``, ``s``; ``NONE`` when not said).
    units : str
        The ordinate's units as the file writes them (``g^2/Hz``, ``m/s^2 / N``).
    quantity : str or None
        What the records say they hold (FRFs: receptance, mobility,
        accelerance; the others: displacement, velocity, acceleration, force,
        pressure; ``"mixed"``), None where they do not say.
    note : str
        The conversion to SI a reader makes (``×9.80665``), or why it would refuse.
    """

    func: int
    name: str
    datasets: int
    channels: tuple[str, ...]
    references: tuple[str, ...]
    n_points: int
    first: float
    last: float
    abscissa: str
    units: str
    quantity: str | None
    note: str = ""

    def summary(self) -> str:
        s = "" if self.datasets == 1 else "s"
        q = self.quantity or "quantity not said"
        head = (f"  {self.name}: {self.datasets} dataset{s}, {self.n_points} points, {self.first:g} – {self.last:g} "
                f"{self.abscissa}, {q} [{self.units}]" + (f"; {self.note}" if self.note else ""))
        ref = "cases" if self.func in (1, 12) else "references"
        lines = [head, f"    channels:   {len(self.channels)}: {_show(self.channels)}"]
        if self.references:  # an HDF5 file's time data has no cases
            lines.append(f"    {ref + ':':<11} {len(self.references)}: {_show(self.references)}")
        return "\n".join(lines)


@dataclass(frozen=True)
class FileScan:
    """What :func:`fbsfast.io.scan` learns of an FRF file from its metadata,
    without reading the FRF data.

    Attributes
    ----------
    path : str
    format : str
        ``"uff"``, ``"hdf5"`` or ``"npz"``.
    outputs, inputs : tuple of str
        The labels :func:`fbsfast.io.read` would give (canonical); empty
        for a UFF file without FRFs.
    freq : (n_lines,) float64
        The frequency axis (snapped to its grid as :func:`read_uff` does);
        empty without FRFs.
    quantity : str or None
        None when the file does not record it (and no ``quantity=`` was given).
    present : (n_outputs, n_inputs) bool
        Which output × input entries the file holds.
    n_datasets : int
        UFF: the FRF datasets 58 found; other formats: the entries present.
    contents : tuple of FunctionScan
        UFF: every function type the file holds (time responses, spectra,
        PSDs, coherence, FRFs…), in order of first appearance.
    datasets : dict
        UFF: the count of datasets of each dataset number (58, 164, 15…).
    units : str
        UFF: the unit system the file declares (dataset 164), ``"SI"`` when none.
    """

    path: str
    format: str
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    freq: np.ndarray
    quantity: str | None
    present: np.ndarray
    n_datasets: int
    contents: tuple[FunctionScan, ...] = ()
    datasets: dict[int, int] = field(default_factory=dict)
    units: str = "SI"

    @property
    def n_lines(self) -> int:
        return int(self.freq.size)

    @property
    def complete(self) -> bool:
        return bool(self.present.all())

    def summary(self) -> str:
        """What the file holds, as ``fbsfast info`` prints it."""
        lines = [f"{self.path}: {self.format.upper()}"]
        if self.datasets:
            held = (f"{c} × {t}" + (f" ({DATASET_NAMES[t]})" if t in DATASET_NAMES else "")
                    for t, c in self.datasets.items())
            lines[0] += f", datasets {', '.join(held)}; units {self.units}"
        if self.outputs:
            f = self.freq
            df = np.diff(f)
            step = f"step {df[0]:g} Hz" if df.size and np.allclose(df, df[0]) else "non-uniform"
            lines += [f"  FRF matrix: {self.quantity or 'quantity not said'}, {f.size} lines, {f[0]:g} – {f[-1]:g} Hz, "
                      f"{step}, {len(self.outputs)} outputs × {len(self.inputs)} inputs"
                      + ("" if self.complete else f", partial ({int(self.present.sum())} of {self.present.size})"),
                      f"    outputs: {_show(self.outputs)}", f"    inputs:  {_show(self.inputs)}"]
        lines += [c.summary() for c in self.contents]
        return "\n".join(lines)

    def __repr__(self) -> str:
        f = self.freq
        what = ", ".join(f"{c.datasets} × {c.name}" for c in self.contents)
        if not self.outputs:
            return f"FileScan({self.path!r}, {self.format}, no FRF{'; ' + what if what else ''})"
        return (f"FileScan({self.path!r}, {self.format}, {self.quantity}, {f.size} lines {f[0]:g}–{f[-1]:g} Hz, "
                f"{len(self.outputs)} outputs × {len(self.inputs)} inputs, {self.n_datasets} datasets"
                f"{'' if self.complete else ', partial'})")
