"""A scenario as a Python object: loaded from a shipped name or a TOML file, changed
field by field, printed back as TOML."""

__all__ = ["Scenario", "SetupError", "shipped_scenarios"]

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rig import scenarios
from rig.analysis.verdict import ExpectationError
from rig.hil import toml_writer
from rig.hil.config import ConfigError, RunConfig
from rig.hil.scenario_file import SCHEMA, ScenarioError, scenario_document

# "controller.zeta" (a TOML section and key) -> "smc.zeta" (the RunConfig target).
_BY_SECTION_KEY = {f"{s}.{k}": t for s, keys in SCHEMA.items() for k, (t, _) in keys.items()}
_PARSERS = {
    t: (f"[{s}] {k}", parse) for s, keys in SCHEMA.items() for k, (t, parse) in keys.items()
}
_TARGETS = frozenset(_PARSERS)


class SetupError(ValueError):
    """A scenario, a change or a set-up that cannot run: the message names the problem
    and the fix (what ``rig.run`` reports as bad input, exit 2)."""


def shipped_scenarios() -> list[str]:
    """The names of the scenarios installed with the package (``rig.run --list-scenarios``)."""
    return scenarios.names()


def _target(key: str) -> str:
    target = _BY_SECTION_KEY.get(key, key)
    if target not in _TARGETS or target == "outages":
        known = ", ".join(k for k in sorted(_BY_SECTION_KEY) if k != "faults.outage")
        raise SetupError(f"scenario change {key!r}: unknown field; use a [section] key: {known}")
    return target


def _toml_value(value: Any) -> Any:
    """A Python value as the TOML reader gives it (tuples as lists, paths as text)."""
    if isinstance(value, tuple | list):
        return [_toml_value(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _change(merged: dict[str, Any], key: str, value: Any) -> None:
    """Type-check one change as the file's value would be, and lay it over ``merged``."""
    target = _target(key)
    where, parse = _PARSERS[target]
    if target == "expect" and isinstance(value, str):
        value = [value]
    try:
        parsed = parse(_toml_value(value))
    except Exception as e:  # the schema's own "must be ..." message
        raise SetupError(f"scenario change {key} ({where}) = {value!r} {e}") from None
    if target == "expect":  # expectations add up, as --expect does
        parsed = (*merged.get("expect", ()), *parsed)
    merged[target] = parsed


class Scenario:
    """One run's whole set-up: a shipped scenario or a file, with changes laid over it.

    Parameters
    ----------
    source : str or Path or None
        A shipped scenario's name (`shipped_scenarios`), a TOML file, or None for the
        built-in defaults (the paper's plant and controller, and its control checks:
        all of ``paper``'s but the timing ones, as ``rig.run`` without ``--scenario``).
    changes : mapping, optional
        Fields to change, keyed ``"section.key"`` as in the file (``"controller.zeta"``,
        ``"run.duration"``) or by their configuration name (``"duration"``, ``"smc.zeta"``).

    Raises
    ------
    SetupError
        The file cannot be read, a key is unknown, a value has the wrong type or the
        configuration cannot run.

    Examples
    --------
    >>> sc = Scenario("paper").replace({"run.duration": 1.0, "controller.zeta": 0.2})
    >>> sc.config.duration, sc.config.smc.zeta
    (1.0, 0.2)
    """

    def __init__(
        self, source: str | Path | None = None, changes: Mapping[str, Any] | None = None
    ) -> None:
        self.source = None if source is None else str(source)
        self.changes: dict[str, Any] = {}
        for key, value in (changes or {}).items():
            _change(self.changes, key, value)
        self.config = _config(self.source, self.changes)

    def replace(self, changes: Mapping[str, Any] | None = None, **fields: Any) -> "Scenario":
        """A copy with more changes: a mapping keyed as in `Scenario` and/or keyword
        fields named as the configuration's (``duration=1.0, fault="drop=0.05"``)."""
        merged = {**self.changes}
        for key, value in {**(changes or {}), **fields}.items():
            _change(merged, key, value)
        return Scenario._of(self.source, merged)

    @classmethod
    def _of(cls, source: str | None, targets: dict[str, Any]) -> "Scenario":
        sc = cls.__new__(cls)
        sc.source, sc.changes = source, targets
        sc.config = _config(source, targets)
        return sc

    def expect(self, *checks: str) -> "Scenario":
        """A copy with more expectations, ``"NAME OP NUMBER"`` each (``--expect``)."""
        return self.replace(expect=checks)

    def document(self) -> dict[str, Any]:
        """The effective scenario as a document (the metrics JSON's ``scenario``)."""
        return scenario_document(self.config)

    def to_toml(self) -> str:
        """The effective scenario as TOML (``--print-config``); a file of it is the same run."""
        return toml_writer.dumps(self.document())

    def __repr__(self) -> str:
        return f"Scenario({self.source!r}, {self.changes!r})"


def _config(source: str | None, targets: dict[str, Any]) -> RunConfig:
    try:
        return RunConfig.from_scenario(source, targets)
    except (ScenarioError, ConfigError, ExpectationError) as e:
        raise SetupError(str(e)) from None
    except (TypeError, ValueError) as e:
        raise SetupError(f"scenario {source or '(defaults)'}: {e}") from None
