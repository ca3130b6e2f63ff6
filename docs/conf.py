"""Sphinx configuration of the ase_bubbles documentation.

Build (offline, a few seconds)::

    python -m pip install ".[docs]"
    python -m sphinx -W -b html docs docs/_build/html

The pages are the Markdown files of docs/ (read through MyST, so they stay plain Markdown on
GitHub); the API reference is generated from the numpydoc docstrings of the package.
"""

import ase_bubbles

project = "ase_bubbles"
author = "ase_bubbles developers"
copyright = "ase_bubbles developers, MIT licence"
release = version = ase_bubbles.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx.ext.mathjax",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "README.md"]
# A page is rebuilt from its Markdown; the generated API pages are build output.
templates_path = []

# MyST: GitHub-style heading anchors, so that links such as theory.md#the-force-jacobian work in
# both places; ``$...$`` maths and ``:::`` fences.
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]

# API reference: one page per module, generated at build time into docs/generated/ (ignored by git).
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": True,
                           "ignore-module-all": True}  # the package re-exports are documented in their modules
autodoc_typehints = "none"  # the numpydoc sections give the types, with units
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Offline build: no intersphinx, no remote images.
html_theme = "furo"
html_title = f"ase_bubbles {release}"
html_static_path = []


def _escape_bars(line):
    """``|x|`` in a docstring is an absolute value, not a reST substitution: escape the bars
    outside inline literals."""
    pieces = line.split("``")
    return "``".join(piece if i % 2 else piece.replace("|", r"\|") for i, piece in enumerate(pieces))


def _process_docstring(app, what, name, obj, options, lines):
    lines[:] = [_escape_bars(line) for line in lines]


def _skip_foreign(app, what, name, obj, skip, options):
    """Document only what ase_bubbles defines (not e.g. scipy's cKDTree imported by a kernel)."""
    module = getattr(obj, "__module__", None)
    if what == "module" and isinstance(module, str) and not module.startswith("ase_bubbles"):
        return True
    return None


def setup(app):
    app.connect("autodoc-process-docstring", _process_docstring, priority=400)  # before numpydoc
    app.connect("autodoc-skip-member", _skip_foreign)
