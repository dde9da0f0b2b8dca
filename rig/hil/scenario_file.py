"""Scenario files: a run's whole set-up as one TOML file, read into `RunConfig` fields.

A scenario has the sections of `SCHEMA` (plant, controller, supervisor, run, bus,
faults, outputs, expect); each key maps to one `RunConfig` field (a dotted target
such as ``smc.zeta`` reaches into its parameter set). `load_scenario` reads and
type-checks a file into those targets; `rig.hil.config.RunConfig.from_args` lays the
command line over them; `scenario_document` turns a configuration back into the
document, which `rig.hil.toml_writer.dumps` prints (``--print-config``) and the
metrics JSON records, so ``--scenario`` of a printed config is the same run.

Shipped scenarios are package data in ``rig/scenarios`` (`rig.scenarios`).
"""

__all__ = [
    "SCHEMA",
    "ScenarioError",
    "load_scenario",
    "resolve_scenario",
    "scenario_document",
]

import math
import tomllib
from collections.abc import Callable, Mapping
from decimal import Decimal
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig import scenarios
from rig.plant.physics import STATE_NAMES
from rig.wire.dbc import DBC_PATH

if TYPE_CHECKING:
    from rig.hil.config import RunConfig


class ScenarioError(ValueError):
    """A scenario that cannot be read: one line naming the file, the key and the fix."""


class _Bad(Exception):
    """A value of the wrong type; the message says what it must be."""


