"""Links between components (the vehicle-sensitivity paper, §2: rigid, soft and
structural links).

A :class:`Link` is a small discrete model over DoFs of the components
(``"component/NODE:DIR"``) and, for a structural link, inner DoFs of its
own (``"link/NODE:DIR"``, kept as discrete coordinates ``u_S`` in the
coupled system, eq. 6). Its matrices are written with one value per kind,

``K = k·K̂,  K_G = η·k·K̂,  C = c·Ĉ,  M = m·M̂``

so that the link's stiffness ``k``, loss factor ``η``, viscous damper
``c`` and mass ``m`` are the parameters of the sensitivities (eq. 20).
:meth:`Link.spring` builds the soft elements of the paper (a spring and
damper per DoF pair); a general structural link passes its patterns and
starts at ``k = c = m = 1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ...data import dofs
from ...data._arrays import scalar

__all__ = ["Link", "LINK_PARAMETERS"]

#: link parameter kinds and the pattern each one scales
LINK_PARAMETERS = ("stiffness", "loss_factor", "damper", "mass")


def _pattern(a: Any, d: int, what: str) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.asarray(a.toarray() if hasattr(a, "toarray") else a)
    if np.iscomplexobj(arr):
        raise ValueError(f"{what} must be real (structural damping goes in loss_factor)")
    arr = np.asarray(arr, dtype=float)
    if arr.shape != (d, d):
        raise ValueError(f"{what} has shape {arr.shape}, expected ({d}, {d}) for the link's {d} DoFs")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} is not finite")
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-300):
        raise ValueError(f"{what} is not symmetric")
    return arr


@dataclass(frozen=True)
class Link:
    """A link: DoF labels, patterns ``K̂``, ``Ĉ``, ``M̂`` over them and the
    values ``stiffness`` (``k``), ``loss_factor`` (``η``), ``damper`` (``c``)
    and ``mass`` (``m``). Labels ``"<this link's name>/…"`` are inner DoFs."""

    name: str
    dofs: tuple[str, ...]
    K: np.ndarray | None = None
    C: np.ndarray | None = None
    M: np.ndarray | None = None
    stiffness: float = 1.0
    loss_factor: float = 0.0
    damper: float = 1.0
    mass: float = 1.0
    _inner: tuple[str, ...] = field(default=(), repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ValueError(f"link name {self.name!r} must be a non-empty string without '/'")
        labels = [self.dofs] if isinstance(self.dofs, str) else list(self.dofs)
        canon = []
        for lab in labels:
            comp, sep, rest = str(lab).partition("/")
            if not sep or not comp:
                raise ValueError(f"link {self.name!r}: DoF {lab!r} is not 'component/NODE:DIR' "
                                 f"(or '{self.name}/NODE:DIR' for an inner DoF)")
            canon.append(f"{comp}/{dofs.parse(rest, f'DoF of link {self.name!r}').label}")
        if len(set(canon)) != len(canon):
            raise ValueError(f"link {self.name!r}: duplicated DoFs")
        d = len(canon)
        if d == 0:
            raise ValueError(f"link {self.name!r} has no DoFs")
        object.__setattr__(self, "dofs", tuple(canon))
        for what in ("K", "C", "M"):
            object.__setattr__(self, what, _pattern(getattr(self, what), d, f"link {self.name!r} {what}"))
        if self.K is None and self.C is None and self.M is None:
            raise ValueError(f"link {self.name!r} needs at least one of K, C, M")
        for what in LINK_PARAMETERS:
            object.__setattr__(self, what, scalar(getattr(self, what), f"link {self.name!r}: {what}"))
        object.__setattr__(self, "_inner", tuple(x for x in canon if x.partition("/")[0] == self.name))

    @classmethod
    def spring(cls, name: str, a: Sequence[str] | str, b: Sequence[str] | str | None = None, *,
               stiffness: float = 0.0, damper: float = 0.0, mass: float = 0.0, loss_factor: float = 0.0) -> Link:
        """A soft link: a spring ``k`` (structural loss factor ``η``) and a
        viscous damper ``c`` between each pair ``a[i]``–``b[i]`` (``b=None``:
        to the ground), and a link mass ``m`` lumped half at each end (all
        at ``a`` when grounded). No inner DoFs."""
        a = [a] if isinstance(a, str) else list(a)
        b = None if b is None else ([b] if isinstance(b, str) else list(b))
        if b is not None and len(b) != len(a):
            raise ValueError(f"link {name!r}: {len(a)} DoFs on side a but {len(b)} on side b")
        n = len(a)
        if b is None:
            E = np.eye(n)
            Mh = np.eye(n)
        else:
            E = np.block([[np.eye(n), -np.eye(n)], [-np.eye(n), np.eye(n)]])
            Mh = 0.5 * np.eye(2 * n)
        labels = a + (b or [])
        return cls(name, tuple(labels), K=E, C=E, M=Mh, stiffness=stiffness, loss_factor=loss_factor,
                   damper=damper, mass=mass)

    @property
    def inner(self) -> tuple[str, ...]:
        """The link's own DoFs (discrete coordinates ``u_S`` of eq. 6)."""
        return self._inner

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(M, C, K, K_G)`` of the link at its current values."""
        d = len(self.dofs)
        z = np.zeros((d, d))
        K = z if self.K is None else self.stiffness * self.K
        return (z if self.M is None else self.mass * self.M, z if self.C is None else self.damper * self.C,
                K, self.loss_factor * K)

    def derivative(self, kind: str, omega: np.ndarray) -> np.ndarray:
        """``∂Z/∂p`` per line (eq. 20's bracket, ``(n_lines, d, d)``) of the
        link's dynamic stiffness ``Z = −ω²M + iωC + (1 + iη)K`` for
        ``p`` = ``kind``."""
        d = len(self.dofs)
        w = np.asarray(omega, dtype=float)[:, None, None]
        pat = {"stiffness": self.K, "loss_factor": self.K, "damper": self.C, "mass": self.M}[kind]
        if pat is None:
            raise ValueError(f"link {self.name!r} has no {'K' if kind in ('stiffness', 'loss_factor') else kind} "
                             f"pattern: {kind}.{self.name} does not act")
        if kind == "stiffness":
            return np.broadcast_to((1 + 1j * self.loss_factor) * pat, (w.shape[0], d, d))
        if kind == "loss_factor":
            return np.broadcast_to(1j * self.stiffness * pat, (w.shape[0], d, d))
        if kind == "damper":
            return 1j * w * pat
        return -(w**2) * pat

    def with_value(self, kind: str, value: float) -> Link:
        """A copy with parameter ``kind`` set to ``value``."""
        if kind not in LINK_PARAMETERS:
            raise ValueError(f"link parameter kind must be one of {LINK_PARAMETERS}, got {kind!r}")
        return replace(self, **{kind: value})
