"""rig.api from the inside: changes are type-checked as the file's values are, the
command lines' outputs are the API's, refusals touch nothing, a firmware command that
never comes up or never answers is one line, and the plugin is declared."""

import json
import random
import socket
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rig.api import (
    Board,
    FirmwareCommand,
    PythonFirmware,
    RunFailedError,
    RunResult,
    Scenario,
    SetupError,
    run,
)
from rig.api.pytest_plugin import _board
from rig.cli import EXIT_FAILED_EXPECTATION, EXIT_OK, EXIT_RUN_FAILED

REPO = Path(__file__).resolve().parents[3]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("name", "value", "held"),
    [
        ("run.duration", 0.5, 0.5),
        ("controller.zeta", 0.2, 0.2),
        ("plant.payload", [0.01, 0.02], (0.01, 0.02)),
        ("supervisor.latch", False, False),
        ("expect.phi_abs_max", 1e-3, 1e-3),
    ],
)
def test_a_change_is_named_as_the_file_and_the_config_name_it(name, value, held):
    section, key = name.split(".")
    for sc in (Scenario("paper", {name: value}), Scenario("paper").replace({name: value})):
        assert getattr(getattr(sc.config, section), key) == held
        assert sc.document()[section][key] == value


@pytest.mark.parametrize("old", ["duration", "smc.zeta", "payload", "checks.phi_abs_max"])
def test_a_second_name_for_a_setting_is_refused_with_its_one_name(old):
    with pytest.raises(SetupError, match="unknown setting; close names: "):
        Scenario("paper", {old: 1.0})


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"run.duration": "1"}, "scenario change run.duration = '1' must be a number"),
        ({"plant.j_eq": 0.1}, "must be a list of 2 numbers"),
        ({"supervisor.watchdog": True}, "must be an integer"),
        ({"faults.outage": []}, "unknown setting"),
        ({"supervisor.watchdog": 0}, "supervisor.watchdog = 0: must be an integer in 1..255"),
        ({"expect.checks": ["theta9 < 1"]}, "unknown metric 'theta9'"),
    ],
)
def test_a_bad_change_is_one_setup_error(changes, message):
    with pytest.raises(SetupError) as e:
        Scenario("paper", changes)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_expectations_add_up_over_the_scenario():
    sc = Scenario(None, {"expect.checks": "theta1_final < 1"})
    sc = sc.expect("theta2_final < 1", "u1_mean < 1")
    assert sc.config.expect.checks == ("theta1_final < 1", "theta2_final < 1", "u1_mean < 1")
    assert sc.replace({"run.duration": 1.0}).config.expect == sc.config.expect


def test_offline_writes_rig_simulates_bytes(tmp_path, run_module):
    mine = tmp_path / "api.csv"
    run(Scenario(None, {"outputs.trace": mine, "run.duration": 2.0}), mode="offline")
    theirs = tmp_path / "sim.csv"
    r = run_module("rig.simulate", "--duration", "2", "--trace", str(theirs), "--quiet")
    assert r.returncode == 0, r.stderr
    assert mine.read_bytes() == theirs.read_bytes()


def test_lockstep_writes_the_metrics_and_junit_of_rig_run(tmp_path):
    metrics, junit = tmp_path / "m.json", tmp_path / "j.xml"
    outputs = {"outputs.metrics": metrics, "outputs.junit": junit}
    sc = Scenario(None, {"run.duration": 0.2, **outputs, "expect.checks": ["theta1_final < 1"]})
    result = run(sc, mode="lockstep")
    written = json.loads(metrics.read_text())
    assert written["verdict"] == result.verdict
    assert written["scenario"] == sc.replace({"run.mode": "lockstep"}).document()  # as it ran
    assert 'name="theta1_final &lt; 1"' in junit.read_text()


def test_a_refused_run_touches_no_file(tmp_path):
    existing = tmp_path / "trace.csv"
    existing.write_text("mine\n")
    for mode in ("offline", "lockstep"):
        with pytest.raises(SetupError, match="exists"):
            run(Scenario(None, {"outputs.trace": existing}), mode=mode)
    assert existing.read_text() == "mine\n"


