"""Sphinx configuration of the winchocp documentation.

Build with ``sphinx-build -W --keep-going -b html docs docs/_build/html`` from the root of
the checkout (``pip install ".[docs]"`` first).  The worked examples are executed while the
pages are read: figures by matplotlib's ``plot`` directive, printed output by the local
``runblock`` / ``runcli`` directives of ``docs/_ext/runblock.py``.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
# the package from this checkout, whether or not it is installed
sys.path.insert(0, str(HERE.parent))
os.environ.setdefault("MPLBACKEND", "Agg")

import winchocp  # noqa: E402

project = "winchocp"
author = "the winchocp authors"
copyright = "the winchocp authors; MIT licence"
release = winchocp.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "matplotlib.sphinxext.plot_directive",
    "runblock",
    "submodules",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path: list[str] = []

# -- MyST ------------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# -- autodoc / napoleon ----------------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_class_signature = "separated"
autodoc_preserve_defaults = True
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False

# -- executed examples -----------------------------------------------------------------
plot_include_source = True
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 110)]
plot_rcparams = {"figure.figsize": (7.0, 5.0), "figure.dpi": 110, "axes.grid": True,
                 "savefig.bbox": "tight"}
plot_apply_rcparams = True

# -- HTML ------------------------------------------------------------------------------
html_theme = "alabaster"
html_title = f"winchocp {release}"
html_theme_options = {
    "description": "a winch drum of time-varying mass winding a heavy rope",
    "fixed_sidebar": True,
    "page_width": "1100px",
    "sidebar_width": "240px",
}
html_static_path: list[str] = []


# -- docstrings ------------------------------------------------------------------------
# napoleon turns NumPy-style sections (Parameters, Returns, ...) into fields.  It also reads
# the first line of an attribute's or property's docstring as "TYPE: description", which
# the package's prose comments ("estimated absolute error of M* (N m): last Newton step")
# are not; those docstrings are kept as written.
_ATTRIBUTE_KINDS = ("attribute", "property", "data")
_kept: dict[str, list[str]] = {}


def _keep_attribute_docstring(app, what, name, obj, options, lines):
    if what in _ATTRIBUTE_KINDS:
        _kept[name] = list(lines)


def _restore_attribute_docstring(app, what, name, obj, options, lines):
    if what in _ATTRIBUTE_KINDS and name in _kept:
        lines[:] = _kept.pop(name)


# The docstrings write absolute values as in plain text, |M| <= Mmax or |x(T) - target|;
# in reStructuredText |...| is a substitution reference.  Escape such bars (outside
# ``literals``) so that they render as written.
_ABSOLUTE = re.compile(r"(?<![\w\\|`])\|(?=[^\s|])([^|`\n]*?[^\s|\\])\|(?![\w|])")


def _absolute_values(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        if "|" in line:
            parts = line.split("``")
            parts[::2] = [_ABSOLUTE.sub(r"\\|\1\\|", part) for part in parts[::2]]
            lines[i] = "``".join(parts)


def setup(app):
    # napoleon's handler runs at the default priority, 500
    app.connect("autodoc-process-docstring", _keep_attribute_docstring, priority=400)
    app.connect("autodoc-process-docstring", _restore_attribute_docstring, priority=600)
    app.connect("autodoc-process-docstring", _absolute_values, priority=700)
