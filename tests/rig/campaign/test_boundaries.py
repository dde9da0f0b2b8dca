"""The boundaries of a campaign's report: on synthetic rows with known boundaries (and
one row in ten against them), each is found at its grid value, with the one before it."""

from pathlib import Path
from typing import Any

import pyarrow as pa
import pytest

from rig.campaign.boundaries import Boundary, boundaries, crossing, swept_field
from rig.campaign.figures import _boundaries
from rig.campaign.results import table_schema
from rig.campaign.spec import Spec, instance_inputs, parse_spec
from rig.campaign.summary import summarise
from rig.campaign.verdict_columns import METRICS

DROPS = [0.01, 0.02, 0.05, 0.1]
SPEC = """
name = "b"
seed = 4
count = 10
[set]
"run.duration" = 1.0
[[part]]
name = "drop"
count = 10
[part.grid]
"faults.drop" = [0.01, 0.02, 0.05, 0.1]
"supervisor.latch" = [true, false]
[[part]]
name = "spread"
count = 10
[part.grid]
"plant.x0.th1_dot" = [0.1, 0.05]
"""


def _row(spec: Spec, i: int) -> dict[str, Any]:
    """Known boundaries: a latched FAULT from drop 0.05 (latching only), no settling from
    0.02, a failed verdict from 0.1; every tenth row the other way."""
    inputs = instance_inputs(spec, i)
    row: dict[str, Any] = {"instance": i, "part": spec.part_of(i).name}
    row.update({k: inputs[k] for k in spec.varied})
    row.update(dict.fromkeys(METRICS))
    drop, latch, odd = inputs["faults.drop"], inputs["supervisor.latch"], i % 10 == 0
    row["fw_fault"] = int((latch and drop >= 0.05) != odd)
    row["theta_settle_s"] = None if (drop >= 0.02) != odd else 1.5
    row.update(verdict="fail" if (drop >= 0.1) != odd else "pass", failed="", error="")
    return row


@pytest.fixture(scope="module")
def found() -> tuple[Spec, pa.Table, list[Boundary]]:
    spec = parse_spec(SPEC, "b.toml")
    rows = [_row(spec, i) for i in range(spec.instances)]
    table = pa.Table.from_pylist(rows, schema=table_schema(spec))
    return spec, table, boundaries(table, spec)


def _one(found: list[Boundary], outcome: str, latch: bool) -> Boundary:
    drops = [b for b in found if b.part == "drop" and b.outcome == outcome]
    (b,) = [b for b in drops if dict(b.group)["supervisor.latch"] is latch]
    return b


@pytest.mark.parametrize(
    ("outcome", "latch", "before", "at"),
    [
        ("fault", True, 0.02, 0.05),
        ("fault", False, None, None),  # never half: no boundary
        ("unsettled", True, 0.01, 0.02),
        ("unsettled", False, 0.01, 0.02),
        ("fail", True, 0.05, 0.1),
    ],
)
def test_known_boundaries_are_found(found, outcome, latch, before, at) -> None:
    b = _one(found[2], outcome, latch)
    assert (b.part, b.field) == ("drop", "faults.drop")
    assert b.values == tuple(DROPS) and b.counts == (10,) * 4
    assert (b.before, b.at) == (before, at)


def test_shares_count_every_row_of_the_group(found) -> None:
    b = _one(found[2], "fault", True)
    assert b.shares == (0.1, 0.1, 0.9, 0.9)  # one row in ten against the boundary


def test_a_share_over_half_at_the_first_value_has_nothing_before() -> None:
    assert crossing([1.0, 2.0], [0.6, 1.0]) == (None, 1.0)
    assert crossing([1.0, 2.0], [0.0, 0.4]) == (None, None)
    assert crossing([1.0, 2.0, 3.0], [0.0, 0.5, 0.2]) == (1.0, 2.0)  # half is reached


def test_only_a_numeric_grid_is_swept_and_the_batch_has_only_verdicts(found) -> None:
    spec, _, bs = found
    assert swept_field(spec.parts[0]) == "faults.drop"
    assert swept_field(spec.parts[1]) == "plant.x0.th1_dot"
    assert {b.outcome for b in bs if b.part == "spread"} == {"fail"}
    text = '[grid]\n"faults.spec" = ["drop=0.1", "dup=0.1"]\n"supervisor.latch" = [true, false]\n'
    assert swept_field(parse_spec(text, "s.toml").parts[0]) is None


def test_the_report_carries_and_plots_them(found, tmp_path: Path) -> None:
    spec, table, bs = found
    s = summarise(table, spec, 3)
    latched = [
        b for b in s["boundaries"] if b["outcome"] == "fault" and b["group"]["supervisor.latch"]
    ]
    assert [(b["before"], b["at"]) for b in latched] == [(0.02, 0.05)]
    _boundaries(bs, tmp_path / "boundaries.png")
    assert (tmp_path / "boundaries.png").stat().st_size > 1000
