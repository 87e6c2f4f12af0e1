"""Solve options: one typed object for every entry point that inverts an
interface matrix (eqs. 4.12–4.25).

:class:`SolveOptions` is validated once, when it is made, and every solver
— :func:`fbsfast.pinv`, :func:`fbsfast.kernel`, :func:`fbsfast.lm_fbs`,
:meth:`fbsfast.Assembly.couple` and the other assembly queries, sweeps,
sensitivities, :func:`fbsfast.identify`, job files — reads it the same way.
The functions also take the options as keyword arguments (numpy's and
pyFBS's names); those given replace the fields of ``options``.

==============  ==========  ==========================================================
option          default     meaning
==============  ==========  ==========================================================
``method``      ``"svd"``   ``"svd"`` truncated SVD pseudo-inverse (an LU stands in
                            where it is certified to give the same answer);
                            ``"lu"`` LU solve, no truncation (numerically singular
                            lines fall back to the SVD); ``"auto"`` LU where the
                            condition estimate is at most ``cond_limit`` and the
                            truncation keeps everything, SVD elsewhere. Sweeps and
                            sensitivities default to ``"lu"`` (a plain LU per
                            variant and line; see :func:`fbsfast.sensitivity.sweep`).
``rtol``        ``1e-15``   keep singular values strictly above ``atol + rtol·σ_max``
                            (scipy's rule; numpy's ``rcond`` is ``rtol``); 0 when
                            only ``atol`` is given
``atol``        ``0``       absolute threshold
``rank``        all         keep at most the ``rank`` largest singular values
``trunc``       none        pyFBS ``tpinv``: with ``mode="remove"`` drop the
                            ``trunc`` smallest, with ``mode="keep"`` keep the
                            ``trunc`` largest
``mode``        ``remove``  see ``trunc``
``cond_limit``  ``1e8``     condition limit of ``method="auto"``
``threads``     all cores   worker threads (``FBSFAST_NUM_THREADS`` if set)
==============  ==========  ==========================================================

The thresholds always apply, also with ``rank``/``trunc``: an exactly zero
singular value is never inverted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import InitVar, dataclass
from typing import Any

import numpy as np

from ._arrays import resolve_threads, scalar

__all__ = ["SolveOptions", "OptionError", "NUMPY_RCOND", "solve_options"]

#: numpy's default relative cut-off of ``np.linalg.pinv``.
NUMPY_RCOND = 1e-15

METHODS = ("svd", "lu", "auto")
MODES = ("remove", "keep")


class OptionError(ValueError):
    """A solve option out of its domain; ``option`` names it."""

    def __init__(self, option: str, message: str):
        super().__init__(message)
        self.option = option


def _count(value: Any, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise OptionError(name, f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def _scalar(value: Any, name: str) -> float | None:
    if value is None:
        return None
    try:
        return scalar(value, name)
    except ValueError as e:
        raise OptionError(name, str(e)) from None


@dataclass(frozen=True)
class SolveOptions:
    """How the interface matrix of every line is inverted; see the module
    docstring for the table of options and defaults.

    ``SolveOptions(rcond=…)`` is accepted as numpy's legacy name for
    ``rtol``. Every field is checked here, once: a bad value raises
    :class:`OptionError` (a ``ValueError``) naming the option.
    """

    method: str = "svd"
    rtol: float | None = None
    atol: float | None = None
    rank: int | None = None
    trunc: int | None = None
    mode: str = "remove"
    cond_limit: float = 1e8
    threads: int | None = None
    rcond: InitVar[float | None] = None

    def __post_init__(self, rcond: Any) -> None:
        set_ = object.__setattr__
        if rcond is not None and self.rtol is not None:
            raise OptionError("rcond", "give rcond or rtol, not both (rcond is numpy's legacy name for rtol)")
        set_(self, "rtol", _scalar(rcond if rcond is not None else self.rtol, "rtol"))
        set_(self, "atol", _scalar(self.atol, "atol"))
        if self.rank is not None and self.trunc is not None:
            raise OptionError("rank", "give rank or trunc, not both")
        if self.mode not in MODES:
            raise OptionError("mode", f"mode must be 'remove' or 'keep', got {self.mode!r}")
        set_(self, "rank", _count(self.rank, "rank"))
        set_(self, "trunc", _count(self.trunc, "trunc"))
        if isinstance(self.cond_limit, bool):
            raise OptionError("cond_limit", f"cond_limit must be a number >= 1, got {self.cond_limit!r}")
        try:
            limit = float(self.cond_limit)
        except (TypeError, ValueError):
            raise OptionError("cond_limit", f"cond_limit must be a number >= 1, got {self.cond_limit!r}") from None
        if not limit >= 1.0:
            raise OptionError("cond_limit", f"cond_limit must be >= 1, got {self.cond_limit!r}")
        set_(self, "cond_limit", limit)
        if self.method not in METHODS:
            raise OptionError("method", f"method must be 'svd', 'lu' or 'auto', got {self.method!r}")
        truncating = [k for k in ("rtol", "atol", "rank", "trunc") if getattr(self, k) is not None]
        if self.method == "lu" and truncating:
            if rcond is not None:
                truncating[truncating.index("rtol")] = "rcond"
            raise OptionError("method",
                              f"method='lu' solves without truncation, but {', '.join(truncating)} was given: "
                              "use method='svd' (or 'auto') to truncate the pseudo-inverse")
        if self.threads is not None:
            try:
                set_(self, "threads", resolve_threads(self.threads))
            except ValueError as e:
                raise OptionError("threads", str(e)) from None

    # ---------------------------------------------------------------- resolved values (read by the core)
    @property
    def effective_rtol(self) -> float:
        """The relative threshold used: ``rtol``, else numpy's ``1e-15``
        (0 when only ``atol`` is given)."""
        if self.rtol is not None:
            return self.rtol
        return 0.0 if self.atol is not None else NUMPY_RCOND

    @property
    def effective_atol(self) -> float:
        return 0.0 if self.atol is None else self.atol

    @property
    def count(self) -> tuple[str, int | None]:
        """The count rule: ``("all", None)``, ``("keep", k)`` or ``("remove", k)``."""
        if self.rank is not None:
            return "keep", self.rank
        if self.trunc is not None:
            return self.mode, self.trunc
        return "all", None

    @property
    def resolved_threads(self) -> int:
        """``threads``, else ``FBSFAST_NUM_THREADS``, else every core."""
        return resolve_threads(self.threads)

    @property
    def truncates(self) -> bool:
        """Whether a threshold or count other than numpy's default is set."""
        return any(getattr(self, k) is not None for k in ("rtol", "atol", "rank", "trunc"))

    def check(self, size: int) -> SolveOptions:
        """Check the options against an interface of ``size`` singular
        values (``trunc`` cannot remove more than there are); returns self."""
        if self.trunc is not None and self.mode == "remove" and self.trunc > size:
            raise OptionError("trunc", f"trunc={self.trunc} removes more singular values than the {size} there are")
        return self

    def replace(self, **changes: Any) -> SolveOptions:
        """A copy with some options changed (validated again)."""
        return dataclasses.replace(self, **changes)


_FIELDS = ("method", "rtol", "atol", "rank", "trunc", "mode", "cond_limit", "threads")


def solve_options(options: SolveOptions | None = None, **given: Any) -> SolveOptions:
    """The options of one call: ``options`` (default :class:`SolveOptions`)
    with the keyword arguments that were given (not None) in their place.
    ``rcond`` is numpy's name for ``rtol``."""
    if options is not None and not isinstance(options, SolveOptions):
        raise OptionError("options", f"options must be an fbsfast.SolveOptions, got {type(options).__name__}")
    unknown = set(given) - set(_FIELDS) - {"rcond"}
    if unknown:
        raise TypeError(f"unknown solve options {sorted(unknown)}")
    changes = {k: v for k, v in given.items() if v is not None}
    if options is None:
        return SolveOptions(**changes)
    if not changes:
        return options
    base = {f: getattr(options, f) for f in _FIELDS}
    if "rcond" in changes and "rtol" not in changes:
        base.pop("rtol")
    base.update(changes)
    return SolveOptions(**base)
