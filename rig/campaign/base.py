"""A campaign's base: a scenario (`rig.hil.scenario_file`) as flat dotted fields, and back.

The fields are the scenario's ``SECTION.KEY`` names (``plant.b_eq``,
``controller.k_sw``, ``supervisor.latch``, ``bus.bitrate``, ``run.duration``,
``expect.settle_band_rad``); a pair is split by link (``plant.j_eq[0]``,
``plant.payload[1]``), the initial state by name (``plant.x0.th1_dot``). Two
campaign fields add to the scenario's: ``faults.<item>`` (a ``--fault`` item such
as ``drop``, appended to ``faults.spec``) and ``controller.phi`` = 0 (no boundary
layer). `run_config` turns an instance's fields into the `RunConfig` that
``rig.run --scenario`` builds from the same scenario with those keys set, so its
verdict is ``rig.run``'s; `scenario_of` writes that configuration back as a
scenario document.
"""

__all__ = [
    "FAULT_ITEMS",
    "base_fields",
    "base_targets",
    "check_field",
    "fault_text",
    "run_config",
    "scenario_of",
]

import argparse
import functools
import re
import uuid
from typing import Any

from rig.hil.config import RunConfig
from rig.hil.scenario_file import SCHEMA, load_scenario, resolve_scenario, scenario_document

FAULT_ITEMS = ("drop", "dup", "corrupt", "reorder", "delay", "jitter")
# What a campaign decides itself (its instances write nothing, run on a private bus).
_DROPPED = {
    "outputs": None,
    "run": ("mode", "role", "spin_us", "start_timeout"),
    "bus": ("interface", "channel", "kwargs", "dbc"),
    "expect": ("checks",),
}
_OUTPUT_TARGETS = ("trace", "log", "metrics", "plot", "junit")
_PAIR = re.compile(r"^(\w+\.\w+)\[([01])\]$")


def _dropped(section: str, key: str) -> bool:
    keys = _DROPPED.get(section, ())
    return keys is None or key in keys


def base_targets(name: str) -> tuple[str, dict[str, Any]]:
    """The scenario's file and its targets (`load_scenario`), outputs removed; raises
    ScenarioError naming the file and key."""
    path = resolve_scenario(name)
    targets = load_scenario(path)
    return str(path), {k: v for k, v in targets.items() if k not in _OUTPUT_TARGETS}


def base_fields(source: str, targets: dict[str, Any]) -> dict[str, Any]:
    """Every field a campaign may set or vary, at the scenario's value."""
    cfg = RunConfig.from_args(argparse.Namespace(), targets, None, source)
    doc = scenario_document(cfg)
    out: dict[str, Any] = {}
    for section, body in doc.items():
        for key, v in body.items():
            if _dropped(section, key):
                continue
            if key == "x0":
                out.update({f"plant.x0.{n}": x for n, x in v.items()})
            elif isinstance(v, list) and section != "expect":
                out.update({f"{section}.{key}[{i}]": x for i, x in enumerate(v)})
            else:
                out[f"{section}.{key}"] = v
    out.setdefault("controller.phi", 0.0)
    out.setdefault("faults.spec", "")
    out.update({f"faults.{k}": 0.0 for k in FAULT_ITEMS})
    return out


def check_field(name: str, base: dict[str, Any]) -> str | None:
    """Why ``name`` is not a field of this base (None: it is)."""
    if name in base:
        return None
    section = name.split(".", 1)[0]
    if section in SCHEMA:
        return f"field {name!r}: the base scenario has no such key (see its --print-config)"
    return f"field {name!r}: unknown section {section!r}; sections: {', '.join(SCHEMA)}"


def fault_text(inputs: dict[str, Any]) -> str | None:
    """The ``--fault`` spec of an instance (its seed is ``run.seed``), or None."""
    items = [inputs["faults.spec"]] if inputs["faults.spec"] else []
    items += [f"{k}={inputs[f'faults.{k}']!r}" for k in FAULT_ITEMS if inputs[f"faults.{k}"]]
    return ",".join(items) or None


@functools.cache
def _route(name: str) -> tuple[str, str, int]:
    """Where a field goes: ("pair", target, link), ("x0", state, 0), ("fault", "", 0)
    or ("plain", target, 0); worked out once a field (a worker joins many instances)."""
    m = _PAIR.match(name)
    if m:
        section, key = m.group(1).split(".")
        return "pair", SCHEMA[section][key][0], int(m.group(2))
    if name.startswith("plant.x0."):
        return "x0", name.removeprefix("plant.x0."), 0
    if name.startswith("faults."):
        return "fault", "", 0
    section, key = name.split(".", 1)
    return "plain", SCHEMA[section][key][0], 0


def _targets(inputs: dict[str, Any]) -> dict[str, Any]:
    """The instance's fields as scenario targets (pairs and x0 joined)."""
    out: dict[str, Any] = {}
    x0: dict[str, float] = {}
    pairs: dict[str, list[Any]] = {}
    for name, v in inputs.items():
        kind, target, link = _route(name)
        if kind == "plain":
            out[target] = v
        elif kind == "pair":
            pairs.setdefault(target, [None, None])[link] = v
        elif kind == "x0":
            x0[target] = v
    out.update({target: (a, b) for target, (a, b) in pairs.items()})
    out["x0"] = x0
    if not out["smc.phi"]:
        out["smc.phi"] = None  # 0: the paper's sign switching
    out["fault"] = fault_text(inputs)
    return out


def run_config(
    source: str,
    targets: dict[str, Any],
    inputs: dict[str, Any],
    expect: tuple[str, ...],
    bus: bool = True,
) -> RunConfig:
    """The instance as ``rig.run --scenario BASE --mode lockstep --quiet`` with its fields
    set: the scenario's checks and expectations, ``expect`` added to them; with ``bus``,
    a bus channel of its own (a worker may run several instances at once in its
    threads; a batch instance has no bus)."""
    over = _targets(inputs)
    over.update(
        interface="virtual",
        channel=f"campaign-{uuid.uuid4().hex}" if bus else "campaign",
        mode="lockstep",
        role="both",
        quiet=True,
        force=True,
        expect=expect,
    )
    return RunConfig.from_args(argparse.Namespace(), targets, None, source, over)


def scenario_of(cfg: RunConfig) -> dict[str, Any]:
    """The instance's configuration as a scenario document (its bus the in-process one)."""
    doc = scenario_document(cfg)
    doc["bus"].pop("channel", None)
    return doc
