"""Scenario files: a run's whole set-up as one TOML file, read into settings.

A scenario's sections and keys are `rig.hil.config.RunConfig`'s sections and their
fields (`rig.hil.settings`): ``[controller] zeta`` is the setting
``controller.zeta``. `load_scenario` reads and type-checks a file into
``{SECTION.KEY: value}``; `rig.hil.config.RunConfig.layered` lays the command line
over it; `rig.hil.config.RunConfig.document` turns a configuration back into the
document, which `rig.hil.toml_writer.dumps` prints (``--print-config``) and the
metrics JSON records, so ``--scenario`` of a printed config is the same run.

Two forms are the file's own: ``[[faults.outage]]`` windows (``start``, ``end``, s),
read into ``faults.spec`` as the ``--fault`` grammar's ``outage=START+LENGTH``, and
``[[calibrate]]`` tables (``at``, s, and settings by their names: ``controller.zeta =
0.2``), read into ``calibrate.schedule`` as the ``--calibrate`` grammar's entries.

Shipped scenarios are package data in ``rig/scenarios`` (`rig.scenarios`).
"""

__all__ = [
    "ScenarioError",
    "default_checks",
    "load_scenario",
    "resolve_scenario",
    "scenario_config",
    "scenario_values",
    "sections",
]

import tomllib
from collections.abc import Mapping
from decimal import Decimal
from pathlib import Path
from typing import Any

from rig import scenarios
from rig.analysis.verdict import TIMING_CHECKS
from rig.hil import settings
from rig.hil.calibrate_spec import entry_text
from rig.hil.config import RunConfig
from rig.hil.settings import TypeProblem

_OUTAGE = "outage"  # [[faults.outage]]: the file's own key
_CALIBRATE = "calibrate"  # [[calibrate]]: the file's own tables
_AT = "at"  # a [[calibrate]] table's time, s


class ScenarioError(ValueError):
    """A scenario that cannot be read: one line naming the file, the key and the fix."""


def sections() -> dict[str, list[str]]:
    """The file's sections and their keys."""
    out: dict[str, list[str]] = {}
    for name, (_, f) in settings.names(RunConfig).items():
        if settings.meta(f).toml:
            section, key = name.split(".", 1)
            out.setdefault(section, []).append(key)
    out["faults"].append(_OUTAGE)
    return out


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


