"""Residues from measured FRFs for given poles: least-squares frequency domain (LSFD).

For the poles ``λ_r`` (continuous time, rad/s, ``Re λ_r < 0``, the
positive-frequency one of each conjugate pair) the receptance of a real
structure is the pole-residue model (Heylen, Lammens & Sas, *Modal Analysis
Theory and Testing*, eq. 2.2.42; Peeters et al. 2004, the LSFD step of
PolyMAX; the thesis' eqs. 4.42–4.43 with ``R_r = ψ_r χ_rᵀ / a_r``)

    H(ω) = Σ_r [ R_r / (iω − λ_r) + R_r* / (iω − λ_r*) ] + UR − LR / ω²,

with ``UR`` the upper residual (the static contribution of the modes above
the band: the ``[R₀]`` of the thesis' static compensation, eqs. 4.46–4.48)
and ``LR`` the lower residual (the residual inertia of the modes below it,
rigid-body modes included: a mode far below contributes ``−φφᵀ/ω²``), both
real. A mobility or an accelerance is the same model times ``(iω)`` or
``(iω)²``, residual terms included. The unknowns enter linearly, so with the
poles fixed one least-squares problem gives them all:

- without participation factors, the residue matrices ``R_r`` and the
  residuals of every output × input entry share one real basis (its real
  and imaginary parts stacked): one pseudo-inverse and one GEMM over ``n_outputs · n_inputs``
  right-hand sides; each ``R_r`` is then factorised to rank one by its SVD,
  ``R_r ≈ σ u vᵀ``: the shape ``ψ_r = u √σ`` at the outputs and the
  participation ``L_r = v √σ`` at the inputs (``R_r = ψ_r L_rᵀ``);
- with participation factors ``L`` (``n_modes × n_refs``, e.g. PolyMAX's
  modal participation vectors), ``R_r = ψ_r L_rᵀ`` and the unknowns are the
  shapes ``ψ_r`` and the residuals of each input: the basis, over lines and
  inputs, is shared by all outputs — one pseudo-inverse and one GEMM over the ``n_outputs``
  right-hand sides.

The identified :class:`~fbsfast.ComplexModalModel` has the DoFs of the
outputs and of the inputs, ``H = Σ ψ_r χ_rᵀ / a_r (iω − λ_r)`` over both poles
of each pair, ``a_r = 1``: the right shapes ``ψ_r`` at the outputs, the left
``χ_r`` at the inputs, scaled so that ``ψ_r ≈ χ_r`` at the driving points
(reciprocity, Maxwell–Betti: ``H = Hᵀ`` for a symmetric structure), which also
gives the right shape at an input that is not an output and the left one at
an output that is not an input. It reproduces every measured entry
(:meth:`LSFD.frf` adds the residual terms) and synthesises, couples in an
:class:`~fbsfast.Assembly` and writes like any other model's FRF.

Real (normal) modes on request, :meth:`LSFD.normal_modes`: the
proportionally damped approximation. For modal viscous damping the
receptance is ``Σ φ_r φ_rᵀ / (ω_r² − ω² + 2iζ_rω_rω)`` (eq. 4.41), whose
residue at ``λ_r = −ζ_rω_r + iω_d`` is ``φ_r φ_rᵀ / (2iω_d)``; so
``φ_r φ_rᵀ ≈ Re(2iω_d R_r)`` (exact for a proportionally damped structure,
the imaginary part dropped otherwise), factorised to rank one and scaled
to be symmetric at the driving points: mass-normalised modes with
``ω_r = |λ_r|`` and ``ζ_r = −Re λ_r / |λ_r|``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..data.frf import FRF, QUANTITIES
from ..models.damping import ModalViscous
from ..models.modal import ComplexModalModel, ModalModel, frequency_lines, quantity_factor

__all__ = ["LSFD", "lsfd", "check_poles"]


def check_poles(poles: Any, what: str = "poles") -> np.ndarray:
    """``poles`` as a 1-D complex array of stable, oscillating poles, one per
    mode (``Re λ < 0``, ``Im λ > 0``), distinct; a ``ValueError`` naming the
    first one that is not."""
    try:
        lam = np.asarray(poles, dtype=complex)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be complex numbers (rad/s), got {poles!r}") from None
    lam = np.atleast_1d(lam)
    if lam.ndim != 1 or lam.size == 0:
        raise ValueError(f"{what} must be a non-empty 1-D array of poles (rad/s), got shape {lam.shape}")
    for bad, why in ((~np.isfinite(lam), "is not finite"),
                     (lam.real >= 0, "is not stable (Re λ >= 0)"),
                     (lam.imag <= 0, "is not the positive-frequency pole of a pair (Im λ <= 0; give "
                                     "one pole per mode, its conjugate is implied)")):
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{what}[{r}] = {lam[r]:.6g} {why}")
    d = np.abs(lam[:, None] - lam[None, :]) <= 1e-12 * np.abs(lam)[:, None]
    np.fill_diagonal(d, False)
    if d.any():
        i, j = (int(x) for x in np.argwhere(d)[0])
        raise ValueError(f"{what}[{i}] and {what}[{j}] are the same pole ({lam[i]:.6g}): the residues of a "
                         "repeated pole are not separable (give it once)")
    return lam


def _participation(L: Any, n_modes: int, n_inputs: int) -> np.ndarray:
    try:
        P = np.asarray(L, dtype=complex)
    except (TypeError, ValueError):
        raise ValueError(f"participation must be a complex (n_modes, n_inputs) array, got {L!r}") from None
    if P.shape != (n_modes, n_inputs):
        raise ValueError(f"participation has shape {P.shape}, expected (n_modes, n_inputs) = ({n_modes}, {n_inputs})")
    if not np.all(np.isfinite(P)):
        r, j = (int(x) for x in np.argwhere(~np.isfinite(P))[0])
        raise ValueError(f"participation is not finite (mode {r}, input {j})")
    zero = np.flatnonzero(np.abs(P).max(axis=1) == 0)
    if zero.size:
        raise ValueError(f"participation of mode {int(zero[0])} is zero at every input: its shape is not "
                         "identifiable")
    return P


def _checked_frf(frf: Any) -> FRF:
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be an fbsfast.FRF, got {type(frf).__name__}")
    if frf.quantity not in QUANTITIES:
        raise ValueError(f"frf is a {frf.quantity!r}: LSFD fits receptances, mobilities or accelerances")
    frf.require(what="lsfd")
    frf.require_finite()
    return frf


def _pole_terms(omega: np.ndarray, lam: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The columns of ``Re R`` and ``Im R`` of each pole pair, ``(n_lines, m)``:
    ``R a + R* b = Re R (a + b) + Im R · i(a − b)``, ``a = (iω)^k/(iω − λ)``,
    ``b = (iω)^k/(iω − λ*)``."""
    s = 1j * omega[:, None]
    f = s**k
    a = f / (s - lam[None, :])
    b = f / (s - lam.conj()[None, :])
    return a + b, 1j * (a - b)


