"""The configuration reference page, written from pfnav's configuration model at each build
(``conf.py`` calls :func:`write`): every section and key with its default and its
description as the code has them, so that it cannot drift."""

from __future__ import annotations

from pathlib import Path

from cli_reference import rst


def page() -> str:
    """The reference as reStructuredText."""
    from pfnav.config import PfnavConfig, _toml_value

    out = [
        "Configuration reference",
        "=======================",
        "",
        "Generated from ``pfnav.config`` when the documentation is built "
        "(``docs/config_reference.py``). A ``--config`` file sets any of these in TOML; "
        "``pfnav config FILE`` validates one, ``pfnav config`` prints every default. A key "
        "left out takes its default, and the values a log decides by itself (noise, mount, "
        "clock, lever arm's doubt) are estimated from it.",
        "",
    ]
    for sec, field in PfnavConfig.model_fields.items():
        model = field.annotation
        out += [f"[{sec}]", "-" * (len(sec) + 2), ""]
        doc = (model.__doc__ or "").strip().splitlines()
        if doc:
            out += [rst(doc[0]), ""]
        out += [".. list-table::", "   :header-rows: 1", "   :widths: 25 20 55", "",
                "   * - key", "     - default", "     - what it is"]  # fmt: skip
        for key, f in model.model_fields.items():
            try:
                default = "unset" if f.default is None else _toml_value(f.default)
            except TypeError:
                default = rst(str(f.default))
            out += [f"   * - ``{key}``", f"     - ``{default}``",
                    f"     - {rst(' '.join((f.description or '').split()))}"]  # fmt: skip
        out.append("")
    return "\n".join(out) + "\n"


def write(path: Path) -> None:
    text = page()
    if not path.exists() or path.read_text() != text:
        path.write_text(text)
