"""``python -m rig.run`` on python-can's virtual bus: determinism, real time, logs, errors."""

import json
import subprocess
import sys
from pathlib import Path

import can
import pytest

from firmware_model import codec
from rig.run import main as run_main
from rig.simulate import main as sim_main
from tests.conftest import UNCHECKED

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "tlfm.dbc"
REQUIRED = {
    "ticks", "frames_tx", "frames_rx", "e2e_errors", "lost_frames", "deadline_misses",
    "lateness_us_p50", "lateness_us_p99", "lateness_us_max", "latency_us_p50",
    "latency_us_p99", "bus_load_percent", "theta1_final", "theta2_final", "phi_abs_max",
}  # fmt: skip


@pytest.fixture
def rig(run_module):
    return lambda *args: run_module("rig.run", *args)


@pytest.mark.slow
def test_lockstep_trace_bit_identical_to_simulate(tmp_path):
    """15 s over the bus, byte for byte the trace of rig.simulate --controller q15."""
    a, b = tmp_path / "rig.csv", tmp_path / "sim.csv"
    m = tmp_path / "m.json"
    assert run_main(["--mode", "lockstep", "--trace", str(a), "--metrics", str(m), "--quiet"]) == 0
    assert sim_main(["--controller", "q15", "--trace", str(b), "--quiet"]) == 0
    assert a.read_bytes() == b.read_bytes()
    met = json.loads(m.read_text())
    assert met["ticks"] == 15000 and met["e2e_errors"] == 0 and met["lost_frames"] == 0
    # 3 frames a tick plus FwStatus at 10 Hz; every frame sent was received once.
    assert met["frames_tx"] == met["frames_rx"] == 3 * 15000 + 150
    assert met["bus_load_percent"] == pytest.approx(40.635, abs=0.01)


@pytest.mark.parametrize("spin", [None, "0"])
def test_realtime_run_settles_and_reports(tmp_path, spin):
    m = tmp_path / "m.json"
    extra = [] if spin is None else ["--spin-us", spin]
    args = ["--scenario", UNCHECKED, "--duration", "2", "--metrics", str(m), "--quiet"]
    assert run_main([*args, *extra]) == 0
    met = json.loads(m.read_text())
    assert met.keys() >= REQUIRED
    assert met["ticks"] == 2000 and met["mode"] == "realtime"
    assert met["spin_us"] == (1000 if spin is None else 0) and met["process_cpu_percent"] > 0
    # Paced, not free-running: 2000 deadlines 1 ms apart cannot pass in less than 2 s.
    # (No upper bound: a slow machine makes a run late, and the metrics report it as
    # lateness and deadline misses, which tests/rig/hil/test_loop.py checks on a fake clock.)
    assert met["wall_s"] >= met["ticks"] * 1e-3
    assert met["lateness_us_max"] >= met["lateness_us_p99"] >= met["lateness_us_p50"] >= 0
    assert met["latency_us_p50"] > 0
    if met["firmware"]["watchdog_trips"] == 0:
        # On the sliding surface by 2 s, as offline (0.0423 rad), up to the one-tick
        # jitter of which torque a late tick used.
        assert abs(met["theta1_final"] - 0.0423) < 0.002
    else:
        # A stall of the shared machine long enough to trip the 3-tick watchdog: the
        # metrics must say so, and the latched safe state must have zeroed the torque.
        assert met["deadline_misses"] > 0 and met["firmware"]["state"] == "FAULT"


@pytest.mark.parametrize("ext", [".log", ".asc", ".blf", ".csv"])
def test_log_readable_by_python_can(tmp_path, ext):
    log, m = tmp_path / f"run{ext}", tmp_path / "m.json"
    assert run_main(["--mode", "lockstep", "--duration", "0.2", "--log", str(log),
                     "--metrics", str(m), "--quiet"]) == 0  # fmt: skip
    msgs = list(can.LogReader(str(log)))
    met = json.loads(m.read_text())
    # The plant's port logs what it sends (sensors) and receives (torque, status).
    assert len(msgs) == 3 * 200 + 2
    ids = {msg.arbitration_id for msg in msgs}
    assert ids == {codec.SENSOR1_ID, codec.SENSOR2_ID, codec.TORQUE_ID, codec.STATUS_ID}
    assert met["frames_tx"] == met["frames_rx"]
    for msg in msgs:
        if msg.arbitration_id != codec.STATUS_ID:
            assert codec.check_e2e(msg.arbitration_id, bytes(msg.data))


