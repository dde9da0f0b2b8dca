"""The test API as a user's test suite uses it: the public `rig.api` names and the
``tlfm_rig`` fixture of the installed pytest plugin, nothing of the rig's insides.

The SIL case runs in the SocketCAN guest suite only (``-m socketcan``); the others on
python-can's virtual bus and on udp_multicast with this module's own port and group.
"""

import random
import socket
import subprocess
import sys

import numpy as np
import pytest

from rig.api import RunResult, Scenario, SetupError, run, shipped_scenarios

# A user's own scenario: one second in lock-step, checks that hold in it, all measured
# on the plant's side (a firmware in another process reports no firmware.* metrics).
SHORT = """\
[run]
mode = "lockstep"
duration = 1.0

[expect]
phi_abs_max = 1.5e-4
e2e_errors = 0
checks = ["theta1_final < 0.2", "late_answer_ticks == 0"]
"""
IN_PROCESS = ["firmware.watchdog_trips == 0", "firmware.lost_frames == 0"]


@pytest.fixture
def short(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(SHORT, encoding="utf-8")
    return path


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def multicast():
    """A udp_multicast bus of this test alone: its own port and multicast group."""
    group = f"239.74.{random.randrange(1, 255)}.{random.randrange(1, 255)}"
    return {"bus.interface": "udp_multicast", "bus.channel": group,
            "bus.kwargs": {"port": _free_port()}}  # fmt: skip


def test_the_paper_scenario_holds_offline(tlfm_rig):
    result = tlfm_rig.run("paper", mode="offline")
    assert isinstance(result, RunResult) and result.passed
    assert result.metrics["theta_settle_s"] < 11.0
    assert result.theta.shape == (15_000, 2) and result.t[-1] == pytest.approx(15.0)


def test_a_scenario_file_in_lockstep_passes_and_equals_the_offline_loop(tlfm_rig, short):
    result = tlfm_rig.run(short, expect=IN_PROCESS)
    assert result.mode == "lockstep" and result.exit_code == 0
    assert [c["check"] for c in result.verdict["checks"]] == [
        "phi_abs_max <= 0.00015", "e2e_errors <= 0", "theta1_final < 0.2",
        "late_answer_ticks == 0", *IN_PROCESS,
    ]  # fmt: skip
    offline = run(Scenario(short), mode="offline")
    assert np.array_equal(result.x, offline.x) and np.array_equal(result.u, offline.u)


def test_a_failed_expectation_fails_the_test_with_the_summary(tlfm_rig, short):
    with pytest.raises(pytest.fail.Exception) as failed:
        tlfm_rig.run(short, expect=["theta1_final < 1e-9"])
    text = str(failed.value)
    assert "verdict: FAIL (1 of 5 checks failed)" in text
    assert "FAIL theta1_final < 1e-9: measured " in text and "wanted < 1e-09" in text


def test_check_false_returns_the_failed_result(tlfm_rig, short):
    result = tlfm_rig.run(short, {"controller.zeta": 0.2}, check=False, expect=["u_abs_max < 0"])
    assert not result.passed and result.exit_code == 1
    assert result.failures == [f"u_abs_max < 0: measured {result.metrics['u_abs_max']:.6g}, "
                               "wanted < 0"]  # fmt: skip
    assert result.config.controller.zeta == 0.2


def test_a_scenario_that_cannot_run_fails_the_test_with_one_line(tlfm_rig):
    with pytest.raises(
        pytest.fail.Exception, match=r"'run.speed': unknown setting; close names: run.seed"
    ):
        tlfm_rig.run("paper", {"run.speed": 2})
    with pytest.raises(SetupError, match="no such file or shipped scenario"):
        Scenario("no-such-scenario")


def test_changes_print_back_as_a_scenario_that_is_the_same_run(tmp_path):
    sc = Scenario("heavy_payload").replace({"run.duration": 0.5, "faults.spec": "drop=0.05,seed=3"})
    printed = tmp_path / "printed.toml"
    printed.write_text(sc.to_toml(), encoding="utf-8")
    assert Scenario(printed).config == sc.config
    assert "paper" in shipped_scenarios() and "heavy_payload" in shipped_scenarios()


def test_real_time_on_the_virtual_bus_reports_its_schedule(tlfm_rig, short):
    # No check on the timing figures: they measure this host's load, not the code.
    result = tlfm_rig.run(short, {"run.duration": 0.3}, mode="realtime")
    assert result.mode == "realtime" and result.theta.shape == (300, 2)
    assert "deadline_misses" in result.metrics and "lateness_us_p99" in result.metrics


def _firmware_argv(bus: dict, mode: str = "lockstep") -> list[str]:
    return [sys.executable, "-m", "rig.run", "--role", "firmware", "--mode", mode, "--quiet",
            "-i", bus["bus.interface"], "-c", bus["bus.channel"],
            "--bus-kwargs", f"port={bus['bus.kwargs']['port']}"]  # fmt: skip


def test_against_a_firmware_command_the_test_names(tlfm_rig, short, multicast):
    firmware = tlfm_rig.command(*_firmware_argv(multicast), ready_line=None)
    result = tlfm_rig.run(short, multicast, firmware=firmware)
    assert result.firmware_end is not None and result.firmware_end.returncode == 0
    assert result.config.run.role == "plant"
    assert np.array_equal(result.x, run(Scenario(short), mode="offline").x)


def test_against_a_board_on_a_named_bus(tlfm_rig, short, multicast):
    # The "board": a firmware this test started itself, on the bus it names.
    board = subprocess.Popen(_firmware_argv(multicast))
    try:
        kwargs = {"bus.kwargs": multicast["bus.kwargs"]}
        fw = tlfm_rig.board(multicast["bus.interface"], multicast["bus.channel"])
        result = tlfm_rig.run(short, kwargs, firmware=fw)
        assert board.wait(60) == 0  # the plant's STOP ended it
    finally:
        if board.poll() is None:
            board.kill()
            board.wait()
    assert result.passed and "firmware" not in result.metrics  # measured on the board


@pytest.mark.socketcan
def test_against_the_c_sil_node(tlfm_rig, short):
    result = tlfm_rig.run(short, firmware=tlfm_rig.sil("vcan0"))
    assert result.firmware_end is not None and result.firmware_end.returncode == 0
    assert np.array_equal(result.x, run(Scenario(short), mode="offline").x)
