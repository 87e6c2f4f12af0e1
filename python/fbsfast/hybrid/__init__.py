"""Hybrid models: System Equivalent Model Mixing (SEMM) and expansion.

System Equivalent Model Mixing (Klaassen, van der Seijs, de Klerk, "System
equivalent model mixing", MSSP 105, 2018) mixes a *numerical* model, known on
many DoFs, with an *overlay*, an FRF measured on a subset of them, into one
hybrid FRF on the numerical model's DoFs that reproduces the measurement.
It is an LM-FBS coupling of three models on the same lines:

- the *parent* ``Y_par``: the numerical model on all its DoFs (outputs ``o``,
  inputs ``i``);
- the *removed* model ``Y_rem``, subtracted (decoupled): the numerical model
  at the overlay's channels ``b_o`` and impacts ``b_i``;
- the *overlay* ``Y_ov``: the measurement at ``b_o × b_i``.

With ``D = Y_rem − Y_ov`` and ``A⁺`` the Moore–Penrose pseudo-inverse, per line:

- **basic** (paper eq. 21; the interface is the overlay DoFs)::

      Y_SEMM = Y_par − Y_par[:, b_i] · Y_rem⁺ · D · Y_rem⁺ · Y_par[b_o, :]

- **fully extended** (eq. 31; every DoF of the numerical model is boundary,
  so the measurement is spread over all of them in the least-squares sense)::

      Y_SEMM = Y_par − Y_par · Y_par[b_o, :]⁺ · D · Y_par[:, b_i]⁺ · Y_par

  ``Y_par[b_o, :]`` is the *compatibility operator* (its rows are the overlay
  channels), ``Y_par[:, b_i]`` the *equilibrium operator* (its columns are
  the overlay impacts).
- **fully extended with SVD filtering** (the paper's singular-value
  truncation of both operators): the same expression with truncated
  pseudo-inverses, ``red_comp`` smallest singular values of the compatibility
  operator and ``red_eq`` smallest of the equilibrium operator dropped on
  every line: the weakest directions of each operator, where the inverse
  amplifies the overlay's noise most, are left out of the fit.

One fused Rust pass over the lines computes ``Y_SEMM`` (``fbsfast-core``'s
``hybrid`` module): per line the operators and ``D`` are formed from ``Y`` in
the task's workspace (no gathered copies in memory), each pseudo-inverse is
applied through the kernels' factorisation policy — a certified thin QR for
a full-rank rectangular operator (the same answer as the SVD pseudo-inverse
to rounding), the truncated SVD otherwise — and the products run through the
thin impact side: ``(Y · Y[b_o, :]⁺ D) · (Y[:, b_i]⁺ Y)``, whose columns at
the impacts are exactly the identity's where nothing is truncated.

Per-line channel *weights* ``w`` (``(n_lines, n_channels)``, ≥ 0) scale the
compatibility equations' rows by ``√w``: ``(√W C)⁺ √W D`` is the weighted
least-squares fit of the overlay channels (basic SEMM: the rows of ``Y_rem``,
``D`` and ``Y_par[b_o, :]``, so both of its ``Y_rem⁺`` are weighted); a zero
weight drops the channel on that line, constant weights change nothing.

Expansion: :func:`expand` (an FRF on unmeasured DoFs by SEMM) and
:func:`serep` (SEREP of mode shapes, ``T = Φ Φ_m⁺``).

Differences from pyFBS 1.0.7 (``pyfbs.expansion.semm``): there the branch
``elif semm_type == "fully-extend" or "extended":`` is always true, so
``semm_type="fully-extend-svd"`` runs plain fully extended SEMM and ignores
``red_comp``/``red_eq``; and its docstring says they count the *largest*
singular values left out while its ``tpinv(..., mode="remove")`` drops the
*smallest*. Here ``"fully-extend-svd"`` truncates, and ``red_comp``/``red_eq``
are the numbers of the **smallest** singular values dropped (pyFBS's code,
not its docstring). pyFBS's basic type inverts ``Y_rem`` with ``inv`` on one
side and ``pinv`` on the other; here both are pseudo-inverses (the same where
``Y_rem`` is square and invertible, and defined where it is not).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core
from ..data import dofs
from ..data._arrays import readable
from ..data.frf import FRF
from ..data.options import SolveOptions, solve_options
from ..linalg import kernel

__all__ = ["KINDS", "semm", "expand", "consistency", "ConsistencyReport", "serep"]

#: SEMM types (pyFBS's ``semm_type`` names; ``"extended"`` is pyFBS's alias of fully extended)
KINDS = ("basic", "fully-extend", "fully-extend-svd")
_ALIASES = {"basic": "basic", "fully-extend": "fully-extend", "extended": "fully-extend",
            "fully-extend-svd": "fully-extend-svd"}


# --------------------------------------------------------------------- inputs
def _kind(kind: str, semm_type: str | None) -> str:
    if semm_type is not None:
        if kind != "fully-extend" and kind != semm_type:
            raise ValueError(f"give kind= or pyFBS's semm_type=, not both (kind={kind!r}, semm_type={semm_type!r})")
        kind = semm_type
    if not isinstance(kind, str) or kind not in _ALIASES:
        raise ValueError(f"kind must be one of {list(KINDS)}, got {kind!r}")
    return _ALIASES[kind]


def _count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0 (the number of smallest singular values dropped), "
                         f"got {value!r}")
    return int(value)


def _reductions(kind: str, red_comp: Any, red_eq: Any) -> tuple[int, int]:
    rc, re = _count(red_comp, "red_comp"), _count(red_eq, "red_eq")
    if kind != "fully-extend-svd" and (rc or re):
        raise ValueError(f"red_comp and red_eq truncate the kind='fully-extend-svd' operators only; "
                         f"kind={kind!r} got red_comp={rc}, red_eq={re}")
    return rc, re


def _with(labels: Sequence[str] | None, needed: Sequence[str]) -> list[str] | None:
    """``labels`` (None: every DoF of the model) with the ``needed`` ones appended where missing."""
    if labels is None:
        return None
    given = [labels] if isinstance(labels, str) else list(labels)
    have = {dofs.parse(x, "DoF").label for x in given}
    return given + [x for x in needed if x not in have]


def _numerical_frf(numerical: Any, overlay: FRF, outputs: Any, inputs: Any, threads: int | None) -> FRF:
    """The numerical model as an FRF on the overlay's lines (synthesised for a model)."""
    if isinstance(numerical, FRF):
        if outputs is not None or inputs is not None:
            raise ValueError("outputs=/inputs= choose the DoFs a model is synthesised on; for an FRF numerical "
                             "model select them with numerical.sel(...) instead")
        overlay.same_lines(numerical, "the numerical model")
        if numerical.quantity != overlay.quantity:
            raise ValueError(f"the numerical model is {numerical.quantity} and the overlay {overlay.quantity}: "
                             "convert one with .to(...)")
        if numerical.is_partial:
            o, i = numerical.missing()[0]
            raise ValueError(f"the numerical model is a partial FRF (entry {o!r}/{i!r} missing): SEMM needs every "
                             "entry of the numerical model")
        return numerical
    if not (hasattr(numerical, "frf") and hasattr(numerical, "dofs")):
        raise ValueError(f"numerical must be an FRF or a ModalModel/MCKModel, got {type(numerical).__name__}")
    model_dofs = set(numerical.dofs)
    for what, labels in (("output", overlay.outputs), ("input", overlay.inputs)):
        for lab in labels:
            if lab not in model_dofs:
                raise ValueError(f"overlay {what} {lab!r} is not a DoF of the numerical model"
                                 f"{dofs.closest(lab, numerical.dofs)}")
    outs = _with(outputs, overlay.outputs)
    ins = _with(inputs, overlay.inputs)
    return numerical.frf(overlay.freq, outs, ins, quantity=overlay.quantity, threads=threads)


