"""Uncertainty of coupled results: first-order propagation of FRF variances
and a Monte Carlo cross-check (confidence bands).

**The model.** A measured FRF ``H`` carries a random error ``δH`` per line
and entry, zero-mean, complex circular (``E δH² = 0``) and independent
between entries and lines, with variance ``var = E|δH|²``
(:class:`FRFUncertainty`). For an H1 estimate from ``n_d`` averages with
coherence ``γ²`` Bendat & Piersol (*Random Data*, 4th ed., 2010, §9.2.4,
Table 9.6) give the normalised random error of the magnitude
``ε[|Ĥ|] ≈ √(1 − γ²) / (|γ| √(2 n_d))`` and of the phase the same in
radians, so ``var|Ĥ| ≈ (1 − γ²) / (2 n_d γ²) |H|²`` and, the magnitude and
the phase error (``|H| δφ``) being the two components of a circular error,

``E|δH|² = (1 − γ²) / (n_d γ²) |H|²`` (:meth:`FRFUncertainty.from_coherence`).

The real part, the imaginary part and — to first order — the magnitude of a
circular error each have the standard deviation ``σ/√2`` where
``σ = √(E|δH|²)``: :attr:`Propagated.std` is ``σ``, :meth:`Propagated.band`
is ``|Y| ± k σ/√2``.

**Linear propagation through LM-FBS** (eqs. 4.1–4.6). With
``Y_C = Y − Y Bᵀ Z B Y`` and ``Z = (B Y Bᵀ + Γ)⁻¹`` (Γ: the connectors,
certain), the first-order change is ``δY_C = L δY R`` with
``L = I − Y Bᵀ Z B`` and ``R = I − Bᵀ Z B Y``. Per line only the rows of
``L`` at the requested outputs and the columns of ``R`` at the requested
inputs are needed: ``L[o, :] = E_o − a B`` and ``R[:, i] = E_i − Bᵀ b``
with the adjoint products ``a = (Y Bᵀ)[o, :] Z`` and ``b = Z (B Y)[:, i]``
that :mod:`fbsfast.sensitivity` uses — one factorisation per line
(``Assembly.adjoints``, the blocks read in place). For independent entries

``var Y_C[o, i] = Σ_S Σ_kl |L_ok|² var_S(k, l) |R_li|²``

over the uncertain substructures ``S`` and their entries ``(k, l)`` at the
outputs/inputs and interface DoFs: two per-line products in Rust
(``_core.predict``). The interface forces per unit input ``λ = b`` change
by ``δλ = Z B δY R`` (:func:`propagate_forces`). A negated (decoupled)
substructure enters as ``−H``: the same variance. The linearisation holds
where ``σ`` is small against the distance of ``B Y Bᵀ + Γ`` from
singularity (lightly damped coupled resonances): :func:`monte_carlo` shows
where it does not.

**Gain errors** (correlated within a line, :class:`FRFUncertainty`
``output_gain``/``input_gain``): one complex circular factor ``ε_j`` per
output channel (sensor calibration) and line with ``δH[j, l] = H[j, l] ε_j``
along its whole row, or ``ε_l`` per input along its column, independent of
the rest. Then ``δY_C = L diag(ε) H R`` (rows) and ``(L H) diag(ε) R``
(columns), so ``var += Σ_j s_j² |L_oj|² |(H R)_ji|²`` and
``Σ_l s_l² |(L H)_ol|² |R_li|²``.

**Covariance** (``propagate(..., covariance=True)``): ``E[δy δyᴴ]`` of the
flattened outputs × inputs ``a = (o, i)`` from the same ``L``, ``R``:
``cov[a, b] = Σ_S Σ_kl L_ok R_li var_kl conj(L_o'k R_li')`` (and the gain
terms alike), as ``P = L_ok conj(L_o'k)`` and ``Q = R_li conj(R_li')``
products over the stacked lines. The sandwich runs in numpy on real
batched GEMMs over cache-sized line chunks, the rows/columns read as views
where their FRF positions are contiguous (memory-bound glue: its cost is
reading the block once); a :meth:`FRFUncertainty.relative` model keeps the
FRF and the level, so only the entries read get a variance.

**The rest of the chain** (first order, from the covariance of ``δY_C``
or the same ``L``/``R`` — one factorisation per line):

- transmissibilities (:func:`propagate_transmissibility`): the interface
  force transmissibility ``δλ = Z B δY R``; the motion transmissibility
  ``T = Y_C[o, i] Y_C[i, i]⁻¹``, ``δT = (δY_C[o, i] − T δY_C[i, i])
  Y_C[i, i]⁻¹`` through the joint covariance of the rows ``o ∪ i`` (they
  share the FRF errors): ``cov T = J C Jᴴ``;
- response PSD (:func:`propagate_response_psd`): ``δS = δH S_in Hᴴ +
  H S_in δHᴴ``, with ``z = vec δH`` circular ``cov S = J₁ C J₁ᴴ + J₂ C̄ J₂ᴴ``;
- path contributions (:func:`propagate_contributions`): ``c_k = −x_k
  (λ f)_k``, ``δc_k = −(δY[o, :] B_kᵀ (λ f)_k + x_k (Z B)_k δY R f)``, a
  linear form ``Σ_jl G_kjl δY_jl`` per substructure; connections and the
  total sum their pairs' ``G`` (so their std carries the correlation);
- virtual points (:func:`propagate_vpt`): ``Y_q = A_u Y A_fᵀ`` with the
  fixed transformations (:meth:`fbsfast.VPT.operators`, per line with
  per-line weights): ``var Y_q = |A_u|² var |A_f|²ᵀ``.

**Blocked forces** (:func:`propagate_blocked_forces`, :mod:`fbsfast.tpa`):
``f = X u`` with ``X`` the regularised pseudo-inverse of ``H`` at its chosen
parameter; ``δf = X (δu − δH f) + G δHᴴ r`` with the residual
``r = u − H f`` and ``G = (HᴴH)⁻¹ = X Xᴴ`` (the last term for
``method="pinv"`` only; it vanishes for consistent data), so per line and
case ``var f_k = Σ_j |X_kj|² (var u_j + Σ_l var H_jl |f_l|²) +
Σ_l |G_kl|² Σ_j var H_jl |r_j|²`` (``δH`` and ``conj δH`` are uncorrelated
for a circular error).

**Monte Carlo** (:func:`monte_carlo`): ``n`` complex Gaussian perturbations
of the uncertain FRFs' needed entries, in one Rust call
(``fbsfast-core``'s ``montecarlo``): each perturbation enters the blocks of
the interface problem ``[[D, x], [y, Cc]]`` through the signed Boolean maps
of its substructure, each (sample, line) is factored like a coupling line,
and mean, standard deviation and percentiles of ``|Y_C|`` are computed per
line in the core; each (sample, line) draws from its own seeded stream.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _core, tpa
from ..coupling.assembly import Assembly
from ..coupling.paths import path_contributions
from ..coupling.sensitivity import study_options
from ..coupling.vpt import VPT
from ..data import dofs
from ..data._arrays import readable
from ..data.frf import FRF
from ..data.operating import Operating
from ..data.options import SolveOptions
from ..linalg import kernel

__all__ = ["FRFUncertainty", "Propagated", "MonteCarlo", "ForceUncertainty", "Spread", "ContributionSpread",
           "propagate", "propagate_forces", "propagate_blocked_forces", "propagate_transmissibility",
           "propagate_response_psd", "propagate_contributions", "propagate_vpt", "monte_carlo", "h1_variance"]

SEP = "/"


def h1_variance(frf: Any, coherence: Any, n_averages: int) -> np.ndarray:
    """``E|δH|² = (1 − γ²) / (n_d γ²) |H|²`` of an H1 estimate (Bendat &
    Piersol, *Random Data*, 4th ed., 2010, Table 9.6: ``var|Ĥ| ≈ (1 − γ²) /
    (2 n_d γ²) |H|²``, the phase error of the same size).

    Parameters
    ----------
    frf : FRF or (n_lines, n_out, n_in) array_like
    coherence : array_like
        Ordinary (or multiple) coherence ``γ²`` in (0, 1], broadcastable to
        the FRF's shape (e.g. ``(n_lines, n_out, 1)`` per output channel).
    n_averages : int
        The number of averages ``n_d`` (≥ 1).
    """
    H = frf.data if isinstance(frf, FRF) else np.asarray(frf)
    if isinstance(n_averages, bool) or not isinstance(n_averages, (int, np.integer)) or n_averages < 1:
        raise ValueError(f"n_averages must be a positive integer, got {n_averages!r}")
    g = np.asarray(coherence, dtype=float)
    try:
        g = np.broadcast_to(g, H.shape)
    except ValueError:
        raise ValueError(f"coherence has shape {g.shape}; it must broadcast to the FRF's {H.shape}") from None
    bad = ~np.isfinite(g) | (g <= 0) | (g > 1)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"coherence must be in (0, 1]; it is {g[idx]!r} at (line, output, input) {idx}")
    return (1.0 - g) / (n_averages * g) * np.abs(H) ** 2


def _gain(value: Any, n_lines: int, n: int, what: str) -> np.ndarray | None:
    """A per-channel gain std as ``(1 | n_lines, n)`` (real, ≥ 0, finite), squared."""
    if value is None:
        return None
    s = np.asarray(value)
    if np.iscomplexobj(s):
        raise ValueError(f"{what} must be real (a relative standard deviation), got complex values")
    try:
        s = np.array(s, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a numeric array, got {type(value).__name__}") from None
    if s.ndim == 1:
        s = s[None]
    if s.ndim != 2 or s.shape[1] != n or s.shape[0] not in (1, n_lines):
        raise ValueError(f"{what} has shape {np.shape(value)}; it must be ({n},) or ({n_lines}, {n}) "
                         "(one relative std per channel, or per line and channel)")
    bad = ~np.isfinite(s) | (s < 0)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{what} must be finite and >= 0; it is {float(s[idx]):g} at (line, channel) {idx}")
    s2 = s**2
    s2.setflags(write=False)
    return s2


def _validated_variance(variance: Any) -> np.ndarray:
    v = np.asarray(variance)
    if np.iscomplexobj(v):
        if np.any(v.imag != 0):
            raise ValueError("variance must be real (E|δH|²), got complex values")
        v = v.real
    try:
        v = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"variance must be a numeric array, got {type(variance).__name__}") from None
    if v.ndim != 3:
        raise ValueError(f"variance must have shape (n_lines, n_outputs, n_inputs), got {v.shape}")
    nan = np.isnan(v)
    if nan.any():
        idx = tuple(int(i) for i in np.argwhere(nan)[0])
        raise ValueError(f"variance is NaN at (line, output, input) {idx}")
    if np.any(np.isinf(v)):
        idx = tuple(int(i) for i in np.argwhere(np.isinf(v))[0])
        raise ValueError(f"variance is infinite at (line, output, input) {idx}")
    if np.any(v < 0):
        idx = tuple(int(i) for i in np.argwhere(v < 0)[0])
        raise ValueError(f"variance is negative ({v[idx]:g}) at (line, output, input) {idx}")
    v.setflags(write=False)
    return v


class FRFUncertainty:
    """The random error of a measured FRF ``H`` ``(n_lines, n_out, n_in)``:
    an independent part and, optionally, gain (calibration) errors.

    - **Independent part**: ``variance`` ``E|δH|²`` per line and entry
      (real, ≥ 0) of a complex circular error independent between entries
      and lines.
    - **Gain errors** (correlated within a line): ``output_gain`` — one
      relative complex circular error ``ε_j`` per output channel (sensor)
      and line, of standard deviation ``s_j``, common to the channel's whole
      row: ``δH[j, l] = H[j, l] ε_j``; ``input_gain`` — one per input
      (force gauge, hammer tip), common to its column:
      ``δH[j, l] = H[j, l] ε_l``. Each is independent of the other and of
      the independent part, between channels and between lines; the nominal
      ``frf`` is the ``H`` they multiply.

    Parameters
    ----------
    variance : (n_lines, n_out, n_in) array_like, optional
        ``E|δH|²`` of the independent part; ``None``: no independent part
        (then ``frf`` is required).
    output_gain : (n_out,) or (n_lines, n_out) array_like, optional
        Relative standard deviation ``s_j`` of each output channel's gain
        error (``0.02``: 2 %).
    input_gain : (n_in,) or (n_lines, n_in) array_like, optional
        Of each input's gain error.
    frf : FRF or (n_lines, n_out, n_in) array_like, optional
        The nominal FRF; required with gain errors (normally the measured
        FRF the uncertainty belongs to).

    Build it from a variance, from a standard deviation (:meth:`from_std`),
    from the coherence of an H1 estimate (:meth:`from_coherence`), as a
    relative level (:meth:`relative`, which keeps the FRF and the level and
    computes variances only where they are read) or from gain errors alone
    (:meth:`gain`).
    """

    __slots__ = ("_var", "_H", "_level", "_out_gain2", "_in_gain2", "_shape", "_cache")

    def __init__(self, variance: Any = None, output_gain: Any = None, input_gain: Any = None, *,
                 frf: Any = None) -> None:
        H = None
        if frf is not None:
            H = frf.data if isinstance(frf, FRF) else np.asarray(frf)
            if H.ndim != 3:
                raise ValueError(f"frf must have shape (n_lines, n_outputs, n_inputs), got {H.shape}")
        v = None if variance is None else _validated_variance(variance)
        if v is None and H is None:
            raise ValueError("give a variance (the independent part) or the nominal frf with gain errors")
        if v is not None and H is not None and v.shape != H.shape:
            raise ValueError(f"variance has shape {v.shape}; frf has {H.shape} (lines, outputs, inputs)")
        shape = v.shape if v is not None else H.shape
        if H is None and (output_gain is not None or input_gain is not None):
            raise ValueError("gain errors multiply the nominal FRF: give frf= with output_gain/input_gain")
        self._init(v, H, None, _gain(output_gain, shape[0], shape[1], "output_gain"),
                   _gain(input_gain, shape[0], shape[2], "input_gain"))

    def _init(self, var, H, level, out2, in2) -> None:
        self._var = var
        self._H = H
        self._level = level
        self._out_gain2 = out2
        self._in_gain2 = in2
        self._shape = tuple(int(n) for n in (var.shape if var is not None else H.shape))
        self._cache = None

    def __repr__(self) -> str:
        kind = ("relative" if self._level is not None else "variance" if self._var is not None else "none")
        gains = [g for g, s in (("output", self._out_gain2), ("input", self._in_gain2)) if s is not None]
        return (f"FRFUncertainty(shape={self._shape}, independent={kind}"
                + (f", gains={'+'.join(gains)}" if gains else "") + ")")

    @classmethod
    def from_std(cls, std: Any) -> FRFUncertainty:
        """From the standard deviation ``σ = √(E|δH|²)`` (≥ 0)."""
        s = np.asarray(std, dtype=float)
        if np.any(s < 0):
            idx = tuple(int(i) for i in np.argwhere(s < 0)[0])
            raise ValueError(f"std is negative at (line, output, input) {idx}")
        return cls(s**2)

    @classmethod
    def from_coherence(cls, frf: Any, coherence: Any, n_averages: int) -> FRFUncertainty:
        """Of an H1 estimate: ``E|δH|² = (1 − γ²)/(n_d γ²) |H|²`` (see :func:`h1_variance`)."""
        return cls(h1_variance(frf, coherence, n_averages))

    @classmethod
    def relative(cls, frf: Any, level: float, *, output_gain: Any = None,
                 input_gain: Any = None) -> FRFUncertainty:
        """A relative independent error of standard deviation ``level · |H|``
        (and optional gain errors, as the constructor).

        Lazy: the FRF and the level are kept; a propagation computes the
        variance of only the entries it reads, and :attr:`variance` is
        computed on first access.
        """
        H = frf.data if isinstance(frf, FRF) else np.asarray(frf)
        if H.ndim != 3:
            raise ValueError(f"frf must have shape (n_lines, n_outputs, n_inputs), got {H.shape}")
        if isinstance(level, bool) or not isinstance(level, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(level) and level >= 0):
            raise ValueError(f"level must be a finite relative standard deviation >= 0, got {level!r}")
        u = cls.__new__(cls)
        u._init(None, H, float(level), _gain(output_gain, H.shape[0], H.shape[1], "output_gain"),
                _gain(input_gain, H.shape[0], H.shape[2], "input_gain"))
        return u

    @classmethod
    def gain(cls, frf: Any, outputs: Any = None, inputs: Any = None) -> FRFUncertainty:
        """Gain (calibration) errors only: relative standard deviations per
        output channel (``outputs``) and per input (``inputs``), each
        ``(n,)`` or ``(n_lines, n)``; no independent part."""
        if outputs is None and inputs is None:
            raise ValueError("give outputs= and/or inputs= (the gains' relative standard deviations)")
        return cls(None, outputs, inputs, frf=frf)

    # ---------------------------------------------------------- the model
    @property
    def shape(self) -> tuple[int, int, int]:
        return self._shape  # type: ignore[return-value]

    @property
    def has_gains(self) -> bool:
        """Whether gain errors (correlated within a line) are part of the model."""
        return self._out_gain2 is not None or self._in_gain2 is not None

    @property
    def variance(self) -> np.ndarray:
        """``E|δH|²`` of the independent part per line and entry (computed
        on first access for a relative model; zeros without one)."""
        if self._var is not None:
            return self._var
        if self._cache is None:
            v = (self._level * np.abs(self._H)) ** 2 if self._level is not None else np.zeros(self._shape)
            v.setflags(write=False)
            self._cache = v
        return self._cache

    @property
    def std(self) -> np.ndarray:
        """``σ = √(E|δH|²)`` of the independent part per line and entry."""
        return np.sqrt(self.variance)

    @property
    def output_gain(self) -> np.ndarray | None:
        """The output channels' relative gain std ``(n_lines, n_out)`` (or ``None``)."""
        g = self._out_gain2
        return None if g is None else np.broadcast_to(np.sqrt(g), (self._shape[0], self._shape[1]))

    @property
    def input_gain(self) -> np.ndarray | None:
        """The inputs' relative gain std ``(n_lines, n_in)`` (or ``None``)."""
        g = self._in_gain2
        return None if g is None else np.broadcast_to(np.sqrt(g), (self._shape[0], self._shape[2]))

    @property
    def marginal_variance(self) -> np.ndarray:
        """``E|δH|²`` of each entry with everything: the independent part
        plus ``|H|² (s_j² + s_l²)`` of the gains (the entries' covariance
        is not in it)."""
        v = np.array(self.variance)
        if self.has_gains:
            s2 = np.zeros(self._shape)
            if self._out_gain2 is not None:
                s2 += self._out_gain2[:, :, None]
            if self._in_gain2 is not None:
                s2 += self._in_gain2[:, None, :]
            v += s2 * np.abs(self._H) ** 2
        return v

    def _independent(self, lines: slice, ri: Any, ci: Any) -> tuple[str, np.ndarray] | None:
        """The independent part on a block: ``("variance", V)`` ``(n, r, c)``
        or ``("relative", Hf²)`` ``(n, r, 2c)`` (the squared real and
        imaginary parts of ``level·H``, interleaved), or ``None``."""
        if self._var is not None:
            return "variance", _block(self._var, lines, ri, ci)
        if self._level is None or self._level == 0.0:
            return None
        h = _block(self._H, lines, ri, ci)
        try:
            f = h.view(np.float64)
        except ValueError:           # a view whose last axis is strided
            f = np.ascontiguousarray(h).view(np.float64)
        f = np.square(f)
        f *= self._level**2
        return "relative", f


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Propagated:
    """A coupled FRF ``frf`` (the nominal one) and its first-order standard
    deviation ``std`` ``(n_lines, p, q)``: ``σ = √(E|δY_C|²)`` of the
    complex circular error."""

    frf: FRF
    std: np.ndarray
    #: ``E[δy δyᴴ]`` ``(n_lines, p·q, p·q)`` of the flattened outputs × inputs
    #: (index ``o·q + i``), complex Hermitian; ``None`` unless requested
    covariance: np.ndarray | None = None

    @property
    def variance(self) -> np.ndarray:
        return self.std**2

    def correlation(self) -> np.ndarray:
        """The correlation coefficients ``cov_ab / (σ_a σ_b)`` ``(n_lines, p·q, p·q)``
        (needs ``covariance=True``; 0 where a σ is 0)."""
        if self.covariance is None:
            raise ValueError("no covariance: propagate with covariance=True")
        s = self.std.reshape(self.std.shape[0], -1)
        d = s[:, :, None] * s[:, None, :]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(d > 0, self.covariance / np.where(d > 0, d, 1.0), 0.0)

    @property
    def magnitude_std(self) -> np.ndarray:
        """The standard deviation of ``|Y_C|`` to first order, ``σ/√2``."""
        return self.std / np.sqrt(2.0)

    def band(self, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` magnitudes ``|Y_C| ∓ k σ/√2`` (the lower one
        clipped at 0): about 95 % of the lines' true magnitudes inside for
        ``k = 2`` where the linearisation holds."""
        m = np.abs(self.frf.data)
        d = k * self.magnitude_std
        return np.maximum(m - d, 0.0), m + d


@dataclass(frozen=True)
class MonteCarlo:
    """Monte Carlo statistics of a coupled FRF over ``n`` samples: complex
    ``mean`` and ``std`` (``√(mean |Y − mean|²)``), ``magnitude_std`` (of
    ``|Y|``) and ``percentiles`` of ``|Y|`` ``(len(q), n_lines, p, q)`` at
    the levels ``q`` (percent); ``samples`` ``(n, n_lines, p, q)`` when kept;
    ``frf`` the nominal coupling."""

    frf: FRF
    mean: np.ndarray
    std: np.ndarray
    magnitude_std: np.ndarray
    percentiles: np.ndarray
    q: tuple[float, ...]
    n: int
    seconds: float
    samples: np.ndarray | None = None

    def percentile(self, level: float) -> np.ndarray:
        """The percentile ``level`` (one of :attr:`q`) of ``|Y|`` per line."""
        if level not in self.q:
            raise ValueError(f"percentile {level!r} was not computed; levels: {self.q}")
        return self.percentiles[self.q.index(level)]


@dataclass(frozen=True)
class ForceUncertainty:
    """Identified forces (:class:`~fbsfast.tpa.Forces`) and the first-order
    standard deviation ``std`` ``(n_lines, n_forces, n_cases)`` of each
    spectrum (``σ = √(E|δf|²)``)."""

    forces: Any
    std: np.ndarray

    def band(self, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` magnitudes ``|f| ∓ k σ/√2`` (lower clipped at 0)."""
        m = np.abs(self.forces.values)
        d = k * self.std / np.sqrt(2.0)
        return np.maximum(m - d, 0.0), m + d


# ------------------------------------------------------------------ the index sets
@dataclass
class _Part:
    """One substructure's part in a query: the FRF rows (outputs ∪
    interface) and columns (inputs ∪ interface) it reads, with their
    positions in its FRF, and the maps to the query and the constraints."""

    name: str
    rows: list[str]
    cols: list[str]
    row_pos: list[int]
    col_pos: list[int]
    E_o: np.ndarray   # (p, r): the requested outputs among the rows
    E_i: np.ndarray   # (c, q): the requested inputs among the columns
    B_r: np.ndarray   # (m, r): the signed Boolean on the rows
    B_c: np.ndarray   # (m, c): on the columns


def _checked(asm: Assembly, uncertainty: Any) -> dict[str, FRFUncertainty]:
    """The uncertainty dict, validated against the assembly."""
    if not isinstance(uncertainty, Mapping) or not uncertainty:
        raise ValueError("uncertainty must be a non-empty dict {substructure: FRFUncertainty}, "
                         f"got {type(uncertainty).__name__}")
    out = {}
    for name, u in uncertainty.items():
        if name not in asm.substructures:
            raise ValueError(f"uncertainty: unknown substructure {name!r}{dofs.closest(str(name), asm.substructures)}")
        if not isinstance(u, FRFUncertainty):
            try:
                u = FRFUncertainty(u)
            except ValueError as e:
                raise ValueError(f"uncertainty of {name!r}: {e}") from None
        shape = asm.substructure(name).data.shape
        if u.shape != shape:
            raise ValueError(f"uncertainty of {name!r} has shape {u.shape}; its FRF has {shape} "
                             "(lines, outputs, inputs)")
        out[name] = u
    return out


def _parts(asm: Assembly, out_names: Sequence[str], in_names: Sequence[str], which: Sequence[str]) -> list[_Part]:
    m = asm.n_pairs
    parts = []
    for name in which:
        frf = asm.substructure(name)
        iface = asm.interface_dofs(name)
        outs = [x.partition(SEP)[2] for x in out_names if x.partition(SEP)[0] == name]
        ins = [x.partition(SEP)[2] for x in in_names if x.partition(SEP)[0] == name]
        rows = list(dict.fromkeys(outs + iface))
        cols = list(dict.fromkeys(ins + iface))
        op = {x: k for k, x in enumerate(frf.outputs)}
        ip = {x: k for k, x in enumerate(frf.inputs)}
        ri = {x: k for k, x in enumerate(rows)}
        ci = {x: k for k, x in enumerate(cols)}
        E_o = np.zeros((len(out_names), len(rows)))
        for o, x in enumerate(out_names):
            sub, _, lab = x.partition(SEP)
            if sub == name:
                E_o[o, ri[lab]] = 1.0
        E_i = np.zeros((len(cols), len(in_names)))
        for i, x in enumerate(in_names):
            sub, _, lab = x.partition(SEP)
            if sub == name:
                E_i[ci[lab], i] = 1.0
        B_r = np.zeros((m, len(rows)))
        B_c = np.zeros((m, len(cols)))
        j = 0
        for c in asm.connections:
            for k in range(len(c.a_dofs)):
                for sub, lab, w in ((c.a, c.a_dofs[k], 1.0), (c.b, None if c.b is None else c.b_dofs[k], -1.0)):
                    if sub == name:
                        B_r[j, ri[lab]] += w
                        B_c[j, ci[lab]] += w
                j += 1
        parts.append(_Part(name, rows, cols, [op[x] for x in rows], [ip[x] for x in cols], E_o, E_i, B_r, B_c))
    return parts


def _gathered(u: FRFUncertainty, part: _Part) -> np.ndarray:
    """The independent variances of a part's entries ``(n_lines, r, c)`` (numpy gather: glue)."""
    if u._var is not None:
        return u._var[:, part.row_pos][:, :, part.col_pos]
    if u._level is None:
        return np.zeros((u.shape[0], len(part.row_pos), len(part.col_pos)))
    return (u._level * np.abs(u._H[:, part.row_pos][:, :, part.col_pos])) ** 2


