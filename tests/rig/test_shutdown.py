"""SIGINT/SIGTERM during a run: prompt stop, complete log, metrics marked interrupted."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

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
    time.sleep(2.0)
    t = time.monotonic()
    p.send_signal(sig)
    _out, err = p.communicate(timeout=30)
    stopped_in = time.monotonic() - t
    assert p.returncode == code, err
    assert "Traceback" not in err
    m = json.loads(met.read_text())
    assert m["interrupted"] is True and 0 < m["ticks"] < 60000
    msgs = list(can.LogReader(str(log)))  # the log parses to the end
    assert len(msgs) == m["logged_frames"] > 0
    # Every frame either node sent is in the plant's log: the firmware's last torque too.
    assert len(msgs) == m["frames_tx"]
    # From the signal to every loop having returned (the nodes poll it every tick, or
    # every 50 ms while waiting on the bus).
    assert m["stop_latency_ms"] <= 100.0
    # Interpreter exit and writing outputs come on top of the <= 100 ms the loops take to
    # notice; 5 s is a generous ceiling for a loaded machine, not the figure we claim.
    assert stopped_in < 5.0
