"""Operating data: labelled response spectra and cross-spectral densities.

Component TPA (:mod:`fbsfast.tpa`; van der Seijs et al., MSSP 2016) starts from
what a vehicle does in operation, not from FRFs. :class:`Operating` holds it
per frequency line, with the same channel labels as :class:`~fbsfast.FRF`:

- ``kind="spectra"``: complex spectra ``(n_lines, n_channels, n_cases)``,
  one column per operating case (a run, a speed, a road, an order cut) —
  each column is one right-hand side of the per-line inversion;
- ``kind="csd"``: cross-spectral density matrices ``(n_lines, n_channels,
  n_channels)``, Hermitian positive semi-definite per line (partially
  coherent road input: the sources are not in phase and only ``S_uu`` is
  meaningful).

``to_csd()`` turns spectra into their ensemble CSD ``S = U Uᴴ / n_cases``.
Nothing is copied on construction except to convert the dtype (once the
shape fits the labels); data whose complex128 form would not fit in the
memory available (a copy, or a view such as a broadcast) is refused first.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from . import dofs
from ._arrays import COMPLEX, check_fits, index_view, numeric, to_complex
from ._scaled import POWER_UNDERFLOW
from ._scaled import rms as scaled_rms
from .bands import band_rms
from .frf import LINE_RTOL, check_same_lines

__all__ = ["Operating", "QUANTITIES", "RESPONSE_OF"]

#: what an operating channel measures
QUANTITIES = ("displacement", "velocity", "acceleration", "force", "pressure", "mixed")
#: the response quantity an FRF quantity turns a force into
RESPONSE_OF = {"receptance": "displacement", "mobility": "velocity", "accelerance": "acceleration"}
#: relative tolerance of the Hermitian check of a CSD (its rounding after averaging)
HERMITIAN_RTOL = 1e-8
KINDS = ("spectra", "csd")


class Operating:
    """Operating responses (or forces) per frequency line, labelled.

    Parameters
    ----------
    freq : (n_lines,) array_like
        Frequencies in Hz, finite, non-negative, strictly increasing.
    data : array_like
        ``kind="spectra"``: ``(n_lines, n_channels, n_cases)`` complex spectra
        (a 2-D ``(n_lines, n_channels)`` array is one case);
        ``kind="csd"``: ``(n_lines, n_channels, n_channels)`` Hermitian
        cross-spectral densities.
    channels : sequence of str
        Channel labels ``NODE:DIR`` as in :class:`~fbsfast.FRF`; unique; a
        reversed channel (``NODE:-DIR``) is stored in the canonical direction
        with its sign flipped.
    cases : sequence of str, optional
        Names of the operating cases (spectra only); ``"case0"``, … by default.
    kind : {"spectra", "csd"}
    quantity : {"displacement", "velocity", "acceleration", "force", "pressure", "mixed"}
        What the channels measure; checked against an FRF's quantity where
        both meet (receptance ↔ displacement, mobility ↔ velocity,
        accelerance ↔ acceleration; ``"mixed"`` is not checked).
    """

    def __init__(self, freq: Any, data: Any, channels: Sequence[str], cases: Sequence[str] | None = None, *,
                 kind: str = "spectra", quantity: str = "displacement") -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {QUANTITIES}, got {quantity!r}")
        f = np.asarray(freq, dtype=float)
        if f.ndim != 1 or f.size == 0:
            raise ValueError(f"freq must be a non-empty 1-D array, got shape {f.shape}")
        if not np.all(np.isfinite(f)) or f.min() < 0:
            raise ValueError("freq must be finite and >= 0 Hz")
        if f.size > 1 and np.any(np.diff(f) <= 0):
            k = int(np.flatnonzero(np.diff(f) <= 0)[0])
            raise ValueError(f"freq must be strictly increasing (line {k + 1}: {f[k + 1]} Hz after {f[k]} Hz)")
        d = numeric(data, "data")  # converted once its shape fits the labels (a broadcast is not copied first)
        if kind == "spectra" and d.ndim == 2:
            d = d[:, :, None]
        if d.ndim != 3:
            raise ValueError(f"data must be (n_lines, n_channels, {'n_cases' if kind == 'spectra' else 'n_channels'})"
                             f", got shape {d.shape}")
        if d.shape[0] != f.size:
            raise ValueError(f"data has {d.shape[0]} lines but freq has {f.size}")
        names, sign = dofs.canonical(channels, "channel")
        ch = tuple(names)
        if len(ch) != d.shape[1]:
            raise ValueError(f"{len(ch)} channel labels for {d.shape[1]} channels in data")
        if kind == "csd":
            if d.shape[2] != d.shape[1]:
                raise ValueError(f"a CSD must be (n_lines, n_channels, n_channels), got shape {d.shape}")
            if cases is not None:
                raise ValueError("cases are for kind='spectra'; a CSD has none")
            cs: tuple[str, ...] = ()
        else:
            given = None if cases is None else tuple(str(c) for c in cases)
            if given is not None and len(given) != d.shape[2]:
                raise ValueError(f"{len(given)} case names for {d.shape[2]} cases in data")
        # every use reads the data in full (the finite check below first): a view (a broadcast) larger
        # than memory is refused like a copy, before a default case name is made
        check_fits(d.shape, COMPLEX, "data")
        if kind == "spectra":
            cs = tuple(f"case{j}" for j in range(d.shape[2])) if given is None else given
            if len(set(cs)) != len(cs):
                raise ValueError("case names must be unique")
        d = to_complex(d, "data")
        if np.any(sign < 0):  # a reversed sensor: flip its sign into the canonical direction
            d = d * sign[None, :, None]
            if kind == "csd":
                d = d * sign[None, None, :]
        bad = _first_nonfinite(d)
        if bad is not None:
            k, i = bad
            raise ValueError(f"data is not finite at line {k} ({f[k]} Hz), channel {ch[i]!r}")
        if kind == "csd":
            check_hermitian(d, f, ch, "data")
        self.freq = f
        self.data = d
        self.channels = ch
        self.cases = cs
        self.kind = kind
        self.quantity = quantity

    # ------------------------------------------------------------------ constructors

    @classmethod
    def spectra(cls, freq: Any, data: Any, channels: Sequence[str], cases: Sequence[str] | None = None, *,
                quantity: str = "displacement") -> Operating:
        """Complex spectra ``(n_lines, n_channels, n_cases)``."""
        return cls(freq, data, channels, cases, kind="spectra", quantity=quantity)

    @classmethod
    def csd(cls, freq: Any, data: Any, channels: Sequence[str], *, quantity: str = "displacement") -> Operating:
        """Cross-spectral densities ``(n_lines, n_channels, n_channels)``."""
        return cls(freq, data, channels, kind="csd", quantity=quantity)

    @classmethod
    def from_validated(cls, freq: np.ndarray, data: np.ndarray, channels: tuple[str, ...], cases: tuple[str, ...],
                       kind: str, quantity: str) -> Operating:
        """Wrap arrays already checked (internal results; no copy, no check)."""
        obj = cls.__new__(cls)
        obj.freq, obj.data, obj.channels, obj.cases = freq, data, channels, cases
        obj.kind, obj.quantity = kind, quantity
        return obj

    # ------------------------------------------------------------------ shape and labels

    @property
    def n_lines(self) -> int:
        return int(self.freq.size)

    @property
    def n_channels(self) -> int:
        return len(self.channels)

    @property
    def n_cases(self) -> int:
        """Operating cases (0 for a CSD)."""
        return len(self.cases)

    @property
    def is_csd(self) -> bool:
        return self.kind == "csd"

    def __repr__(self) -> str:
        what = f"{self.n_cases} cases" if self.kind == "spectra" else "CSD"
        return (f"Operating({self.n_lines} lines {self.freq[0]:g}–{self.freq[-1]:g} Hz, {self.n_channels} channels, "
                f"{what}, {self.quantity})")

    def channel_index(self, labels: Iterable[str]) -> np.ndarray:
        """Positions of ``labels`` among the channels; a missing label is named."""
        pos = {c: i for i, c in enumerate(self.channels)}
        out = []
        for x in labels:
            if x not in pos:
                raise ValueError(f"channel {x!r} is not in the operating data (channels like "
                                 f"{list(self.channels[:4])})")
            out.append(pos[x])
        return np.asarray(out, dtype=np.intp)

    def sel(self, channels: Iterable[str] | None = None, cases: Iterable[str] | None = None) -> Operating:
        """The operating data at ``channels`` (and ``cases``, spectra only)."""
        d, ch, cs = self.data, self.channels, self.cases
        if channels is not None:
            labels = list(channels)
            idx = index_view(self.channel_index(labels))  # a view for a slice of channels
            d = d[:, idx, :][:, :, idx] if self.is_csd else d[:, idx, :]
            ch = tuple(labels)
        if cases is not None:
            if self.is_csd:
                raise ValueError("a CSD has no cases to select")
            names = list(cases)
            pos = {c: j for j, c in enumerate(self.cases)}
            missing = [c for c in names if c not in pos]
            if missing:
                raise ValueError(f"case {missing[0]!r} is not in the operating data (cases {list(self.cases)[:6]})")
            d = d[:, :, [pos[c] for c in names]]
            cs = tuple(names)
        return Operating.from_validated(self.freq, d, ch, cs, self.kind, self.quantity)

    def lines(self, index: slice | Sequence[int]) -> Operating:
        """The operating data on a subset of lines."""
        return Operating.from_validated(self.freq[index], self.data[index], self.channels, self.cases, self.kind,
                                        self.quantity)

    def band(self, fmin: float | None = None, fmax: float | None = None) -> Operating:
        """The lines with ``fmin <= f <= fmax``."""
        lo = -np.inf if fmin is None else fmin
        hi = np.inf if fmax is None else fmax
        return self.lines(np.flatnonzero((self.freq >= lo) & (self.freq <= hi)))

    # ------------------------------------------------------------------ derived quantities

    def to_csd(self) -> Operating:
        """The ensemble CSD of spectra, ``S = U Uᴴ / n_cases`` per line (a CSD is returned as it is)."""
        if self.is_csd:
            return self
        self._power()                                # refused where a power leaves float64
        u = self.data
        s = np.matmul(u, u.conj().transpose(0, 2, 1)) / max(u.shape[2], 1)
        return Operating.from_validated(self.freq, s, self.channels, (), "csd", self.quantity)

    def auto(self) -> np.ndarray:
        """Each channel's power per line ``(n_lines, n_channels)``: the CSD's
        diagonal, or ``mean_j |u_ij|²`` over the cases of spectra."""
        if self.is_csd:
            return np.einsum("kii->ki", self.data).real.copy()
        return self._power()

    def _power(self) -> np.ndarray:
        """``mean_j |u_ij|²`` of spectra, refused where it leaves float64 (spectra beyond about 1e154 or,
        not zero, below 1e-154 in the units given), naming channel and line: a
        CSD or power of ``inf`` or rounded to the subnormals is no result."""
        d = self.data
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            p = np.mean(np.abs(d) ** 2, axis=2)          # one formula whatever the layout: the same rounding
        suspect = ~np.isfinite(p) | (p < POWER_UNDERFLOW)
        if suspect.any():
            ks, cs = np.nonzero(suspect)
            r = scaled_rms(d[ks, cs], axis=1)            # exact at any scale: only the suspect entries
            bad = ~np.isfinite(p[ks, cs]) | (r > 0)
            if bad.any():
                a = int(np.argmax(bad))
                k, c = int(ks[a]), int(cs[a])
                way = "overflows" if not np.isfinite(p[k, c]) else "underflows"
                raise ValueError(f"the power of channel {self.channels[c]!r} {way} float64 at line {k} "
                                 f"({self.freq[k]:g} Hz; RMS {r[a]:.3g}): give the data in other units")
        return p

    def band_rms(self, band: tuple[float, float] | None = None) -> np.ndarray:
        """Each channel's RMS over ``band`` (Hz; all lines if None),
        ``√(∫ S df)`` of its auto-spectrum (a CSD; spectra as their mean
        power per line), by :func:`fbsfast.band_rms`."""

        return band_rms(self.freq, self.auto(), band)

    def same_lines(self, freq: np.ndarray, what: str, rtol: float = LINE_RTOL) -> None:
        """Refuse ``freq`` unless it is this data's frequency axis (within ``rtol``)."""
        check_same_lines(self.freq, np.asarray(freq, dtype=float), what, rtol)

    def copy(self) -> Operating:
        return Operating.from_validated(self.freq.copy(), self.data.copy(), self.channels, self.cases, self.kind,
                                        self.quantity)


