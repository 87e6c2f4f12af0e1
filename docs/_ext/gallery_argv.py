"""Command-line arguments sphinx-gallery gives each example (``reset_argv``).

A module of its own so that the gallery configuration names it as a string
(a callable in ``conf.py`` could not be cached by Sphinx).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

OUT = Path(tempfile.mkdtemp(prefix="fbsfast-docs-"))


def reset_argv(gallery_conf, script_vars) -> list[str]:
    """The plots of an example go to a temporary folder, not into the source tree."""
    if Path(script_vars["src_file"]).name == "identify_bushings.py":
        return ["--out", str(OUT / "identify")]
    return []
