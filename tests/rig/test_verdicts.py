"""Verdicts from the command line: every shipped scenario's expectations hold, a failed
expectation exits 1 naming measured and wanted values, the metrics JSON carries the
verdict and the scenario, and --junit writes XML that parses."""

import dataclasses
import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest

from rig import scenarios
from rig.cli import EXIT_FAILED_EXPECTATION, EXIT_OK
from rig.hil.sections import Expect
from tests.conftest import UNCHECKED, RunModule

REPO = Path(__file__).resolve().parents[2]
LOCKSTEP = [n for n in scenarios.names() if n != "paper"]  # the paper's runs in real time


def _verdict(run_module: RunModule, tmp_path: Path, *args: str) -> tuple[int, dict[str, Any]]:
    m = tmp_path / "m.json"
    r = run_module("rig.run", *args, "--quiet", "--metrics", str(m), timeout=300)
    assert "Traceback" not in r.stderr, r.stderr
    return r.returncode, json.loads(m.read_text())


@pytest.mark.parametrize("name", LOCKSTEP)
def test_a_shipped_scenarios_expectations_hold(
    run_module: RunModule, tmp_path: Path, name: str
) -> None:
    code, m = _verdict(run_module, tmp_path, "--scenario", name)
    failed = [c for c in m["verdict"]["checks"] if not c["passed"]]
    assert code == EXIT_OK, failed
    assert m["verdict"]["passed"] and len(m["verdict"]["checks"]) >= 4
    assert m["scenario"]["run"]["mode"] == "lockstep"


def test_the_paper_scenarios_control_checks_hold_in_lockstep(
    run_module: RunModule, tmp_path: Path
) -> None:
    # As shipped it runs in real time, and its deadline and latency checks are wall-clock
    # targets that no test asserts (a busy host misses deadlines); in lock-step they hold
    # trivially and the control checks are the ones that count.
    code, m = _verdict(run_module, tmp_path, "--scenario", "paper", "--mode", "lockstep")
    assert code == EXIT_OK, m["verdict"]
    assert m["theta_settle_s"] == 9.536


def test_a_failed_expectation_exits_1_naming_measured_and_wanted(
    run_module: RunModule, tmp_path: Path
) -> None:
    junit = tmp_path / "j.xml"
    m = tmp_path / "m.json"
    r = run_module(
        "rig.run", "--scenario", UNCHECKED, "--mode", "lockstep", "--duration", "2", "--quiet",
        "--metrics", str(m),
        "--expect", "theta1_final < 0.001", "--expect", "e2e_errors == 0",
        "--junit", str(junit),
    )  # fmt: skip
    assert r.returncode == EXIT_FAILED_EXPECTATION, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(
        "python -m rig.run: expectation failed: theta1_final < 0.001: measured 0.0"
    )
    assert lines[0].endswith(", wanted < 0.001")
    v = json.loads(m.read_text())["verdict"]
    assert [(c["check"], c["passed"]) for c in v["checks"]] == [
        ("theta1_final < 0.001", False),
        ("e2e_errors == 0", True),
    ]
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "1"
    failure = suite.findall("testcase")[0].find("failure")
    assert failure is not None and "wanted < 0.001" in (failure.get("message") or "")


def test_expect_adds_to_the_scenarios_checks(run_module: RunModule, tmp_path: Path) -> None:
    code, m = _verdict(run_module, tmp_path, "--scenario", "bus_500k", "--duration", "12",
                       "--expect", "bitrate == 500000")  # fmt: skip
    assert code == EXIT_OK, m["verdict"]
    checks = [c["check"] for c in m["verdict"]["checks"]]
    assert checks[-2:] == ["bus_load_percent < 90", "bitrate == 500000"]


def test_a_run_without_a_scenario_checks_the_papers_control(
    run_module: RunModule, tmp_path: Path
) -> None:
    code, m = _verdict(run_module, tmp_path, "--mode", "lockstep")
    assert code == EXIT_OK, m["verdict"]
    checks = [c["check"] for c in m["verdict"]["checks"]]
    assert checks == [
        "firmware_ran >= 0.99", "firmware.watchdog_trips == 0", "theta_settle_s <= 11",
        "phi_abs_max <= 0.00015", "u_abs_max <= 0.25", "e2e_errors <= 0",
    ]  # fmt: skip
    assert m["firmware_ran"] == 1.0 and m["no_fresh_torque_ticks"] == 0
    assert m["scenario"]["bus"] == {"interface": "virtual", "bitrate": 1000000}
    assert m["scenario"]["expect"]["firmware_ran"] == 0.99


def test_a_scenario_without_expectations_still_records_its_verdict(
    run_module: RunModule, tmp_path: Path
) -> None:
    code, m = _verdict(run_module, tmp_path, "--scenario", UNCHECKED, "--mode", "lockstep",
                       "--duration", "0.5")  # fmt: skip
    assert code == EXIT_OK
    assert m["verdict"] == {"passed": True, "checks": []}


