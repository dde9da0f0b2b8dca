"""A small TOML writer for the types a scenario holds (``tomllib`` only reads).

Values: str, bool, int, float (``repr``, so it reads back to the same double), lists
of those, tables (dicts) and lists of tables. Keys are bare words. ``tomllib.loads``
of the text gives the document back (tests/rig/hil/test_scenario.py).
"""

__all__ = ["dumps"]

import math
from collections.abc import Mapping, Sequence
from typing import Any

_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _string(v: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped, the
    rest as it is (TOML takes any other Unicode scalar value raw)."""
    out = []
    for ch in v:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ch < " " or ch == "\x7f":
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, Sequence):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    raise TypeError(f"TOML writer: {type(v).__name__} {v!r} is not a scenario value")


def _is_table_list(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def _table(out: list[str], name: str, body: Mapping[str, Any]) -> None:
    plain = {k: v for k, v in body.items() if not isinstance(v, Mapping) and not _is_table_list(v)}
    if name and (plain or not body):
        out.append(f"\n[{name}]")
    out.extend(f"{k} = {_scalar(v)}" for k, v in plain.items())
    for k, v in body.items():
        full = f"{name}.{k}" if name else k
        if isinstance(v, Mapping):
            _table(out, full, v)
        elif _is_table_list(v):
            for item in v:
                out.append(f"\n[[{full}]]")
                out.extend(f"{ik} = {_scalar(iv)}" for ik, iv in item.items())


def dumps(doc: Mapping[str, Any]) -> str:
    """The document as TOML text: top-level values first, then each table."""
    out: list[str] = []
    _table(out, "", doc)
    return "\n".join(out).lstrip("\n") + "\n"
