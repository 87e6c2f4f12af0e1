"""Deterministic time-domain synthesis: force time histories through FRFs.

Each path ``j → t`` (a force DoF ``j`` — a blocked force, an interface
force, a pseudo-force — to a target ``t``) is the force convolved with the
path's impulse response (:mod:`._impulse`)::

    y_tj[n] = Σ_{k=0}^{L-1} h_tj[k] f_j[n − k],      y_t[n] = Σ_j y_tj[n]

the time-domain form of the path contributions ``Y_tj f_j`` that
:meth:`fbsfast.tpa.Forces.contributions` and
:func:`fbsfast.coupling.path_contributions` give per line (van der Seijs,
de Klerk, Rixen, "General framework for transfer path analysis", MSSP 2016,
eq. 6: ``u_t = Σ_j Y_tj f_j``). The record starts from rest (``f[n] = 0``
before the first sample) and each output has the input's length (the
response after the last force sample is not emitted). The total ``y_t`` is
*constructed* as the sum of its paths, so the paths add up to it to the
rounding of that sum.

The convolution is overlap-add in the Rust core (``_core.Convolver``):
each hop of ``N − L + 1`` samples of every force is transformed once and
shared by the paths leaving it, rayon across forces, then across paths.
The record is fed in chunks (:class:`SynthesisOptions` ``chunk_samples``),
so a file-backed :class:`~fbsfast.TimeData` streams: :func:`stream` yields
the outputs chunk by chunk in memory bounded by one chunk, :func:`synthesize`
fills whole arrays. Memory beside the outputs: the filter spectra (``8 N``
bytes per path, ``N`` the FFT length), one spectrum per force (``8 N``
bytes each), one chunk of forces when they are read from a file or
reordered. A fresh result is memory the kernel must fault in on its first
touch (on a VM with transparent huge pages and ``defrag=madvise`` this can
cost more than the convolution: :meth:`Synthesiser.run` takes ``out=`` to
write into a reused result). ``SynthesisOptions(dtype=np.float32)`` computes
and writes in single precision: half the output memory (and its page
faults), twice the SIMD lanes in the FFTs, within ``FLOAT32_RTOL`` (2e-6)
of each path's peak of the float64 synthesis.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..data import dofs
from ..data._arrays import check_fits
from ..data.frf import FRF, QUANTITIES
from ..data.operating import RESPONSE_OF
from ..data.timedata import TimeData
from ._impulse import ImpulseResponses, impulse_responses
from ._options import ImpulseOptions, SynthesisOptions

__all__ = ["PathSignals", "Synthesiser", "synthesize", "stream"]


def _response_quantity(frf: FRF, target: str, quantity: str | None) -> str:
    if quantity is not None:
        return quantity
    if dofs.parse(target, "target").is_scalar:
        return "pressure"  # a microphone (NODE:S) in a vibro-acoustic FRF
    return RESPONSE_OF.get(frf.quantity, "displacement")


@dataclass(frozen=True)
class PathSignals:
    """The response at the targets and each path's share, as time signals.

    ``paths`` ``(n_targets, n_inputs, n_samples)`` of the options' dtype
    (float64 by default, or float32): the share of
    force ``inputs[j]`` at ``targets[t]``; ``total`` ``(n_targets,
    n_samples)``: their sum over ``j``; ``fs`` (Hz), ``start`` (s),
    ``quantities`` per target; ``impulse``: the impulse responses used and
    the error they leave."""

    paths: np.ndarray
    total: np.ndarray
    targets: tuple[str, ...]
    inputs: tuple[str, ...]
    fs: float
    start: float
    quantities: tuple[str, ...]
    impulse: ImpulseResponses

    @property
    def n_samples(self) -> int:
        return int(self.total.shape[1])

    def total_timedata(self) -> TimeData:
        """The total responses as a :class:`~fbsfast.TimeData` (channels: the targets)."""
        return TimeData(self.total, self.targets, self.fs, quantities=self.quantities, start=self.start)

    def path_timedata(self, target: str | int) -> TimeData:
        """The paths at ``target`` as a :class:`~fbsfast.TimeData`: one channel
        per force, labelled with the force DoF, holding its share of the response."""
        t = _target_index(self.targets, target)
        return TimeData(self.paths[t], self.inputs, self.fs, quantities=self.quantities[t], start=self.start)


def _target_index(targets: Sequence[str], target: str | int) -> int:
    if isinstance(target, str):
        return int(dofs.index_of(list(targets), [target], "target")[0])
    if isinstance(target, bool) or not isinstance(target, (int, np.integer)) or not -len(targets) <= target < len(
            targets):
        raise ValueError(f"target must be a label or an index below {len(targets)}, got {target!r}")
    return int(target) % len(targets)


class Synthesiser:
    """The paths ``forces → targets`` of ``frf`` as a convolver, built once
    (impulse responses designed, their spectra transformed in the core) and
    run on any record of those forces at ``fs``.

    Parameters
    ----------
    frf : FRF
        Transfer FRFs ``Y[targets, forces]`` on ``rfftfreq(n_fft, 1/fs)``
        (or another grid with ``ImpulseOptions(grid="interpolate")``).
    forces : sequence of str
        The force DoFs (the FRF's inputs the force channels are).
    fs : float
        The sampling rate of the force records, Hz.
    targets : sequence of str, optional
        The FRF's outputs to synthesise (default all).
    impulse : ImpulseOptions, optional
    options : SynthesisOptions, optional
    quantity : str, optional
        The targets' quantity (default: ``"pressure"`` for a scalar ``NODE:S``
        target, else the response quantity of the FRF's).
    """

    def __init__(self, frf: FRF, forces: Sequence[str], fs: float, targets: Sequence[str] | None = None, *,
                 impulse: ImpulseOptions | None = None, options: SynthesisOptions | None = None,
                 quantity: str | None = None) -> None:
        if not isinstance(frf, FRF):
            raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__}")
        if impulse is not None and not isinstance(impulse, ImpulseOptions):
            raise ValueError(f"impulse must be an ImpulseOptions, got {type(impulse).__name__}")
        if options is not None and not isinstance(options, SynthesisOptions):
            raise ValueError(f"options must be a SynthesisOptions, got {type(options).__name__}")
        self.options = options if options is not None else SynthesisOptions()
        forces = [forces] if isinstance(forces, str) else list(forces)
        missing = [f for f in forces if dofs.canonical([f], "force")[0][0] not in frf.inputs]
        if missing:
            raise ValueError(f"force channels {missing} are not inputs of the FRF (inputs {list(frf.inputs)[:8]}"
                             f"{' …' if len(frf.inputs) > 8 else ''})")
        y = frf.sel(list(targets) if targets is not None else None, forces)
        y.require(what="transfer paths of the synthesis")
        y.require_finite(what="the FRF of the synthesis")
        # a receptance, mobility or accelerance is per newton: its inputs are forces (a ratio's are motions)
        self.input_quantity = "force" if y.quantity in QUANTITIES else None
        self.frf_quantity = y.quantity
        self.targets = tuple(y.outputs)
        self.inputs = tuple(y.inputs)
        self.fs = float(fs)
        self.quantities = tuple(_response_quantity(y, t, quantity) for t in self.targets)
        self.impulse = impulse_responses(y.freq, y.data, self.fs, impulse, "the FRF")
        nt, nq = len(self.targets), len(self.inputs)
        # path p = t * n_inputs + j: the (n_targets, n_inputs) order of the outputs
        filters = self.impulse.h.reshape(self.impulse.length, nt * nq).T  # a strided view: the core reads it
        tg = np.repeat(np.arange(nt, dtype=np.int64), nq)
        ip = np.tile(np.arange(nq, dtype=np.int64), nt)
        self._conv = _core.Convolver(filters, tg, ip, nt, nq, self.options)

    @property
    def fft_len(self) -> int:
        return int(self._conv.fft_len)

    @property
    def dtype(self) -> np.dtype:
        """The precision of the outputs (``SynthesisOptions.dtype``)."""
        return self.options.dtype

    def _records(self, forces: TimeData) -> Iterator[tuple[int, np.ndarray]]:
        if not isinstance(forces, TimeData):
            raise ValueError(f"forces must be an fbsfast.TimeData, got {type(forces).__name__}")
        if abs(forces.fs - self.fs) > 1e-9 * self.fs:
            raise ValueError(f"the forces are sampled at {forces.fs:g} Hz but the synthesiser was built for "
                             f"{self.fs:g} Hz (its impulse responses are on that grid)")
        # the channels in the synthesiser's order are read as views; another order is a selection (a copy
        # of each chunk)
        rec = forces if forces.channels == self.inputs else forces.select(list(self.inputs))
        if self.input_quantity is not None:
            wrong = [(c, q) for c, q in zip(rec.channels, rec.quantities) if q != self.input_quantity]
            if wrong:
                c, q = wrong[0]
                raise ValueError(f"forces: channel {c!r} holds {q}, not force: the FRF is a {self.frf_quantity} "
                                 "(response per newton), so its inputs are force time histories in N; give "
                                 "TimeData(..., quantities='force') (TimeData's default is acceleration)")
        chunk = min(self.options.resolved_chunk, rec.n_samples)
        a = 0
        for block in rec.blocks(chunk, partial=True):
            yield a, np.asarray(block, dtype=np.float64)
            a += block.shape[1]

    def stream(self, forces: TimeData) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """``(first_sample, total, paths)`` chunk by chunk (``total``
        ``(n_targets, m)``, ``paths`` ``(n_targets, n_inputs, m)``), from
        rest: memory bounded by one chunk whatever the record's length."""
        self._conv.reset()
        nt, nq = len(self.targets), len(self.inputs)
        for a, x in self._records(forces):
            m = x.shape[1]
            paths = np.empty((nt, nq, m), self.dtype)
            total = np.empty((nt, m), self.dtype)
            self._conv.process(x, paths.reshape(nt * nq, m), total)
            yield a, total, paths

    def run(self, forces: TimeData, *, out: tuple[np.ndarray, np.ndarray] | None = None) -> PathSignals:
        """Every target's total and paths over the whole record, from rest.
        ``out=(paths, total)``: C-contiguous arrays of the options' dtype
        ``(n_targets, n_inputs, n_samples)`` and ``(n_targets, n_samples)``
        written in place (a result reused: no fresh memory to fault in)."""
        nt, nq, n, dt = len(self.targets), len(self.inputs), forces.n_samples, self.dtype
        if out is None:
            try:
                check_fits((nt * (nq + 1), n), dt, "the path signals")
            except ValueError as exc:
                raise ValueError(f"{exc}: stream them chunk by chunk with Synthesiser.stream (or "
                                 "fbsfast.auralisation.stream), or select fewer targets") from None
            paths = np.empty((nt, nq, n), dt)
            total = np.empty((nt, n), dt)
        else:
            try:
                paths, total = out
            except (TypeError, ValueError):
                raise ValueError("out must be a pair of arrays (paths, total)") from None
            for a, nm, shape in ((paths, "paths", (nt, nq, n)), (total, "total", (nt, n))):
                if not (isinstance(a, np.ndarray) and a.dtype == dt and a.shape == shape
                        and a.flags.c_contiguous and a.flags.writeable):
                    raise ValueError(f"out: {nm} must be a writable, C-contiguous {dt} array of shape {shape} "
                                     f"(SynthesisOptions.dtype), got {getattr(a, 'dtype', type(a).__name__)} "
                                     f"{getattr(a, 'shape', '')}")
        flat = paths.reshape(nt * nq, n)
        self._conv.reset()
        for a, x in self._records(forces):
            b = a + x.shape[1]
            self._conv.process(x, flat[:, a:b], total[:, a:b])
        return PathSignals(paths, total, self.targets, self.inputs, self.fs, forces.start, self.quantities,
                           self.impulse)

    def fft_floor(self, n_samples: int) -> None:
        """The FFTs alone that ``n_samples`` samples take through this plan (for benchmarks)."""
        self._conv.fft_floor(int(n_samples))


def synthesize(forces: TimeData, frf: FRF, targets: Sequence[str] | None = None, *,
               impulse: ImpulseOptions | None = None, options: SynthesisOptions | None = None,
               quantity: str | None = None) -> PathSignals:
    """The response at ``targets`` and each force's path share as time
    signals: every channel of ``forces`` (force time histories, SI) through
    ``frf``'s paths (see the module docstring and :class:`Synthesiser`)."""
    if not isinstance(forces, TimeData):
        raise ValueError(f"forces must be an fbsfast.TimeData, got {type(forces).__name__}")
    return Synthesiser(frf, forces.channels, forces.fs, targets, impulse=impulse, options=options,
                       quantity=quantity).run(forces)


def stream(forces: TimeData, frf: FRF, targets: Sequence[str] | None = None, **kwargs: Any
           ) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """:meth:`Synthesiser.stream` of a synthesiser built for ``forces``:
    ``(first_sample, total, paths)`` chunk by chunk, for records longer
    than memory (a file-backed :class:`~fbsfast.TimeData`)."""
    if not isinstance(forces, TimeData):
        raise ValueError(f"forces must be an fbsfast.TimeData, got {type(forces).__name__}")
    return Synthesiser(frf, forces.channels, forces.fs, targets, **kwargs).stream(forces)
