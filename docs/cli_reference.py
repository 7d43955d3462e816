"""The CLI reference page, written from the typer app itself at each build (``conf.py``
calls :func:`write`), so that it cannot drift from the code: every command, its usage, its
help, and every option with its type, default and help as ``--help`` shows them."""

from __future__ import annotations

import re
from pathlib import Path

import typer.main

SPECIAL = re.compile(r"([\\`*|_])")


def rst(text: str) -> str:
    """Plain text as reStructuredText: the markup characters escaped."""
    return SPECIAL.sub(r"\\\1", text)


def option_rows(cmd, ctx) -> list[tuple[str, str]]:
    """(the option and its value's kind, its help with its default or "required") of each of
    ``cmd``'s parameters, as ``--help`` prints them (the app's own help records)."""
    return [p.get_help_record(ctx) for p in cmd.params if p.get_help_record(ctx) is not None]


def page(app) -> str:
    """The reference as reStructuredText."""
    group = typer.main.get_command(app)
    out = [
        "CLI reference",
        "=============",
        "",
        "Generated from the ``pfnav`` command itself when the documentation is built "
        "(``docs/cli_reference.py``): what ``pfnav COMMAND --help`` prints.",
        "",
    ]
    for name in sorted(group.commands):
        cmd = group.commands[name]
        ctx = cmd.context_class(cmd, info_name=f"pfnav {name}")
        out += [f"pfnav {name}", "-" * (6 + len(name)), ""]
        out += ["::", "", "    " + cmd.get_usage(ctx).replace("\n", "\n    "), ""]
        out += [rst(line) for line in (cmd.help or "").strip().splitlines()] + [""]
        rows = option_rows(cmd, ctx)
        if rows:
            out += [".. list-table::", "   :header-rows: 1", "   :widths: 30 70", "",
                    "   * - option", "     - help"]  # fmt: skip
            for flags, hlp in rows:
                out += [f"   * - ``{flags}``", f"     - {rst(' '.join(hlp.split()))}"]
            out.append("")
    return "\n".join(out) + "\n"


def write(path: Path) -> None:
    """Write the page to ``path`` (only when it changed: Sphinx rebuilds what changed)."""
    from pfnav.cli import app

    text = page(app)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
