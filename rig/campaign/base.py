"""A campaign's base: a scenario (`rig.hil.scenario_file`) as flat dotted fields, and back.

The fields are the scenario's ``SECTION.KEY`` names (``plant.b_eq``,
``controller.k_sw``, ``supervisor.latch``, ``bus.bitrate``, ``run.duration``,
``expect.settle_band_rad``); a pair is split by link (``plant.j_eq[0]``,
``plant.payload[1]``), the initial state by name (``plant.x0.th1_dot``). Two
campaign fields add to the scenario's: ``faults.<item>`` (a ``--fault`` item such
as ``drop``, appended to ``faults.spec``) and ``controller.phi`` = 0 (no boundary
layer). Two more make an outage and a babbler a number, so a campaign can grid them:
``faults.outage`` (a window's length, s, from ``faults.outage_at`` s) and
``faults.babble`` (frames/s from ID ``faults.babble_id``). `run_config` turns an
instance's fields into the `RunConfig` that ``rig.run --scenario`` builds from the
same scenario with those keys set, so its verdict is ``rig.run``'s; `scenario_of`
writes that configuration back as a scenario document.
"""

__all__ = [
    "FAULT_ITEMS",
    "FAULT_NUMBERS",
    "base_fields",
    "base_targets",
    "check_field",
    "fault_text",
    "run_config",
    "scenario_of",
]

import functools
import re
import uuid
from typing import Any

from rig.hil import settings
from rig.hil.config import RunConfig
from rig.hil.scenario_file import load_scenario, resolve_scenario, sections

FAULT_ITEMS = ("drop", "dup", "corrupt", "reorder", "delay", "jitter")
# The campaign's numeric outage and babbler (0: none) and where they sit.
OUTAGE_AT_DEFAULT_S = 0.0
BABBLE_ID_DEFAULT = 0x100  # the torque command's ID (the babbling_node scenario's)
FAULT_NUMBERS = (*FAULT_ITEMS, "outage", "babble")  # any of them non-zero: a fault run
# What a campaign decides itself (its instances write nothing, run on a private bus).
_DROPPED = {
    "outputs": None,
    "run": ("mode", "role", "spin_us", "start_timeout"),
    "bus": ("interface", "channel", "kwargs", "dbc"),
    "expect": ("checks",),
    "calibrate": None,  # a gain change in the run is the lock-step rig's (its XCP master)
    "daq": None,  # as is a DAQ list (its file is an output)
}
_PAIR = re.compile(r"^(\w+\.\w+)\[([01])\]$")


def _dropped(section: str, key: str) -> bool:
    keys = _DROPPED.get(section, ())
    return keys is None or key in keys


def base_targets(name: str) -> tuple[str, dict[str, Any]]:
    """The scenario's file and its settings (`load_scenario`), outputs removed; raises
    ScenarioError naming the file and key."""
    path = resolve_scenario(name)
    values = load_scenario(path)
    return str(path), {k: v for k, v in values.items() if not k.startswith("outputs.")}


def base_fields(source: str, targets: dict[str, Any]) -> dict[str, Any]:
    """Every field a campaign may set or vary, at the scenario's value."""
    doc = RunConfig.layered(None, targets, None, source).document()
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
    out.update({f"faults.{k}": 0.0 for k in FAULT_NUMBERS})
    out["faults.outage_at"] = OUTAGE_AT_DEFAULT_S
    out["faults.babble_id"] = BABBLE_ID_DEFAULT
    return out


def check_field(name: str, base: dict[str, Any]) -> str | None:
    """Why ``name`` is not a field of this base (None: it is)."""
    if name in base:
        return None
    section = name.split(".", 1)[0]
    known = sections()
    if section in known:
        return f"field {name!r}: the base scenario has no such key (see its --print-config)"
    return f"field {name!r}: unknown section {section!r}; sections: {', '.join(known)}"


def fault_text(inputs: dict[str, Any]) -> str | None:
    """The ``--fault`` spec of an instance (its seed is ``run.seed``), or None."""
    items = [inputs["faults.spec"]] if inputs["faults.spec"] else []
    items += [f"{k}={inputs[f'faults.{k}']!r}" for k in FAULT_ITEMS if inputs[f"faults.{k}"]]
    if inputs["faults.outage"]:
        items.append(f"outage={inputs['faults.outage_at']!r}+{inputs['faults.outage']!r}")
    if inputs["faults.babble"]:
        items.append(f"babble={inputs['faults.babble_id']:#x}@{inputs['faults.babble']!r}")
    return ",".join(items) or None


@functools.cache
def _route(name: str) -> tuple[str, str, int]:
    """Where a field goes: ("pair", setting, link), ("x0", state, 0), ("fault", "", 0)
    or ("plain", setting, 0); worked out once a field (a worker joins many instances)."""
    m = _PAIR.match(name)
    if m:
        return "pair", m.group(1), int(m.group(2))
    if name.startswith("plant.x0."):
        return "x0", name.removeprefix("plant.x0."), 0
    if name.startswith("faults."):
        return "fault", "", 0
    return "plain", name, 0


def _targets(inputs: dict[str, Any]) -> dict[str, Any]:
    """The instance's fields as settings (pairs and x0 joined), each value as a
    scenario file's would be read (so a bad one is refused as the file's would be)."""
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
    out.update({target: [a, b] for target, (a, b) in pairs.items()})
    out["plant.x0"] = x0
    if not out["controller.phi"]:
        out["controller.phi"] = None  # 0: the paper's sign switching
    out["faults.spec"] = fault_text(inputs)
    return {k: settings.coerce(RunConfig, k, v) for k, v in out.items()}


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
    over.update({
        "bus.interface": "virtual",
        "bus.channel": f"campaign-{uuid.uuid4().hex}" if bus else "campaign",
        "run.mode": "lockstep",
        "run.role": "both",
        "outputs.quiet": True,
        "outputs.force": True,
        "expect.checks": tuple(expect),
    })  # fmt: skip
    return RunConfig.layered(over, targets, None, source)


def scenario_of(cfg: RunConfig) -> dict[str, Any]:
    """The instance's configuration as a scenario document (its bus the in-process one)."""
    doc = cfg.document()
    doc["bus"].pop("channel", None)
    return doc
