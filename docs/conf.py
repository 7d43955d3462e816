"""Sphinx configuration of pfnav's documentation (``make docs``; ``make test`` builds it with
warnings as errors, so that a broken reference fails CI)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "src"))

import cli_reference  # noqa: E402
import config_reference  # noqa: E402

cli_reference.write(HERE / "cli.rst")
config_reference.write(HERE / "config.rst")

project = "pfnav"
author = "the pfnav developers"
copyright = "2026, the pfnav developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]
napoleon_numpy_docstring = True
napoleon_google_docstring = False
autodoc_typehints = "description"
autodoc_member_order = "bysource"
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []
