"""Fault campaigns through rig.run (lock-step, one process: reproducible to the frame)."""

import json
from pathlib import Path

import pytest

from rig.run import main as run_main
from tests.conftest import NO_CHECKS


def campaign(tmp_path: Path, spec: str, *extra: str, duration: str = "3") -> dict:
    met = tmp_path / "m.json"
    args = [*NO_CHECKS, "--mode", "lockstep", "--duration", duration, "--fault", spec]
    args += ["--metrics", str(met)]
    assert run_main([*args, "--quiet", *extra]) == 0
    return json.loads(met.read_text())


def test_every_single_bit_corruption_is_detected(tmp_path):
    m = campaign(tmp_path, "corrupt=0.05,seed=3")
    f = m["faults"]["corrupt"]
    # Every single-bit flip of a 1 kHz (E2E-protected) frame is caught; FwStatus has no CRC.
    assert f["injected_e2e"] > 300
    assert f["detected"] == f["injected_e2e"]


@pytest.mark.parametrize("watchdog", [1, 3, 5])
def test_outage_trips_within_n_ticks_latched(tmp_path, watchdog):
    m = campaign(tmp_path, "outage=1.5s+0.1s,seed=1", "--watchdog", str(watchdog))
    (w,) = m["faults"]["outage_windows"]
    assert w["tripped"] and w["reaction_ticks"] == watchdog
    assert w["recovered_after_end_ticks"] is None  # latched: waits for a RESET
    assert m["firmware"]["state"] == "FAULT" and m["firmware"]["fault_code"] == "SENSOR_TIMEOUT"


def test_outage_recovers_after_m_good_ticks_unlatched(tmp_path):
    m = campaign(tmp_path, "outage=1.5s+0.1s,outage=2.0s+1ms,seed=1", "--no-latch")
    long_w, short_w = m["faults"]["outage_windows"]
    assert long_w["tripped"] and long_w["reaction_ticks"] == 3
    assert long_w["recovered_after_end_ticks"] == 10  # M = 10 consecutive good ticks
    assert not short_w["tripped"]  # 1 tick < N: the last good sample carries it
    assert m["firmware"]["state"] == "RUN"


@pytest.mark.slow
def test_arm_settles_with_5_percent_drops(tmp_path):
    m = campaign(tmp_path, "drop=0.05,seed=7", "--no-latch", duration="15")
    assert m["faults"]["drop"]["injected"] > 1500
    assert m["lost_frames"] > 0
    # Settled as without faults (0.0113 rad at 15 s) and on the sliding surface.
    assert abs(m["theta1_final"] - 0.0113) < 0.002
    assert abs(m["theta1_dot_final"] + 0.1 * m["theta1_final"]) < 5e-4


def test_duplicates_rejected_as_stale(tmp_path):
    m = campaign(tmp_path, "dup=0.05,seed=2")
    f = m["faults"]["duplicate"]
    assert f["injected_e2e"] > 300 and f["detected"] == f["injected_e2e"]


@pytest.mark.parametrize(
    "spec", ["drop=abc", "drop=2", "delay=fast", "outage=5s", "babble=0x123", "warp=0.1", "seed=x"]
)
def test_malformed_spec_one_line_exit_2(run_module, one_line_error, spec):
    r = run_module("rig.run", "--fault", spec, "--duration", "0.1")
    one_line_error(r, f"faults.spec = '{spec}'")