def _overlay(overlay: Any) -> FRF:
    if not isinstance(overlay, FRF):
        raise ValueError(f"overlay must be an fbsfast.FRF (the measured FRFs), got {type(overlay).__name__}")
    if overlay.is_partial:
        o, i = overlay.missing()[0]
        raise ValueError(f"the overlay is a partial FRF (entry {o!r}/{i!r} missing): measure it or select the "
                         "complete part with overlay.sel(...)")
    return overlay


def _positions(numerical: FRF, overlay: FRF) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the overlay channels and columns of its impacts in the numerical model."""
    pos_o = {lab: k for k, lab in enumerate(numerical.outputs)}
    pos_i = {lab: k for k, lab in enumerate(numerical.inputs)}
    for what, labels, pos, names in (("output", overlay.outputs, pos_o, numerical.outputs),
                                     ("input", overlay.inputs, pos_i, numerical.inputs)):
        for lab in labels:
            if lab not in pos:
                raise ValueError(f"overlay {what} {lab!r} is not an {what} of the numerical model"
                                 f"{dofs.closest(lab, names)}")
    return (np.array([pos_o[x] for x in overlay.outputs], dtype=np.intp),
            np.array([pos_i[x] for x in overlay.inputs], dtype=np.intp))


def _root_weights(weights: Any, n_lines: int, channels: Sequence[str]) -> np.ndarray | None:
    """``√(w / max_line w)`` as ``(n_lines, n_channels)``, or None where every line is uniform.

    Normalising by each line's largest weight leaves the weighted least-squares
    fit unchanged and makes a uniform line's factors exactly 1, so constant
    weights give the unweighted numbers exactly."""
    if weights is None:
        return None
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("weights must be a real array (n_lines, n_overlay_channels)") from None
    n = len(channels)
    if w.ndim == 1 and w.shape == (n,):
        w = np.broadcast_to(w, (n_lines, n))
    if w.shape != (n_lines, n):
        raise ValueError(f"weights must have shape (n_lines, n_overlay_channels) = ({n_lines}, {n}) "
                         f"(or ({n},) for the same weights on every line), got {w.shape}")
    bad = ~np.isfinite(w)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise ValueError(f"weights must be finite: line {k}, channel {channels[j]!r} is {w[k, j]!r}")
    neg = w < 0
    if neg.any():
        k, j = np.argwhere(neg)[0]
        raise ValueError(f"weights must be >= 0: line {k}, channel {channels[j]!r} has {w[k, j]!r}")
    top = w.max(axis=1, keepdims=True)
    if np.all(top > 0) and np.all(w == top):
        return None                                   # uniform on every line: the unweighted fast path
    return np.sqrt(w / np.where(top > 0, top, 1.0))   # vectorised over the stack (glue, no line loop)


# --------------------------------------------------------------------- algebra
def _opts(red: int, threads: int | None) -> dict:
    return {"trunc": red, "mode": "remove", "threads": threads} if red else {"threads": threads}


def _block(Y: np.ndarray, rows: np.ndarray | None, cols: np.ndarray | None) -> np.ndarray:
    if rows is not None:
        Y = Y[:, rows, :]
    if cols is not None:
        Y = Y[:, :, cols]
    return Y


def _check_out(out: Any, shape: tuple[int, int, int], inputs: tuple) -> None:
    """An ``out=`` array must be a writeable, C-contiguous complex128 array of ``shape`` sharing no
    memory with the inputs: a clear error names what is wrong."""
    if out is None:
        return
    if not isinstance(out, np.ndarray):
        raise TypeError(f"out must be a numpy array, got {type(out).__name__}")
    if out.dtype != np.complex128:
        raise ValueError(f"out must be complex128, got {out.dtype}")
    if out.shape != shape:
        raise ValueError(f"out has shape {out.shape}; the hybrid model is {shape}")
    if not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError("out must be C-contiguous and writeable")
    if any(x is not None and np.may_share_memory(out, x) for x in inputs):
        raise ValueError("out shares memory with an input (the numerical model, the overlay or the weights)")


def _mix(Y: np.ndarray, ob: np.ndarray, ib: np.ndarray, ov: np.ndarray, kind: str, sw: np.ndarray | None,
         red_comp: int, red_eq: int, rows: np.ndarray | None, cols: np.ndarray | None,
         threads: int | None, out: np.ndarray | None = None) -> np.ndarray:
    """``Y_SEMM[rows, cols]`` (None: all) in one fused Rust pass over the
    lines (``fbsfast-core``'s ``hybrid``): the operators are formed per line
    from ``Y`` itself, ``D = Y[b_o, b_i] − Y_ov`` included."""
    nf, no, ni = Y.shape
    rows = np.arange(no) if rows is None else np.asarray(rows)
    cols = np.arange(ni) if cols is None else np.asarray(cols)

    def opts(red: int) -> SolveOptions:
        return solve_options(None, trunc=red or None, mode="remove" if red else None, threads=threads)

    w = None if sw is None else np.ascontiguousarray(sw, dtype=float)
    return _core.semm(readable(Y), readable(ov), _idx(ob), _idx(ib), _idx(rows), _idx(cols),
                      "basic" if kind == "basic" else "fully-extend", w, opts(red_comp), opts(red_eq), out)


def _idx(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


def _check_reductions(kind: str, rc: int, re: int, n_bo: int, n_bi: int, Y: np.ndarray) -> None:
    if kind != "fully-extend-svd":
        return
    k_comp, k_eq = min(n_bo, Y.shape[2]), min(Y.shape[1], n_bi)
    if rc > k_comp:
        raise ValueError(f"red_comp={rc} drops more singular values than the compatibility operator "
                         f"Y_par[b_o, :] ({n_bo} x {Y.shape[2]}) has ({k_comp})")
    if re > k_eq:
        raise ValueError(f"red_eq={re} drops more singular values than the equilibrium operator "
                         f"Y_par[:, b_i] ({Y.shape[1]} x {n_bi}) has ({k_eq})")


# --------------------------------------------------------------------- SEMM
def semm(numerical: Any, overlay: FRF, *, kind: str = "fully-extend", red_comp: int = 0, red_eq: int = 0,
         weights: Any = None, outputs: Any = None, inputs: Any = None, semm_type: str | None = None,
         threads: int | None = None, out: np.ndarray | None = None) -> FRF:
    """System Equivalent Model Mixing: the hybrid FRF of a numerical model and a measured overlay.

    Parameters
    ----------
    numerical : FRF, ModalModel, ComplexModalModel or MCKModel
        The numerical model. An FRF must have the overlay's lines and
        quantity; a model is synthesised on the overlay's lines, on
        ``outputs`` × ``inputs`` (default: every DoF of the model; the
        overlay's DoFs are added where missing).
    overlay : FRF
        The measured FRFs: its outputs (channels) must be outputs of the
        numerical model and its inputs (impacts) inputs of it.
    kind : {"basic", "fully-extend", "fully-extend-svd"}
        The SEMM type (module text). ``"extended"`` is accepted for
        ``"fully-extend"``.
    red_comp, red_eq : int
        ``kind="fully-extend-svd"`` only: the numbers of the *smallest*
        singular values of the compatibility operator ``Y_par[b_o, :]`` and
        of the equilibrium operator ``Y_par[:, b_i]`` dropped from their
        pseudo-inverses on every line (0: none, the plain fully extended
        result).
    weights : (n_lines, n_overlay_channels) array_like, optional
        Per-line channel weights ``≥ 0`` (``(n_overlay_channels,)`` for the
        same on every line): the compatibility equations of channel ``j`` on
        line ``k`` are scaled by ``√w[k, j]``. Constant weights give the
        unweighted result exactly; a zero weight removes the channel on that
        line (a line with every weight zero keeps the numerical model).
    outputs, inputs : sequence of str, optional
        For a model ``numerical``: the DoFs to synthesise (see above).
    semm_type : str, optional
        pyFBS's name for ``kind``.
    threads : int, optional
        Worker threads of the kernels.
    out : ndarray, optional
        A C-contiguous complex128 array of the result's shape
        ``(n_lines, n_outputs, n_inputs)`` to write the hybrid model into,
        as numpy's ``out=``: repeated SEMMs of a large model (weight or
        overlay studies) then reuse one buffer instead of new memory every
        call. The returned FRF holds it (no copy). It must not share memory
        with the inputs.

    Returns
    -------
    FRF
        The hybrid model on the numerical model's outputs × inputs and the
        overlay's lines; an FRF like any other (e.g. a substructure of an
        :class:`~fbsfast.Assembly`).

    Raises
    ------
    ValueError
        An overlay DoF that is not in the numerical model (named), lines or
        quantities that differ, weights of the wrong shape, negative or not
        finite (the line and channel named), or a truncation larger than
        the operator.
    """
    return _hybrid(numerical, overlay, kind, red_comp, red_eq, weights, outputs, inputs, semm_type, threads, out=out)


def _hybrid(numerical: Any, overlay: Any, kind: str, red_comp: Any, red_eq: Any, weights: Any, outputs: Any,
            inputs: Any, semm_type: str | None, threads: int | None, want_rows: Sequence[str] | None = None,
            want_cols: Sequence[str] | None = None, out: np.ndarray | None = None) -> FRF:
    """:func:`semm` on the rows ``want_rows`` × columns ``want_cols`` of the
    hybrid model only (None: all) — the core computes no other entry."""
    kind = _kind(kind, semm_type)
    rc, re = _reductions(kind, red_comp, red_eq)
    ov = _overlay(overlay)
    num = _numerical_frf(numerical, ov, outputs, inputs, threads)
    ob, ib = _positions(num, ov)
    sw = _root_weights(weights, num.n_lines, ov.outputs)
    Y = num.data
    _check_reductions(kind, rc, re, ob.size, ib.size, Y)
    rows = None if want_rows is None else num.output_index(want_rows)
    cols = None if want_cols is None else num.input_index(want_cols)
    shape = (Y.shape[0], Y.shape[1] if rows is None else len(rows), Y.shape[2] if cols is None else len(cols))
    _check_out(out, shape, (Y, ov.data, sw))
    out = _mix(Y, ob, ib, ov.data, kind, sw, rc, re, rows, cols, threads, out)
    # the labels as FRF.sel gives them (canonical: a reversed label names the same DoF)
    outs = num.outputs if rows is None else tuple(num.outputs[i] for i in rows)
    ins = num.inputs if cols is None else tuple(num.inputs[i] for i in cols)
    return FRF.from_validated(num.freq, out, outs, ins, num.quantity)


def expand(numerical: Any, measured: FRF, outputs: Any = None, *, kind: str = "fully-extend", **options: Any) -> FRF:
    """Expand measured FRFs to unmeasured DoFs by SEMM.

    The hybrid model of :func:`semm` at ``outputs`` (default: every output
    of the numerical model) and the measured inputs: the measurement where it
    was taken, the numerical model's dynamics mixed with it elsewhere.

    Parameters
    ----------
    numerical : FRF or model
        As in :func:`semm`.
    measured : FRF
        The overlay.
    outputs : sequence of str, optional
        The DoFs wanted (each an output of the numerical model).
    kind : str
        The SEMM type, as in :func:`semm` (default fully extended: every
        numerical DoF takes part).
    **options
        The other keywords of :func:`semm` (``weights``, ``red_comp``,
        ``red_eq``, ``threads``; for a model ``outputs``/``inputs`` are the
        DoFs synthesised: pass ``model_outputs=``/``model_inputs=``).

    Returns
    -------
    FRF
        ``outputs`` × the measured inputs.
    """
    mo, mi = options.pop("model_outputs", None), options.pop("model_inputs", None)
    unknown = set(options) - {"weights", "red_comp", "red_eq", "threads", "semm_type"}
    if unknown:
        raise TypeError(f"expand() got unexpected keyword arguments {sorted(unknown)}")
    ov = _overlay(measured)
    want = None if outputs is None else [outputs] if isinstance(outputs, str) else list(outputs)
    # only the wanted rows × the measured inputs are computed (by the core)
    return _hybrid(numerical, ov, kind, options.get("red_comp", 0), options.get("red_eq", 0), options.get("weights"),
                   mo, mi, options.get("semm_type"), options.get("threads"), want, list(ov.inputs))


# --------------------------------------------------------------------- consistency
def _coherence(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """pyFBS's coherence criterion of two FRFs, entry by entry:
    ``|x + y|² / (2 (|x|² + |y|²))`` (1 when equal, 0.5 when one is zero)."""
    num = np.abs(x + y) ** 2
    den = 2 * (np.abs(x) ** 2 + np.abs(y) ** 2)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)


def _frac(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """FRAC over the lines (axis 0): ``|Σ x̄ y|² / (Σ|x|² Σ|y|²)``."""
    num = np.abs(np.sum(np.conj(x) * y, axis=0)) ** 2
    den = np.sum(np.abs(x) ** 2, axis=0) * np.sum(np.abs(y) ** 2, axis=0)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)


@dataclass(frozen=True)
class ConsistencyReport:
    """The leave-one-channel-out check of an overlay (:func:`consistency`).

    Attributes
    ----------
    channels : tuple of str
        The overlay channels, in order.
    coherence : (n_channels,) ndarray
        Coherence criterion between each channel's measured FRFs and the
        SEMM prediction made without it, averaged over lines and impacts.
    frac : (n_channels,) ndarray
        FRAC of the same pair, averaged over the impacts (blind to a sign or
        scale error of a channel; the coherence criterion is not).
    coherence_lines : (n_lines, n_channels) ndarray
        The coherence averaged over the impacts only, per line.
    predicted : FRF
        The predictions: the overlay's channels × impacts, each channel from
        the SEMM without it.
    criterion : {"coherence", "frac"}
        The value compared with ``threshold``.
    threshold : float
        Channels whose criterion is below it are flagged.
    removed : tuple of str or None
        With ``iterate=True``: the channels left out one at a time, worst
        first, until the rest passed; None otherwise.
    """

    channels: tuple[str, ...]
    coherence: np.ndarray
    frac: np.ndarray
    coherence_lines: np.ndarray
    predicted: FRF
    criterion: str
    threshold: float
    removed: tuple[str, ...] | None = None

    @property
    def values(self) -> np.ndarray:
        """The criterion per channel."""
        return self.coherence if self.criterion == "coherence" else self.frac

    @property
    def flagged(self) -> tuple[str, ...]:
        """The bad channels: ``removed`` with ``iterate=True``, else the
        channels below the threshold in the pass with every channel, worst
        first."""
        if self.removed is not None:
            return self.removed
        v = self.values
        order = np.argsort(v, kind="stable")
        return tuple(self.channels[j] for j in order if v[j] < self.threshold)

    @property
    def ok(self) -> bool:
        """No channel flagged."""
        return not self.flagged

    def table(self) -> str:
        """One line per channel: coherence, FRAC, flagged."""
        w = max(len(c) for c in self.channels)
        rows = [f"{'channel':<{w}}  coherence   FRAC  {self.criterion} < {self.threshold:g}"]
        bad = set(self.flagged)
        for j, c in enumerate(self.channels):
            flag = "BAD" if c in bad else ""
            rows.append(f"{c:<{w}}  {self.coherence[j]:9.4f}  {self.frac[j]:5.3f}  {flag}")
        return "\n".join(rows)

    def __repr__(self) -> str:
        return (f"ConsistencyReport({len(self.channels)} channels, {len(self.flagged)} flagged "
                f"({self.criterion} < {self.threshold:g}): {list(self.flagged)})")


def _leave_one_out(Y: np.ndarray, ob: np.ndarray, ib: np.ndarray, meas: np.ndarray, kind: str,
                   sw: np.ndarray | None, rc: int, re: int, threads: int | None) -> np.ndarray:
    """Each channel's FRFs at the impacts predicted by the SEMM without it, ``(n_lines, n_ch, n_imp)``."""
    D = Y[:, ob][:, :, ib] - meas
    n = ob.size
    pred = np.empty(meas.shape, dtype=complex)
    if kind != "basic":
        comp = Y[:, ob, :]
        dp = kernel(D, Y[:, :, ib], Y[:, :, ib], **_opts(re, threads))     # D Y_par[:, b_i]⁺ Y_par[:, b_i], once
        if sw is not None:
            comp, dp = comp * sw[:, :, None], dp * sw[:, :, None]
    for j in range(n):                                                     # over channels, not lines
        keep = np.delete(np.arange(n), j)
        row = ob[j:j + 1]
        if kind == "basic":
            s = None if sw is None else sw[:, keep]
            pred[:, j, :] = _mix(Y, ob[keep], ib, meas[:, keep], kind, s, 0, 0, row, ib, threads)[:, 0, :]
        else:
            corr = kernel(Y[:, row, :], comp[:, keep], dp[:, keep], **_opts(rc, threads))
            pred[:, j, :] = Y[:, ob[j], ib] - corr[:, 0, :]
    return pred