def _outages(v: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise TypeProblem("must be a list of tables with start and end, s: [[faults.outage]]")
    out = []
    for w in v:
        if set(w) != {"start", "end"}:
            raise TypeProblem(f"entry {w!r} needs exactly start and end, s")
        start, end = (settings.coerce_float(w[k]) for k in ("start", "end"))
        if not 0 <= start < end:
            raise TypeProblem(f"entry {w!r} needs 0 <= start < end")
        out.append((start, end))
    return tuple(out)


def _fault_text(spec: str | None, outages: tuple[tuple[float, float], ...]) -> str | None:
    # Each window as the --fault grammar's START+LENGTH, the length computed in decimal
    # from the numbers as written (5.2 - 5.0 is 0.2, not 0.20000000000000018).
    items = [spec] if spec else []
    for start, end in outages:
        length = Decimal(repr(end)) - Decimal(repr(start))
        items.append(f"outage={start!r}s+{length}s")
    return ",".join(items) if items else None


def _value(path: Path, known: dict[str, list[str]], section: str, key: str, value: Any) -> Any:
    if key not in known[section]:
        raise ScenarioError(
            f"scenario {path}: [{section}] unknown key {key!r}; known: {', '.join(known[section])}"
        )
    try:
        if (section, key) == ("faults", _OUTAGE):
            return _outages(value)
        return settings.coerce(RunConfig, f"{section}.{key}", value)
    except TypeProblem as e:
        raise ScenarioError(f"scenario {path}: [{section}] {key} = {value!r} {e}") from None


def _calibration_entries(path: Path, tables: list[Any]) -> tuple[str, ...]:
    """``[[calibrate]]`` tables as ``--calibrate`` entries: each setting of a table at
    its ``at``."""
    out: list[str] = []
    for t in tables:
        settings_of = {k: v for k, v in t.items() if k != _AT} if isinstance(t, dict) else {}
        at = t.get(_AT) if isinstance(t, dict) else None
        if isinstance(at, bool) or not isinstance(at, int | float) or not settings_of:
            raise ScenarioError(
                f"scenario {path}: [[calibrate]] {t!r}: give at (s) and settings, e.g. "
                "at = 5.0 and controller.zeta = 0.2"
            )
        for section, body in settings_of.items():
            if not isinstance(body, dict):
                body, section = {section: body}, ""  # a bare key: its own error below
            for key, value in body.items():
                name = f"{section}.{key}" if section else key
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ScenarioError(
                        f"scenario {path}: [[calibrate]] {name} = {value!r} must be a number"
                    )
                out.append(entry_text(name, float(value), at))
    return tuple(out)


def _file_tables(path: Path, doc: dict[str, Any]) -> dict[str, Any]:
    """The file's ``[[calibrate]]`` tables read into ``calibrate.schedule`` (and taken out
    of ``doc``)."""
    tables = doc.get(_CALIBRATE)
    if not isinstance(tables, list):
        return {}
    del doc[_CALIBRATE]
    return {"calibrate.schedule": _calibration_entries(path, tables)}


def load_scenario(path: Path) -> dict[str, Any]:
    """Read and type-check a scenario file into ``{SECTION.KEY: value}`` (the outage
    windows folded into ``faults.spec``).

    Raises ScenarioError, one line naming the file and the key: an unknown section or
    key (with the known ones), a value of the wrong type. A value of the right type
    out of its range is its section's to refuse (`rig.hil.config`), the same way on
    every path.
    """
    doc = _read(path)
    known = sections()
    out: dict[str, Any] = _file_tables(path, doc)
    for section, body in doc.items():
        if section not in known or not isinstance(body, dict):
            raise ScenarioError(
                f"scenario {path}: unknown section [{section}]; sections: {', '.join(known)}"
            )
        for key, value in body.items():
            out[f"{section}.{key}"] = _value(path, known, section, key, value)
    outages = out.pop(f"faults.{_OUTAGE}", ())
    if outages or "faults.spec" in out:
        out["faults.spec"] = _fault_text(out.get("faults.spec"), outages)
    return out


def default_checks() -> dict[str, Any]:
    """What a run without a scenario checks: the ``paper`` scenario's control checks, all
    but its timing ones (`rig.analysis.verdict.TIMING_CHECKS`): the control holds on a
    busy host whose deadlines do not."""
    values = load_scenario(resolve_scenario("paper"))
    timing = {f"expect.{k}" for k in TIMING_CHECKS}
    return {k: v for k, v in values.items() if k.startswith("expect.") and k not in timing}


def scenario_values(source: str, given: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a run's scenario gives: its file's; without one, `default_checks`
    (none for a firmware alone: the checks are the plant's verdict)."""
    if source:
        return load_scenario(resolve_scenario(source))
    if given.get("run.role", "both") == "firmware":
        return {}
    return default_checks()


def scenario_config(
    name_or_file: str | Path | None = None, changes: Mapping[str, Any] | None = None
) -> RunConfig:
    """A shipped scenario's or a file's configuration (None: the defaults and
    `default_checks`), with
    ``changes`` (``{"run.duration": 1.0, "controller.zeta": 0.2}``, values as their
    fields hold them) laid over it, as options are. The bus is the scenario's or the
    virtual one (python-can's configuration is the command line's business).

    Raises ScenarioError (the file) or ConfigError (the values)."""
    source = "" if name_or_file is None else str(name_or_file)
    return RunConfig.layered(changes, scenario_values(source, changes or {}), None, source)
