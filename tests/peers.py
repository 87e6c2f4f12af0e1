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


def _environment() -> dict[str, str]:
    return dict(os.environ, QT_QPA_PLATFORM=os.environ.get("QT_QPA_PLATFORM", "offscreen"))


@functools.cache
def probe(module: str) -> tuple[bool, str]:
    """``(True, "")`` when ``import module`` succeeds in a fresh interpreter,
    else ``(False, why)``: its exception, the signal that killed it, or the
    timeout."""
    try:
        res = subprocess.run([sys.executable, "-c", f"import {module}"], env=_environment(),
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
    return importlib.import_module(module)
