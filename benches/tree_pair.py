#!/usr/bin/env python3
"""Two source trees (Python and compiled core together) timed alternately in
fresh processes: for a change of the Python side and the core at once, where
``benches/paired.py`` (two cores in one process) does not apply.

    git worktree add /tmp/old <commit before>      # and its built core in /tmp/old/python/fbsfast
    python benches/tree_pair.py /tmp/old/python python --threads 1 --rounds 3
    python benches/tree_pair.py /tmp/old/python python --threads 0 --rounds 3   # all cores

Each round runs one fresh process per tree (old, new); each process times
component TPA's ``blocked_forces`` (1024 lines, 60 indicators x 24 forces, 50
cases) for pinv, Tikhonov + GCV, TSVD + GCV and Tikhonov + discrepancy, best
of 3 calls, in µs per line. BENCHMARKS.md's issue-31 TPA rows are this
command's output.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

CHOICES = {
    "pinv": {"method": "pinv"},
    "tikhonov gcv": {"method": "tikhonov", "choice": "gcv"},
    "tsvd gcv": {"method": "tsvd", "choice": "gcv"},
    "tikhonov discrepancy": {"method": "tikhonov", "choice": "discrepancy", "relative_noise": 0.01},
}


def measure(threads: int | None) -> str:
    """One process's line: µs per line of each choice, best of 3."""
    import numpy as np

    from fbsfast import FRF, Operating, tpa

    g = np.random.default_rng(0)
    nf, no, nb, nc = 1024, 60, 24, 50
    f = np.arange(1, nf + 1) * 1.0
    H = g.standard_normal((nf, no, nb)) + 1j * g.standard_normal((nf, no, nb))
    F = g.standard_normal((nf, nb, nc)) + 1j * g.standard_normal((nf, nb, nc))
    u = H @ F + 0.01 * g.standard_normal((nf, no, nc))
    frf = FRF(f, H, [f"o{i}:+Z" for i in range(no)], [f"b{i}:+Z" for i in range(nb)])
    op = Operating(f, u, [f"o{i}:+Z" for i in range(no)])
    out = []
    for name, kw in CHOICES.items():
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            tpa.blocked_forces(frf, op, threads=threads, **kw)
            best = min(best, time.perf_counter() - t)
        out.append(f"{name} {best / nf * 1e6:.0f}")
    return " | ".join(out) + " µs/line"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", nargs="?", help="the old tree's python/ folder")
    ap.add_argument("new", nargs="?", help="the new tree's python/ folder")
    ap.add_argument("--threads", type=int, default=1, help="threads of the call (0: all cores)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    threads = a.threads or None
    if a.child:
        print(measure(threads))
        return
    # one BLAS thread per core used, as the references elsewhere
    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(a.threads or os.cpu_count()))
    for r in range(a.rounds):
        for tag, tree in (("old", a.old), ("new", a.new)):
            res = subprocess.run([sys.executable, __file__, "--child", "--threads", str(a.threads)],
                                 env={**env, "PYTHONPATH": os.path.abspath(tree)}, capture_output=True,
                                 text=True, check=True)
            print(f"round {r + 1} {tag}: {res.stdout.strip()}", flush=True)


if __name__ == "__main__":
    main()