def consistency(numerical: Any, overlay: FRF, *, kind: str = "fully-extend", threshold: float = 0.9,
                criterion: str = "coherence", iterate: bool = False, red_comp: int = 0, red_eq: int = 0,
                weights: Any = None, outputs: Any = None, inputs: Any = None, semm_type: str | None = None,
                threads: int | None = None) -> ConsistencyReport:
    """Leave-one-channel-out consistency of an overlay (pyFBS's ``identification_algorithm``, ``axis=0``).

    For each overlay channel: the SEMM of the numerical model with the
    overlay *without* that channel predicts the channel's FRFs at the
    overlay's impacts; a channel that the others and the numerical model do
    not explain (a sensor mounted the wrong way round, a loose sensor, a
    swapped cable) has a low coherence/FRAC between prediction and
    measurement.

    Parameters
    ----------
    numerical, overlay, kind, red_comp, red_eq, weights, outputs, inputs, semm_type, threads
        As in :func:`semm` (``red_comp`` must fit the operator with one
        channel fewer).
    threshold : float
        Flag channels whose criterion is below it (0 < threshold ≤ 1).
    criterion : {"coherence", "frac"}
        What the threshold applies to.
    iterate : bool
        A bad channel also spoils the predictions of the others (it is in
        their overlays), so more channels than the bad ones can fall below
        the threshold. ``True`` flags the worst channel below the threshold,
        leaves it out and checks the rest again, until every remaining
        channel passes (or two are left): ``flagged`` are the channels left
        out, in that order.

    Returns
    -------
    ConsistencyReport
        Per-channel coherence and FRAC and the predictions of the pass with
        every channel, and the flagged channels.

    Notes
    -----
    One SEMM per channel, each a batched kernel call over all lines (the
    loop is over channels, never lines). For the fully extended types the
    equilibrium factor ``D Y_par[:, b_i]⁺ Y_par[:, b_i]`` is computed once
    per pass and its rows reused.
    """
    kind = _kind(kind, semm_type)
    rc, re = _reductions(kind, red_comp, red_eq)
    if criterion not in ("coherence", "frac"):
        raise ValueError(f"criterion must be 'coherence' or 'frac', got {criterion!r}")
    thr = float(threshold)
    if not 0 < thr <= 1:
        raise ValueError(f"threshold must be in (0, 1], got {threshold!r}")
    ov = _overlay(overlay)
    if len(ov.outputs) < 2:
        raise ValueError("the consistency check leaves one channel out: the overlay needs at least 2 channels")
    num = _numerical_frf(numerical, ov, outputs, inputs, threads)
    ob, ib = _positions(num, ov)
    sw = _root_weights(weights, num.n_lines, ov.outputs)
    Y = num.data
    _check_reductions(kind, rc, re, ob.size - 1, ib.size, Y)
    active = np.arange(ob.size)
    removed: list[str] = []
    first = None
    while True:
        s = None if sw is None else sw[:, active]
        meas = ov.data[:, active]
        pred = _leave_one_out(Y, ob[active], ib, meas, kind, s, rc, re, threads)
        coh_lines = _coherence(meas, pred).mean(axis=2)
        coh, frac = coh_lines.mean(axis=0), _frac(meas, pred).mean(axis=1)
        if first is None:
            first = (coh, frac, coh_lines, pred)
            if not iterate:
                break
        v = coh if criterion == "coherence" else frac
        worst = int(np.argmin(v))
        if v[worst] >= thr or active.size <= 2 or (rc and active.size - 2 < rc):
            break
        removed.append(ov.outputs[active[worst]])
        active = np.delete(active, worst)
    coh, frac, coh_lines, pred = first
    predicted = FRF.from_validated(ov.freq, pred, ov.outputs, ov.inputs, ov.quantity)
    return ConsistencyReport(ov.outputs, coh, frac, coh_lines, predicted, criterion, thr,
                             tuple(removed) if iterate else None)


