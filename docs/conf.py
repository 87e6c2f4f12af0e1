"""Sphinx configuration of the fbsfast documentation.

Why Sphinx: the package's docstrings are numpydoc, and numpydoc (the renderer
numpy and scipy use) is a Sphinx extension; sphinx-gallery runs the scripts of
``examples/`` at every build, so their pages show real output and fail the
build when they break; myst-parser renders the Markdown pages (``jobs.md``,
``files.md``, ...) as they are, so they stay readable on a repository browser
too. Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``
(after ``pip install ".[docs]"``; see docs/README.md).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import fbsfast  # noqa: E402  (the installed package, or PYTHONPATH=python with a built core)

project = "fbsfast"
author = "the fbsfast developers"
copyright = "the fbsfast developers, MIT licence"
release = fbsfast.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "fbsfast_api",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "README.md", "Thumbs.db", ".DS_Store"]
templates_path: list[str] = []

# -- autodoc / numpydoc -------------------------------------------------------
autosummary_generate = False          # the pages are written by _ext/fbsfast_api.py
autodoc_member_order = "bysource"
autodoc_typehints = "none"            # the numpydoc Parameters sections carry the types
autodoc_default_options = {"inherited-members": False}
numpydoc_show_class_members = False   # autodoc's :members: documents methods once
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True
numpydoc_xref_param_type = False

# -- MyST (the Markdown pages) -------------------------------------------------
myst_heading_anchors = 3              # GitHub-style #anchors, as README.md and jobs.md link them
myst_enable_extensions = ["deflist"]

# -- sphinx-gallery: examples/ run at every build -------------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(HERE.parent / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r".*\.py$",          # every script is executed
    "reset_argv": "gallery_argv.reset_argv",   # docs/_ext/gallery_argv.py
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "download_all_examples": False,
    "remove_config_comments": True,
    "plot_gallery": "True",
    "min_reported_time": 1,
    "show_memory": False,
}
os.environ.setdefault("MPLBACKEND", "Agg")

# -- HTML ------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"fbsfast {release}"
html_theme_options = {"navigation_with_keys": False, "show_toc_level": 2}
html_static_path: list[str] = []