def _residual_terms(omega: np.ndarray, k: int, lower: bool, upper: bool) -> list[np.ndarray]:
    """The columns of the real ``LR`` and ``UR``: ``(iω)^k · (1/(iω)²)`` (i.e.
    ``−(iω)^k/ω²``) and ``(iω)^k``."""
    s = 1j * omega
    cols = []
    if lower:
        cols.append(s ** (k - 2))
    if upper:
        cols.append(s**k)
    return cols


def _solve(A: np.ndarray, blocks: list[np.ndarray], rcond: float | None) -> np.ndarray:
    """Least squares of the complex equations ``A x = B`` for real ``x``, ``B``
    given as its row blocks (stacked in order: no copy of ``B`` is made). With
    ``A_r = [Re A; Im A]`` (columns scaled to unit norm: the pole and residual
    columns differ by decades), ``x = A_r⁺ [Re B; Im B]`` — one SVD of the
    small basis and one GEMM over all right-hand sides. A rank-deficient
    basis (poles that these lines cannot tell apart) is an error, not a
    minimum-norm answer."""
    n = A.shape[0]
    Ar = np.concatenate([A.real, A.imag], axis=0)
    scale = np.linalg.norm(Ar, axis=0)
    scale[scale == 0] = 1.0
    Ar /= scale
    u, sv, vt = np.linalg.svd(Ar, full_matrices=False)
    del Ar
    cut = (np.finfo(float).eps * max(2 * n, A.shape[1]) if rcond is None else rcond) * sv[0]
    if sv[-1] <= cut:
        raise ValueError(f"the LSFD basis is rank-deficient (condition number {sv[0] / max(sv[-1], 1e-300):.3g}): "
                         "two poles, or a pole and a residual term, are not separable on these lines "
                         "(widen the band, or drop a pole)")
    # Re((P_re − i P_im)(B_re + i B_im)) = P_re B_re + P_im B_im: a complex GEMM on B as it lies
    # (B.real is a strided view, which BLAS cannot take)
    vs = vt.T / sv
    pc = np.empty((vs.shape[0], n), complex)  # (n_unknowns, n), each part made in place: no complex temporaries
    pc.real = vs @ u[:n].T
    pc.imag = vs @ u[n:].T
    np.negative(pc.imag, out=pc.imag)
    del u
    x = np.zeros((A.shape[1], blocks[0].shape[1]))
    row = 0
    for b in blocks:  # one block per input at most
        x += (pc[:, row:row + b.shape[0]] @ np.ascontiguousarray(b)).real
        row += b.shape[0]
    return x / scale[:, None]