# --------------------------------------------------------------------- SEREP
def _matrix(a: Any, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if not np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_:
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"{name} must be a (n_dofs, n_modes) matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} is not finite")
    return arr


def serep(shapes_full: Any, measured_dofs: Any, measured_shapes: Any, *, dofs_full: Sequence[str] | None = None,
          return_transform: bool = False, threads: int | None = None) -> Any:
    """SEREP expansion of measured mode shapes to every DoF of a numerical model.

    ``T = Φ Φ_m⁺`` (``Φ`` the numerical shapes on all DoFs, ``Φ_m`` their rows
    at the measured DoFs) maps the measured shapes ``Φ_x`` onto the
    numerical model's mode space: ``Φ_expanded = T Φ_x`` (one call of the
    kernel ``Φ · Φ_m⁺ · Φ_x``). At the measured DoFs the result is ``Φ_x``
    projected on the span of ``Φ_m`` (``Φ_x`` itself where it lies in it).

    Parameters
    ----------
    shapes_full : (n_dofs, n_modes) array_like or ModalModel
        The numerical mode shapes (a ModalModel gives its shapes and DoF labels).
    measured_dofs : sequence of str or of int
        The measured DoFs: labels (of ``dofs_full`` or the model) or row indices.
    measured_shapes : (n_measured, n_shapes) array_like
        The measured shapes, one row per measured DoF, in that order.
    dofs_full : sequence of str, optional
        Labels of the rows of an array ``shapes_full``.
    return_transform : bool
        Also return ``T`` ``(n_dofs, n_measured)``.
    threads : int, optional

    Returns
    -------
    (n_dofs, n_shapes) ndarray (real when every input is real), and ``T``.

    Notes
    -----
    With fewer measured DoFs than modes (``Φ_m`` wide) the expansion is not
    unique and the pseudo-inverse gives the minimum-norm one; keep the
    numerical modes to those the measurement observes.
    """
    if hasattr(shapes_full, "shapes") and hasattr(shapes_full, "dofs"):
        labels = list(shapes_full.dofs)
        phi = _matrix(shapes_full.shapes, "shapes_full")
    else:
        phi = _matrix(shapes_full, "shapes_full")
        labels = None if dofs_full is None else list(dofs_full)
        if labels is not None and len(labels) != phi.shape[0]:
            raise ValueError(f"dofs_full has {len(labels)} labels for {phi.shape[0]} rows of shapes_full")
    x = _matrix(measured_shapes, "measured_shapes")
    md = [measured_dofs] if isinstance(measured_dofs, (str, int, np.integer)) else list(measured_dofs)
    if md and all(isinstance(v, str) for v in md):
        if labels is None:
            raise ValueError("measured_dofs are labels: give dofs_full= (the labels of the rows of shapes_full)")
        idx = dofs.index_of(labels, md, "measured DoF")
    elif all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in md):
        idx = np.asarray(md, dtype=np.intp)
        if idx.size and (idx.min() < 0 or idx.max() >= phi.shape[0]):
            raise ValueError(f"measured_dofs must be row indices in [0, {phi.shape[0]}), got {md}")
    else:
        raise ValueError("measured_dofs must be DoF labels or row indices")
    if len(set(idx.tolist())) != idx.size or idx.size == 0:
        raise ValueError("measured_dofs must be distinct and not empty")
    if x.shape[0] != idx.size:
        raise ValueError(f"measured_shapes has {x.shape[0]} rows for {idx.size} measured DoFs")
    real = not (np.iscomplexobj(phi) or np.iscomplexobj(x))
    phi_m = phi[idx]
    out = kernel(phi, phi_m, x, threads=threads)
    if real:
        out = out.real.copy()
    if not return_transform:
        return out
    T = kernel(phi, phi_m, np.eye(idx.size), threads=threads)
    return out, (T.real.copy() if real else T)
