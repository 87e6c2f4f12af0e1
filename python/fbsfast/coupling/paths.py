"""Transfer path analysis of a coupled model (eqs. 4.4, 4.7–4.11).

From one factorisation of the interface matrix per line,
:meth:`fbsfast.Assembly.forces` gives the interface forces per unit input
``λ = Cc⁺ (Bu Y)[:, Q]`` and the terms ``x = (Y Bfᵀ)[R, :]``, ``Y[R, Q]`` of
the coupled FRF ``Y_C = Y[R, Q] − x λ``. This module turns them into what an
NVH engineer reads:

- interface force transmissibility (eqs. 4.7–4.11) and interface forces for
  an input spectrum;
- path contributions to an output — the terms of ``x λ f`` split by
  interface pair and by connection — ranked by RMS;
- operating responses to input spectra or an input PSD matrix (forces or
  imposed motions), and their band RMS.

Every function takes the solve options of :meth:`fbsfast.Assembly.couple`
(:class:`fbsfast.SolveOptions`, or its fields as keyword arguments).

Signs: ``λ_k`` is the force the connection applies on the pair's second DoF
(``−λ_k`` on the first); the thesis' ``R = −Cc⁻¹ H_A[ca, ia]`` is ``−λ``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..data._arrays import as_array, check_finite_small
from ..data._scaled import rms as scaled_rms
from ..data.bands import band_rms
from ..data.frf import FRF
from ..linalg import kernel

if TYPE_CHECKING:  # annotations only: Assembly's methods call this module
    from .assembly import Assembly

__all__ = ["PathContributions", "transmissibility", "interface_forces", "path_contributions", "response",
           "motion_transmissibility", "response_psd", "band_rms"]


@dataclass(frozen=True)
class PathContributions:
    """Contributions to the response of one output.

    ``by_pair`` ``(n_lines, n_pairs)`` and ``by_connection`` ``(n_lines,
    n_connections)`` sum, with ``direct`` (the output's own response to the
    inputs when it is on the loaded substructure), to ``total``.
    ``ranking`` lists the connections by RMS contribution over the lines,
    largest first: ``(name, rms, share of the sum of the RMS)``.
    """

    freq: np.ndarray
    output: str
    total: np.ndarray
    direct: np.ndarray
    by_pair: np.ndarray
    pair_labels: list[str]
    by_connection: np.ndarray
    connection_names: list[str]
    ranking: list[tuple[str, float, float]] = field(default_factory=list)

    def table(self) -> str:
        rows = [f"{'rank':>4}  {'connection':<24} {'RMS':>12} {'share':>7}"]
        for i, (nm, rms, share) in enumerate(self.ranking, 1):
            rows.append(f"{i:>4}  {nm:<24} {rms:12.4e} {share:7.1%}")
        return "\n".join(rows)


def transmissibility(asm: Assembly, inputs: Sequence[str] | str, **options: Any) -> FRF:
    """Interface force transmissibility (eqs. 4.7–4.11): the force ``λ`` in
    every connected pair per unit input, an FRF whose outputs are the pairs
    (``connection:a>b``)."""
    _, in_names = asm.dof_indices(inputs, "input")
    lam, _, _, _ = asm.forces(in_names, **options)
    return FRF.from_validated(asm.freq, lam, tuple(asm.pair_labels), tuple(in_names), "receptance")


def interface_forces(asm: Assembly, inputs: Sequence[str] | str, spectrum: Any, **options: Any) -> np.ndarray:
    """The force ``λ`` in every pair, ``(n_lines, n_pairs)``, for the input
    force spectra ``spectrum`` ``(n_lines, n_inputs)``."""
    lam, _, _, _ = asm.forces(inputs, **options)
    f = _spectrum(spectrum, lam.shape[0], lam.shape[2])
    with np.errstate(over="ignore", invalid="ignore"):   # refused below
        out = np.einsum("kmq,kq->km", lam, f)
    return _representable(out, "the interface forces", "spectrum")


def path_contributions(asm: Assembly, output: str, inputs: Sequence[str] | str, spectrum: Any,
                       **options: Any) -> PathContributions:
    """Split the response of ``output`` to the input spectra into the direct
    part and one contribution per interface pair and connection (eq. 4.4
    split by path), ranked by RMS."""
    qual = asm.dof_indices([output], "output")[1][0]
    lam, x, d, _ = asm.forces(inputs, outputs=[qual], **options)
    f = _spectrum(spectrum, lam.shape[0], lam.shape[2])
    with np.errstate(over="ignore", invalid="ignore"):
        by_pair = _representable(-x[:, 0, :] * np.einsum("kmq,kq->km", lam, f), "the path contributions", "spectrum")
    direct = np.einsum("kq,kq->k", d[:, 0, :], f)
    total = direct + by_pair.sum(axis=1)
    names = [c.name for c in asm.connections]
    sizes = [len(c.a_dofs) for c in asm.connections]
    by_conn = np.stack([s.sum(axis=1) for s in np.split(by_pair, np.cumsum(sizes)[:-1], axis=1)], axis=1)
    rms = scaled_rms(by_conn, axis=0)  # |·|² over- or underflows beyond 1e±154
    order = np.argsort(-rms)
    tot = rms.sum() or 1.0
    ranking = [(names[i], float(rms[i]), float(rms[i] / tot)) for i in order]
    return PathContributions(asm.freq, qual, total, direct, by_pair, asm.pair_labels, by_conn, names, ranking)


def response(asm: Assembly, outputs, inputs, spectrum: Any, **options: Any) -> np.ndarray:
    """Output spectra ``(n_lines, n_outputs)`` for input spectra
    ``(n_lines, n_inputs)`` (``Y_C f`` per line)."""
    H = asm.couple(outputs, inputs, **options).data
    f = _spectrum(spectrum, H.shape[0], H.shape[2])
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.einsum("kpq,kq->kp", H, f)
    return _representable(out, "the output spectra", "spectrum")


def motion_transmissibility(asm: Assembly, outputs, inputs, **options: Any) -> FRF:
    """Outputs per unit *motion* imposed at the inputs (e.g. a road
    displacement at the tyre patch): ``T = Y_C[o, i] · Y_C[i, i]⁺``, the
    forces at the inputs that produce that motion, applied. The inputs must
    also be outputs (their driving-point FRFs are needed)."""
    Hoi = asm.couple(outputs, inputs, **options)
    Hii = asm.couple(inputs, inputs, **options)
    q = Hii.data.shape[1]
    opts = options.get("options")
    threads = options.get("threads") or (opts.threads if opts is not None else None)
    T = kernel(Hoi.data, Hii.data, np.eye(q, dtype=complex), threads=threads)
    return FRF.from_validated(asm.freq, T, Hoi.outputs, Hoi.inputs, asm.quantity)


def response_psd(asm: Assembly, outputs, inputs, psd: Any, *, excitation: str = "force",
                 **options: Any) -> np.ndarray:
    """Output PSD matrices ``S_x = H S_in Hᴴ`` per line, ``(n_lines, p, p)``,
    for an input PSD matrix ``(n_lines, q, q)`` (or ``(n_lines, q)``
    uncorrelated inputs): forces (``H = Y_C``), or ``excitation="motion"``
    for imposed motions such as a road displacement PSD at the tyre patches
    (``H`` = :func:`motion_transmissibility`)."""
    if excitation not in ("force", "motion"):
        raise ValueError(f"excitation must be 'force' or 'motion', got {excitation!r}")
    H = (asm.couple(outputs, inputs, **options) if excitation == "force"
         else motion_transmissibility(asm, outputs, inputs, **options)).data
    nf, p, q = H.shape
    S = as_array(psd, "psd")
    check_finite_small(S, "psd")
    if S.shape == (nf, q):
        S = S[:, :, None] * np.eye(q)[None]
    if S.shape != (nf, q, q):
        raise ValueError(f"psd has shape {S.shape}, expected ({nf}, {q}, {q}) or ({nf}, {q})")
    with np.errstate(over="ignore", invalid="ignore"):
        out = H @ S @ H.conj().transpose(0, 2, 1)
    return _representable(out, "the output PSD", "psd")


def _representable(out: np.ndarray, what: str, arg: str) -> np.ndarray:
    """``out`` computed from finite data, or a ValueError where it left float64's range."""
    bad = ~np.isfinite(out)
    if bad.any():
        line = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{what} overflow float64 (beyond about 1.8e308) on line {line}, from finite FRFs and "
                         f"{arg}: give {arg} or the FRFs in other units")
    return out


def _spectrum(spectrum: Any, nf: int, q: int) -> np.ndarray:
    f = as_array(spectrum, "spectrum")
    check_finite_small(f, "spectrum")
    if f.ndim == 1 and q == 1 and f.shape == (nf,):
        f = f[:, None]
    if f.shape != (nf, q):
        raise ValueError(f"spectrum has shape {f.shape}, expected (n_lines, n_inputs) = ({nf}, {q})")
    return f
