"""The environment of a benchmark run, before numpy is imported: numpy's
OpenBLAS at its best (no core-type or cache-size overrides)."""

from __future__ import annotations

import json
import os
import sys

REEXEC_MARKER = "FBSFAST_BENCH_REEXECUTED"
OPENBLAS_OVERRIDES = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def reexec_without_openblas_overrides() -> None:
    """Re-execute this script once with the OpenBLAS overrides removed."""
    if os.environ.get(REEXEC_MARKER):
        return
    found = {k: os.environ[k] for k in OPENBLAS_OVERRIDES if k in os.environ}
    if not found:
        return
    env = {k: v for k, v in os.environ.items() if k not in OPENBLAS_OVERRIDES}
    env[REEXEC_MARKER] = json.dumps(found)
    argv = list(getattr(sys, "orig_argv", None) or [sys.executable, *sys.argv])
    print(f"[bench] re-executing without {', '.join(sorted(found))} so numpy's OpenBLAS picks its own kernels",
          flush=True)
    sys.stderr.flush()
    os.execve(sys.executable, argv, env)
