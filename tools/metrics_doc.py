"""Write the metrics reference, ``docs/api/metrics.rst``, from the records of
`rig.hil.metrics`: one table per record, a row per JSON key (its type, and what it
holds), so the page cannot drift from the JSON a run writes.

    python -m tools.metrics_doc [--out docs/api/metrics.rst] [--check]

``--check`` writes nothing and exits 1 when the file differs from a fresh generation
(tests/tools/test_metrics_doc.py runs it).
"""

import argparse
import dataclasses
import re
import sys
import types
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from rig.hil import metrics

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "api" / "metrics.rst"

HEAD = """\
Metrics and verdicts
====================

.. This page is written by ``python -m tools.metrics_doc`` from rig.hil.metrics;
   edit the records' field docs there, not this file.

A run's metrics are the metrics JSON's keys (``result.metrics``); an expectation
names one of them (a dotted path reaches into a section, ``firmware.watchdog_trips``).
The verdict lists every check with its measured and wanted values.

A run without a scenario applies the ``paper`` scenario's control checks, all but its
timing ones (``deadline_misses``, ``latency_us_p99``); ``--scenario paper`` applies them
all. A firmware-only run (``--role firmware``) carries none: the checks are the plant's.

.. automodule:: rig.analysis.verdict
   :members: Checks, Expectation, parse_expectation, evaluate, failures, junit_xml

The numeric metrics of a run on a bus, and of the offline loop:

.. autodata:: rig.analysis.verdict.RUN_METRICS
   :no-value:

.. autodata:: rig.analysis.verdict.SIMULATE_METRICS
   :no-value:

.. code-block:: python

   from rig.analysis.verdict import RUN_METRICS, SIMULATE_METRICS
   print("\\n".join(RUN_METRICS))

The metrics JSON
----------------

Each record below is a section of the JSON (``PlantMetrics`` is the document of a
plant-side run, ``FirmwareRoleMetrics`` that of ``--role firmware``); a key marked
*optional* is left out when the run has no such figure. The trace's figures
(``TraceFigures``) sit at the document's top level; a snapshot written while the run
goes (``"complete": false``) holds ``PlantSnapshot``'s keys.
"""


def _type_name(t: Any) -> str:
    if get_origin(t) in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(t) if a is not type(None))
    if get_origin(t) is tuple:
        return f"list of {_type_name(get_args(t)[0])}"
    if get_origin(t) is not None:
        return "mapping"
    return {"str": "string", "int": "integer", "float": "number", "bool": "boolean"}.get(
        t.__name__, t.__name__
    )


def _none_ok(t: Any) -> bool:
    return get_origin(t) in (Union, types.UnionType) and type(None) in get_args(t)


def _cell(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def record_table(cls: type) -> str:
    """One record as a section: its docstring's first line and a list-table of its keys."""
    hints = get_type_hints(cls)
    title = f"``{cls.__name__}``"
    lines = [title, "~" * len(title), "", _cell((cls.__doc__ or "").strip()), ""]
    base = next((b for b in cls.__bases__ if dataclasses.is_dataclass(b)), None)
    inherited = {f.name for f in dataclasses.fields(base)} if base else set()
    if base is not None:
        lines += [f"Every key of ``{base.__name__}``, and:", ""]
    lines += [".. list-table::", "   :header-rows: 1", "   :widths: 30 20 50", ""]
    lines += ["   * - key", "     - type", "     - what it holds"]
    for f in dataclasses.fields(cls):
        if f.name in inherited:
            continue
        t = hints[f.name]
        kind = _type_name(t)
        if f.metadata["flat"]:
            kind = f"{kind} (its keys at this level)"
        elif f.metadata["optional"]:
            kind += ", optional"
        elif _none_ok(t):
            kind += " or null"
        lines += [f"   * - ``{f.name}``", f"     - {kind}", f"     - {_cell(f.metadata['doc'])}"]
    return "\n".join(lines) + "\n"


def render() -> str:
    records = (metrics.PlantSnapshot, *metrics.RECORDS)
    return HEAD + "".join("\n" + record_table(cls) for cls in records)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.metrics_doc", description=__doc__)
    p.add_argument("--out", type=Path, default=OUT, help="the page (default: %(default)s)")
    p.add_argument("--check", action="store_true", help="exit 1 if the page is not fresh")
    args = p.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            print(f"{args.out}: stale; run python -m tools.metrics_doc", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