def _float(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _Bad("must be a finite number")
    return float(v)


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _Bad("must be an integer")
    return v


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _Bad("must be true or false")
    return v


def _str(v: Any) -> str:
    if not isinstance(v, str):
        raise _Bad("must be a string")
    return v


def _path(v: Any) -> Path:
    return Path(_str(v))


def _pair(v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise _Bad("must be two numbers, link 1 and link 2, e.g. [0.099, 0.092]")
    return _float(v[0]), _float(v[1])


def _x0(v: Any) -> dict[str, float]:
    if not isinstance(v, dict):
        raise _Bad(f"must be a table of {', '.join(STATE_NAMES)}")
    for k in v:
        if k not in STATE_NAMES:
            raise _Bad(f"has unknown state {k!r}; known: {', '.join(STATE_NAMES)}")
    return {k: _float(x) for k, x in v.items()}


def _kwargs(v: Any) -> dict[str, int | float | bool | str]:
    if not isinstance(v, dict):
        raise _Bad("must be a table of can.Bus arguments, e.g. {port = 43114}")
    for k, x in v.items():
        if not isinstance(x, int | float | str):  # bool is an int
            raise _Bad(f"key {k!r} must be a number, a bool or a string")
    return dict(v)


def _strings(v: Any) -> tuple[str, ...]:
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise _Bad("must be a list of strings, e.g. ['theta1_final < 0.02']")
    return tuple(v)


def _outages(v: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise _Bad("must be a list of tables with start and end, s: [[faults.outage]]")
    out = []
    for w in v:
        if set(w) != {"start", "end"}:
            raise _Bad(f"entry {w!r} needs exactly start and end, s")
        start, end = _float(w["start"]), _float(w["end"])
        if not 0 <= start < end:
            raise _Bad(f"entry {w!r} needs 0 <= start < end")
        out.append((start, end))
    return tuple(out)


Kind = Callable[[Any], Any]
# section -> key -> (RunConfig target, value parser). Dotted targets reach into the
# plant's (PlantParams), the controller's (SmcParams) and the checks' (Checks) fields.
SCHEMA: dict[str, dict[str, tuple[str, Kind]]] = {
    "plant": {
        "b_eq": ("plant.b_eq", _float), "k_stiff": ("plant.k_stiff", _float),
        "j_eq": ("plant.j_eq", _pair), "j_link": ("plant.j_link", _pair),
        "payload": ("payload", _pair), "x0": ("x0", _x0),
    },
    "controller": {
        "zeta": ("smc.zeta", _float), "k_sw": ("smc.k_sw", _float),
        "u_max": ("smc.u_max", _float), "phi": ("smc.phi", _float),
        "b_eq": ("smc.b_eq", _float), "k_stiff": ("smc.k_stiff", _float),
        "j_eq": ("smc.j_eq", _pair),
    },
    "supervisor": {"watchdog": ("watchdog", _int), "latch": ("latch", _bool)},
    "run": {
        "mode": ("mode", _str), "role": ("role", _str), "duration": ("duration", _float),
        "seed": ("seed", _int), "spin_us": ("spin_us", _int),
        "start_timeout": ("start_timeout", _float),
    },
    "bus": {
        "interface": ("interface", _str), "channel": ("channel", _str),
        "bitrate": ("bitrate", _int), "kwargs": ("bus_kwargs", _kwargs), "dbc": ("dbc", _path),
    },
    "faults": {"spec": ("fault", _str), "outage": ("outages", _outages)},
    "outputs": {
        "trace": ("trace", _path), "log": ("log", _path), "metrics": ("metrics", _path),
        "plot": ("plot", _path), "junit": ("junit", _path),
    },
    "expect": {
        "checks": ("expect", _strings), "firmware_ran": ("checks.firmware_ran", _float),
        "no_fault": ("checks.no_fault", _bool),
        "fault_within_ticks": ("checks.fault_within_ticks", _int),
        "settle_time_s": ("checks.settle_time_s", _float),
        "settle_band_rad": ("checks.settle_band_rad", _float),
        "phi_abs_max": ("checks.phi_abs_max", _float),
        "u_abs_max": ("checks.u_abs_max", _float),
        "deadline_misses": ("checks.deadline_misses", _int),
        "latency_us_p99": ("checks.latency_us_p99", _float),
        "e2e_errors": ("checks.e2e_errors", _int),
    },
}  # fmt: skip


def resolve_scenario(name_or_file: str) -> Path:
    """A shipped scenario's name (``paper``) or a file's path; ScenarioError if neither."""
    p = Path(name_or_file)
    if p.suffix == ".toml" or len(p.parts) > 1 or p.is_file():
        if not p.is_file():
            raise ScenarioError(f"--scenario {name_or_file}: no such file")
        return p
    shipped = scenarios.path(name_or_file)
    if shipped is None:
        raise ScenarioError(
            f"--scenario {name_or_file}: no such file or shipped scenario; shipped: "
            f"{', '.join(scenarios.names())} (python -m rig.run --list-scenarios)"
        )
    return shipped


def _read(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ScenarioError(f"scenario {path}: cannot read it ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ScenarioError(f"scenario {path}: not TOML ({e})") from None


def _fault_text(spec: str | None, outages: tuple[tuple[float, float], ...]) -> str | None:
    # Each window as the --fault grammar's START+LENGTH, the length computed in decimal
    # from the numbers as written (5.2 - 5.0 is 0.2, not 0.20000000000000018).
    items = [spec] if spec else []
    for start, end in outages:
        length = Decimal(repr(end)) - Decimal(repr(start))
        items.append(f"outage={start!r}s+{length}s")
    return ",".join(items) if items else None


def load_scenario(path: Path) -> dict[str, Any]:
    """Read and type-check a scenario file into ``{target: value}`` (`SCHEMA`'s targets;
    the faults' outage windows folded into the ``fault`` spec text).

    Raises ScenarioError, one line naming the file and the key: an unknown section or
    key (with the known ones), a value of the wrong type.
    """
    doc = _read(path)
    out: dict[str, Any] = {}
    for section, body in doc.items():
        keys = SCHEMA.get(section)
        if keys is None or not isinstance(body, dict):
            raise ScenarioError(
                f"scenario {path}: unknown section [{section}]; sections: {', '.join(SCHEMA)}"
            )
        for key, value in body.items():
            if key not in keys:
                raise ScenarioError(
                    f"scenario {path}: [{section}] unknown key {key!r}; known: {', '.join(keys)}"
                )
            target, parse = keys[key]
            try:
                out[target] = parse(value)
            except _Bad as e:
                raise ScenarioError(f"scenario {path}: [{section}] {key} = {value!r} {e}") from None
    outages = out.pop("outages", ())
    if outages or "fault" in out:
        out["fault"] = _fault_text(out.get("fault"), outages)
    return out


def _plant(cfg: "RunConfig") -> dict[str, Any]:
    p = cfg.plant
    return {
        "b_eq": p.b_eq, "k_stiff": p.k_stiff, "j_eq": list(p.j_eq), "j_link": list(p.j_link),
        "payload": list(cfg.payload), "x0": dict(zip(STATE_NAMES, cfg.x0, strict=True)),
    }  # fmt: skip


def _controller(cfg: "RunConfig") -> dict[str, Any]:
    s = cfg.smc
    d: dict[str, Any] = {"zeta": s.zeta, "k_sw": s.k_sw, "u_max": s.u_max}
    if s.phi is not None:
        d["phi"] = s.phi
    d.update(b_eq=s.b_eq, k_stiff=s.k_stiff, j_eq=list(s.j_eq))
    return d


def _bus(cfg: "RunConfig") -> dict[str, Any]:
    d: dict[str, Any] = {"interface": cfg.interface}
    if cfg.channel is not None:
        d["channel"] = cfg.channel
    d["bitrate"] = cfg.bitrate
    if cfg.dbc != DBC_PATH:
        d["dbc"] = str(cfg.dbc)
    if cfg.bus_kwargs:
        d["kwargs"] = dict(cfg.bus_kwargs)
    return d


def _expect(cfg: "RunConfig") -> dict[str, Any]:
    d: dict[str, Any] = {"checks": list(cfg.expect)} if cfg.expect else {}
    for key, (target, _) in SCHEMA["expect"].items():
        if target.startswith("checks."):
            v = getattr(cfg.checks, target.removeprefix("checks."))
            if v is not None and v is not False:
                d[key] = v
    return d


def scenario_document(cfg: "RunConfig") -> dict[str, Any]:
    """The configuration as a scenario document (what ``--print-config`` prints and the
    metrics JSON records): every value in effect; None values and empty sections left out."""
    doc: dict[str, Any] = {
        "plant": _plant(cfg),
        "controller": _controller(cfg),
        "supervisor": {"watchdog": cfg.watchdog, "latch": cfg.latch},
        "run": {
            "mode": cfg.mode, "role": cfg.role, "duration": cfg.duration, "seed": cfg.seed,
            "spin_us": cfg.spin_us, "start_timeout": cfg.start_timeout,
        },
        "bus": _bus(cfg),
        "faults": {"spec": cfg.fault} if cfg.fault is not None else {},
        "outputs": {
            k: str(getattr(cfg, k))
            for k in ("trace", "log", "metrics", "plot", "junit")
            if getattr(cfg, k) is not None
        },
        "expect": _expect(cfg),
    }  # fmt: skip
    return {k: v for k, v in doc.items() if v}


def section_of(target: str) -> str:
    """``[section] key`` of a target, for messages."""
    for section, keys in SCHEMA.items():
        for key, (t, _) in keys.items():
            if t == target:
                return f"[{section}] {key}"
    return target


def fields_of(over: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """The targets under ``prefix.`` (``smc``, ``plant``, ``checks``), prefix removed."""
    return {k.removeprefix(prefix + "."): v for k, v in over.items() if k.startswith(prefix + ".")}
