"""Sphinx configuration: API reference from the numpydoc docstrings, offline.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``
(what ``.ci/run`` does). Nothing is fetched from the network (no intersphinx).
"""

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# Document this tree's sources, whatever copy of torsionkit is installed.
sys.path.insert(0, str(HERE.parent / "src"))
sys.path.insert(0, str(HERE / "_ext"))
# argparse help as plain text, the same width everywhere.
os.environ["COLUMNS"] = "90"
os.environ["NO_COLOR"] = "1"

import torsionkit  # noqa: E402

project = "torsionkit"
author = "The torsionkit authors"
copyright = "2026, The torsionkit authors"
release = torsionkit.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "tkdocs",
]

source_suffix = {".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build"]
# The Markdown pages (benchmarks, algorithms, reproducibility) are read on the
# repository's web view; the HTML build copies them beside the pages it links from.
html_extra_path = sorted(p.name for p in HERE.glob("*.md"))

autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc sections give the types, shapes and units
autodoc_preserve_defaults = True

numpydoc_show_class_members = False  # autodoc's :members: lists them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_title = f"torsionkit {release}"
html_static_path = []