def _rank_one(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R_r ≈ σ u vᵀ`` for a stack ``(m, p, q)``: ``(ψ (p, m), L (m, q))``
    with ``ψ_r = u √σ``, ``L_r = v √σ`` (numpy's SVD on the stack)."""
    u, s, vh = np.linalg.svd(R, full_matrices=False)
    root = np.sqrt(s[:, 0])
    return (u[:, :, 0] * root[:, None]).T, vh[:, 0, :] * root[:, None]


def _driving(outputs: tuple, inputs: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the driving-point DoFs (in both) among the outputs and the inputs."""
    pos = {lab: i for i, lab in enumerate(outputs)}
    common = [(pos[lab], j) for j, lab in enumerate(inputs) if lab in pos]
    if not common:
        return np.zeros(0, int), np.zeros(0, int)
    o, i = zip(*common)
    return np.asarray(o), np.asarray(i)


def _reciprocal(psi: np.ndarray, L: np.ndarray, oc: np.ndarray, ic: np.ndarray, what: str) -> tuple:
    """Rescale ``ψ_r → α_r ψ_r``, ``L_r → L_r / α_r`` (``ψ_r L_rᵀ`` kept) so that
    ``ψ_r ≈ L_r`` at the driving points in least squares:
    ``α_r² = ψ_cᴴ L_c / ψ_cᴴ ψ_c``. ``psi`` (p, m), ``L`` (m, q)."""
    pc, lc = psi[oc], L[:, ic].T  # (c, m)
    num = np.einsum("cm,cm->m", pc.conj(), lc)
    den = np.einsum("cm,cm->m", pc.conj(), pc).real
    small = np.abs(num) <= 1e-10 * np.sqrt(den * np.einsum("cm,cm->m", lc.conj(), lc).real)
    if small.any():
        r = int(np.flatnonzero(small)[0])
        raise ValueError(f"mode {r} is not seen at any driving point (its residue there is ~0): the left and "
                         f"right vectors cannot be scaled by reciprocity for the {what}")
    alpha = np.sqrt(num / den)
    return psi * alpha[None, :], L / alpha[:, None]


@dataclass(frozen=True, eq=False)
class LSFD:
    """The result of :func:`lsfd`.

    Attributes
    ----------
    poles : (m,) complex — the given poles ``λ_r`` (rad/s).
    residues : (m, n_outputs, n_inputs) complex — ``R_r`` (receptance form).
    shapes : (n_outputs, m) complex — ``ψ_r``, with ``participation``
        (m, n_inputs) ``L_r``: ``R_r = ψ_r L_rᵀ`` (the given ``L`` if one was
        given, else the rank-one factors of ``R_r``).
    lower, upper : (n_outputs, n_inputs) real or None — ``LR``, ``UR``
        (receptance form: ``+ UR − LR/ω²``).
    outputs, inputs : the labels; ``quantity`` — of the fitted FRF;
    lines_hz : the lines the fit used.
    """

    poles: np.ndarray
    residues: np.ndarray
    shapes: np.ndarray
    participation: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    outputs: tuple
    inputs: tuple
    quantity: str
    lines_hz: np.ndarray

    @property
    def n_modes(self) -> int:
        return self.poles.size

    @property
    def freq_hz(self) -> np.ndarray:
        """Undamped natural frequencies ``|λ_r|/2π``."""
        return np.abs(self.poles) / (2 * np.pi)

    @property
    def damping_ratio(self) -> np.ndarray:
        """``ζ_r = −Re λ_r / |λ_r|``."""
        return -self.poles.real / np.abs(self.poles)

    @property
    def dofs(self) -> list[str]:
        """The model's DoFs: the outputs, then the inputs that are not outputs."""
        return list(self.outputs) + [i for i in self.inputs if i not in set(self.outputs)]

    def _completed(self, psi: np.ndarray, L: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
        """Right and left vectors at all :attr:`dofs` (``(n, m)`` each): ψ at the
        outputs, L at the inputs, scaled by reciprocity, each completed by the other."""
        oc, ic = _driving(self.outputs, self.inputs)
        if oc.size == 0:
            raise ValueError(f"no input is also an output (no driving point): the {what} needs one to scale "
                             "the left and right vectors by reciprocity")
        psi, L = _reciprocal(psi, L, oc, ic, what)
        extra = [j for j, lab in enumerate(self.inputs) if lab not in set(self.outputs)]
        right = np.concatenate([psi, L[:, extra].T], axis=0)
        row = {lab: i for i, lab in enumerate(self.dofs)}
        left = right.copy()  # reciprocity at the outputs that are not inputs
        left[[row[lab] for lab in self.inputs]] = L.T  # the left vectors at the inputs as identified
        return right, left

    @property
    def model(self) -> ComplexModalModel:
        """The identified :class:`~fbsfast.ComplexModalModel` (both poles of each
        pair, ``a_r = 1``; its ``frf`` is the modal part without the residual
        terms; :meth:`frf` adds them)."""
        right, left = self._completed(self.shapes, self.participation, "complex modal model")
        lam = np.concatenate([self.poles, self.poles.conj()])
        return ComplexModalModel(lam, np.concatenate([right, right.conj()], axis=1), np.ones(lam.size),
                                 self.dofs, left_shapes=np.concatenate([left, left.conj()], axis=1))

    def normal_modes(self) -> ModalModel:
        """Real, mass-normalised modes by the proportionally damped
        approximation ``φ_r φ_rᵀ ≈ Re(2iω_d R_r)`` (module docstring), with
        modal viscous damping ``ζ_r``: a :class:`~fbsfast.ModalModel` at :attr:`dofs`.

        Raises a ``ValueError`` for a mode whose driving-point residue has the
        wrong sign (no real mass-normalised mode fits it)."""
        Rn = (2j * self.poles.imag[:, None, None] * self.residues).real
        psi, L = _rank_one(Rn)  # a real SVD: real singular vectors
        oc, ic = _driving(self.outputs, self.inputs)
        if oc.size == 0:
            raise ValueError("no input is also an output (no driving point): real modes need one to be "
                             "mass-normalised")
        # φ_out = α u √σ, φ_in = v √σ / α with α² = ψ_cᵀ L_c / ψ_cᵀ ψ_c real: > 0 for a physical mode
        a2 = np.einsum("cm,cm->m", psi[oc], L[:, ic].T) / np.einsum("cm,cm->m", psi[oc], psi[oc])
        if np.any(a2 <= 0):
            r = int(np.flatnonzero(a2 <= 0)[0])
            raise ValueError(f"mode {r} ({self.freq_hz[r]:g} Hz): its driving-point residue Re(2iω_d R) is "
                             "not positive, so no real mass-normalised mode fits it")
        right, _ = self._completed(psi, L, "normal modes")
        return ModalModel(self.freq_hz, right, self.dofs, ModalViscous(self.damping_ratio))

    def _residual_basis(self, f: np.ndarray, q: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The fitted residual terms as columns ``(n_lines,)`` and their real
        ``(n_outputs, n_inputs)`` coefficients: ``(iω)^k`` for ``UR``,
        ``(iω)^(k−2)`` (``−(iω)^k/ω²``) for ``LR``."""
        w = 2 * np.pi * f
        cols, coef = [], []
        if self.upper is not None:
            cols.append(quantity_factor(w, q))
            coef.append(self.upper)
        if self.lower is not None:
            if np.any(w == 0) and QUANTITIES[q] < 2:
                raise ValueError("the lower residual −LR/ω² is infinite at 0 Hz for a "
                                 f"{q}: give lines above 0 Hz")
            with np.errstate(divide="ignore", invalid="ignore"):  # (iω)^(k−2): 1 at 0 Hz for an accelerance
                cols.append((1j * w) ** (QUANTITIES[q] - 2))
            coef.append(self.lower)
        return cols, coef

    def residual(self, freq: Any, quantity: str | None = None) -> np.ndarray:
        """``(iω)^k (UR − LR/ω²)`` on ``freq`` (Hz), ``(n_lines, n_outputs,
        n_inputs)``; zeros where a term was not fitted."""
        f = frequency_lines(freq)
        cols, coef = self._residual_basis(f, self.quantity if quantity is None else quantity)
        shape = (len(self.outputs), len(self.inputs))
        if not cols:
            return np.zeros((f.size, *shape), complex)
        return (np.stack(cols, axis=1) @ np.stack(coef).reshape(len(coef), -1)).reshape(f.size, *shape)

    def frf(self, freq: Any = None, quantity: str | None = None, *, residuals: bool = True,
            outputs: Any = None) -> FRF:
        """The synthesised FRF of the measured outputs × inputs on ``freq``
        (default: the fitted lines), in ``quantity`` (default: the fitted
        one): the modal part and, with ``residuals``, the residual terms;
        ``outputs`` (labels, default all) synthesises only those rows."""
        f = self.lines_hz if freq is None else frequency_lines(freq)
        q = self.quantity if quantity is None else quantity
        if outputs is None:
            rows, outs = slice(None), self.outputs
        else:
            pos = {lab: i for i, lab in enumerate(self.outputs)}
            outs = tuple(outputs)
            bad = [o for o in outs if o not in pos]
            if bad or not outs:
                raise ValueError(f"outputs must be labels of the fitted outputs; {bad[0] if bad else 'none'!r} "
                                 f"is not one (fitted: {list(self.outputs)[:4]}…)")
            rows = [pos[o] for o in outs]
        w = 2 * np.pi * f
        s = 1j * w[:, None]
        d = quantity_factor(w, q)[:, None] * np.concatenate(
            [1 / (s - self.poles[None, :]), 1 / (s - self.poles.conj()[None, :])], axis=1)
        res = self.residues[:, rows]
        R = np.concatenate([res, res.conj()], axis=0).reshape(2 * self.n_modes, -1)
        if residuals:  # the residual terms as more columns of the basis: the FRF is made once, no temporaries
            cols, coef = self._residual_basis(f, q)
            if cols:
                d = np.concatenate([d, np.stack(cols, axis=1)], axis=1)
                R = np.concatenate([R, np.stack([c[rows] for c in coef]).reshape(len(coef), -1)], axis=0)
        H = (d @ R).reshape(f.size, len(outs), len(self.inputs))  # one GEMM over all lines
        return FRF.from_validated(f, H, outs, self.inputs, q)


def lsfd(frf: FRF, poles: Any, participation: Any = None, *, band: tuple[float | None, float | None] | None = None,
         lower: bool = True, upper: bool = True, rcond: float | None = None) -> LSFD:
    """Residues (and residual terms) of ``frf`` for given ``poles`` by LSFD.

    Parameters
    ----------
    frf : FRF
        Measured receptances, mobilities or accelerances, complete (not partial), finite.
    poles : (m,) complex
        ``λ_r`` in rad/s, ``Re λ < 0``, ``Im λ > 0`` (one per mode: its conjugate is implied).
    participation : (m, n_inputs) complex, optional
        Modal participation factors ``L_r``: then ``R_r = ψ_r L_rᵀ`` and only
        the shapes are fitted; without, the residue matrices and their rank-one SVD.
    band : (fmin, fmax), optional
        The lines used (Hz, inclusive); default all. A 0 Hz line is left out
        when the lower residual is fitted on a receptance or mobility (the
        term ``LR/ω²`` is infinite there).
    lower, upper : bool
        Fit the lower (``−LR/ω²``) and upper (``UR``) residual terms.
    rcond : float, optional
        Relative cutoff on the singular values of the (column-scaled) basis
        below which it counts as rank-deficient, an error (default
        ``eps · max(shape)``, as :func:`numpy.linalg.lstsq`).

    Returns
    -------
    :class:`LSFD` — residues, shapes, participation, residual terms, the
    identified :attr:`LSFD.model` and :meth:`LSFD.frf`.
    """
    frf = _checked_frf(frf)
    lam = check_poles(poles)
    m = lam.size
    P, Q = len(frf.outputs), len(frf.inputs)
    L = None if participation is None else _participation(participation, m, Q)
    if band is not None:
        try:
            fmin, fmax = band
        except (TypeError, ValueError):
            raise ValueError(f"band must be (fmin, fmax) in Hz, got {band!r}") from None
        if fmin is not None and fmax is not None and fmax <= fmin:
            raise ValueError(f"band must have fmin < fmax, got {band!r}")
        frf = frf.band(fmin, fmax)
    k = QUANTITIES[frf.quantity]
    first = 1 if (lower and k < 2 and frf.freq[0] == 0) else 0  # lines increase: only the first can be 0 Hz
    f = frf.freq[first:]
    H = frf.data[first:]  # a view
    N = f.size
    w = 2 * np.pi * f
    n_res = int(lower) + int(upper)
    unknowns = 2 * m + n_res * (1 if L is None else Q)
    equations = 2 * N * (1 if L is None else Q)
    if equations < unknowns or N == 0:
        raise ValueError(f"{N} lines give {equations} real equations per "
                         f"{'entry' if L is None else 'output'} for {unknowns} unknowns "
                         f"({m} modes{', residual terms' if n_res else ''}): widen the band or give fewer poles")
    cre, cim = _pole_terms(w, lam, k)
    res = _residual_terms(w, k, lower, upper)
    if L is None:
        A = np.stack([*cre.T, *cim.T, *res], axis=1)  # (N, 2m + n_res), shared by every entry
        x = _solve(A, [H.reshape(N, P * Q)], rcond).reshape(-1, P, Q)
        R = x[:m] + 1j * x[m:2 * m]
        psi, Lr = _rank_one(R)
        resid = x[2 * m:]
    else:
        # R_r = ψ_r L_rᵀ: Re ψ multiplies L a + L* b, Im ψ multiplies i(L a − L* b), per input j
        # rows (input j, line k): input j's block of the right-hand side is H[:, :, j], one column per output
        s = 1j * w[None, :, None]
        a = s**k / (s - lam[None, None, :]) * L.T[:, None, :]          # (Q, N, m)
        b = s**k / (s - lam.conj()[None, None, :]) * L.conj().T[:, None, :]
        eye = np.eye(Q)[:, None, :]                                     # residuals of input j only
        A = np.concatenate([a + b, 1j * (a - b)] + [c[None, :, None] * eye for c in res], axis=2)
        del a, b
        x = _solve(A.reshape(Q * N, -1), [H[:, :, j] for j in range(Q)], rcond)
        psi = (x[:m] + 1j * x[m:2 * m]).T                      # (P, m)
        Lr = L
        R = np.einsum("pm,mq->mpq", psi, L)
        resid = x[2 * m:].reshape(n_res, Q, P).transpose(0, 2, 1)
    lo = resid[0] if lower else None
    up = resid[int(lower)] if upper else None
    return LSFD(lam, R, psi, Lr, lo, up, frf.outputs, frf.inputs, frf.quantity, f)