def _c(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.complex128)


def _sandwich_variance(L2: np.ndarray, var: np.ndarray, R2: np.ndarray, threads: int) -> np.ndarray:
    """``|L|² var |R|²`` per line: two per-line products in Rust."""
    t = _core.predict(_c(var), _c(R2), False, threads)
    return _core.predict(_c(L2), t, False, threads).real


def _block(X: np.ndarray, lines: slice, ri: Any, ci: Any) -> np.ndarray:
    """``X[lines][:, ri][:, :, ci]``: a view where ``ri`` and ``ci`` are slices."""
    if isinstance(ri, slice) or isinstance(ci, slice):
        return X[lines, ri, ci]
    return X[lines][:, ri][:, :, ci]


def _axis(pos: Sequence[int]) -> tuple[np.ndarray, Any]:
    """The order that sorts FRF positions and the index of the sorted ones:
    a slice where they are a contiguous range (the gather is then a view)."""
    p = np.asarray(pos, dtype=np.intp)
    order = np.argsort(p, kind="stable")
    s = p[order]
    if s.size and s[-1] - s[0] + 1 == s.size:
        return order, slice(int(s[0]), int(s[-1]) + 1)
    return order, s


def _left(A: np.ndarray, cov: bool) -> np.ndarray:
    """``|A|²`` ``(n, p, k)``, or ``A_ok conj(A_o'k)`` ``(n, p², k)`` for a covariance."""
    if not cov:
        return np.square(A.real) + np.square(A.imag)
    n, p, k = A.shape
    return (A[:, :, None, :] * A.conj()[:, None, :, :]).reshape(n, p * p, k)


