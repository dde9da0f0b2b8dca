"""Sphinx configuration of the API reference: ``python -m sphinx -W -b html docs/api build/api``."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, installed or not

project = "tlfm-hil"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_ivar = True  # Attributes sections as fields: no duplicate object entries
autodoc_member_order = "bysource"
autodoc_typehints = "description"
default_role = "py:obj"
nitpicky = False
html_theme = "alabaster"
exclude_patterns = ["_build"]

# The docstrings write absolute values as |x|, which reST reads as substitutions.
_ABS = ("deflection", "phi", "theta", "theta1", "theta2", "torque", "u", "S")
rst_prolog = "\n".join(f".. |{w}| replace:: \\|{w}\\|" for w in _ABS) + "\n"
