"""Expectations, the built-in checks, the verdict and its JUnit XML (rig.analysis.verdict),
and the metric catalogues the expectations are checked against before a run."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rig.analysis.verdict import (
    RUN_METRICS,
    SIMULATE_METRICS,
    Checks,
    Expectation,
    ExpectationError,
    SettleWatch,
    evaluate,
    failures,
    junit_xml,
    parse_expectation,
)
from rig.offline.closed_loop import run_q15
from tests.conftest import UNCHECKED, RunModule


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("theta1_final < 0.02", Expectation("theta1_final", "<", 0.02)),
        ("  e2e_errors<=0", Expectation("e2e_errors", "<=", 0.0)),
        ("firmware.watchdog_trips == 1", Expectation("firmware.watchdog_trips", "==", 1.0)),
        ("u_abs_max >= 1e-3", Expectation("u_abs_max", ">=", 1e-3)),
        ("lost_frames != 0", Expectation("lost_frames", "!=", 0.0)),
        ("ticks > 14999", Expectation("ticks", ">", 14999.0)),
    ],
)
def test_expectations_parse(text: str, want: Expectation) -> None:
    assert parse_expectation(text, RUN_METRICS) == want


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("theta1_final", "write NAME OP NUMBER"),
        ("theta1_final =< 0.02", "write NAME OP NUMBER"),
        ("theta1_final < abc", "'abc' is not a number"),
        ("theta1_final < nan", "not a finite number"),
        (
            "theta_final < 0.02",
            "unknown metric 'theta_final'; close names: theta2_final, theta1_final",
        ),
        ("zzz < 1", "unknown metric 'zzz'; see docs/api/metrics.rst"),
    ],
)
def test_bad_expectations_name_the_problem(text: str, needle: str) -> None:
    with pytest.raises(ExpectationError, match=needle):
        parse_expectation(text, RUN_METRICS)


def test_the_verdict_gives_each_check_its_measured_and_wanted_values() -> None:
    m = {"theta1_final": 0.0116, "e2e_errors": 0, "firmware": {"watchdog_trips": 2}}
    exps = [
        Expectation("theta1_final", "<", 0.02),
        Expectation("theta1_final", "<", 0.001),
        Expectation("firmware.watchdog_trips", "==", 0.0),
        Expectation("e2e_errors", "<=", 0.0),
        Expectation("latency_us_p99", "<=", 500.0),  # not in this run's metrics
    ]
    v = evaluate(exps, m)
    assert [c["passed"] for c in v["checks"]] == [True, False, False, True, False]
    assert v["passed"] is False
    assert failures(v) == [
        "theta1_final < 0.001: measured 0.0116, wanted < 0.001",
        "firmware.watchdog_trips == 0: measured 2, wanted == 0",
        "latency_us_p99 <= 500: not measured in this run, wanted <= 500",
    ]
    assert evaluate([], m) == {"passed": True, "checks": []}


def test_a_metric_never_reached_fails_and_one_the_entry_cannot_measure_is_skipped() -> None:
    v = evaluate([Expectation("theta_settle_s", "<=", 11.0)], {"theta_settle_s": None})
    assert failures(v) == ["theta_settle_s <= 11: measured none (never reached), wanted <= 11"]
    v = evaluate([Expectation("e2e_errors", "<=", 0.0)], {}, SIMULATE_METRICS)
    assert v["passed"] and v["checks"][0]["skipped"]


def test_built_in_checks_are_expectations() -> None:
    c = Checks(no_fault=True, settle_time_s=11.0, settle_band_rad=0.02, deadline_misses=30)
    assert [e.text for e in c.expectations()] == [
        "firmware.watchdog_trips == 0",
        "theta_settle_s <= 11",
        "deadline_misses <= 30",
    ]
    assert Checks().expectations() == []
    assert [e.text for e in Checks(fault_within_ticks=3).expectations()] == [
        "fault_reaction_ticks <= 3"
    ]


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"no_fault": True, "fault_within_ticks": 3}, "contradict"),
        ({"settle_time_s": 1.0}, "needs settle_band_rad"),
        ({"phi_abs_max": -1.0}, "must be a number > 0"),
        ({"deadline_misses": -1}, "must be a number >= 0"),
    ],
)
def test_bad_checks_are_refused(kwargs: dict[str, Any], needle: str) -> None:
    with pytest.raises(ExpectationError, match=needle):
        Checks(**kwargs)


def test_settling_time_is_the_first_tick_after_which_theta_stays_in_the_band() -> None:
    w = SettleWatch(0.1, 1e-3)
    for th in (0.5, 0.05, 0.2, 0.05, 0.01):  # last out: row 2
        w.add((th, 0, 0, 0, -th / 2, 0, 0, 0), (0.3, -0.4))
    assert w.values() == {"theta_settle_s": 0.003, "u_abs_max": 0.4, "phi_abs_final": 0.0}
    w.add((0.0, 0, 0, 0, 0.2, 0, 0.5, 0), (0.0, 0.0))  # link 2 leaves it at the end
    assert w.values()["theta_settle_s"] is None
    assert SettleWatch(0.1, 1e-3).values()["theta_settle_s"] is None


def test_settling_time_of_the_paper_run_matches_a_whole_trace_computation() -> None:
    t = run_q15(15.0)
    w = SettleWatch(0.02, t.dt)
    for x, u in zip(t.x.tolist(), t.u.tolist(), strict=True):
        w.add(x, u)
    out = np.nonzero(np.abs(t.x[:, [0, 4]]).max(axis=1) > 0.02)[0]
    assert w.values()["theta_settle_s"] == (out[-1] + 1) * t.dt
    assert w.values()["u_abs_max"] == float(np.abs(t.u).max())


@pytest.mark.parametrize("block", [1, 7, 100])
def test_blocks_of_rows_watch_as_rows_do(block: int) -> None:
    # Lock-step hands SettleWatch blocks (add_rows): the same values as row by row,
    # with a nan state and a nan torque in the run too.
    t = run_q15(2.0)
    x, u = t.x.copy(), t.u.copy()
    x[500, 4], u[700, 1] = np.nan, np.nan
    x[-1, 6] = np.nan  # the last row's |phi|: max() of a nan and a number, as add takes it
    by_row, by_block = SettleWatch(0.02, t.dt), SettleWatch(0.02, t.dt)
    for xr, ur in zip(x.tolist(), u.tolist(), strict=True):
        by_row.add(xr, ur)
    for lo in range(0, len(x), block):
        by_block.add_rows(x[lo : lo + block], u[lo : lo + block])
    got, want = by_block.values(), by_row.values()
    assert got.keys() == want.keys() and by_block.ticks == by_row.ticks
    for k, v in want.items():
        assert got[k] == v or (np.isnan(v) and np.isnan(got[k])), k


def test_junit_xml_has_a_case_per_check_and_parses() -> None:
    m = {"theta1_final": 0.0116, "e2e_errors": 0}
    exps = [Expectation("theta1_final", "<", 0.001), Expectation("e2e_errors", "<=", 0.0)]
    text = junit_xml(evaluate(exps, m), "rig.run.paper", 1.5)
    root = ET.fromstring(text)
    suite = root.find("testsuite")
    assert suite is not None
    assert suite.get("tests") == "2" and suite.get("failures") == "1"
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["theta1_final < 0.001", "e2e_errors <= 0"]
    failure = cases[0].find("failure")
    assert failure is not None
    assert failure.get("message") == "theta1_final < 0.001: measured 0.0116, wanted < 0.001"
    assert cases[1].find("failure") is None


def _numeric_leaves(d: dict[str, Any], prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _numeric_leaves(v, f"{prefix}{k}.")
        elif isinstance(v, int | float) and not isinstance(v, bool):
            out.add(prefix + k)
    return out


# Numeric leaves that are not judged: the configuration the metrics record (scenario,
# bus kwargs), the verdict, the fault report's bookkeeping and the stop latency.
_NOT_JUDGED = ("bus_kwargs.", "verdict.", "scenario.")
_BOOKKEEPING = {"stop_latency_ms", "faults.in_flight"}


def _judged(leaves: set[str]) -> set[str]:
    return {
        k for k in leaves
        if not k.startswith(_NOT_JUDGED) and k not in _BOOKKEEPING
        and not k.endswith(".injected_e2e")
    }  # fmt: skip


def test_the_run_catalogue_names_the_metrics_of_real_runs(
    run_module: RunModule, tmp_path: Path
) -> None:
    faults = "drop=0.01,dup=0.01,corrupt=0.01,delay=1ms,reorder=0.01,outage=0.05s+0.01s"
    runs = {
        "ls.json": ["--mode", "lockstep", "--duration", "0.2", "--fault", faults],
        "rt.json": ["--mode", "realtime", "--duration", "0.05", "--spin-us", "0"],
        "bb.json": ["--mode", "lockstep", "--duration", "0.2", "--fault", "babble=0x155@100"],
    }
    seen: set[str] = set()
    for name, args in runs.items():
        out = ["--quiet", "--metrics", str(tmp_path / name)]
        r = run_module("rig.run", "--scenario", UNCHECKED, *args, *out)
        assert r.returncode == 0, r.stderr
        seen |= _numeric_leaves(json.loads((tmp_path / name).read_text()))
    # The controller metrics' settling times are null (never reached) in runs this short.
    assert _judged(seen) <= set(RUN_METRICS)
    assert set(RUN_METRICS) - _judged(seen) <= {"theta1_settling_s", "theta2_settling_s"}


def test_the_simulate_catalogue_names_its_metrics(run_module: RunModule, tmp_path: Path) -> None:
    m = tmp_path / "m.json"
    r = run_module("rig.simulate", "--duration", "15", "--expect", "ticks == 15000", "--quiet",
                   "--metrics", str(m))  # fmt: skip
    assert r.returncode == 0, r.stderr
    got = _judged(_numeric_leaves(json.loads(m.read_text())))
    assert got <= set(SIMULATE_METRICS)
    assert set(SIMULATE_METRICS) - got <= {"theta1_settling_s", "theta2_settling_s"}
