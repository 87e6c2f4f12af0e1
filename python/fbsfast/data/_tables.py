"""Channel and impact tables as rows: the one reader behind :mod:`fbsfast.vpt`
and the pyFBS converters of :mod:`fbsfast.io.peers` (pyFBS's columns)."""

from __future__ import annotations

import csv
from collections.abc import Mapping
from typing import Any


def records(table: Any, what: str) -> list[dict[str, Any]]:
    """Rows of a DataFrame, a mapping of columns, a list of dicts or a CSV path."""
    if isinstance(table, (str, bytes)) or hasattr(table, "__fspath__"):
        try:
            with open(table, newline="", encoding="utf-8-sig") as fh:
                return [dict(r) for r in csv.DictReader(fh)]
        except OSError as exc:
            raise ValueError(f"{what}: cannot read {table!r}: {exc.strerror or exc}") from None
    if hasattr(table, "to_dict") and hasattr(table, "columns"):  # pandas DataFrame, duck-typed
        return list(table.to_dict("records"))
    if isinstance(table, Mapping):
        cols = {k: list(v) for k, v in table.items()}
        n = {len(v) for v in cols.values()}
        if len(n) > 1:
            raise ValueError(f"{what}: columns have different lengths {sorted(n)}")
        return [{k: v[i] for k, v in cols.items()} for i in range(n.pop() if n else 0)]
    rows = list(table)
    if not all(isinstance(r, Mapping) for r in rows):
        raise ValueError(f"{what}: expected a DataFrame, a CSV path, a mapping of columns or a list of dicts")
    return [dict(r) for r in rows]