@pytest.mark.parametrize("ext", [".log", ".asc"])
def test_log_replays_intact_with_can_player(tmp_path, ext):
    log = tmp_path / f"run{ext}"
    args = ["--mode", "lockstep", "--duration", "0.05", "--log", str(log), "--quiet"]
    assert run_main(["--scenario", UNCHECKED, *args]) == 0
    want = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(log))]
    # python -m can.player itself runs: the same replay onto a bus in another process.
    r = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "replay",
                        "--ignore-timestamps", str(log)], capture_output=True, text=True,
                       timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    # And in-process, what can.player does (LogReader + send) arrives intact.
    with can.Bus(interface="virtual", channel="replay-t") as tx, \
            can.Bus(interface="virtual", channel="replay-t") as rx:  # fmt: skip
        for msg in can.LogReader(str(log)):
            tx.send(msg)
        got = []
        while (m := rx.recv(0)) is not None:
            got.append((m.arbitration_id, bytes(m.data)))
    assert got == want


def test_candump_format_log_decodes_with_cantools(tmp_path):
    """python-can's .log is candump -L format; cantools decode reads it against our DBC."""
    log = tmp_path / "run.log"
    args = ["--mode", "lockstep", "--duration", "0.02", "--log", str(log), "--quiet"]
    assert run_main(["--scenario", UNCHECKED, *args]) == 0
    lines = log.read_text().splitlines()
    assert lines[0].startswith("(") and "#" in lines[0]  # (ts) channel ID#DATA
    r = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DBC)],
        input=log.read_text(), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.count(" ::") == len(lines)  # one decoded message per frame
    assert "error" not in r.stdout.lower()
    assert r.stdout.count("SensorLink1(") == r.stdout.count("TorqueCmd(") == 20
    assert "SensorLink1_ThetaDot" in r.stdout and "TorqueCmd_U1" in r.stdout


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["-i", "nosuchbus"], "bus.interface = 'nosuchbus': must be an interface python-can"),
        (["-i", "pcan"], "needs a channel"),
        (["--iface", "vcan0"], "vcan0"),
        (["--duration", "0"], "run.duration = 0.0: must be a number of s, at least one tick"),
        (["--duration", "-2"], "run.duration = -2.0: must be a number of s, at least one tick"),
        (["--mode", "fast"], "run.mode = 'fast': must be one of realtime, lockstep"),
        (["--role", "gateway"], "run.role = 'gateway': must be one of both, plant, firmware"),
        (["--dbc", "/nonexistent.dbc"], "bus.dbc = '/nonexistent.dbc': must be an existing file"),
        (["--u-max", "5"], "exceeds the torque full scale"),
        (["--k-sw", "0"], "k_sw"),
        (["--log", "/nonexistent-dir/x.log"], "does not exist"),
        (["--metrics", "/proc/tlfm-m.json"], "cannot be written"),
        (["--trace", "/"], "is a directory"),
        (["--log", "x.pcap"], "unknown log format"),
        (["--watchdog", "0"], "supervisor.watchdog = 0: must be an integer in 1..255"),
        (["--bitrate", "0"], "bus.bitrate = 0: must be a CAN bit rate"),
        (["--spin-us", "-1"], "run.spin_us = -1: must be an integer in 0..1000"),
        (["--spin-us", "1001"], "run.spin_us = 1001: must be an integer in 0..1000"),
    ],
)
def test_bad_input_one_line_exit_2(rig, one_line_error, args, words):
    one_line_error(
        rig(*args, "--duration", "0.1") if "--duration" not in args else rig(*args), words
    )


def test_no_socketcan_message_names_the_alternatives(rig):
    if Path("/sys/class/net/vcan0").exists():
        pytest.skip("this kernel has vcan0")
    r = rig("--iface", "vcan0", "--duration", "0.1")
    assert r.returncode == 2
    assert "tools/vcan-up" in r.stderr or "tools/vcan-vm" in r.stderr


def test_dbc_that_disagrees_is_refused(rig, one_line_error, tmp_path):
    bad = tmp_path / "bad.dbc"
    bad.write_text(DBC.read_text().replace("(0.0001220703125,0)", "(0.0001,0)", 1))
    r = rig("--dbc", str(bad), "--duration", "0.1")
    assert r.returncode == 2 and "factor" in r.stderr.lower() and "Traceback" not in r.stderr
    gone = tmp_path / "gone.dbc"
    gone.write_text("\n".join(ln for ln in DBC.read_text().splitlines() if "TorqueCmd" not in ln))
    r = rig("--dbc", str(gone), "--duration", "0.1")
    assert r.returncode == 2 and "TorqueCmd" in r.stderr
    garbage = tmp_path / "garbage.dbc"
    garbage.write_text("BO_ this is not a DBC\n")
    one_line_error(rig("--dbc", str(garbage), "--duration", "0.1"), "--dbc")


def test_existing_outputs_are_never_overwritten(rig, tmp_path):
    log = tmp_path / "x.log"
    log.write_text("precious")
    r = rig("--log", str(log), "--duration", "0.1")
    assert r.returncode == 2 and "already exists" in r.stderr and log.read_text() == "precious"
