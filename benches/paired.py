#!/usr/bin/env python3
"""Paired A/B of two builds of the compiled core in one process.

On a noisy machine two benchmark runs minutes apart differ by more than a
change is worth; two builds timed alternately in one process, on the same
data, do not. This loads an older ``_core`` shared object beside the
installed one and times the same call with each in turn:

    cp python/fbsfast/_core*.so /tmp/old_core.so     # before the change
    ... rebuild / reinstall ...
    python benches/paired.py /tmp/old_core.so lm_fbs --threads 1
    python benches/paired.py /tmp/old_core.so kernel
    python benches/paired.py /tmp/old_core.so adjoints
    python benches/paired.py /tmp/old_core.so semm      # case 17's data, 128 lines

``lm_fbs``, ``kernel`` and ``adjoints`` run case 15's problem (1024 lines,
201 outputs x 6 inputs, m = 30 / 60 / 120; ``kernel`` on the contiguous
blocks numpy gets). Printed: the best time per line of each build and the
median over the pairs of old / new (above 1: the new build is faster).
BENCHMARKS.md quotes these medians where it says "paired".
"""

from __future__ import annotations

import argparse
import importlib.machinery
import importlib.util
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / "cases"))

import fbsfast  # noqa: E402
import fbsfast.coupling  # noqa: E402
import fbsfast.hybrid  # noqa: E402
import fbsfast.linalg  # noqa: E402
from data import random_symmetric  # noqa: E402
from fbsfast.data.options import solve_options  # noqa: E402


def load_core(path: str) -> types.ModuleType:
    """The shared object at ``path`` as a module of its own package (so that it
    does not replace the installed ``fbsfast._core``)."""
    pkg = types.ModuleType("paired_old")
    pkg.__path__ = []
    sys.modules["paired_old"] = pkg
    loader = importlib.machinery.ExtensionFileLoader("paired_old._core", path)
    spec = importlib.util.spec_from_file_location("paired_old._core", path, loader=loader)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def home(func: Callable[..., Any]) -> types.ModuleType:
    """The module that defines ``func``: the one whose ``_core`` it calls."""
    return sys.modules[func.__module__]


def pairs(modules: dict[str, Any], users: list[Any], call: Callable[[], Any], reps: int) -> dict[str, list[float]]:
    """Time ``call`` with each core in turn, ``reps`` times; ``users`` are the
    fbsfast modules whose ``_core`` is swapped."""
    times: dict[str, list[float]] = {k: [] for k in modules}
    saved = [u._core for u in users]
    try:
        for _ in range(reps):
            for name, core in modules.items():
                for u in users:
                    u._core = core
                t = time.perf_counter()
                call()
                times[name].append(time.perf_counter() - t)
    finally:
        for u, c in zip(users, saved):
            u._core = c
    return times


def report(label: str, times: dict[str, list[float]], per: int) -> None:
    old, new = np.array(times["old"]), np.array(times["new"])
    print(f"{label}: old {old.min() / per * 1e6:.0f} new {new.min() / per * 1e6:.0f} us/line, "
          f"median old/new {np.median(old / new):.3f}", flush=True)


def small_solve(m: int) -> tuple[Any, ...]:
    nf, no, ni = 1024, 201, 6
    rng = np.random.default_rng(m)
    ya, yb = random_symmetric(rng, nf, ni + m), random_symmetric(rng, nf, no + m)
    n = ni + m + no + m
    bu = fbsfast.signed_boolean([(ni + i, ni + m + no + i) for i in range(m)], n)
    rows, cols = np.arange(ni + m, ni + m + no), np.arange(ni)
    return nf, ya, yb, bu, rows, cols


def small(modules: dict[str, Any], what: str, m: int, th: int, reps: int) -> None:
    """One of case 15's calls at interface size ``m``, paired."""
    nf, ya, yb, bu, rows, cols = small_solve(m)
    if what == "lm_fbs":
        for method in ("lu", "svd"):
            times = pairs(modules, [home(fbsfast.lm_fbs)], lambda method=method: fbsfast.lm_fbs(
                [ya, yb], bu, rows=rows, cols=cols, method=method, threads=th), reps)
            report(f"m={m} lm_fbs {method} threads={th}", times, nf)
    elif what == "kernel":
        no, ni = len(rows), len(cols)
        x, c, y = yb[:, :no, no:].copy(), ya[:, ni:, ni:] + yb[:, no:, no:], ya[:, ni:, :ni].copy()
        times = pairs(modules, [home(fbsfast.kernel)], lambda: fbsfast.kernel(x, c, y, method="lu", threads=th), reps)
        report(f"m={m} kernel lu threads={th}", times, nf)
    else:
        opts = solve_options(None, method="lu", threads=th).check(m)

        def adjoints() -> Any:
            problem, _ = fbsfast.coupling.coupling_problem([ya, yb], bu)
            return problem.adjoints(list(rows), list(cols), opts)
        times = pairs(modules, [home(fbsfast.coupling.coupling_problem)], adjoints, reps)
        report(f"m={m} adjoints lu threads={th}", times, nf)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("old", help="the older build's _core shared object")
    ap.add_argument("what", choices=["lm_fbs", "kernel", "adjoints", "semm"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--reps", type=int, default=7)
    args = ap.parse_args()
    modules = {"old": load_core(args.old), "new": fbsfast._core}
    th = args.threads
    if args.what == "semm":
        from case17 import semm_data
        nf = 128
        num, ov = semm_data(nf)
        times = pairs(modules, [home(fbsfast.hybrid.semm)],
                      lambda: fbsfast.hybrid.semm(num, ov, semm_type="fully-extend", threads=th), args.reps)
        report(f"semm fully-extend threads={th}", times, nf)
        return
    for m in (30, 60, 120):
        small(modules, args.what, m, th, args.reps)


if __name__ == "__main__":
    main()
