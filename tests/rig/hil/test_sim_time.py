"""Lock-step runs live in simulated time (tick n at n ms): the log's timestamps, the status
line's bus load and the latency, so a lock-step log replays at the real rate."""

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import can
import pytest

from rig.hil import status as status_mod
from rig.hil.status import StatusLine
from tests.conftest import NO_CHECKS

REPO = Path(__file__).resolve().parents[3]
BITS_PER_TICK = 3 * (55 + 80)  # two sensor frames and a torque, 8 bytes each, as Port counts


def _status(sim_time: bool, ticks: int, bits: int) -> StatusLine:
    plant = SimpleNamespace(tick=ticks, e2e_errors=0, lost_frames=0, driver_off_ticks=0)
    port = SimpleNamespace(bits=bits)
    s = StatusLine(False, plant, port, 1_000_000, sim_time=sim_time)  # type: ignore[arg-type]
    s._t0 = 0.0
    return s


@pytest.mark.parametrize("wall_s", [0.05, 0.1, 1.0])
def test_lockstep_bus_load_is_per_simulated_second(monkeypatch, wall_s):
    # 1000 ticks (1 s of simulated time) took wall_s of wall time: the load is the wire's,
    # the same however fast the run went (before, 0.1 s of wall time showed ~10x the load).
    monkeypatch.setattr(status_mod.time, "perf_counter", lambda: wall_s)
    s = _status(True, 1000, 1000 * BITS_PER_TICK)
    text, _ = s._line((0.0, 0, 0))
    assert "bus  40.5 %" in text, text


def test_realtime_bus_load_is_per_wall_second(monkeypatch):
    monkeypatch.setattr(status_mod.time, "perf_counter", lambda: 2.0)
    s = _status(False, 1000, 1000 * BITS_PER_TICK)
    text, _ = s._line((0.0, 0, 0))
    assert "bus  20.2 %" in text, text  # the same frames over 2 s


def test_lockstep_log_is_stamped_in_tick_time(tmp_path):
    log = tmp_path / "run.asc"
    r = subprocess.run(
        [sys.executable, "-m", "rig.run", "--mode", "lockstep", *NO_CHECKS, "--duration", "2",
         "--log", str(log), "--quiet"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    stamps = [m.timestamp for m in can.LogReader(str(log))]
    # Tick 0's frames at 0 s, the last tick's at 1.999 s: 2 s of run, whatever the wall took.
    assert stamps[0] == pytest.approx(0.0, abs=1e-9)
    assert stamps[-1] == pytest.approx(1.999, abs=1e-6)
    assert stamps == sorted(stamps)
