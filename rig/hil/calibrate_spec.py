"""The ``--calibrate`` grammar: a gain change scheduled at a tick, as physical values.

One entry is ``SETTING=VALUE@TIME``: a scalar controller setting by its one name
(``controller.zeta``), its new value in the setting's unit, and the run time it takes
effect at (``5s``, ``2500ms``; a bare number is s), which must fall on a tick. Entries
at the same tick are one gain set: the rig's XCP master downloads it whole and commits
it once, and tick n's step runs on it (`rig.hil.xcp_master`); ``rig.simulate`` swaps the
same gains in before tick n's step (`rig.offline.closed_loop`). A scenario file gives
the same entries as ``[[calibrate]]`` tables (`rig.hil.scenario_file`).

Only the grammar is checked here. `rig.hil.config.RunConfig` checks what spans
sections: that the firmware accepts the gain set each entry leaves (`smc_init_q15`)
and that the tick falls inside the run.
"""

__all__ = [
    "CALIBRATABLE",
    "CalibrateSpecError",
    "Calibration",
    "entry_text",
    "parse_entry",
]

import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation

from rig.analysis.verdict import finite_number

# The controller's scalar settings, whose gains the firmware's calibration page holds
# (`smc_init_q15` derives the page's raw fields from them). controller.j_eq is a pair
# (no scalar value to give) and the boundary layer's on/off is the run's (phi none).
CALIBRATABLE = (
    "controller.zeta",
    "controller.k_sw",
    "controller.u_max",
    "controller.phi",
    "controller.b_eq",
    "controller.k_stiff",
)
TICK_MS = 1  # the control tick, ms: a calibration takes effect on a tick boundary
_ENTRY_RE = re.compile(r"\s*([a-z_.0-9]+)\s*=\s*([^@]*?)\s*@\s*(\S+?)\s*")
_TIME_RE = re.compile(r"([0-9]+(?:\.[0-9]*)?|\.[0-9]+)(s|ms)?")
EXAMPLE = "controller.zeta=0.2@5s"


class CalibrateSpecError(ValueError):
    """An entry that is not ``SETTING=VALUE@TIME``: the message says why and the fix."""


@dataclass(frozen=True)
class Calibration:
    """One scheduled change: ``name`` (a `CALIBRATABLE` setting) becomes ``value`` (its
    unit) before tick ``tick``'s step."""

    name: str
    value: float
    tick: int


def _tick(text: str) -> int:
    m = _TIME_RE.fullmatch(text)
    if m is None:
        raise CalibrateSpecError(f"time {text!r}: give a time >= 0 in s or ms, e.g. @5s")
    try:
        ms = Decimal(m.group(1)) * (1 if m.group(2) == "ms" else 1000)
    except InvalidOperation:
        raise CalibrateSpecError(f"time {text!r}: not a number") from None
    if ms % TICK_MS != 0:
        raise CalibrateSpecError(f"time {text!r}: falls between ticks; give a multiple of 1 ms")
    return int(ms // TICK_MS)


def _value(name: str, text: str) -> float:
    try:
        return finite_number(text)
    except ValueError as e:
        raise CalibrateSpecError(f"{name}={text!r}: the value {e}") from None


def parse_entry(text: str) -> Calibration:
    """One ``SETTING=VALUE@TIME`` entry; CalibrateSpecError names what is wrong."""
    m = _ENTRY_RE.fullmatch(text)
    if m is None:
        raise CalibrateSpecError(f"{text!r}: give SETTING=VALUE@TIME, e.g. {EXAMPLE}")
    name, value, at = m.groups()
    if name not in CALIBRATABLE:
        raise CalibrateSpecError(
            f"{name}: not a calibratable setting; give one of {', '.join(CALIBRATABLE)}"
        )
    return Calibration(name, _value(name, value), _tick(at))


def entry_text(name: str, value: float, at_s: float) -> str:
    """The entry of a change given as numbers (a scenario file's ``[[calibrate]]``)."""
    return f"{name}={value!r}@{Decimal(repr(at_s))}s"
