"""Old names kept importable for one release, with a ``DeprecationWarning``.

Two kinds: an attribute renamed inside a module (``renamed_attributes``,
used as the module's ``__getattr__``) and a module renamed or moved
(``alias_module``, ``alias_modules``: ``import fbsfast.old`` / ``from
fbsfast.old import x`` give the new module's objects and warn once per name;
an alias of a package answers its old submodules with their own aliases).
"""

from __future__ import annotations

import importlib
import sys
import types
import warnings
from collections.abc import Callable
from typing import Any

REMOVED_IN = "0.3"


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} is deprecated and will be removed in fbsfast {REMOVED_IN}: use {new}",
                  DeprecationWarning, stacklevel=3)


def renamed_attributes(module: str, renames: dict[str, tuple[str, Callable[[], Any]]]):
    """A module ``__getattr__`` that answers the old names of ``renames``
    (``old -> (new name, getter of the new object)``) with a warning."""

    def __getattr__(name: str) -> Any:
        if name in renames:
            new, get = renames[name]
            _warn(f"{module}.{name}", new)
            return get()
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__


class _AliasModule(types.ModuleType):
    """A module object standing for another one under its old name."""

    def __init__(self, old: str, target: types.ModuleType):
        super().__init__(old, f"Deprecated alias of {target.__name__}.")
        object.__setattr__(self, "_target", target)

    def __getattr__(self, name: str) -> Any:
        sub = sys.modules.get(f"{self.__name__}.{name}")
        if isinstance(sub, _AliasModule):   # an old submodule of an old package path
            return sub
        target = object.__getattribute__(self, "_target")
        value = getattr(target, name)
        if not name.startswith("__"):
            _warn(f"{self.__name__}.{name}", f"{target.__name__}.{name}")
        return value

    def __dir__(self) -> list[str]:
        return dir(object.__getattribute__(self, "_target"))


def alias_module(old: str, target: types.ModuleType) -> types.ModuleType:
    """Register ``old`` (a full dotted name) as a deprecated alias of ``target``."""
    alias = _AliasModule(old, target)
    sys.modules[old] = alias
    return alias


def alias_modules(root: str, moved: dict[str, str]) -> None:
    """Register every ``root.old`` of ``moved`` (``old -> new``, both relative
    to ``root``) as a deprecated alias of the imported module ``root.new``;
    parents before their submodules, as the import system asks for them."""
    for old in sorted(moved, key=lambda o: o.count(".")):
        alias_module(f"{root}.{old}", importlib.import_module(f"{root}.{moved[old]}"))


def moved_attributes(root: str, moved: dict[str, str],
                     keep: set[str] = frozenset()) -> dict[str, tuple[str, Callable[[], Any]]]:
    """The ``renamed_attributes`` entries of the top-level old module names
    of ``moved`` (not those in ``keep``): ``fbsfast.data.frf`` answers the alias."""
    return {old: (f"{root}.{new}", lambda old=old: sys.modules[f"{root}.{old}"])
            for old, new in moved.items() if "." not in old and old not in keep}
