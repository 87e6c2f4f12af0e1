"""The edits of a what-if study: what is changed on which path."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..models.connectors import Connector

__all__ = ["Edit", "Scale", "Mute", "Replace", "ScaleStiffness", "checked_edits"]


def _factor(value: Any, what: str) -> complex:
    if isinstance(value, bool):
        raise ValueError(f"{what} must be a number, got {value!r}")
    try:
        s = complex(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(s):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return s


def _path(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{what}: the path must be a non-empty string (a connection, force or group name), "
                         f"got {value!r}")
    return value


class Edit:
    """Base class of an edit of one path (a connection of an assembly, a
    force DoF or a group of them of component TPA)."""

    path: str

    def describe(self) -> str:
        raise NotImplementedError


@dataclass(frozen=True)
class Scale(Edit):
    """The path's contribution multiplied by ``factor`` (the contribution
    itself, no re-coupling: the other paths stay as they are)."""

    path: str
    factor: Any

    def __post_init__(self) -> None:
        _path(self.path, "Scale")
        _factor(self.factor, f"Scale({self.path!r}): factor")

    def describe(self) -> str:
        s = _factor(self.factor, "factor")
        return f"scaling {self.path} by {s.real:g}" if s.imag == 0 else f"scaling {self.path} by {s:g}"


@dataclass(frozen=True)
class Mute(Edit):
    """The path removed: its contribution set to 0 (``Scale(path, 0)``);
    the target is re-synthesised from the other paths."""

    path: str

    def __post_init__(self) -> None:
        _path(self.path, "Mute")

    @property
    def factor(self) -> float:
        return 0.0

    def describe(self) -> str:
        return f"muting {self.path}"


@dataclass(frozen=True)
class Replace(Edit):
    """The path's element replaced by ``value``:

    - on an assembly (:class:`~fbsfast.whatif.CoupledBaseline`) a
      :class:`~fbsfast.models.connectors.Connector` for the connection
      ``path``, or its new stiffness (a number, one per pair or ``(d, d)``: a
      ``Spring``; per line ``(n_lines, …)``: a ``Bushing``): the assembly is
      re-coupled with it;
    - in component TPA (:class:`~fbsfast.whatif.TPABaseline`) an array of
      force spectra ``(n_lines, n, n_cases)`` (or ``(n_lines, n)``: the same
      in every case) for the ``n`` force DoFs of ``path``, or transfer FRFs
      ``(n_lines, n)`` from those DoFs to the target (an :class:`~fbsfast.FRF`
      whose outputs hold the target and whose inputs are those DoFs, or an
      array): ``kind="force"`` or ``"transfer"``.

    A replacement is exact (a design value, no error of its own): the edited
    prediction keeps the errors of what was not replaced.
    """

    path: str
    value: Any
    kind: str | None = None

    def __post_init__(self) -> None:
        _path(self.path, "Replace")
        if self.kind not in (None, "force", "transfer"):
            raise ValueError(f"Replace({self.path!r}): kind must be 'force' or 'transfer' (component TPA) or None "
                             f"(a connector), got {self.kind!r}")

    def describe(self) -> str:
        if isinstance(self.value, Connector):
            return f"replacing the connector of {self.path} by {self.value!r}"
        if self.kind is None:
            return f"replacing the stiffness of {self.path}"
        return f"replacing the {self.kind or 'force'} of {self.path}"


@dataclass(frozen=True)
class ScaleStiffness(Edit):
    """The connection's stiffness multiplied by ``factor`` (``< 1``:
    softer), re-coupled: ``Replace(path, Scaled(connector, factor))``
    (:class:`~fbsfast.models.connectors.Scaled`). Assemblies only."""

    path: str
    factor: Any

    def __post_init__(self) -> None:
        _path(self.path, "ScaleStiffness")
        s = _factor(self.factor, f"ScaleStiffness({self.path!r}): factor")
        if s == 0:
            raise ValueError(f"ScaleStiffness({self.path!r}): factor must be non-zero (a zero stiffness "
                             "disconnects: Mute the path, or remove the connection)")

    def describe(self) -> str:
        s = _factor(self.factor, "factor")
        if s.imag != 0 or s.real < 0:       # a complex or negative factor is no softening or stiffening
            return f"scaling the stiffness of {self.path} by {s.real:g}" if s.imag == 0 else \
                f"scaling the stiffness of {self.path} by {s:g}"
        word = "softening" if s.real < 1 else "stiffening"
        return f"{word} {self.path} to {s.real:g} × its stiffness"


def checked_edits(edits: Any) -> list[Edit]:
    """The edits as a list (one edit or a sequence), each an :class:`Edit`."""
    if isinstance(edits, Edit):
        return [edits]
    if edits is None or isinstance(edits, (str, bytes)):
        raise ValueError(f"edits must be an Edit or a sequence of them, got {edits!r}")
    try:
        out = list(edits)
    except TypeError:
        raise ValueError(f"edits must be an Edit or a sequence of them, got {type(edits).__name__}") from None
    for k, e in enumerate(out):
        if not isinstance(e, Edit):
            raise ValueError(f"edits[{k}] is a {type(e).__name__}, not an Edit (Scale, Mute, Replace, "
                             "ScaleStiffness)")
    return out