def _right(B: np.ndarray, cov: bool) -> np.ndarray:
    """``|B|²`` ``(n, k, q)``, or ``B_li conj(B_li')`` ``(n, k, q²)`` for a covariance."""
    if not cov:
        return np.square(B.real) + np.square(B.imag)
    n, k, q = B.shape
    return (B[:, :, :, None] * B.conj()[:, :, None, :]).reshape(n, k, q * q)


def _real_times(V: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``V @ M`` for a real ``V``: a complex ``M`` is multiplied as its
    interleaved real view (no complex copy of ``V``)."""
    if not np.iscomplexobj(M):
        return V @ M
    return (V @ np.ascontiguousarray(M).view(np.float64)).view(np.complex128)


#: bytes of one line-chunk's gathered block in :func:`_moments` (cache-sized work arrays)
CHUNK_BYTES = 2_000_000


def _moments(u: FRFUncertainty, part: _Part, Lf: np.ndarray, R: np.ndarray, cov: bool) -> np.ndarray:
    """The second moments of ``δ = Lf δH R`` for one substructure's error
    ``δH`` on a part's rows and columns: the variance ``(n_lines, p, q)``
    or the covariance ``(n_lines, p·q, p·q)`` (``cov``).

    Independent part: ``Σ_kl |L_ok|² var_kl |R_li|²`` (covariance:
    ``Σ_kl L_ok R_li var_kl conj(L_o'k R_li')``); output gains
    ``Σ_j s_j² |L_oj|² |(H R)_ji|²``; input gains
    ``Σ_l s_l² |(L H)_ol|² |R_li|²``. Rows and columns are sorted so that
    contiguous FRF positions are read as views, and the lines are taken in
    cache-sized chunks: real batched GEMMs over the stacked lines, a
    memory-bound glue (numpy) whose cost is reading the block once.
    """
    nf, p, r = Lf.shape
    c, q = R.shape[1:]
    ro, ri = _axis(part.row_pos)
    co, ci = _axis(part.col_pos)
    Lf = Lf[:, :, ro]
    R = R[:, co, :]
    rows = np.asarray(part.row_pos, dtype=np.intp)[ro]
    cols = np.asarray(part.col_pos, dtype=np.intp)[co]
    s2o = None if u._out_gain2 is None else u._out_gain2[:, rows]
    s2i = None if u._in_gain2 is None else u._in_gain2[:, cols]
    P, K = (p * p, q * q) if cov else (p, q)
    out = np.zeros((nf, P, K), dtype=complex if cov else float)
    step = max(1, min(nf, CHUNK_BYTES // max(16 * r * c, 1)))
    for a in range(0, nf, step):
        sl = slice(a, min(nf, a + step))
        Lc, Rc = Lf[sl], R[sl]
        PL, QR = _left(Lc, cov), _right(Rc, cov)
        acc = out[sl]
        ind = u._independent(sl, ri, ci)
        if ind is not None:
            kind, V = ind
            acc += PL @ _real_times(V, QR if kind == "variance" else np.repeat(QR, 2, axis=1))
        if s2o is not None or s2i is not None:
            Hc = _block(u._H, sl, ri, ci)
            if s2o is not None:
                g = s2o if s2o.shape[0] == 1 else s2o[sl]
                acc += PL @ (g[:, :, None] * _right(Hc @ Rc, cov))
            if s2i is not None:
                g = s2i if s2i.shape[0] == 1 else s2i[sl]
                acc += (_left(Lc @ Hc, cov) * g[:, None, :]) @ QR
    if cov:
        out = out.reshape(nf, p, p, q, q).transpose(0, 1, 3, 2, 4).reshape(nf, p * q, p * q)
    return out


def _right_factor(part: _Part, b: np.ndarray) -> np.ndarray:
    """``R[c, i] = E_i − B_cᵀ b`` ``(n_lines, c, q)``: one GEMM over the stacked lines (glue)."""
    nf, m, q = b.shape
    bt = b.transpose(0, 2, 1).reshape(nf * q, m) @ part.B_c      # (nf·q, c)
    return part.E_i[None] - bt.reshape(nf, q, -1).transpose(0, 2, 1)


def _names(asm: Assembly, outputs, inputs) -> tuple[list[str], list[str]]:
    _, out_names = asm.dof_indices(outputs, "output")
    _, in_names = asm.dof_indices(inputs, "input")
    return out_names, in_names


# ------------------------------------------------------------------ linear propagation
def propagate(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str,
              uncertainty: Mapping[str, Any], *, covariance: bool = False, method: str | None = None,
              threads: int | None = None, options: SolveOptions | None = None, **solve: Any) -> Propagated:
    """First-order standard deviation (and, on request, covariance) of the
    coupled FRF from ``inputs`` to ``outputs`` (labels, as
    :meth:`Assembly.couple`).

    Parameters
    ----------
    asm : Assembly
    outputs, inputs : labels
    uncertainty : {substructure: FRFUncertainty or variance array}
        The uncertain substructures (the others are exact); each variance
        has its FRF's shape. Gain errors (:class:`FRFUncertainty`
        ``output_gain``/``input_gain``) are propagated with their
        correlation.
    covariance : bool
        Also return the per-line covariance ``E[δy δyᴴ]`` of the flattened
        outputs × inputs ``(n_lines, p·q, p·q)`` (complex Hermitian).
    method, threads, options, **solve
        Solve options as :func:`fbsfast.sensitivity.sensitivity`
        (``method="lu"`` by default): the interface matrix must be
        invertible — a truncated pseudo-inverse has no such derivative.

    Returns
    -------
    Propagated
        ``frf`` (the nominal coupling), ``std`` ``(n_lines, p, q)`` and
        ``covariance`` (or ``None``).
    """
    unc = _checked(asm, uncertainty)
    out_names, in_names = _names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    Yc, a, b = asm.adjoints(out_names, in_names, options=opts)       # one factorisation per line, blocks in place
    nf, p, m = a.shape
    q = b.shape[2]
    acc = np.zeros((nf, p * q, p * q), dtype=complex) if covariance else np.zeros((nf, p, q))
    for part in _parts(asm, out_names, in_names, list(unc)):
        # L[o, r] = E_o − a B_r: one GEMM over the stacked lines (glue)
        L = part.E_o[None] - (a.reshape(nf * p, m) @ part.B_r).reshape(nf, p, -1)
        R = _right_factor(part, b)
        acc += _moments(unc[part.name], part, L, R, covariance)
    frf = FRF.from_validated(asm.freq, Yc, tuple(out_names), tuple(in_names), asm.quantity)
    if not covariance:
        return Propagated(frf, np.sqrt(acc))
    var = np.maximum(np.einsum("nii->ni", acc).real, 0.0).reshape(nf, p, q)
    return Propagated(frf, np.sqrt(var), acc)


def propagate_forces(asm: Assembly, inputs: Sequence[str] | str, uncertainty: Mapping[str, Any], *,
                     method: str | None = None, threads: int | None = None, options: SolveOptions | None = None,
                     **solve: Any) -> tuple[np.ndarray, np.ndarray]:
    """The interface forces per unit input ``λ = Z (B Y)[:, inputs]``
    ``(n_lines, m, q)`` (:meth:`Assembly.forces`, the interface force
    transmissibility) and their first-order standard deviation, from
    ``δλ = Z B δY R`` (gain errors included). Options as :func:`propagate`.
    Returns ``(λ, std)``."""
    unc = _checked(asm, uncertainty)
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    lam, var = _force_moments(asm, in_names, unc, opts, False)
    return lam, np.sqrt(var)


def propagate_blocked_forces(frf: FRF, responses: Operating, *, frf_uncertainty: Any = None,
                             response_variance: Any = None, indicators: Sequence[str] | None = None,
                             forces: Sequence[str] | None = None, threads: int | None = None,
                             **regularisation: Any) -> ForceUncertainty:
    """Blocked (or interface) forces ``f = X u`` (:func:`fbsfast.tpa.identify_forces`)
    and their first-order standard deviation.

    Parameters
    ----------
    frf : FRF
        The transfer paths (outputs ⊇ indicators, inputs = forces).
    responses : Operating
        Operating spectra (a CSD is refused: its error model is another).
    frf_uncertainty : FRFUncertainty or variance array, optional
        Of ``frf`` (its shape).
    response_variance : array_like, optional
        ``E|δu|²`` of the responses, broadcastable to their spectra
        ``(n_lines, n_channels, n_cases)``.
    indicators, forces, threads, **regularisation
        As :func:`fbsfast.tpa.identify_forces`. ``X`` is the regularised
        inverse at the parameter chosen per line, held fixed.

    Returns
    -------
    ForceUncertainty
    """

    if not isinstance(responses, Operating) or responses.is_csd:
        raise ValueError("responses must be an fbsfast.Operating of spectra (kind='spectra'); a CSD's error "
                         "is not modelled here")
    if frf_uncertainty is None and response_variance is None:
        raise ValueError("give frf_uncertainty and/or response_variance: nothing is uncertain")
    if "validation" in regularisation:
        raise ValueError("validation channels are not part of the propagation; validate the forces separately")
    f = tpa.identify_forces(frf, responses, indicators=indicators, forces=forces, threads=threads, **regularisation)
    ind, fl = list(f.indicators), list(f.labels)
    H = frf.sel(ind, fl)
    nf, mi, nfo = H.data.shape
    th = int(threads) if threads is not None else _core.available_threads()
    # X at the chosen parameter: the (now linear) inversion of unit responses, in Rust
    fixed = dict(regularisation)
    method = f.info.method
    for k in ("choice", "lam", "rank", "noise", "relative_noise", "tau", "bands"):
        fixed.pop(k, None)
    if method == "tikhonov":
        fixed.update(method="tikhonov", lam=f.info.parameter)
    elif method == "tsvd":
        fixed.update(method="tsvd", rank=f.info.parameter)
    unit = Operating.from_validated(frf.freq, np.broadcast_to(np.eye(mi, dtype=complex), (nf, mi, mi)).copy(),
                                    tuple(ind), tuple(f"e{j}" for j in range(mi)), "spectra", responses.quantity)
    X = tpa.identify_forces(H, unit, indicators=ind, forces=fl, threads=threads, **fixed).values  # (nf, n, m)
    X2 = _c(np.abs(X) ** 2)
    fv = f.values
    nc = fv.shape[2]
    var = np.zeros(fv.shape)
    if response_variance is not None:
        u_all = responses.sel(ind).data
        try:
            vu = np.broadcast_to(np.asarray(response_variance, dtype=float), u_all.shape)
        except ValueError:
            raise ValueError(f"response_variance has shape {np.shape(response_variance)}; it must broadcast to "
                             f"the indicators' spectra {u_all.shape} (lines, channels, cases)") from None
        if np.any(np.isnan(vu)) or np.any(vu < 0):
            idx = tuple(int(i) for i in np.argwhere(np.isnan(vu) | (vu < 0))[0])
            raise ValueError(f"response_variance is negative or NaN at (line, channel, case) {idx}")
        var += _core.predict(X2, _c(vu), False, th).real
    if frf_uncertainty is not None:
        u = frf_uncertainty if isinstance(frf_uncertainty, FRFUncertainty) else FRFUncertainty(frf_uncertainty)
        if u.has_gains:
            raise ValueError("frf_uncertainty has gain errors; blocked forces propagate the independent part only")
        if u.shape != frf.data.shape:
            raise ValueError(f"frf_uncertainty has shape {u.shape}; the FRF has {frf.data.shape}")
        op = {x: k for k, x in enumerate(frf.outputs)}
        ip = {x: k for k, x in enumerate(frf.inputs)}
        vH = u.variance[:, [op[x] for x in ind]][:, :, [ip[x] for x in fl]]      # (nf, m, n) gather: glue
        var += _sandwich_variance(X2, vH, np.abs(fv) ** 2, th)
        if method == "pinv":
            r = responses.sel(ind).data - _core.predict(readable(H.data), readable(fv), False, th)
            G = _core.predict(_c(X), _c(np.conj(X).transpose(0, 2, 1)), False, th)   # (HᴴH)⁻¹ = X Xᴴ
            t = _core.predict(_c(vH.transpose(0, 2, 1)), _c(np.abs(r) ** 2), False, th)
            var += _core.predict(_c(np.abs(G) ** 2), t, False, th).real
    assert var.shape == (nf, nfo, nc)
    return ForceUncertainty(f, np.sqrt(var))


# ------------------------------------------------------------------ the rest of the chain
@dataclass(frozen=True)
class Spread:
    """A first-order propagated quantity: its nominal ``value``, ``std``
    ``σ = √(E|δ|²)`` of the same shape and, on request, ``covariance``.
    ``circular``: the error is complex circular (a linear image of the FRF
    errors: ``|value|`` has the std ``σ/√2``) or not (an auto-spectrum, a
    real quantity: ``σ``)."""

    value: np.ndarray
    std: np.ndarray
    covariance: np.ndarray | None = None
    circular: bool = True

    def band(self, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` magnitudes ``|value| ∓ k σ/√2`` (``∓ k σ`` for a
        non-circular error; lower clipped at 0)."""
        m = np.abs(self.value)
        d = k * self.std / (np.sqrt(2.0) if self.circular else 1.0)
        return np.maximum(m - d, 0.0), m + d


