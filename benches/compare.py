#!/usr/bin/env python3
"""Compare two benchmark results files: the fbsfast rows of every case
measured in both, best time before and after and their ratio, as markdown.

    python benches/compare.py benches/results-0.1.json benches/results.json

A ratio above 1 + the noise of the runs (their spread, also shown) is a
slowdown worth looking at; both files should come from the same machine.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(before: dict, after: dict) -> list[list[str]]:
    out = []
    for key in sorted(set(before["cases"]) & set(after["cases"]), key=int):
        b = {c["name"]: c for c in before["cases"][key]["contenders"] if c["kind"] == "fbsfast"}
        a = {c["name"]: c for c in after["cases"][key]["contenders"] if c["kind"] == "fbsfast"}
        for name in [n for n in a if n in b]:
            tb, ta = b[name]["best_s"], a[name]["best_s"]
            noise = max(b[name].get("spread") or 1.0, a[name].get("spread") or 1.0)
            out.append([key, name, f"{tb:.4f}", f"{ta:.4f}", f"{ta / tb:.2f}", f"{noise:.2f}"])
    return out


def markdown(before: dict, after: dict) -> str:
    head = ["case", "fbsfast contender", "before (s)", "after (s)", "after / before", "run spread"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|---:|---:|---:|---:|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows(before, after)]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    before, after = (json.loads(Path(p).read_text(encoding="utf-8")) for p in argv)
    sys.stdout.write(markdown(before, after))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
