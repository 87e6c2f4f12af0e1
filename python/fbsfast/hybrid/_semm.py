"""System Equivalent Model Mixing (the method: the package docstring):
:func:`semm`, :func:`expand`, and what every SEMM shares — its checked inputs
(the type, the truncations, the overlay, the numerical model on the overlay's
lines, the weights) and the one fused Rust pass over the lines (:func:`mix`),
which the consistency check runs too."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import _core
from ..data import dofs
from ..data._arrays import readable
from ..data.frf import FRF
from ..data.options import SolveOptions, solve_options

#: SEMM types (pyFBS's ``semm_type`` names; ``"extended"`` is pyFBS's alias of fully extended)
KINDS = ("basic", "fully-extend", "fully-extend-svd")
_ALIASES = {"basic": "basic", "fully-extend": "fully-extend", "extended": "fully-extend",
            "fully-extend-svd": "fully-extend-svd"}


# --------------------------------------------------------------------- inputs
def semm_kind(kind: str, semm_type: str | None) -> str:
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


def reductions(kind: str, red_comp: Any, red_eq: Any) -> tuple[int, int]:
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


def numerical_frf(numerical: Any, overlay: FRF, outputs: Any, inputs: Any, threads: int | None) -> FRF:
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


def checked_overlay(overlay: Any) -> FRF:
    if not isinstance(overlay, FRF):
        raise ValueError(f"overlay must be an fbsfast.FRF (the measured FRFs), got {type(overlay).__name__}")
    if overlay.is_partial:
        o, i = overlay.missing()[0]
        raise ValueError(f"the overlay is a partial FRF (entry {o!r}/{i!r} missing): measure it or select the "
                         "complete part with overlay.sel(...)")
    return overlay


def overlay_positions(numerical: FRF, overlay: FRF) -> tuple[np.ndarray, np.ndarray]:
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


def root_weights(weights: Any, n_lines: int, channels: Sequence[str]) -> np.ndarray | None:
    """``√(w / max_line w)`` as ``(n_lines, n_channels)``, or None where every line is uniform.

    Normalising by each line's largest weight leaves the weighted least-squares
    fit unchanged and makes a uniform line's factors exactly 1, so constant
    weights give the unweighted numbers exactly."""
    if weights is None:
        return None
    try:
        w = np.asarray(weights)
        if np.iscomplexobj(w):    # numpy's cast would keep the real part with only a ComplexWarning
            if np.any(w.imag != 0):
                raise TypeError
            w = w.real
        w = np.asarray(w, dtype=float)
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


def mix(Y: np.ndarray, ob: np.ndarray, ib: np.ndarray, ov: np.ndarray, kind: str, sw: np.ndarray | None,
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


def check_reductions(kind: str, rc: int, re: int, n_bo: int, n_bi: int, Y: np.ndarray) -> None:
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
    kind = semm_kind(kind, semm_type)
    rc, re = reductions(kind, red_comp, red_eq)
    ov = checked_overlay(overlay)
    num = numerical_frf(numerical, ov, outputs, inputs, threads)
    ob, ib = overlay_positions(num, ov)
    sw = root_weights(weights, num.n_lines, ov.outputs)
    Y = num.data
    check_reductions(kind, rc, re, ob.size, ib.size, Y)
    rows = None if want_rows is None else num.output_index(want_rows)
    cols = None if want_cols is None else num.input_index(want_cols)
    shape = (Y.shape[0], Y.shape[1] if rows is None else len(rows), Y.shape[2] if cols is None else len(cols))
    _check_out(out, shape, (Y, ov.data, sw))
    out = mix(Y, ob, ib, ov.data, kind, sw, rc, re, rows, cols, threads, out)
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
    ov = checked_overlay(measured)
    want = None if outputs is None else [outputs] if isinstance(outputs, str) else list(outputs)
    # only the wanted rows × the measured inputs are computed (by the core)
    return _hybrid(numerical, ov, kind, options.get("red_comp", 0), options.get("red_eq", 0), options.get("weights"),
                   mo, mi, options.get("semm_type"), options.get("threads"), want, list(ov.inputs))
