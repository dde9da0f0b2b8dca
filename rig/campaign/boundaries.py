"""Where an outcome sets in: a campaign's boundaries along each part's swept input.

A part that grids a numeric field over several values (``faults.drop``,
``faults.outage``, ...) sweeps it; its other grid fields (``supervisor.latch``,
``faults.delay``) split it into groups. For each group and each outcome (the
firmware ended in FAULT, the arm never settled, the verdict failed) the share of
instances with that outcome is taken at every swept value, and the boundary is the
first value at which it reaches one half, with the value before it: the outage
length at which the latching supervisor ends in FAULT, the drop rate at which the
arm stops settling. Shares that never reach one half have no boundary; shares that
start above it have no value before it.
"""

__all__ = ["OUTCOMES", "Boundary", "boundaries", "crossing", "swept_field"]

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pyarrow as pa

from rig.campaign.spec import Part, Spec

THRESHOLD = 0.5
Row = dict[str, Any]
Group = tuple[tuple[str, Any], ...]  # the other grid fields' values
# Outcome -> what it is, and whether a row has it (rows that could not run are left out).
OUTCOMES: dict[str, tuple[str, Callable[[Row], bool]]] = {
    "fault": ("the firmware ended in FAULT", lambda r: r["fw_fault"] == 1),
    "unsettled": ("the arm never settled", lambda r: r["theta_settle_s"] is None),
    "fail": ("the verdict failed", lambda r: r["verdict"] == "fail"),
}


@dataclass(frozen=True)
class Boundary:
    """One group's share of one outcome along a part's swept field.

    Attributes
    ----------
    part, field, outcome : str
        The part, its swept field, the outcome (`OUTCOMES`).
    group : tuple of (str, value)
        The part's other grid fields at this group's values.
    values, shares : tuple of float
        The swept values in increasing order and the share of the group's instances
        with the outcome at each.
    counts : tuple of int
        Instances at each value.
    at : float or None
        The first value whose share reaches one half (None: none does).
    before : float or None
        The value before ``at`` (None: ``at`` is the first value, or there is no ``at``).
    """

    part: str
    field: str
    outcome: str
    group: Group
    values: tuple[float, ...]
    shares: tuple[float, ...]
    counts: tuple[int, ...]
    at: float | None
    before: float | None

    def label(self) -> str:
        return ", ".join(f"{k} = {v}" for k, v in self.group) or "all"


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def swept_field(part: Part) -> str | None:
    """The part's numeric grid field with the most values (2 or more), or None."""
    numeric = [d for d in part.grid if len(d.values) > 1 and all(map(_is_number, d.values))]
    if not numeric:
        return None
    return max(numeric, key=lambda d: len(d.values)).field


def crossing(values: list[float], shares: list[float]) -> tuple[float | None, float | None]:
    """(before, at): the first value whose share reaches one half, and the one before it."""
    for k, share in enumerate(shares):
        if share >= THRESHOLD:
            return (values[k - 1] if k else None), values[k]
    return None, None


def _groups(part: Part, field: str, rows: list[Row]) -> dict[Group, list[Row]]:
    others = [d.field for d in part.grid if d.field != field]
    out: dict[Group, list[Row]] = {}
    for r in rows:
        out.setdefault(tuple((k, r[k]) for k in others), []).append(r)
    return out


def _along(part: Part, field: str, group: Group, rows: list[Row], outcome: str) -> Boundary:
    has = OUTCOMES[outcome][1]
    by_value: dict[float, list[bool]] = {}
    for r in rows:
        by_value.setdefault(float(r[field]), []).append(has(r))
    values = sorted(by_value)
    shares = [sum(by_value[v]) / len(by_value[v]) for v in values]
    before, at = crossing(values, shares)
    counts = tuple(len(by_value[v]) for v in values)
    return Boundary(
        part.name, field, outcome, group, tuple(values), tuple(shares), counts, at, before
    )


def boundaries(table: pa.Table, spec: Spec) -> list[Boundary]:
    """Every part's boundaries, per group and outcome, from a campaign's rows."""
    rows = [r for r in table.to_pylist() if r["verdict"] != "error"]
    out: list[Boundary] = []
    for part in spec.parts:
        field = swept_field(part)
        mine = [r for r in rows if r["part"] == part.name]
        if field is None or not mine:
            continue
        for group, members in _groups(part, field, mine).items():
            for outcome in OUTCOMES:
                if outcome != "fail" and part.path != "lockstep":
                    continue  # the batch has no firmware state and no settling time
                out.append(_along(part, field, group, members, outcome))
    return out
