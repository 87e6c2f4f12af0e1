"""Labelled FRFs: ``fbsfast.FRF``.

An FRF matrix per frequency line, ``data[k, i, j] = output_i / input_j`` at
``freq[k]`` (Hz), with DoF labels on both axes (see :mod:`fbsfast.dofs`) and
a quantity: receptance (displacement / force), mobility (velocity / force)
or accelerance (acceleration / force). Selections by label and by frequency
are views whenever numpy can make one; nothing is copied on construction
except to convert the dtype or to flip a reversed sensor's sign.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from . import dofs
from ._arrays import as_array

#: quantity -> power of (iω) relative to receptance
QUANTITIES = {"receptance": 0, "mobility": 1, "accelerance": 2}


def _as_index(idx: np.ndarray) -> slice | np.ndarray:
    """A slice for an arithmetic progression (so that numpy returns a view)."""
    if idx.size == 0:
        return idx
    if idx.size == 1:
        return slice(int(idx[0]), int(idx[0]) + 1)
    step = int(idx[1] - idx[0])
    if step > 0 and np.all(np.diff(idx) == step):
        return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


class FRF:
    """Frequency response functions with labelled outputs and inputs.

    Parameters
    ----------
    freq : (n_lines,) array_like
        Frequencies in Hz, finite, non-negative, strictly increasing.
    data : array_like
        ``(n_lines, n_outputs, n_inputs)`` (pyFBS layout) or
        ``(n_outputs, n_inputs, n_lines)`` (SDynPy layout); real or complex,
        converted to complex128.
    outputs, inputs : sequence of str
        DoF labels ``NODE:DIR`` (``-DIR`` for a reversed sensor/excitation,
        ``NODE:S`` for a scalar); unique.
    quantity : {"receptance", "mobility", "accelerance"}
    layout : {"auto", "pyfbs", "sdynpy"}
        Which axis holds the lines; ``"auto"`` decides from the shapes and
        refuses when they are ambiguous.
    """

    __slots__ = ("freq", "data", "outputs", "inputs", "quantity")

    def __init__(self, freq: Any, data: Any, outputs: Sequence[str], inputs: Sequence[str],
                 quantity: str = "receptance", layout: str = "auto"):
        f0 = np.asarray(freq)
        if np.iscomplexobj(f0):
            raise ValueError(f"freq must be real frequencies in Hz, got dtype {f0.dtype}")
        try:
            f = f0.astype(float)
        except (TypeError, ValueError):
            raise ValueError(f"freq must be real frequencies in Hz, got dtype {f0.dtype}") from None
        if f.ndim != 1 or f.size == 0:
            raise ValueError(f"freq must be a non-empty 1-D array of frequencies in Hz, got shape {f.shape}")
        if not np.all(np.isfinite(f)) or f[0] < 0 or np.any(np.diff(f) <= 0):
            raise ValueError("freq must be finite, non-negative and strictly increasing")
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {sorted(QUANTITIES)}, got {quantity!r}")
        outs, osign = dofs.canonical(outputs, "output")
        ins, isign = dofs.canonical(inputs, "input")
        if not outs or not ins:
            raise ValueError(f"an FRF needs at least one output and one input, got {len(outs)} outputs "
                             f"and {len(ins)} inputs")
        d = as_array(data, "data")
        if d.ndim != 3:
            raise ValueError(f"data must be 3-D (lines, outputs, inputs) or (outputs, inputs, lines), got {d.shape}")
        nf, no, ni = f.size, len(outs), len(ins)
        pyfbs, sdynpy = d.shape == (nf, no, ni), d.shape == (no, ni, nf)
        if layout == "auto":
            if pyfbs and sdynpy:
                raise ValueError(f"data of shape {d.shape} fits both layouts: give layout='pyfbs' or 'sdynpy'")
            layout = "pyfbs" if pyfbs else "sdynpy" if sdynpy else ""
        if layout == "sdynpy":
            if not sdynpy:
                raise ValueError(f"data has shape {d.shape}, expected (outputs, inputs, lines) = ({no}, {ni}, {nf})")
            d = np.moveaxis(d, -1, 0)  # a view
        elif layout == "pyfbs":
            if not pyfbs:
                raise ValueError(f"data has shape {d.shape}, expected (lines, outputs, inputs) = ({nf}, {no}, {ni})")
        else:
            raise ValueError(
                f"data of shape {d.shape} matches neither (lines, outputs, inputs) = ({nf}, {no}, {ni}) "
                f"nor (outputs, inputs, lines) = ({no}, {ni}, {nf})"
                if layout == "" else f"layout must be 'auto', 'pyfbs' or 'sdynpy', got {layout!r}"
            )
        if (osign < 0).any() or (isign < 0).any():
            d = d * (osign[None, :, None] * isign[None, None, :])  # one copy, into the canonical frame
        self.freq = f
        self.data = d
        self.outputs = tuple(outs)
        self.inputs = tuple(ins)
        self.quantity = quantity

    # ------------------------------------------------------------ construction
    @classmethod
    def from_validated(cls, freq: np.ndarray, data: np.ndarray, outputs: tuple, inputs: tuple,
                       quantity: str) -> FRF:
        """An FRF from parts already in the canonical form — a float
        ``freq``, complex128 ``(n_lines, n_outputs, n_inputs)`` ``data``,
        tuples of canonical labels — with no check and no copy: for results
        fbsfast computed itself (use the constructor for anything else)."""
        self = object.__new__(cls)
        self.freq, self.data, self.outputs, self.inputs, self.quantity = freq, data, outputs, inputs, quantity
        return self

    @classmethod
    def from_sdynpy(cls, freq: Any, data: Any, outputs: Sequence[str], inputs: Sequence[str],
                    quantity: str = "receptance") -> FRF:
        """From SDynPy's frequency-last layout ``(outputs, inputs, lines)``."""
        return cls(freq, data, outputs, inputs, quantity, layout="sdynpy")

    # ------------------------------------------------------------ properties
    @property
    def n_lines(self) -> int:
        return self.freq.size

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.data.shape  # type: ignore[return-value]

    @property
    def omega(self) -> np.ndarray:
        return 2 * np.pi * self.freq

    @property
    def sdynpy_layout(self) -> np.ndarray:
        """The data as ``(outputs, inputs, lines)`` (a view)."""
        return np.moveaxis(self.data, 0, -1)

    @property
    def T(self) -> FRF:
        """Outputs and inputs swapped (the reciprocal reading; a view)."""
        return FRF.from_validated(self.freq, self.data.transpose(0, 2, 1), self.inputs, self.outputs, self.quantity)

    def __repr__(self) -> str:
        return (f"FRF({self.quantity}, {self.n_lines} lines {self.freq[0]:g}–{self.freq[-1]:g} Hz, "
                f"{len(self.outputs)} outputs × {len(self.inputs)} inputs)")

    # ------------------------------------------------------------ selection
    def output_index(self, labels: Iterable[str]) -> np.ndarray:
        return dofs.index_of(self.outputs, labels, "output")

    def input_index(self, labels: Iterable[str]) -> np.ndarray:
        return dofs.index_of(self.inputs, labels, "input")

    def sel(self, outputs: Iterable[str] | None = None, inputs: Iterable[str] | None = None) -> FRF:
        """The FRFs of the given output and input labels (in that order).

        A reversed label (``-X``) names the same DoF as ``+X``: the result is
        in the canonical frame, like every FRF. Contiguous selections are
        views.
        """
        data, outs, ins = self.data, self.outputs, self.inputs
        if outputs is not None:
            oi = self.output_index([outputs] if isinstance(outputs, str) else outputs)
            data = data[:, _as_index(oi), :]
            outs = tuple(self.outputs[i] for i in oi)
        if inputs is not None:
            ii = self.input_index([inputs] if isinstance(inputs, str) else inputs)
            data = data[:, :, _as_index(ii)]
            ins = tuple(self.inputs[i] for i in ii)
        return FRF.from_validated(self.freq, data, outs, ins, self.quantity)

    def band(self, fmin: float | None = None, fmax: float | None = None) -> FRF:
        """The lines with ``fmin <= freq <= fmax`` (a view)."""
        lo = 0 if fmin is None else int(np.searchsorted(self.freq, fmin, side="left"))
        hi = self.n_lines if fmax is None else int(np.searchsorted(self.freq, fmax, side="right"))
        if hi <= lo:
            raise ValueError(f"no frequency line in [{fmin}, {fmax}] Hz "
                             f"(data spans {self.freq[0]:g}–{self.freq[-1]:g} Hz)")
        return self.lines(slice(lo, hi))

    def lines(self, index: slice | Sequence[int]) -> FRF:
        """A subset of lines by index (a view for a slice)."""
        f = self.freq[index]
        if f.ndim != 1 or f.size == 0:
            raise ValueError("the line selection is empty")
        return FRF.from_validated(f, self.data[index], self.outputs, self.inputs, self.quantity)

    # ------------------------------------------------------------ quantities
    def to(self, quantity: str) -> FRF:
        """Convert between receptance, mobility and accelerance: each step
        multiplies motion outputs by ``iω``; scalar outputs (``NODE:S``, e.g.
        a pressure per force) are unchanged."""
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {sorted(QUANTITIES)}, got {quantity!r}")
        k = QUANTITIES[quantity] - QUANTITIES[self.quantity]
        if k == 0:
            return self
        if k < 0 and self.freq[0] == 0.0:
            raise ValueError(f"cannot convert {self.quantity} to {quantity} at 0 Hz (division by iω = 0)")
        factor = (1j * self.omega) ** k
        motion = np.array([not dofs.parse(x).is_scalar for x in self.outputs])
        scale = np.where(motion[None, :], factor[:, None], 1.0)[:, :, None]
        return FRF.from_validated(self.freq, self.data * scale, self.outputs, self.inputs, quantity)

    def copy(self) -> FRF:
        return FRF.from_validated(self.freq.copy(), self.data.copy(), self.outputs, self.inputs, self.quantity)

    def same_lines(self, other: Any, what: str = "FRF") -> None:
        """Raise unless ``other`` has these frequency lines (see :func:`check_same_lines`)."""
        check_same_lines(self.freq, other.freq, what)


