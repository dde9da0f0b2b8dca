"""Sphinx configuration of the docs: ``python -m sphinx -W -b html docs build/docs``.

The pages are Markdown (myst-parser), the API reference reStructuredText under ``api/``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout, installed or not

project = "tlfm-hil"
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
myst_heading_anchors = 3  # [text](page.md#a-heading) links, as GitHub renders them
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True  # Attributes sections as fields: no duplicate object entries
autodoc_member_order = "bysource"
autodoc_typehints = "description"
default_role = "py:obj"
nitpicky = False
html_theme = "alabaster"
exclude_patterns = ["_build"]
# Links to files outside docs/ (../rig/..., ../firmware_model/c/README.md) are for GitHub
# readers; Sphinx cannot resolve them. tests/docs/test_links.py checks every relative link
# of the pages and the README against the tree instead.
suppress_warnings = ["myst.xref_missing"]

# The docstrings write absolute values as |x|, which reST reads as substitutions.
_ABS = ("deflection", "phi", "theta", "theta1", "theta2", "torque", "u", "S")
rst_prolog = "\n".join(f".. |{w}| replace:: \\|{w}\\|" for w in _ABS) + "\n"
