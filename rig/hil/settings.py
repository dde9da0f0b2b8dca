"""Settings as typed sections: the walks over them that every path shares.

A configuration is a frozen dataclass whose fields are sections, each a frozen
dataclass of settings (`Section`). A setting's one name is ``SECTION.KEY``, its TOML
section and key (``controller.zeta``): the attribute path (``cfg.controller.zeta``),
the command line's dest, a scenario change's and a campaign field's name. Each field
carries its meaning, its option and its `Rule` in its metadata (`setting`); the
section checks each value with that rule when it is made, so a value is refused with
the same line whichever path it came by.

The walks here read that metadata and nothing else: `names` (every setting), `coerce`
(a value as its field's type, the way the TOML reader gives it), `build` (a
configuration from ``{name: value}``), `changed`, `document` (the scenario as TOML
prints it), `to_plain` / `from_plain` (JSON and back).
"""

__all__ = [
    "ConfigError",
    "Rule",
    "Section",
    "Setting",
    "TypeProblem",
    "build",
    "changed",
    "coerce",
    "coerce_float",
    "document",
    "from_plain",
    "meta",
    "names",
    "setting",
    "to_plain",
]

import dataclasses
import inspect
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration that cannot run: the message names the problem and the fix."""


class TypeProblem(ValueError):
    """A value of the wrong type for its setting; the message says what it must be."""


@dataclass(frozen=True)
class Rule:
    """What a setting accepts: ``text`` for people (the docs' valid range) and
    ``problem`` for the check (None: fine; else why not, after ``must``)."""

    text: str
    problem: Callable[[Any], str | None]

    @classmethod
    def where(cls, text: str, ok: Callable[[Any], bool]) -> "Rule":
        """A rule whose problem is ``must be TEXT`` when ``ok`` fails."""
        return cls(text, lambda v: None if ok(v) else f"must be {text}")

    @classmethod
    def parses(cls, text: str, parse: Callable[[Any], object], error: type[Exception]) -> "Rule":
        """A rule whose problem is the line of the ``error`` that ``parse`` raises (a
        grammar's own parser is its check)."""

        def problem(v: Any) -> str | None:
            try:
                parse(v)
            except error as e:
                return str(e)
            return None

        return cls(text, problem)


@dataclass(frozen=True)
class Setting:
    """One setting's metadata: see `setting`."""

    help: str
    option: tuple[str, ...] = ()
    rule: Rule | None = None
    toml: bool = True
    omit: tuple[Any, ...] = ()
    parse: Callable[[Any], Any] | None = None
    dump: Callable[[Any], Any] | None = None
    any_value: str = ""
    valid: str = ""

    @property
    def accepts(self) -> str:
        """What it accepts, for people (the docs page)."""
        return self.rule.text if self.rule is not None else self.valid or self.any_value


def setting(
    default: Any = dataclasses.MISSING,
    *,
    help: str,
    option: tuple[str, ...] = (),
    rule: Rule | None = None,
    toml: bool = True,
    omit: tuple[Any, ...] = (),
    parse: Callable[[Any], Any] | None = None,
    dump: Callable[[Any], Any] | None = None,
    any_value: str = "",
    valid: str = "",
    factory: Callable[[], Any] | None = None,
) -> Any:
    """A section's field with its metadata.

    Parameters
    ----------
    help : the meaning (the option's --help and the docs page).
    option : the command line's flags that set it (none: no option).
    rule : what it accepts; None with ``any_value``: every value of its type, and why;
        None with ``valid``: what the section's own check accepts.
    toml : a key of the scenario file and the printed document (False: the command
        line's or the API's only, e.g. ``outputs.force``).
    omit : values the printed document leaves out besides None and empty ones.
    parse, dump : the TOML form of a value that is not its field's type, and back.
    """
    meta = {"setting": Setting(help, option, rule, toml, omit, parse, dump, any_value, valid)}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def meta(f: dataclasses.Field[Any]) -> Setting:
    """A field's metadata (a field of a dataclass outside the rig, such as
    `rig.analysis.verdict.Checks`, gives its ``help``, ``valid``, ``any_value`` and
    ``omit`` as plain metadata)."""
    s = f.metadata.get("setting")
    if not isinstance(s, Setting):
        md = f.metadata
        return Setting(
            str(md.get("help", "")), omit=tuple(md.get("omit", ())),
            any_value=str(md.get("any_value", "")), valid=str(md.get("valid", "")),
        )  # fmt: skip
    return s


class Section:
    """A section of settings: its rules run when it is made (frozen dataclasses only)."""

    NAME: ClassVar[str]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            rule = meta(f).rule
            value = getattr(self, f.name)
            if rule is None or value is None:
                continue
            why = rule.problem(value)
            if why is not None:
                shown = _toml_form(f, value)
                raise ConfigError(f"{self.NAME}.{f.name} = {shown!r}: {why}")


def _toml_form(f: dataclasses.Field[Any], value: Any) -> Any:
    dump = meta(f).dump
    return dump(value) if dump is not None else _plain(value)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


_HINTS: dict[type, dict[str, Any]] = {}
_NAMES: dict[type, dict[str, tuple[type, dataclasses.Field[Any]]]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _sections(root: type) -> dict[str, type]:
    """The root's sections: field name (the TOML section) -> its dataclass."""
    hints = _hints(root)
    return {
        f.name: hints[f.name]
        for f in dataclasses.fields(root)
        if isinstance(hints[f.name], type) and issubclass(hints[f.name], Section)
    }


def _own_first(cls: type) -> list[dataclasses.Field[Any]]:
    """A section's fields, its own before those it inherits (the document's order)."""
    own = set(inspect.get_annotations(cls))
    fs = list(dataclasses.fields(cls))
    return [f for f in fs if f.name in own] + [f for f in fs if f.name not in own]


def names(root: type) -> dict[str, tuple[type, dataclasses.Field[Any]]]:
    """Every setting of ``root``: ``SECTION.KEY`` -> (section class, field), in order."""
    if root not in _NAMES:
        _NAMES[root] = {
            f"{section}.{f.name}": (cls, f)
            for section, cls in _sections(root).items()
            for f in _own_first(cls)
        }
    return _NAMES[root]


def _is_optional(kind: Any) -> tuple[bool, Any]:
    args = typing.get_args(kind)
    if isinstance(kind, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return True, rest[0]
    return False, kind


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise TypeProblem("must be true or false")
    return v


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeProblem("must be an integer")
    return v


def _float(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TypeProblem("must be a number")
    return float(v)


def _str(v: Any) -> str:
    if not isinstance(v, str):
        raise TypeProblem("must be a string")
    return v


def _path(v: Any) -> Path:
    if not isinstance(v, str | Path):
        raise TypeProblem("must be a string (a path)")
    return Path(v)


_SCALARS: dict[Any, Callable[[Any], Any]] = {
    bool: _bool, int: _int, float: _float, str: _str, Path: _path,
}  # fmt: skip


def _as(kind: Any, v: Any) -> Any:
    """``v`` (as TOML or JSON give it) as ``kind``; TypeProblem if it is not one."""
    optional, kind = _is_optional(kind)
    if v is None and optional:
        return None
    scalar = _SCALARS.get(kind)
    return scalar(v) if scalar is not None else _as_tuple(kind, v)


_PLURAL = {float: "numbers", int: "integers", str: "strings", bool: "true or false values"}


def _as_tuple(kind: Any, v: Any) -> tuple[Any, ...]:
    args = typing.get_args(kind)
    if typing.get_origin(kind) is not tuple:
        raise TypeError(f"a setting of type {kind} needs a parse function")
    many = len(args) == 2 and args[1] is Ellipsis
    what = _PLURAL.get(args[0], str(args[0]))
    if not isinstance(v, list | tuple) or (not many and len(v) != len(args)):
        raise TypeProblem(f"must be a list of {'' if many else f'{len(args)} '}{what}")
    if many:
        return tuple(_as(args[0], x) for x in v)
    return tuple(_as(a, x) for a, x in zip(args, v, strict=True))


def coerce_float(v: Any) -> float:
    """``v`` as a float (an int is one); TypeProblem if it is no number."""
    out: float = _as(float, v)
    return out


def coerce(root: type, name: str, value: Any) -> Any:
    """``value`` as setting ``name``'s field holds it (TypeProblem: the wrong type).

    Raises KeyError for a name that is no setting of ``root``."""
    cls, f = names(root)[name]
    parse = meta(f).parse
    if parse is not None:
        return parse(value)
    return _as(_hints(cls)[f.name], value)


def _section(cls: type[T], values: Mapping[str, Any]) -> T:
    return cls(**values)


def build(root: type[T], values: Mapping[str, Any], **extra: Any) -> T:
    """``root`` of ``{SECTION.KEY: value}`` (values as their fields hold them; the
    others at their defaults); each section checks its values (ConfigError)."""
    known = names(root)
    by_section: dict[str, dict[str, Any]] = {s: {} for s in _sections(root)}
    for name, v in values.items():
        if name not in known:
            raise ConfigError(f"{name}: no such setting; see docs/settings.md")
        section, key = name.split(".", 1)
        by_section[section][key] = v
    made: dict[str, Any] = {s: _section(cls, by_section[s]) for s, cls in _sections(root).items()}
    return root(**made, **extra)


def changed(cfg: T, values: Mapping[str, Any]) -> T:
    """``cfg`` with some settings changed (checked as `build` checks them)."""
    root = type(cfg)
    by_section: dict[str, dict[str, Any]] = {}
    known = names(root)
    for name, v in values.items():
        if name not in known:
            raise ConfigError(f"{name}: no such setting; see docs/settings.md")
        section, key = name.split(".", 1)
        by_section.setdefault(section, {})[key] = v
    made = {s: dataclasses.replace(getattr(cfg, s), **kv) for s, kv in by_section.items()}
    return dataclasses.replace(cfg, **made)  # type: ignore[type-var]


def _left_out(s: Setting, v: Any) -> bool:
    if v is None or (isinstance(v, tuple | list | dict) and not v):
        return True
    return any(v == o and type(v) is type(o) for o in s.omit)


def document(cfg: Any) -> dict[str, Any]:
    """The configuration as a scenario document (what ``--print-config`` prints and the
    metrics JSON records): every TOML setting in effect; None, empty and ``omit``
    values and empty sections left out."""
    doc: dict[str, Any] = {}
    for name, (_, f) in names(type(cfg)).items():
        s = meta(f)
        section, key = name.split(".", 1)
        v = getattr(getattr(cfg, section), key)
        if not s.toml or _left_out(s, v):
            continue
        doc.setdefault(section, {})[key] = _toml_form(f, v)
    return doc


def to_plain(cfg: Any) -> dict[str, dict[str, Any]]:
    """Every setting as JSON holds it (`from_plain` reads it back)."""
    out: dict[str, dict[str, Any]] = {}
    for name, (_, f) in names(type(cfg)).items():
        section, key = name.split(".", 1)
        out.setdefault(section, {})[key] = _toml_form(f, getattr(getattr(cfg, section), key))
    return out


def from_plain(root: type[T], doc: Mapping[str, Mapping[str, Any]], **extra: Any) -> T:
    """The configuration of `to_plain`'s document."""
    values = {
        f"{s}.{k}": coerce(root, f"{s}.{k}", v) for s, body in doc.items() for k, v in body.items()
    }
    return build(root, values, **extra)


def is_finite_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