@pytest.mark.parametrize("scenario", [(), ("--scenario", "paper")], ids=["default", "paper"])
def test_a_firmware_whose_frames_are_all_dropped_fails_firmware_ran(
    run_module: RunModule, tmp_path: Path, scenario: tuple[str, ...]
) -> None:
    # Every frame dropped: the firmware never leaves INIT, and no torque reaches the plant.
    code, m = _verdict(run_module, tmp_path, *scenario, "--mode", "lockstep", "--fault",
                       "drop=1", "--duration", "1")  # fmt: skip
    assert code == EXIT_FAILED_EXPECTATION
    assert m["no_fresh_torque_ticks"] == m["ticks"] == 1000
    assert (m["firmware_reached_run"], m["firmware_ran"]) == (False, 0.0)
    failed = {c["check"]: c for c in m["verdict"]["checks"] if not c["passed"]}
    assert "firmware_ran >= 0.99" in failed
    # no trips, and yet no_fault fails: a firmware that never ran proves nothing
    trips = failed["firmware.watchdog_trips == 0"]
    assert trips["measured"] == 0 and trips["vacuous"] == "the firmware never reported RUN"


def test_the_failure_line_names_firmware_ran(run_module: RunModule) -> None:
    r = run_module("rig.run", "--mode", "lockstep", "--fault", "drop=1", "--duration", "1",
                   "--quiet")  # fmt: skip
    assert r.returncode == EXIT_FAILED_EXPECTATION, r.stderr
    assert (
        "python -m rig.run: expectation failed: firmware_ran >= 0.99: measured 0, wanted >= 0.99"
        in r.stderr.splitlines()
    )
    assert "watchdog_trips == 0: measured 0 (the firmware never reported RUN)" in r.stderr


def test_simulate_judges_what_it_measures_and_skips_the_rest(
    run_module: RunModule, tmp_path: Path
) -> None:
    junit = tmp_path / "j.xml"
    r = run_module("rig.simulate", "--scenario", "heavy_payload", "--quiet",
                   "--junit", str(junit))  # fmt: skip
    assert r.returncode == EXIT_OK, r.stderr
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite is not None
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("5", "0", "2")
    r = run_module("rig.simulate", "--scenario", "heavy_payload", "--quiet",
                   "--expect", "phi_abs_max < 1e-4")  # fmt: skip
    assert r.returncode == EXIT_FAILED_EXPECTATION
    assert "phi_abs_max < 1e-4: measured 0.000340" in r.stderr


def test_the_tools_take_a_scenario(run_module: RunModule, tmp_path: Path) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text("[controller]\nzeta = 0.2\nphi = 0.05\n")
    a = run_module("tools.export_gains", "--scenario", str(sc), "--name", "g")
    b = run_module("tools.export_gains", "--zeta", "0.2", "--phi", "0.05", "--name", "g")
    assert a.returncode == 0 and a.stdout == b.stdout
    c = run_module("tools.export_gains", "--scenario", str(sc), "--zeta", "0.3", "--name", "g")
    assert c.stdout != a.stdout  # the option overrides the file
    out = tmp_path / "paper"
    d = run_module("tools.reproduce_paper", "--scenario", "heavy_payload", "--out", str(out),
                   timeout=300)  # fmt: skip
    assert d.returncode == 0, d.stderr
    assert d.stdout.startswith("Scenario heavy_payload: 15 s")
    assert json.loads((out / "metrics.json").read_text())["q15"]["phi_abs_max"] > 3e-4


def test_the_documented_scenario_runs_and_holds(run_module: RunModule, tmp_path: Path) -> None:
    text = (REPO / "docs" / "scenarios.md").read_text()
    section = text[text.index("## Scenario files") :]
    example = section[section.index("```toml\n") + 8 : section.index("```\n", 10)]
    (tmp_path / "heavy.toml").write_text(example)
    r = run_module("rig.run", "--scenario", "heavy.toml", "--quiet", cwd=tmp_path, timeout=300)
    assert r.returncode == EXIT_OK, r.stderr
    m = json.loads((tmp_path / "heavy.json").read_text())  # its [outputs] metrics
    assert m["verdict"]["passed"] and len(m["verdict"]["checks"]) == 4
    assert m["bitrate"] == 500_000 and m["faults"]["drop"]["injected"] > 0


def test_the_default_checks_are_the_plant_sides_on_every_entry() -> None:
    from rig.api import Scenario
    from rig.hil.scenario_file import scenario_config

    paper = scenario_config("paper").expect
    default = scenario_config(None).expect
    assert default == dataclasses.replace(paper, deadline_misses=None, latency_us_p99=None)
    assert default.firmware_ran == 0.99 and paper.deadline_misses == 30
    assert Scenario().config.expect == default  # rig.api's default, as rig.run's
    alone = {"run.role": "firmware", "bus.interface": "udp_multicast"}
    firmware = scenario_config(None, alone)
    assert firmware.expect == Expect() and not firmware.expectations()


def test_simulate_without_a_scenario_judges_as_rig_run_does(
    run_module: RunModule, tmp_path: Path
) -> None:
    m = tmp_path / "m.json"
    r = run_module("rig.simulate", "--expect", "ticks == 15000", "--quiet", "--metrics", str(m))
    assert r.returncode == EXIT_OK, r.stderr
    checks = {c["check"]: c for c in json.loads(m.read_text())["verdict"]["checks"]}
    assert list(checks)[:3] == [
        "firmware_ran >= 0.99", "firmware.watchdog_trips == 0", "theta_settle_s <= 11",
    ]  # fmt: skip
    # what only a bus and a supervisor measure is skipped offline, the control is judged
    assert checks["firmware_ran >= 0.99"]["skipped"]
    assert checks["theta_settle_s <= 11"]["passed"] and "skipped" not in checks["u_abs_max <= 0.25"]