def _first_nonfinite(d: np.ndarray) -> tuple[int, int] | None:
    bad = ~np.isfinite(d)
    if not bad.any():
        return None
    k, i, _ = np.argwhere(bad)[0]
    return int(k), int(i)


def check_hermitian(s: np.ndarray, freq: np.ndarray, channels: Sequence[str], what: str,
                    rtol: float = HERMITIAN_RTOL) -> None:
    """Refuse a CSD that is not Hermitian per line (to ``rtol`` of its
    largest diagonal entry) or whose diagonal is negative, naming the first
    offending line and entry."""
    if s.shape[1] == 0:
        return
    diag = np.einsum("kii->ki", s)
    scale = np.maximum(np.abs(diag).max(axis=1), np.finfo(float).tiny)
    asym = np.abs(s - s.conj().transpose(0, 2, 1)).max(axis=(1, 2)) / scale
    bad = np.flatnonzero(asym > rtol)
    if bad.size:
        k = int(bad[0])
        d = np.abs(s[k] - s[k].conj().T)
        i, j = np.unravel_index(int(np.argmax(d)), d.shape)
        raise ValueError(f"{what} is not Hermitian at line {k} ({freq[k]} Hz): S[{channels[i]!r}, {channels[j]!r}] "
                         f"differs from conj(S[{channels[j]!r}, {channels[i]!r}]) by {asym[k]:.2e} of the largest "
                         f"auto-spectrum")
    neg = diag.real < -rtol * scale[:, None]
    if neg.any():
        k, i = np.argwhere(neg)[0]
        raise ValueError(f"{what} has a negative auto-spectrum at line {int(k)} ({freq[int(k)]} Hz), channel "
                         f"{channels[int(i)]!r}: {diag[k, i].real:.3e}")