def test_bad_modes_and_targets_are_setup_errors():
    with pytest.raises(SetupError, match="mode 'fast'"):
        run(None, mode="fast")
    with pytest.raises(SetupError, match="offline runs the firmware model"):
        run(None, mode="offline", firmware=Board("socketcan", "vcan0"))
    with pytest.raises(SetupError, match="--role plant needs a peer in another process"):
        run(None, mode="lockstep", firmware=Board())  # on the in-process virtual bus


def test_a_firmware_command_that_cannot_start_or_never_says_ready():
    with pytest.raises(SetupError, match="cannot start it"):
        FirmwareCommand(("/nonexistent/firmware",)).start()
    silent = FirmwareCommand((sys.executable, "-c", "print('booting')"), ready_timeout=30)
    with pytest.raises(SetupError, match=r"no 'ready' line .* printed 'booting', exit 0"):
        silent.start()


def test_a_firmware_command_that_never_answers_is_a_failed_run():
    group = f"239.74.{random.randrange(1, 255)}.{random.randrange(1, 255)}"
    sc = Scenario(None, {"bus.interface": "udp_multicast", "bus.channel": group,
                         "bus.kwargs": {"port": _free_port()}, "run.start_timeout": 0.5,
                         "run.duration": 0.1})  # fmt: skip
    # Says ready, then sleeps without a bus: no STOP will end it, so the run kills it.
    script = "import time; print('ready', flush=True); time.sleep(600)"
    mute = FirmwareCommand((sys.executable, "-c", script), stop_timeout=600)
    with pytest.raises(RunFailedError, match="no firmware answered on udp_multicast"):
        run(sc, mode="lockstep", firmware=mute)


def test_exit_codes_and_summaries_of_results():
    cfg = Scenario(None).config
    ok = RunResult(cfg, "offline", {}, None)
    assert ok.passed and ok.exit_code == EXIT_OK and ok.summary() == "verdict: no checks"
    check = {"check": "a < 1", "metric": "a", "op": "<", "wanted": 1.0, "measured": 2.5}
    verdict = {"passed": False, "checks": [{**check, "measured_in_run": True, "passed": False}]}
    failed = RunResult(cfg, "lockstep", {"verdict": verdict}, None)
    assert failed.exit_code == EXIT_FAILED_EXPECTATION
    assert failed.failures == ["a < 1: measured 2.5, wanted < 1"]
    broken = RunResult(cfg, "lockstep", {"verdict": verdict}, None, error="the bus went away")
    assert broken.exit_code == EXIT_RUN_FAILED
    assert broken.summary().splitlines()[0] == "run failed: the bus went away"
    with pytest.raises(ValueError, match="recorded no plant trace"):
        _ = ok.theta


def test_the_trace_arrays_are_the_state_columns():
    r = run(Scenario(None, {"run.duration": 0.05}), mode="offline", controller="f64")
    assert np.array_equal(r.theta, r.x[:, [0, 4]]) and np.array_equal(r.phi, r.x[:, [2, 6]])
    assert r.t[0] == pytest.approx(0.001) and r.u.shape == (50, 2) and r.raw is None


def test_the_plugin_is_declared_under_its_module_name_and_parses_board():
    doc = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    assert doc["project"]["entry-points"]["pytest11"] == {
        "rig.api.pytest_plugin": "rig.api.pytest_plugin"
    }
    assert _board("socketcan:can0") == Board("socketcan", "can0")
    assert _board(None) is None
    with pytest.raises(pytest.UsageError, match="give INTERFACE:CHANNEL"):
        _board("can0")
    assert isinstance(PythonFirmware().bus(), dict)


def test_the_plugin_loads_from_its_entry_point_in_an_outside_project(tmp_path):
    """pytest in a folder outside the repository finds tlfm_rig through the installed
    package's metadata (skipped where the installed tlfm-hil is not this checkout)."""
    from importlib.metadata import entry_points

    names = {ep.name for ep in entry_points(group="pytest11")}
    if "rig.api.pytest_plugin" not in names:
        pytest.skip("the installed tlfm-hil is not this checkout (pip install -e .)")
    (tmp_path / "test_outside.py").write_text(
        "def test_it(tlfm_rig):\n    assert tlfm_rig.run(None, mode='offline').passed\n"
    )
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
