"""The rig on a real SocketCAN stack (vcan0): run where vcan0 exists, e.g. in tools/vcan-vm.

Emulated guests are 10-20x slower than the host, so these tests assert on lock-step
results (bit for bit) and treat real-time runs as smoke tests.
"""

import json
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from firmware_model import codec
from tests.conftest import NO_CHECKS

pytestmark = pytest.mark.socketcan

# The bit-identical runs: 3 s (3,000 ticks) over vcan0 prove what 15 s did, byte for byte
# the rig.simulate trace of the same duration, at a fifth of the emulated guest's time.
# The 15 s proof runs on the host, over the virtual bus (tests/rig/test_run.py).
DURATION_S = "3"

REPO = Path(__file__).resolve().parents[3]
# <asm-generic/socket.h>'s SO_RCVBUFFORCE (Python's socket module does not name it): a
# receive buffer above net.core.rmem_max, for root, which the guest's tests run as.
SO_RCVBUFFORCE = 33
DBC = REPO / "dbc" / "tlfm.dbc"


def run(*args: str, timeout: float = 900, **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout, **kw
    )


@pytest.fixture(scope="module")
def sim_trace(simulate_trace) -> bytes:
    return simulate_trace("--controller", "q15", "--duration", DURATION_S)


def test_lockstep_over_vcan0_bit_identical(tmp_path, sim_trace):
    """--role both on SocketCAN: the firmware runs in its own process, as a second ECU."""
    trace, met = tmp_path / "rig.csv", tmp_path / "m.json"
    r = run("-m", "rig.run", "--iface", "vcan0", "--mode", "lockstep", *NO_CHECKS,
            "--duration", DURATION_S, "--trace", str(trace), "--metrics", str(met),
            "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert trace.read_bytes() == sim_trace
    m = json.loads(met.read_text())
    assert m["e2e_errors"] == 0 and m["lost_frames"] == 0 and m["unanswered_ticks"] == 0
    assert m["firmware"]["state"] == "RUN"


def test_plant_and_firmware_as_separate_commands(tmp_path, sim_trace):
    trace, fmet = tmp_path / "rig.csv", tmp_path / "fw.json"
    fw = subprocess.Popen(
        [sys.executable, "-m", "rig.run", "--iface", "vcan0", "--role", "firmware", "--mode",
         "lockstep", "--metrics", str(fmet), "--quiet"],
        cwd=REPO, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    time.sleep(3.0)  # the firmware opens its socket (slow in an emulated guest)
    r = run("-m", "rig.run", "--iface", "vcan0", "--role", "plant", "--mode", "lockstep",
            *NO_CHECKS, "--duration", DURATION_S, "--trace", str(trace), "--quiet")  # fmt: skip
    _, err = fw.communicate(timeout=120)
    assert r.returncode == 0, r.stderr
    assert fw.returncode == 0, err
    assert trace.read_bytes() == sim_trace
    assert json.loads(fmet.read_text())["ended"] == "stop"


@pytest.mark.skipif(shutil.which("candump") is None, reason="can-utils not installed")
def test_candump_records_and_cantools_decodes(tmp_path):
    dump = tmp_path / "candump.log"
    with open(dump, "w") as f:
        cd = subprocess.Popen(["candump", "-L", "vcan0"], stdout=f)
        time.sleep(0.5)
        r = run("-m", "rig.run", "--iface", "vcan0", "--mode", "lockstep",
                *NO_CHECKS, "--duration", "0.5",
                "--quiet")  # fmt: skip
        time.sleep(0.5)
        cd.terminate()
        cd.wait(10)
    assert r.returncode == 0, r.stderr
    lines = dump.read_text().splitlines()
    rig_ids = {f"{i:03X}" for i in (codec.SENSOR1_ID, codec.SENSOR2_ID, codec.TORQUE_ID,
                                    codec.STATUS_ID, codec.CONTROL_ID)}  # fmt: skip
    rig_lines = [ln for ln in lines if ln.split()[2].split("#")[0] in rig_ids]
    assert len(rig_lines) >= 3 * 500
    d = run("-m", "cantools", "decode", str(DBC), input="\n".join(rig_lines) + "\n")
    assert d.returncode == 0, d.stderr
    assert d.stdout.count(" ::") == len(rig_lines)
    assert "error" not in d.stdout.lower() and "Unknown frame id" not in d.stdout


def test_rig_log_replays_onto_vcan0_intact(tmp_path):
    log = tmp_path / "rig.log"
    r = run("-m", "rig.run", "--iface", "vcan0", "--mode", "lockstep",
            *NO_CHECKS, "--duration", "0.2",
            "--log", str(log), "--quiet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    want = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(log))]
    with can.Bus(interface="socketcan", channel="vcan0") as rx:
        # can.player floods vcan0 (--ignore-timestamps) faster than this process reads under
        # emulation: the default buffer (rmem_max, some 270 frames) lost the log's last 11.
        rx.socket.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 16 << 20)
        p = subprocess.Popen([sys.executable, "-m", "can.player", "-i", "socketcan", "-c",
                              "vcan0", "--ignore-timestamps", str(log)], cwd=REPO)  # fmt: skip
        got = []
        end = time.monotonic() + 120
        while len(got) < len(want) and time.monotonic() < end:
            m = rx.recv(1.0)
            if m is not None:
                got.append((m.arbitration_id, bytes(m.data)))
        p.wait(60)
    assert p.returncode == 0
    assert got == want


def test_realtime_smoke_over_vcan0(tmp_path):
    met = tmp_path / "m.json"
    r = run("-m", "rig.run", "--iface", "vcan0",
            *NO_CHECKS, "--duration", "2", "--metrics", str(met),
            "--quiet", "--no-latch")  # fmt: skip
    assert r.returncode == 0, r.stderr
    m = json.loads(met.read_text())
    assert m["ticks"] == 2000 and m["frames_tx"] > 0 and m["frames_rx"] > 0
    for key in ("lateness_us_p99", "deadline_misses", "latency_us_p50", "bus_load_percent"):
        assert key in m


def test_missing_interface_is_a_clear_error():
    r = run("-m", "rig.run", "--iface", "vcan9", "--duration", "0.1")
    assert r.returncode == 2
    assert "vcan9: no such CAN interface; create it with tools/vcan-up" in r.stderr
    assert "Traceback" not in r.stderr


def test_interface_down_is_a_clear_error():
    subprocess.run(["ip", "link", "add", "dev", "vcan7", "type", "vcan"], check=False)
    subprocess.run(["ip", "link", "set", "down", "vcan7"], check=True)
    try:
        r = run("-m", "rig.run", "--iface", "vcan7", "--duration", "0.1")
    finally:
        subprocess.run(["ip", "link", "del", "vcan7"], check=False)
    assert r.returncode == 2
    assert "vcan7: interface is down" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.skipif(shutil.which("cangen") is None, reason="can-utils not installed")
def test_lockstep_survives_a_cangen_flood(tmp_path):
    """Random IDs, lengths and data flood vcan0 during a lock-step run: it completes,
    the firmware and plant count what they rejected, and the arm still settles."""
    met = tmp_path / "m.json"
    # 250 random frames/s: in an emulated guest each costs the nodes about 1 ms of Python,
    # so a 1 kHz flood would mostly measure the socket buffer overflowing.
    flood = subprocess.Popen(["cangen", "vcan0", "-g", "4", "-I", "r", "-L", "r", "-D", "r"])
    try:
        r = run("-m", "rig.run", "--iface", "vcan0", "--mode", "lockstep",
                *NO_CHECKS, "--duration", "2",
                "--metrics", str(met), "--quiet")  # fmt: skip
    finally:
        flood.terminate()
        flood.wait(10)
    assert r.returncode == 0, r.stderr
    m = json.loads(met.read_text())
    rejected = sum(m["firmware"]["rejected"].values())
    assert rejected > 0
    assert m["plant_rx"]["not_for_plant"] > 0
    assert m["firmware"]["state"] == "RUN"
    # Settled as offline: th1 at 2 s is 0.0423 rad there, and S = th' + zeta th sits in
    # its chattering band ((K/Je) dt = 1e-4 rad/s, plus sensor rounding).
    assert abs(m["theta1_final"] - 0.0423) < 0.002
    assert abs(m["theta1_dot_final"] + 0.1 * m["theta1_final"]) < 5e-4