@dataclass(frozen=True)
class ContributionSpread:
    """Path contributions (:class:`fbsfast.coupling.PathContributions`) and the
    first-order std of each: ``total_std``, ``direct_std`` ``(n_lines,)``,
    ``by_pair_std`` ``(n_lines, n_pairs)``, ``by_connection_std``
    ``(n_lines, n_connections)`` (complex circular errors: a band is
    ``|c| ± k σ/√2``)."""

    contributions: Any
    total_std: np.ndarray
    direct_std: np.ndarray
    by_pair_std: np.ndarray
    by_connection_std: np.ndarray


def _diag_std(cov: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return np.sqrt(np.maximum(np.einsum("nii->ni", cov).real, 0.0)).reshape(shape)


def _force_moments(asm: Assembly, in_names: list[str], unc: dict[str, FRFUncertainty], opts: SolveOptions,
                   cov: bool) -> tuple[np.ndarray, np.ndarray]:
    """``λ`` ``(n_lines, m, q)`` and the moments of ``δλ = Z B δY R``."""
    th = opts.resolved_threads
    m = asm.n_pairs
    sub0 = in_names[0].partition(SEP)[0]   # any output will do for the blocks: λ needs none
    out0 = [f"{sub0}{SEP}{asm.substructure(sub0).outputs[0]}"]
    C, X, Yy, D = asm.blocks(out0, in_names, threads=th)
    _Yc, _a, b = _core.adjoints(C, X, Yy, D, opts)
    parts = _parts(asm, [], in_names, list(unc))
    # Z B_r for every part in one kernel call: I · C⁻¹ · [B_r …] (Rust)
    widths = [p.B_r.shape[1] for p in parts]
    ZB = kernel(np.eye(m, dtype=complex), C, np.concatenate([p.B_r for p in parts], axis=1).astype(complex),
                options=opts)
    nf, _, q = b.shape
    acc = np.zeros((nf, m * q, m * q), dtype=complex) if cov else np.zeros(b.shape)
    o = 0
    for part, w in zip(parts, widths):
        acc += _moments(unc[part.name], part, ZB[:, :, o:o + w], _right_factor(part, b), cov)
        o += w
    return b, acc


def propagate_transmissibility(asm: Assembly, inputs: Sequence[str] | str, uncertainty: Mapping[str, Any], *,
                               kind: str = "force", outputs: Sequence[str] | str | None = None,
                               covariance: bool = False, method: str | None = None, threads: int | None = None,
                               options: SolveOptions | None = None, **solve: Any) -> Propagated:
    """First-order std (and covariance) of a transmissibility of
    :mod:`fbsfast.coupling.paths`.

    ``kind="force"``: the interface force transmissibility
    (:func:`fbsfast.coupling.paths.transmissibility`, outputs the pairs), ``δλ = Z B δY R``.
    ``kind="motion"``: :func:`fbsfast.coupling.paths.motion_transmissibility`
    ``T = Y_C[o, i] Y_C[i, i]⁻¹`` of ``outputs`` per unit motion at the
    ``inputs``; the rows share the FRF errors, so ``δT = (δY_C[o, i] −
    T δY_C[i, i]) Y_C[i, i]⁻¹`` is taken through the joint covariance of
    ``δY_C`` on the rows ``o ∪ i`` (:func:`propagate` with
    ``covariance=True``): ``cov T = J cov(Y_C) Jᴴ``,
    ``J = (S_o − T S_i) ⊗ Y_C[i, i]⁻ᵀ`` per line (``Y_C[i, i]`` must be
    invertible). Options as :func:`propagate`.
    """
    unc = _checked(asm, uncertainty)
    if kind not in ("force", "motion"):
        raise ValueError(f"kind must be 'force' or 'motion', got {kind!r}")
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    if kind == "force":
        if outputs is not None:
            raise ValueError("the interface force transmissibility has the pairs as outputs: give no outputs "
                             "(or kind='motion')")
        lam, acc = _force_moments(asm, in_names, unc, opts, covariance)
        frf = FRF.from_validated(asm.freq, lam, tuple(asm.pair_labels), tuple(in_names), "receptance")
        if not covariance:
            return Propagated(frf, np.sqrt(acc))
        return Propagated(frf, _diag_std(acc, lam.shape), acc)
    if outputs is None:
        raise ValueError("kind='motion' needs outputs (the responses per unit motion at the inputs)")
    _, out_names = asm.dof_indices(outputs, "output")
    _, as_outputs = asm.dof_indices(in_names, "output")      # the inputs' driving points are needed
    rows = list(dict.fromkeys(out_names + as_outputs))
    full = propagate(asm, rows, in_names, unc, covariance=True, options=opts)
    Y, Cy = full.frf.data, full.covariance
    nf, n, q = Y.shape
    io = [rows.index(x) for x in out_names]
    ii = [rows.index(x) for x in as_outputs]
    p = len(io)
    Yinv = np.linalg.inv(Y[:, ii, :])                          # (q, q) per line (numpy glue)
    T = Y[:, io, :] @ Yinv
    A = -(T @ np.eye(n)[ii])                                    # S_o − T S_i  (nf, p, n)
    A[:, np.arange(p), io] += 1.0
    J = np.einsum("nok,nli->noikl", A, Yinv).reshape(nf, p * q, n * q)
    cov = J @ Cy @ np.conj(J.transpose(0, 2, 1))
    frf = FRF.from_validated(asm.freq, T, tuple(out_names), tuple(in_names), asm.quantity)
    return Propagated(frf, _diag_std(cov, T.shape), cov if covariance else None)


def propagate_response_psd(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str, psd: Any,
                           uncertainty: Mapping[str, Any], *, excitation: str = "force", covariance: bool = False,
                           method: str | None = None, threads: int | None = None,
                           options: SolveOptions | None = None, **solve: Any) -> Spread:
    """First-order std of the response PSD matrices ``S = H S_in Hᴴ``
    (:func:`fbsfast.coupling.paths.response_psd`; ``H = Y_C``, or the motion
    transmissibility for ``excitation="motion"``), the input PSD ``psd``
    ``(n_lines, q, q)`` or ``(n_lines, q)`` held exact.

    ``δS = δH S_in Hᴴ + H S_in δHᴴ`` is linear in ``δH`` and its conjugate;
    with ``z = vec δH`` circular (``E z zᵀ = 0``) ``cov S = J₁ C J₁ᴴ +
    J₂ C̄ J₂ᴴ`` from the covariance ``C`` of ``H``. Returns a
    :class:`Spread` ``(n_lines, p, p)`` (``circular=False``: an auto-PSD's
    error is real; ``covariance`` ``(n_lines, p², p²)`` on request).
    """
    if excitation not in ("force", "motion"):
        raise ValueError(f"excitation must be 'force' or 'motion', got {excitation!r}")
    solve_kw = dict(method=method, threads=threads, options=options, **solve)
    if excitation == "force":
        P = propagate(asm, outputs, inputs, uncertainty, covariance=True, **solve_kw)
    else:
        P = propagate_transmissibility(asm, inputs, uncertainty, kind="motion", outputs=outputs, covariance=True,
                                       **solve_kw)
    H, C = P.frf.data, P.covariance
    nf, p, q = H.shape
    S_in = np.asarray(psd, dtype=complex)
    if S_in.shape == (nf, q):
        S_in = S_in[:, :, None] * np.eye(q)[None]
    if S_in.shape != (nf, q, q):
        raise ValueError(f"psd has shape {S_in.shape}, expected ({nf}, {q}, {q}) or ({nf}, {q})")
    Hh = np.conj(H.transpose(0, 2, 1))
    S = H @ S_in @ Hh
    M, N = S_in @ Hh, H @ S_in                                  # (q, p), (p, q)
    eye = np.eye(p)
    J1 = np.einsum("uw,niv->nuvwi", eye, M).reshape(nf, p * p, p * q)
    J2 = np.einsum("vw,nui->nuvwi", eye, N).reshape(nf, p * p, p * q)
    cov = J1 @ C @ np.conj(J1.transpose(0, 2, 1)) + J2 @ np.conj(C) @ np.conj(J2.transpose(0, 2, 1))
    return Spread(S, _diag_std(cov, S.shape), cov if covariance else None, circular=False)


def _linear_variance(u: FRFUncertainty, part: _Part, G: np.ndarray, lines: slice) -> np.ndarray:
    """``E|Σ_jl G_kjl δH_jl|²`` ``(n, K)`` for the lines ``lines`` and
    coefficients ``G`` ``(n, K, r, c)`` on a part's rows and columns (the
    independent part and the gains)."""
    ro, ri = _axis(part.row_pos)
    co, ci = _axis(part.col_pos)
    G = G[:, :, ro][:, :, :, co]
    out = np.zeros(G.shape[:2])
    ind = u._independent(lines, ri, ci)
    if ind is not None:
        kind, V = ind
        if kind == "relative":
            V = V[..., 0::2] + V[..., 1::2]
        out += np.einsum("nkjl,njl->nk", np.square(G.real) + np.square(G.imag), V)
    if u.has_gains:
        Hc = _block(u._H, lines, ri, ci)
        rows = np.asarray(part.row_pos, dtype=np.intp)[ro]
        cols = np.asarray(part.col_pos, dtype=np.intp)[co]
        if u._out_gain2 is not None:
            s2 = u._out_gain2[:, rows]
            g = np.einsum("nkjl,njl->nkj", G, Hc)
            out += np.einsum("nkj,nj->nk", np.abs(g) ** 2, s2 if s2.shape[0] == 1 else s2[lines])
        if u._in_gain2 is not None:
            s2 = u._in_gain2[:, cols]
            g = np.einsum("nkjl,njl->nkl", G, Hc)
            out += np.einsum("nkl,nl->nk", np.abs(g) ** 2, s2 if s2.shape[0] == 1 else s2[lines])
    return out


def propagate_contributions(asm: Assembly, output: str, inputs: Sequence[str] | str, spectrum: Any,
                            uncertainty: Mapping[str, Any], *, method: str | None = None,
                            threads: int | None = None, options: SolveOptions | None = None,
                            **solve: Any) -> ContributionSpread:
    """Path contributions to ``output`` (:func:`fbsfast.coupling.paths.path_contributions`)
    for the input spectra ``spectrum`` ``(n_lines, q)`` (exact) and the
    first-order std of each contribution, of each connection's sum, of the
    direct part and of the total.

    The contribution of pair ``k`` is ``c_k = −x_k (λ f)_k`` with
    ``x = (Y Bᵀ)[o, :]`` (uncoupled) and ``λ = Z B Y R``-derived interface
    forces, so ``δc_k = −(δY[o, :] B_kᵀ (λ f)_k + x_k (Z B)_k δY R f)``:
    a linear form ``Σ_jl G_kjl δY_jl`` per substructure whose variance is
    ``Σ_jl |G_kjl|² var_jl`` (plus the gains); a connection's or the
    total's ``G`` is the sum of its pairs' (the direct part ``Y[o, i] f``
    added to the total), so their std carries the pairs' correlation.
    Cost per line ``∝ n_pairs · rows · columns`` (numpy, in line chunks).
    """

    unc = _checked(asm, uncertainty)
    qual = asm.dof_indices([output], "output")[1][0]
    _, in_names = asm.dof_indices(inputs, "input")
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    th = opts.resolved_threads
    pc = path_contributions(asm, qual, in_names, spectrum, options=opts)
    lam, x, _d, _ = asm.forces(in_names, outputs=[qual], options=opts)
    nf, m, q = lam.shape
    f = np.asarray(spectrum, dtype=complex).reshape(nf, q)
    lf = np.einsum("nkq,nq->nk", lam, f)
    C = asm.blocks([qual], in_names, threads=th)[0]
    sizes = [len(c.a_dofs) for c in asm.connections]
    W = np.zeros((len(sizes), m))                              # pairs -> connections
    for j, (a, s) in enumerate(zip(np.cumsum([0] + sizes[:-1]), sizes)):
        W[j, a:a + s] = 1.0
    nq = m + len(sizes) + 2                                    # pairs, connections, direct, total
    var = np.zeros((nf, nq))
    for part in _parts(asm, [qual], in_names, list(unc)):
        r, c = len(part.rows), len(part.cols)
        ZB = kernel(np.eye(m, dtype=complex), C, part.B_r.astype(complex), options=opts)    # (nf, m, r) (Rust)
        Rf = np.einsum("ncq,nq->nc", _right_factor(part, lam), f)
        eo, ef = part.E_o[0], np.einsum("cq,nq->nc", part.E_i, f)
        step = max(1, min(nf, CHUNK_BYTES * 4 // max(16 * nq * r * c, 1)))
        for a0 in range(0, nf, step):
            sl = slice(a0, min(nf, a0 + step))
            G = np.empty((sl.stop - a0, nq, r, c), dtype=complex)
            Gp = G[:, :m]
            Gp[...] = -(eo[None, None, :, None] * (part.B_c[None] * lf[sl, :, None])[:, :, None, :])
            Gp -= (x[sl, 0, :, None] * ZB[sl])[:, :, :, None] * Rf[sl, None, None, :]
            G[:, m:m + len(sizes)] = np.einsum("jk,nkrc->njrc", W, Gp)
            G[:, -2] = eo[None, :, None] * ef[sl, None, :]
            G[:, -1] = Gp.sum(axis=1) + G[:, -2]
            var[sl] += _linear_variance(unc[part.name], part, G, sl)
    sd = np.sqrt(var)
    return ContributionSpread(pc, sd[:, -1], sd[:, -2], sd[:, :m], sd[:, m:m + len(sizes)])


def propagate_vpt(vpt: Any, frf: FRF, uncertainty: Any, *, covariance: bool = False) -> Propagated:
    """First-order std (and covariance) of a virtual point transformation
    ``Y_q = T_u Y T_fᵀ`` (:meth:`fbsfast.VPT.transform`) of a measured
    ``frf`` with the error model ``uncertainty`` (its shape), the
    transformations held fixed: ``var Y_q = |A_u|² var |A_f|²ᵀ`` per line
    for independent errors (:meth:`fbsfast.VPT.operators`: ``T_u``, ``T_f``
    and the passed-through channels; per line with per-line weights), the
    gain errors as in :func:`propagate`."""

    if not isinstance(vpt, VPT):
        raise ValueError(f"vpt must be an fbsfast.VPT, got {type(vpt).__name__}")
    if not isinstance(frf, FRF):
        raise ValueError(f"frf must be a labelled fbsfast.FRF, got {type(frf).__name__}")
    u = uncertainty if isinstance(uncertainty, FRFUncertainty) else FRFUncertainty(uncertainty)
    if u.shape != frf.data.shape:
        raise ValueError(f"uncertainty has shape {u.shape}; the FRF has {frf.data.shape} (lines, outputs, inputs)")
    Yq = vpt.transform(frf)                                    # checks the labels and the lines
    op = {x: k for k, x in enumerate(frf.outputs)}
    ip = {x: k for k, x in enumerate(frf.inputs)}
    rows = [op[x] for x in vpt.channels.labels]
    cols = [ip[x] for x in vpt.impacts.labels]
    Au, Af = vpt.operators()
    nf = frf.data.shape[0]
    Lf = np.broadcast_to(Au, (nf,) + Au.shape[-2:])
    R = np.broadcast_to(np.swapaxes(Af, -1, -2), (nf, Af.shape[-1], Af.shape[-2]))
    empty = np.zeros((0, 0))
    part = _Part("vpt", list(vpt.channels.labels), list(vpt.impacts.labels), rows, cols, empty, empty, empty, empty)
    acc = _moments(u, part, Lf, R, covariance)
    if not covariance:
        return Propagated(Yq, np.sqrt(acc))
    return Propagated(Yq, _diag_std(acc, Yq.data.shape), acc)


# ------------------------------------------------------------------ Monte Carlo
def _maps(part: _Part, p: int, q: int, sign: float) -> tuple[np.ndarray, ...]:
    """The part's rows and columns as CSR maps into ``G = [[D, x], [y, Cc]]``
    (rows: the ``p`` outputs then the constraints; columns: the ``q`` inputs
    then the constraints); the sign of a decoupled part on the rows."""
    rows = np.concatenate([part.E_o, part.B_r], axis=0) * sign     # (p + m, r)
    cols = np.concatenate([part.E_i.T, part.B_c], axis=0)          # (q + m, c)

    def csr(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = a.T                                                     # one row per entry of the block
        nz = t != 0
        ptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int64)
        to = np.nonzero(nz)[1].astype(np.int64)
        return ptr, to, np.ascontiguousarray(t[nz], dtype=float)

    return (*csr(rows), *csr(cols))


def monte_carlo(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str,
                uncertainty: Mapping[str, Any], n: int = 1000, seed: int | None = 0, *,
                q: Sequence[float] = (2.5, 50.0, 97.5), common_random_numbers: bool = False,
                keep_samples: bool = False, method: str | None = None, threads: int | None = None,
                options: SolveOptions | None = None, **solve: Any) -> MonteCarlo:
    """Monte Carlo statistics of the coupled FRF under the FRF errors of
    ``uncertainty`` (as :func:`propagate`), in one Rust call.

    Each sample perturbs every needed entry of each uncertain substructure
    (its rows at the outputs and interface, columns at the inputs and
    interface) by an independent complex circular Gaussian of variance
    ``E|δH|²`` and, where the model has gain errors, by ``H[j, l] (ε_j +
    ε_l)`` with one circular Gaussian gain error per output channel and per
    input (the row's or column's common factor): the perturbation enters the blocks of the interface problem
    through the same signed Boolean maps as the FRF itself, and each
    (sample, line) is solved like a coupling line. A task is one line with
    all its samples, so mean, standard deviations and percentiles are
    computed in the core without holding the samples (``n × n_lines × p ×
    q``) unless ``keep_samples``.

    Parameters
    ----------
    n : int
        Samples (≥ 2).
    seed : int or None
        The random streams: sample ``s`` of line ``k`` has its own stream
        keyed by ``(seed, s, k)`` — the results do not depend on
        ``threads``. None draws a fresh seed.
    q : percent levels of the percentiles of ``|Y|``.
    common_random_numbers : bool
        One random pattern per sample for every line (keyed by ``(seed,
        s)``), scaled by each line's σ: each line's statistics are still
        exact, but the lines' Monte Carlo errors are correlated (smooth
        bands across frequency).
    keep_samples : keep the samples ``(n, n_lines, p, q)`` in the result.
    method, threads, options, **solve
        Solve options (``method="lu"`` by default).
    """
    import time

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2 (samples), got {n!r}")
    levels = tuple(float(x) for x in q)
    if any(not 0 <= x <= 100 for x in levels):
        raise ValueError(f"percentile levels q must be in [0, 100], got {levels}")
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0])
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64) or None, got {seed!r}")
    t0 = time.perf_counter()
    unc = _checked(asm, uncertainty)
    out_names, in_names = _names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    nominal = asm.couple(out_names, in_names, options=opts)
    C, X, Yy, D = asm.blocks(out_names, in_names, threads=opts.resolved_threads)
    p, qn = D.shape[1:]
    parts = []
    for part in _parts(asm, out_names, in_names, list(unc)):
        if not part.rows or not part.cols:
            continue
        sign = -1.0 if asm.is_negated(part.name) else 1.0
        u = unc[part.name]
        independent = u._var is not None or u._level is not None
        std = np.ascontiguousarray(np.sqrt(_gathered(u, part))) if independent else None
        H = rg = cg = None
        if u.has_gains:    # the gains multiply the model's nominal FRF at the part's entries
            H = np.ascontiguousarray(u._H[:, part.row_pos][:, :, part.col_pos], dtype=complex)
            if u._out_gain2 is not None:
                rg = np.ascontiguousarray(u.output_gain[:, part.row_pos], dtype=float)
            if u._in_gain2 is not None:
                cg = np.ascontiguousarray(u.input_gain[:, part.col_pos], dtype=float)
        parts.append((*_maps(part, p, qn, sign), std, H, rg, cg))
    mean, std, mstd, pct, samples = _core.monte_carlo(C, X, Yy, D, parts, int(n), int(seed),
                                                      bool(common_random_numbers), list(levels),
                                                      bool(keep_samples), opts)
    return MonteCarlo(nominal, mean, std, mstd, pct, levels, int(n), time.perf_counter() - t0, samples)
