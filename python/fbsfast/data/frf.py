"""Labelled FRFs: ``fbsfast.FRF``.

An FRF matrix per frequency line, ``data[k, i, j] = output_i / input_j`` at
``freq[k]`` (Hz), with DoF labels on both axes (see :mod:`fbsfast.data.dofs`) and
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
from ._arrays import COMPLEX, check_fits, index_view, numeric, to_complex

#: quantity -> power of (iω) relative to receptance
QUANTITIES = {"receptance": 0, "mobility": 1, "accelerance": 2}
#: the quantity of a ratio that is no motion per force — a transmissibility (force/force,
#: motion/motion) or a pressure per motion: held and selected like any FRF, but never converted
#: (:meth:`FRF.to` refuses it: (iω)^k on its outputs would be wrong) nor coupled
RATIO = "ratio"


class FRF:
    """Frequency response functions with labelled outputs and inputs.

    Parameters
    ----------
    freq : (n_lines,) array_like
        Frequencies in Hz, finite, non-negative, strictly increasing.
    data : array_like
        ``(n_lines, n_outputs, n_inputs)`` (pyFBS layout) or
        ``(n_outputs, n_inputs, n_lines)`` (SDynPy layout); real or complex,
        converted to complex128 (once its shape fits the labels). Data whose
        complex128 form would not fit in the memory available -- a copy or a
        view such as a broadcast -- is refused before it is touched.
    outputs, inputs : sequence of str
        DoF labels ``NODE:DIR`` (``-DIR`` for a reversed sensor/excitation,
        ``NODE:S`` for a scalar); unique.
    quantity : {"receptance", "mobility", "accelerance", "ratio"}
        ``"ratio"`` (:data:`RATIO`): a transmissibility or a pressure per
        motion, which :meth:`to` refuses to convert.
    layout : {"auto", "pyfbs", "sdynpy"}
        Which axis holds the lines; ``"auto"`` decides from the shapes and
        refuses when they are ambiguous.
    present : (n_outputs, n_inputs) array_like of bool, optional
        Which entries were measured (a *partial* FRF, e.g. an incomplete UFF
        file). Missing entries hold 0 in ``data`` (never NaN) and must not
        be used: :class:`~fbsfast.Assembly` refuses a coupling that needs
        one, naming it. ``None`` (default): every entry is present.

    Notes
    -----
    Labels are stored canonically. A label given reversed (``1:-X``) is
    stored as ``1:+X`` and its row/column negated, so ``data`` always holds
    the response along ``+X``. Selecting with a reversed label
    (``sel("1:-X")``) names the same DoF and returns it in the canonical
    frame, labelled ``1:+X``; :meth:`values` returns the numbers *along the
    directions asked* (negated for ``-X``).
    """

    __slots__ = ("freq", "data", "outputs", "inputs", "quantity", "present")

    def __init__(self, freq: Any, data: Any, outputs: Sequence[str], inputs: Sequence[str],
                 quantity: str = "receptance", layout: str = "auto", present: Any = None):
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
        if quantity not in QUANTITIES and quantity != RATIO:
            raise ValueError(f"quantity must be one of {sorted(QUANTITIES) + [RATIO]}, got {quantity!r}")
        outs, osign = dofs.canonical(outputs, "output")
        ins, isign = dofs.canonical(inputs, "input")
        if not outs or not ins:
            raise ValueError(f"an FRF needs at least one output and one input, got {len(outs)} outputs "
                             f"and {len(ins)} inputs")
        d = numeric(data, "data")  # converted once its shape fits the labels (a broadcast is not copied first)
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
        # every use reads the data in full: a view (a broadcast) larger than memory is refused like a copy
        check_fits(d.shape, COMPLEX, "data")
        d = to_complex(d, "data")
        if (osign < 0).any() or (isign < 0).any():
            d = d * (osign[None, :, None] * isign[None, None, :])  # one copy, into the canonical frame
        mask = _present_mask(present, (no, ni))
        if mask is not None and not mask.all():
            d = np.where(mask[None, :, :], d, 0)  # missing entries hold 0, never NaN
        self.freq = f
        self.data = d
        self.outputs = tuple(outs)
        self.inputs = tuple(ins)
        self.quantity = quantity
        self.present = mask

    # ------------------------------------------------------------ construction
    @classmethod
    def from_validated(cls, freq: np.ndarray, data: np.ndarray, outputs: tuple, inputs: tuple,
                       quantity: str, present: np.ndarray | None = None) -> FRF:
        """An FRF from parts already in the canonical form — a float
        ``freq``, complex128 ``(n_lines, n_outputs, n_inputs)`` ``data``,
        tuples of canonical labels, an optional boolean ``present`` mask
        (``None`` when complete) — with no check and no copy: for results
        fbsfast computed itself (use the constructor for anything else)."""
        self = object.__new__(cls)
        self.freq, self.data, self.outputs, self.inputs, self.quantity = freq, data, outputs, inputs, quantity
        self.present = None if present is None or present.all() else present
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
        return FRF.from_validated(self.freq, self.data.transpose(0, 2, 1), self.inputs, self.outputs, self.quantity,
                                  None if self.present is None else self.present.T)

    def __repr__(self) -> str:
        return (f"FRF({self.quantity}, {self.n_lines} lines {self.freq[0]:g}–{self.freq[-1]:g} Hz, "
                f"{len(self.outputs)} outputs × {len(self.inputs)} inputs"
                f"{'' if self.present is None else f', {int((~self.present).sum())} entries missing'})")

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
        data, outs, ins, mask = self.data, self.outputs, self.inputs, self.present
        if outputs is not None:
            oi = self.output_index([outputs] if isinstance(outputs, str) else outputs)
            data = data[:, index_view(oi), :]
            outs = tuple(self.outputs[i] for i in oi)
            mask = None if mask is None else mask[oi, :]
        if inputs is not None:
            ii = self.input_index([inputs] if isinstance(inputs, str) else inputs)
            data = data[:, :, index_view(ii)]
            ins = tuple(self.inputs[i] for i in ii)
            mask = None if mask is None else mask[:, ii]
        return FRF.from_validated(self.freq, data, outs, ins, self.quantity, mask)

    def values(self, outputs: Iterable[str] | str | None = None, inputs: Iterable[str] | str | None = None
               ) -> np.ndarray:
        """The ``(n_lines, outputs, inputs)`` array of the given labels *along
        the directions asked*: a reversed label (``1:-X``) gives the negated
        response (the FRF with respect to the ``-X`` direction), unlike
        :meth:`sel`, which names the DoF and returns it in the canonical
        frame. Missing entries of a partial FRF are refused, naming them.
        Always a new array."""
        outs = list(self.outputs) if outputs is None else ([outputs] if isinstance(outputs, str) else list(outputs))
        ins = list(self.inputs) if inputs is None else ([inputs] if isinstance(inputs, str) else list(inputs))
        part = self.sel(outs, ins)
        part.require(what="FRF.values")
        so = np.array([dofs.parse(x, "output").sign for x in outs], dtype=np.float64)
        si = np.array([dofs.parse(x, "input").sign for x in ins], dtype=np.float64)
        return part.data * (so[None, :, None] * si[None, None, :])

    @property
    def is_partial(self) -> bool:
        """Whether some output × input entries are missing (see ``present``)."""
        return self.present is not None

    def missing(self) -> list[tuple[str, str]]:
        """The ``(output, input)`` label pairs with no data (empty when complete)."""
        if self.present is None:
            return []
        return [(self.outputs[i], self.inputs[j]) for i, j in np.argwhere(~self.present)]

    def require(self, outputs: Iterable[str] | None = None, inputs: Iterable[str] | None = None,
                what: str = "FRF") -> None:
        """Raise a ``ValueError`` naming the first missing entry among
        ``outputs`` × ``inputs`` (default: all) of a partial FRF."""
        if self.present is None:
            return
        oi = np.arange(len(self.outputs)) if outputs is None else self.output_index(outputs)
        ii = np.arange(len(self.inputs)) if inputs is None else self.input_index(inputs)
        sub = self.present[np.ix_(oi, ii)]
        if not sub.all():
            a, b = np.argwhere(~sub)[0]
            o, i = self.outputs[oi[a]], self.inputs[ii[b]]
            n = int((~sub).sum())
            raise ValueError(f"{what}: the FRF from input {i} to output {o} was not measured (missing in a "
                             f"partial FRF; {n} needed entr{'y is' if n == 1 else 'ies are'} missing)")

    def require_finite(self, outputs: Iterable[str] | None = None, inputs: Iterable[str] | None = None,
                       what: str = "frf", lines: slice | None = None) -> None:
        """Raise a ``ValueError`` naming the first line (and its frequency)
        and entry among ``outputs`` × ``inputs`` (default: all measured
        entries) on ``lines`` (default all) that is NaN or infinite."""
        oi = np.arange(len(self.outputs)) if outputs is None else self.output_index(outputs)
        ii = np.arange(len(self.inputs)) if inputs is None else self.input_index(inputs)
        sl = slice(None) if lines is None else lines
        first = sl.indices(self.n_lines)[0]
        sub = self.data[sl]
        if outputs is not None or inputs is not None:
            sub = sub[:, oi[:, None], ii[None, :]]          # a copy only of the entries asked for
        elif self.present is None and np.isfinite(np.sum(sub)):
            return                                          # a NaN or inf anywhere makes the sum non-finite
        bad = ~np.isfinite(sub)
        if self.present is not None:
            bad &= self.present[np.ix_(oi, ii)][None]
        if bad.any():
            k, a, b = (int(v) for v in np.argwhere(bad)[0])
            raise ValueError(f"{what} is not finite at line {first + k} ({self.freq[first + k]:g} Hz), output "
                             f"{self.outputs[oi[a]]}, input {self.inputs[ii[b]]}: {sub[k, a, b]}")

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
        return FRF.from_validated(f, self.data[index], self.outputs, self.inputs, self.quantity, self.present)

    # ------------------------------------------------------------ quantities
    def to(self, quantity: str) -> FRF:
        """Convert between receptance, mobility and accelerance: each step
        multiplies motion outputs by ``iω``; scalar outputs (``NODE:S``, e.g.
        a pressure per force) are unchanged."""
        if self.quantity == RATIO:
            raise ValueError(f"cannot convert a ratio to {quantity!r}: this FRF is a transmissibility or a "
                             f"pressure per motion (quantity 'ratio'), not a motion per force, so (iω)^k does "
                             f"not apply to it")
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
        return FRF.from_validated(self.freq, self.data * scale, self.outputs, self.inputs, quantity, self.present)

    def copy(self) -> FRF:
        return FRF.from_validated(self.freq.copy(), self.data.copy(), self.outputs, self.inputs, self.quantity,
                                  None if self.present is None else self.present.copy())

    def same_lines(self, other: Any, what: str = "FRF") -> None:
        """Raise unless ``other`` has these frequency lines (see :func:`check_same_lines`)."""
        check_same_lines(self.freq, other.freq, what)


def _present_mask(present: Any, shape: tuple[int, int]) -> np.ndarray | None:
    """A boolean ``(n_outputs, n_inputs)`` mask, or None when every entry is present."""
    if present is None:
        return None
    m = np.asarray(present)
    if m.dtype != np.bool_:
        raise ValueError(f"present must be a boolean array, got dtype {m.dtype}")
    if m.shape != shape:
        raise ValueError(f"present has shape {m.shape}, expected (outputs, inputs) = {shape}")
    if m.all():
        return None
    return m.copy()


#: Lines of two files are the same line when they agree to this relative
#: precision (UFF 58 ASCII keeps 6 significant digits of the abscissa) and
#: to a hundredth of the line spacing. :class:`~fbsfast.Assembly` takes its
#: own (``Assembly(freq_rtol=...)``).
LINE_RTOL = 1e-5


def check_rtol(rtol: Any, what: str = "freq_rtol") -> float:
    """A relative line tolerance: a finite number in [0, 0.01)."""
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what} must be a number, got {rtol!r}")
    r = float(rtol)
    if not (np.isfinite(r) and 0 <= r < 0.01):
        raise ValueError(f"{what} must be a finite number in [0, 0.01), got {rtol!r}")
    return r


def line_tolerance(a: np.ndarray, b: np.ndarray, spacing_of: np.ndarray | None = None,
                   rtol: float = LINE_RTOL) -> np.ndarray:
    """How far apart lines ``a`` and ``b`` may be and still be the same
    line: ``rtol`` relative (default :data:`LINE_RTOL`) and 1 % of the
    smallest line spacing (of ``spacing_of``, default ``a``)."""
    ref = a if spacing_of is None else spacing_of
    spacing = np.min(np.diff(ref)) if ref.size > 1 else np.inf
    return np.minimum(rtol * np.maximum(np.abs(a), np.abs(b)), 0.01 * spacing)


def check_same_lines(a: np.ndarray, b: np.ndarray, what: str, rtol: float = LINE_RTOL) -> None:
    """Raise, saying where, unless the frequency vectors ``a`` and ``b`` hold
    the same lines: equal, or equal to the precision of the files they come
    from (``rtol`` relative, default :data:`LINE_RTOL`, and 1 % of the
    smallest line spacing)."""
    if b.shape == a.shape and np.array_equal(a, b):
        return
    if b.shape != a.shape:
        raise ValueError(f"{what}: frequency lines differ ({a.size} vs {b.size} lines)")
    tol = line_tolerance(a, b, rtol=rtol)
    bad = np.flatnonzero(np.abs(a - b) > tol)
    if bad.size:
        k = int(bad[0])
        rel = abs(a[k] - b[k]) / max(abs(a[k]), abs(b[k]))
        raise ValueError(f"{what}: frequency lines differ (first difference at line {k}: {a[k]:.9g} vs "
                         f"{b[k]:.9g} Hz, relative {rel:.2g}; the tolerance is {rtol:g} relative and 1 % of "
                         "the line spacing)")
