"""A scenario as a Python object: loaded from a shipped name or a TOML file, changed
field by field, printed back as TOML."""

__all__ = ["Scenario", "SetupError", "shipped_scenarios"]

import difflib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rig import scenarios
from rig.hil import settings, toml_writer
from rig.hil.config import RunConfig
from rig.hil.scenario_file import ScenarioError, scenario_config
from rig.hil.settings import ConfigError, TypeProblem

_SETTINGS = settings.names(RunConfig)


class SetupError(ValueError):
    """A scenario, a change or a set-up that cannot run: the message names the problem
    and the fix (what ``rig.run`` reports as bad input, exit 2)."""


def shipped_scenarios() -> list[str]:
    """The names of the scenarios installed with the package (``rig.run --list-scenarios``)."""
    return scenarios.names()


def _change(merged: dict[str, Any], key: str, value: Any) -> None:
    """Type-check one change as the file's value would be, and lay it over ``merged``."""
    if key not in _SETTINGS:
        close = difflib.get_close_matches(key, _SETTINGS, n=3, cutoff=0.5)
        hint = f"close names: {', '.join(close)}; " if close else ""
        raise SetupError(
            f"scenario change {key!r}: unknown setting; {hint}every setting is SECTION.KEY "
            "(docs/settings.md)"
        )
    if key == "expect.checks" and isinstance(value, str):
        value = [value]
    if isinstance(value, Path):
        value = str(value)
    try:
        parsed = settings.coerce(RunConfig, key, value)
    except TypeProblem as e:  # the type's own "must be ..." message
        raise SetupError(f"scenario change {key} = {value!r} {e}") from None
    if key == "expect.checks":  # expectations add up, as --expect does
        parsed = (*merged.get(key, ()), *parsed)
    merged[key] = parsed


class Scenario:
    """One run's whole set-up: a shipped scenario or a file, with changes laid over it.

    Parameters
    ----------
    source : str or Path or None
        A shipped scenario's name (`shipped_scenarios`), a TOML file, or None for the
        built-in defaults (the paper's plant and controller, and its control checks:
        all of ``paper``'s but the timing ones, as ``rig.run`` without ``--scenario``).
    changes : mapping, optional
        Settings to change, by their one name, ``SECTION.KEY`` as in the file
        (``"controller.zeta"``, ``"run.duration"``; docs/settings.md lists them).

    Raises
    ------
    SetupError
        The file cannot be read, a key is unknown, a value has the wrong type or the
        configuration cannot run.

    Examples
    --------
    >>> sc = Scenario("paper").replace({"run.duration": 1.0, "controller.zeta": 0.2})
    >>> sc.config.run.duration, sc.config.controller.zeta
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

    def replace(self, changes: Mapping[str, Any] | None = None) -> "Scenario":
        """A copy with more changes, keyed as in `Scenario`
        (``{"run.duration": 1.0, "faults.spec": "drop=0.05"}``)."""
        merged = {**self.changes}
        for key, value in (changes or {}).items():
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
        return self.replace({"expect.checks": list(checks)})

    def document(self) -> dict[str, Any]:
        """The effective scenario as a document (the metrics JSON's ``scenario``)."""
        return self.config.document()

    def to_toml(self) -> str:
        """The effective scenario as TOML (``--print-config``); a file of it is the same run."""
        return toml_writer.dumps(self.document())

    def __repr__(self) -> str:
        return f"Scenario({self.source!r}, {self.changes!r})"


def _config(source: str | None, changes: dict[str, Any]) -> RunConfig:
    try:
        return scenario_config(source, changes)
    except (ScenarioError, ConfigError) as e:
        raise SetupError(str(e)) from None
