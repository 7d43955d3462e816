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

# the generated pages: their sources are placeholders, filled as Sphinx reads them (nothing
# is written into the checkout) and read again at every build
GENERATED = {"cli": cli_reference.page, "config": config_reference.page}


def _fill(app, docname: str, source: list[str]) -> None:
    if docname in GENERATED:
        from pfnav.cli import app as cli_app

        source[0] = GENERATED[docname](cli_app) if docname == "cli" else GENERATED[docname]()


def _always(app, env, added, changed, removed) -> list[str]:
    return list(GENERATED)


def setup(app) -> None:
    app.connect("source-read", _fill)
    app.connect("env-get-outdated", _always)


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
