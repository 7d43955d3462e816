"""The documentation's CLI reference against the command itself (#26): the page is written
from the typer app at each build (``docs/cli_reference.py``), and every command's ``--help``
prints each option with the help and default the page gives it — so neither can drift from
the code. (``make test`` builds the whole site with warnings as errors.)"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import typer.main
from typer.testing import CliRunner

from pfnav.cli import app

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs"))
import cli_reference  # noqa: E402


def _flat(text: str) -> str:
    """Whitespace as one space, and a word --help wrapped at its hyphen joined again."""
    return " ".join(re.sub(r"(?<=\w-)\n\s+", "", text).split())


def test_every_command_and_option_is_in_the_reference_as_help_prints_it():
    page = cli_reference.page(app)
    group = typer.main.get_command(app)
    assert set(group.commands) >= {"run", "live", "batch", "simulate", "config", "report"}
    runner = CliRunner()
    n = 0
    for name, cmd in group.commands.items():
        assert f"\npfnav {name}\n" in page, name
        helped = runner.invoke(app, [name, "--help"], terminal_width=100)
        assert helped.exit_code == 0, (name, helped.output)
        shown = _flat(helped.output)
        ctx = cmd.context_class(cmd, info_name=f"pfnav {name}")
        for opts, text in cli_reference.option_rows(cmd, ctx):
            # --help: the option, then its help (wrapped, its default or [required] after)
            assert _flat(f"{opts} {text}") in shown, (name, opts)
            # the page: the same record
            assert f"``{opts}``" in page and cli_reference.rst(_flat(text)) in page, (name, opts)
            n += 1
    assert n > 80  # every option of every command (89 today)


def test_the_guides_toml_examples_are_valid_configurations(tmp_path):
    """Every ``.. code-block:: toml`` of the guide pages is a configuration pfnav accepts."""
    from pfnav.config import load_config

    docs = Path(__file__).resolve().parents[1] / "docs"
    n = 0
    for page in sorted(docs.rglob("*.rst")):
        text = page.read_text()
        for m in re.finditer(r"\.\. code-block:: toml\n\n((?:   .*\n|\n)+)", text):
            body = "\n".join(line[3:] for line in m.group(1).splitlines())
            f = tmp_path / f"{page.stem}-{n}.toml"
            f.write_text(body)
            load_config(f)  # raises ConfigError, naming the key, when a page is wrong
            n += 1
    assert n >= 6  # own_log's, the guide's inputs, models, raw GNSS and live pages'
