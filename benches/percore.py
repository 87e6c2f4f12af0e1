#!/usr/bin/env python3
"""Case 15's per-core comparison, warm and after a pause.

On the project's Firecracker VMs memory freed by a process goes back to the
host within seconds (free page reporting), and the first touch of a fresh
huge page then costs about 1–3 s/GB (see issue 15 in BENCHMARKS.md). A call
that allocates its result pays that once per call: for case 15's 19.8 MB
result, 10–25 µs per line at m = 30, as much as the coupling itself.
`benches/run.py` interleaves its contenders, so whether a row paid it
depends on the host. This script times the same calls two ways:

- **warm**: the calls back to back (the memory a call frees is reused by
  the next, warm);
- **after a pause**: each call after `--pause` seconds of sleep (the freed
  memory has gone back to the host).

    python benches/percore.py [--reps 7] [--pause 3]

Printed: µs per line (best of the reps) and fbsfast's speed-up over numpy
on one BLAS thread, for m = 30 / 60 / 120 (1024 lines, 201 outputs x 6
inputs: `benches/paired.py`'s problem).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / "cases"))

from threadpoolctl import threadpool_limits  # noqa: E402

import fbsfast  # noqa: E402
from paired import small_solve  # noqa: E402


def best_of(calls: dict[str, Callable[[], Any]], reps: int, pause: float) -> dict[str, float]:
    """The best time of each call, the calls interleaved, `pause` s before each."""
    times: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(reps):
        for name, call in calls.items():
            time.sleep(pause)
            t = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - t)
    return {k: min(v) for k, v in times.items()}


def contenders(m: int) -> tuple[int, dict[str, Callable[[], Any]]]:
    """Case 15's calls at interface size `m`: numpy on its contiguous blocks
    (made here, before any timing) and fbsfast reading the full `Y` in place."""
    nf, ya, yb, bu, rows, cols = small_solve(m)
    no, ni = len(rows), len(cols)
    yboc, ybcc = yb[:, :no, no:].copy(), yb[:, no:, no:].copy()

    def lm(method: str, th: int) -> Callable[[], Any]:
        return lambda: fbsfast.lm_fbs([ya, yb], bu, rows=rows, cols=cols, method=method, threads=th)

    return nf, {
        "numpy": lambda: yboc @ np.linalg.solve(ya[:, ni:, ni:] + ybcc, ya[:, ni:, :ni]),
        "lu": lm("lu", 1),
        "svd": lm("svd", 1),
        "lu, 2 threads": lm("lu", 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--pause", type=float, default=3.0)
    args = ap.parse_args()
    rows_out = []
    for m in (30, 60, 120):
        nf, calls = contenders(m)
        with threadpool_limits(1):
            for mode, pause, reps in (("warm", 0.0, args.reps), ("after a pause", args.pause, max(3, args.reps // 2))):
                t = best_of(calls, reps, pause)
                us = {k: v / nf * 1e6 for k, v in t.items()}
                rows_out.append((m, mode, us))
                print(f"m={m} {mode}: " + ", ".join(f"{k} {v:.0f}" for k, v in us.items()), flush=True)
    print()
    print("| m | timing | numpy `solve` + matmul | `lm_fbs` lu | `lm_fbs` svd | `lm_fbs` lu, 2 threads |")
    print("|---:|---|---:|---:|---:|---:|")
    for m, mode, us in rows_out:
        n = us["numpy"]
        cells = [f"{us[k]:.0f} ({n / us[k]:.2f}×)" for k in ("lu", "svd", "lu, 2 threads")]
        print(f"| {m} | {mode} | {n:.0f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
