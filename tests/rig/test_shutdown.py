"""SIGINT/SIGTERM during a run: clean stop, complete log, metrics marked interrupted."""

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from rig.hil import roles as rig_roles
from tests.conftest import NO_CHECKS

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("sig", "code", "mode"),
    [
        (signal.SIGINT, 130, "realtime"),
        (signal.SIGTERM, 143, "realtime"),
        (signal.SIGINT, 130, "lockstep"),
    ],
)
def test_signal_stops_cleanly_and_keeps_every_frame(tmp_path, sig, code, mode):
    log, met = tmp_path / "run.log", tmp_path / "m.json"
    p = subprocess.Popen(
        [sys.executable, "-m", "rig.run", "--mode", mode, "--duration", "60", "--quiet",
         "--log", str(log), "--metrics", str(met)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    # The handler is installed before the log is opened: frames in the log mean a signal
    # now reaches the handler (an earlier one would kill the child with a traceback).
    while not (log.exists() and log.stat().st_size > 0):
        assert p.poll() is None, p.communicate()
        time.sleep(0.05)
    p.send_signal(sig)
    _out, err = p.communicate(timeout=120)  # a hang guard, not a figure
    assert p.returncode == code, err
    assert "Traceback" not in err
    m = json.loads(met.read_text())
    assert m["interrupted"] is True and 0 < m["ticks"] < 60000
    msgs = list(can.LogReader(str(log)))  # the log parses to the end
    assert len(msgs) == m["logged_frames"] > 0
    # Every frame either node sent is in the plant's log: the firmware's last torque too.
    assert len(msgs) == m["frames_tx"]
    # The metrics say how long the loops took to notice. How long that is depends on the
    # machine; that every loop checks the stop between two ticks is proved without a
    # clock in tests/rig/hil/test_loop.py (test_*_stops_between_ticks).
    assert math.isfinite(m["stop_latency_ms"]) and m["stop_latency_ms"] >= 0.0


def test_stop_latency_is_measured_from_the_signal(monkeypatch):
    """Stopper.stop_ms: from the handler's perf_counter() to the call, in ms (fake clock)."""
    now = [100.0]
    monkeypatch.setattr(rig_roles.time, "perf_counter", lambda: now[0])
    stopper = rig_roles.Stopper()
    assert stopper.stop_ms() is None and stopper.exit_code == 0  # no signal, no figure
    stopper._handler(signal.SIGTERM, None)
    assert stopper.event.is_set() and stopper.exit_code == 143
    now[0] += 0.0375
    assert stopper.stop_ms() == pytest.approx(37.5)


def test_rig_run_gives_the_signal_handlers_back() -> None:
    # Before, rig.run.main left its SIGTERM handler installed: a pool worker forked after an
    # in-process run ignored the pool's SIGTERM and the pool hung.
    import signal

    from rig import run as rig_run

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    assert rig_run.main(["--mode", "lockstep", *NO_CHECKS, "--duration", "0.05", "--quiet"]) == 0
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
