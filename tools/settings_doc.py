"""``python -m tools.settings_doc``: write the settings page (``docs/api/settings.rst``).

Every setting of `rig.hil.config.RunConfig`, section by section: its one name (the
TOML section and key, the config's attribute path, a scenario change's and a campaign
field's name), its command-line option, its type, its default, what it accepts and
what it means, all read from the sections' field metadata (`rig.hil.settings`).
``tests/tools/test_settings_doc.py`` checks the committed page is this output.
"""

import argparse
import dataclasses
import sys
import types
import typing
from pathlib import Path
from typing import Any

from rig.cli import EXIT_OK, Parser, run_main
from rig.hil import settings
from rig.hil.config import RunConfig

PROG = "python -m tools.settings_doc"
REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "api" / "settings.rst"
_HEAD = """\
The settings
============

.. This page is generated: python -m tools.settings_doc (do not edit it by hand).

Every setting has one name, ``SECTION.KEY``: its TOML section and key in a scenario
file, its attribute path in `rig.hil.config.RunConfig` (``cfg.controller.zeta``), its
command-line option's dest, a `rig.api.Scenario` change's key and a campaign spec's
field. Each value is checked in one place, its section, so a value it refuses is
refused with the same line (exit 2, a ``SetupError`` in Python) whether it came from
the command line, a scenario file, ``Scenario.replace`` or a campaign spec. A setting
marked *not in the file* is the command line's or Python's only.
"""


def _type_name(kind: Any) -> str:
    args = typing.get_args(kind)
    if isinstance(kind, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return f"{_type_name(rest[0])} or none"
    if typing.get_origin(kind) is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_name(args[0])}"
        return f"{len(args)} {_type_name(args[0])}s"
    return {Path: "path"}.get(kind, getattr(kind, "__name__", str(kind)))


def _shown(f: dataclasses.Field[Any]) -> str:
    if f.default is dataclasses.MISSING:
        return "(computed)"
    v = f.default
    if isinstance(v, Path) and v.is_absolute():
        v = v.relative_to(REPO)
    form = settings.meta(f).dump
    v = form(v) if form is not None else v
    if v is None or v == ():
        return "none"
    return f"``{_plain(v)!r}``"


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    return v


def _cell(text: str) -> str:
    return text.replace("\n", " ") or "\\-"


def _row(name: str, cls: type, f: dataclasses.Field[Any]) -> list[str]:
    s = settings.meta(f)
    meaning = s.help + ("" if s.toml else " (not in the file)")
    option = ", ".join(f"``{o}``" for o in s.option)
    kind = _type_name(typing.get_type_hints(cls)[f.name])
    cells = [f"``{name}``", option, kind, _shown(f), s.accepts, meaning]
    return [_cell(c) for c in cells]


def _section(section: str, cls: type, rows: list[list[str]]) -> list[str]:
    title = f"``[{section}]``"
    doc = (cls.__doc__ or "").strip().split("\n\n")[0].removeprefix(f"{title}: ")
    out = [title, "-" * len(title), "", " ".join(doc.split()), ""]
    out += [".. list-table::", "   :header-rows: 1", "   :widths: 18 14 10 14 20 24", ""]
    header = ["setting", "option", "type", "default", "accepts", "meaning"]
    for row in [header, *rows]:
        out.append(f"   * - {row[0]}")
        out += [f"     - {c}" for c in row[1:]]
    return [*out, ""]


def render() -> str:
    """The page's text."""
    by_section: dict[str, tuple[type, list[list[str]]]] = {}
    for name, (cls, f) in settings.names(RunConfig).items():
        section = name.split(".")[0]
        by_section.setdefault(section, (cls, []))[1].append(_row(name, cls, f))
    lines = [_HEAD]
    for section, (cls, rows) in by_section.items():
        lines += _section(section, cls, rows)
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=OUT, help=f"the page ({OUT.relative_to(REPO)})")
    args: argparse.Namespace = p.parse_args(argv)
    args.out.write_text(render(), encoding="utf-8")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