#: Lines of two files are the same line when they agree to this relative
#: precision (UFF 58 ASCII keeps 6 significant digits of the abscissa) and
#: to a hundredth of the line spacing.
LINE_RTOL = 1e-5


def line_tolerance(a: np.ndarray, b: np.ndarray, spacing_of: np.ndarray | None = None) -> np.ndarray:
    """How far apart lines ``a`` and ``b`` may be and still be the same
    line: :data:`LINE_RTOL` relative and 1 % of the smallest line spacing
    (of ``spacing_of``, default ``a``)."""
    ref = a if spacing_of is None else spacing_of
    spacing = np.min(np.diff(ref)) if ref.size > 1 else np.inf
    return np.minimum(LINE_RTOL * np.maximum(np.abs(a), np.abs(b)), 0.01 * spacing)


def check_same_lines(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Raise, saying where, unless the frequency vectors ``a`` and ``b`` hold
    the same lines: equal, or equal to the precision of the files they come
    from (:data:`LINE_RTOL` relative, and 1 % of the smallest line spacing)."""
    if b.shape == a.shape and np.array_equal(a, b):
        return
    if b.shape != a.shape:
        raise ValueError(f"{what}: frequency lines differ ({a.size} vs {b.size} lines)")
    bad = np.flatnonzero(np.abs(a - b) > line_tolerance(a, b))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"{what}: frequency lines differ (first difference at line {k}: {a[k]:.9g} vs "
                         f"{b[k]:.9g} Hz)")
