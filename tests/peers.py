"""Peer packages (SDynPy, ForceFinder, pyFBS) are probed in a subprocess
before a test imports them.

On a machine with Mesa GL and no display, ``import sdynpy`` (and so
``import forcefinder``) probes the GPU through pyvista and starts a Qt
application, and the process dies with a segmentation fault;
``QT_QPA_PLATFORM=offscreen`` does not prevent it. Imported inside the
pytest process, that killed the whole suite at collection. Here each peer
is first imported by a separate Python (once per session, with a timeout):
a crash, a hang or an import error skips the tests that need it, with the
reason; only a peer that imports cleanly there is imported here.

SDynPy's crash is its plotting set-up: at import it calls
``pyvista.GPUInfo()`` and, when that answers, starts a ``QApplication``,
which dies without a display. SDynPy itself catches a ``RuntimeError`` from
the probe ("No GPU Found, Geometry plotting will not work!") and goes on
without plots, which no comparison here needs. So before a peer is imported,
in the probe and in this process alike, :func:`neutralise_gpu_probe` makes
the probe raise that error: the comparisons run on a machine with Mesa GL
and no display instead of skipping. A peer that still dies at import (any
other crash) is skipped as before.
"""

from __future__ import annotations

import functools
import importlib
import os
import subprocess
import sys
from types import ModuleType

import pytest

PROBE_TIMEOUT_S = 240
_HERE = os.path.dirname(os.path.abspath(__file__))


def neutralise_gpu_probe() -> None:
    """Make ``pyvista.GPUInfo`` raise ``RuntimeError`` (no-op without pyvista).

    SDynPy takes that error as "no GPU" and skips its Qt start-up (see the
    module docstring); nothing the tests compare is drawn.
    """
    try:
        import pyvista
    except Exception:   # no pyvista (or a broken one): nothing to neutralise
        return

    def no_gpu(*args: object, **kwargs: object) -> None:
        raise RuntimeError("GPU probe disabled by fbsfast's tests (no display)")

    pyvista.GPUInfo = no_gpu


def _environment() -> dict[str, str]:
    return dict(os.environ, QT_QPA_PLATFORM=os.environ.get("QT_QPA_PLATFORM", "offscreen"))


@functools.cache
def probe(module: str) -> tuple[bool, str]:
    """``(True, "")`` when ``import module`` succeeds in a fresh interpreter,
    else ``(False, why)``: its exception, the signal that killed it, or the
    timeout."""
    try:
        code = (f"import sys; sys.path.insert(0, {_HERE!r}); import peers; "
                f"peers.neutralise_gpu_probe(); import {module}")
        res = subprocess.run([sys.executable, "-c", code], env=_environment(),
                             capture_output=True, text=True, timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return False, f"'import {module}' did not finish in {PROBE_TIMEOUT_S} s in a subprocess"
    if res.returncode == 0:
        return True, ""
    if res.returncode < 0:
        return False, (f"'import {module}' killed its process with signal {-res.returncode} "
                       "(a GPU/Qt probe at import; not run inside the test process)")
    last = (res.stderr.strip().splitlines() or ["no message"])[-1]
    return False, f"'import {module}' fails: {last}"


def require(module: str, hint: str = "scripts/test.sh installs it") -> ModuleType:
    """The peer module, imported here only after its probe passed; else skip."""
    ok, why = probe(module)
    if not ok:
        pytest.skip(f"{why}; {hint}")
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    neutralise_gpu_probe()
    return importlib.import_module(module)
