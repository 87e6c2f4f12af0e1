"""Degree-of-freedom labels: ``NODE:DIR``.

``DIR`` is one of ``+X +Y +Z +RX +RY +RZ`` — or ``-X`` … ``-RZ`` for a
sensor or an excitation mounted the other way round — or ``S`` for a scalar
such as a microphone's pressure. ``NODE`` is any non-empty text and may hold
colons itself: ``FRLI1:+X``, ``ti_l:INP:+RX``, ``mic:reri:S``.

A reversed label is stored in its canonical (``+``) form with a sign of −1:
the FRF row (output) or column (input) is negated once, when the data is
labelled, so that every later operation works in one consistent frame.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: direction names, and their unit vectors / rotation axes
DIRECTIONS = ("X", "Y", "Z", "RX", "RY", "RZ")
SCALAR = "S"


@dataclass(frozen=True)
class DoF:
    """A parsed label: ``node``, canonical ``direction`` (``X`` … ``RZ`` or
    ``S``) and the ``sign`` (−1 for a reversed sensor/excitation)."""

    node: str
    direction: str
    sign: int = 1

    @property
    def label(self) -> str:
        """The canonical label (``+`` direction, or ``S``)."""
        return f"{self.node}:{self.direction}" if self.direction == SCALAR else f"{self.node}:+{self.direction}"

    @property
    def is_scalar(self) -> bool:
        return self.direction == SCALAR

    @property
    def is_rotation(self) -> bool:
        return self.direction.startswith("R")


def parse(label: str, what: str = "label") -> DoF:
    """Parse ``NODE:DIR``; a clear ``ValueError`` names a malformed label."""
    if not isinstance(label, str):
        raise ValueError(f"{what} {label!r} is not a string 'NODE:DIR'")
    node, sep, d = label.strip().rpartition(":")
    if not sep or not node:
        raise ValueError(f"{what} {label!r} is not 'NODE:DIR' (DIR one of +X +Y +Z +RX +RY +RZ, -…, or S)")
    d = d.upper()
    if not d:
        raise ValueError(f"{what} {label!r} has no direction after ':' (+X +Y +Z +RX +RY +RZ, -…, or S)")
    if d == SCALAR:
        return DoF(node, SCALAR, 1)
    sign = 1
    if d[:1] in "+-":
        sign = -1 if d[0] == "-" else 1
        d = d[1:]
    if d not in DIRECTIONS:
        raise ValueError(f"{what} {label!r}: direction {label.rpartition(':')[2]!r} is not one of "
                         "+X +Y +Z +RX +RY +RZ (or -…) or S")
    return DoF(node, d, sign)


def canonical(labels: Iterable[str], what: str) -> tuple[list[str], np.ndarray]:
    """Canonical labels and signs of a label list; duplicates are an error
    naming them (a label and its reversed form are the same DoF)."""
    dofs = [parse(x, what) for x in labels]
    names = [d.label for d in dofs]
    seen: dict[str, int] = {}
    dup = []
    for i, nm in enumerate(names):
        if nm in seen:
            dup.append(nm)
        seen.setdefault(nm, i)
    if dup:
        raise ValueError(f"duplicated {what}s: {sorted(set(dup))}")
    return names, np.array([d.sign for d in dofs], dtype=np.int8)


def closest(label: str, known: Sequence[str], n: int = 3) -> str:
    """`` (closest: a, b)`` for an error message, or ``""``."""
    near = difflib.get_close_matches(label, list(known), n=n, cutoff=0.5)
    return f" (closest: {', '.join(near)})" if near else ""


def index_of(labels: Sequence[str], wanted: Iterable[str], what: str) -> np.ndarray:
    """Positions of ``wanted`` labels (canonicalised) in ``labels``."""
    pos = {nm: i for i, nm in enumerate(labels)}
    out = []
    for w in wanted:
        d = parse(w, what)
        i = pos.get(d.label)
        if i is None:
            raise ValueError(f"unknown {what} {w!r}{closest(d.label, labels)}")
        out.append(i)
    return np.array(out, dtype=np.intp)


def per_dof(value: Any, labels: Sequence[str], what: str) -> np.ndarray:
    """``value`` as one complex number per label: one number for all, one
    per label (in order), or a table by direction (``{"X": 1e6, "RZ": 2e3}``,
    looked up with each label's direction)."""
    d = len(labels)
    if isinstance(value, Mapping):
        table = {str(key).upper().lstrip("+"): v for key, v in value.items()}
        out = []
        for lab in labels:
            dirn = parse(lab, what).direction
            if dirn not in table:
                raise ValueError(f"{what}: no value for direction {dirn!r} of {lab!r} (given: {sorted(table)})")
            out.append(table[dirn])
        return np.asarray(out, dtype=complex)
    arr = np.asarray(value, dtype=complex)
    if arr.ndim == 0:
        return np.full(d, complex(arr))
    if arr.shape != (d,):
        raise ValueError(f"{what} has shape {arr.shape}, expected a scalar, ({d},) or a direction mapping")
    return arr
