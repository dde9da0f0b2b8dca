"""rig.hil.live: ``rig.run --live`` republishes every frame on udp_multicast for another
process to watch, never waits for it, and leaves the trace as it was; ``--plotjuggler``
streams the trace rows as JSON.

Every test here uses its own multicast group and a free UDP port, never python-can's
defaults (other runs on this machine use them)."""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from rig.hil.live import (
    _RECORD,
    QUEUE_FRAMES,
    FramePipe,
    LiveTee,
    PlotJugglerSink,
    Tee,
    _records,
    _Sender,
    tee,
)
from rig.run import main as run_main
from tests.conftest import NO_CHECKS

pytest.importorskip("msgpack")

REPO = Path(__file__).resolve().parents[3]  # python-can's udp_multicast packs frames with it

# Receives frames on (group, port) until 2 s of silence after the first one; prints them.
RECEIVER = """
import json, sys, can
bus = can.Bus(interface="udp_multicast", channel=sys.argv[1], port=int(sys.argv[2]))
print("ready", flush=True)
frames, idle = [], 0.0
while idle < (2.0 if frames else 30.0):
    m = bus.recv(0.1)
    if m is None:
        idle += 0.1
        continue
    idle = 0.0
    frames.append([m.arbitration_id, m.data.hex()])
bus.shutdown()
print(json.dumps(frames), flush=True)
"""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return int(s.getsockname()[1])


def _group(tag: int) -> str:
    # A group of this test run's own: no other helper's or test's traffic lands in it.
    return f"239.201.{tag}.{_free_port() % 250 + 1}"


def _log_frames(path):
    with can.LogReader(str(path)) as reader:
        return [(m.arbitration_id, m.data.hex()) for m in reader]


def test_another_process_receives_every_frame_of_the_run(tmp_path):
    group, port = _group(1), _free_port()
    rx = subprocess.Popen(
        [sys.executable, "-c", RECEIVER, group, str(port)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert rx.stdout is not None and rx.stdout.readline().strip() == "ready"
        log, m = tmp_path / "run.asc", tmp_path / "m.json"
        argv = [*NO_CHECKS, "--mode", "lockstep", "--duration", "0.5", "--quiet"]
        argv += ["--log", str(log)]
        argv += ["--live", group, "--live-port", str(port), "--metrics", str(m)]
        assert run_main(argv) == 0
        out, _ = rx.communicate(timeout=60)
    finally:
        rx.kill()
    got = [tuple(f) for f in json.loads(out.strip().splitlines()[-1])]
    logged = _log_frames(log)
    live = json.loads(m.read_text())["live"]["udp_multicast"]
    assert live["frames"] == len(logged)
    assert live["sent"] + live["dropped"] + live["errors"] == len(logged)
    assert live["errors"] == 0
    # UDP may lose a datagram; what arrives are the run's frames, in the run's order.
    assert len(got) >= 0.95 * live["sent"]
    it = iter(logged)
    assert all(f in it for f in got)
    assert {0x100, 0x110, 0x111, 0x300} <= {i for i, _ in got}


def test_the_trace_with_live_is_the_trace_without(tmp_path):
    a, b = tmp_path / "live.csv", tmp_path / "plain.csv"
    argv = ["--mode", "lockstep", *NO_CHECKS, "--duration", "1", "--quiet"]
    view = ["--live", _group(2), "--live-port", str(_free_port())]
    view += ["--plotjuggler", f"127.0.0.1:{_free_port()}"]
    assert run_main([*argv, "--trace", str(a), *view]) == 0
    assert run_main([*argv, "--trace", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()


def test_the_tee_never_waits_for_its_sender():
    """A sender stuck in a send: offers return at once, and what does not fit is dropped."""
    inside, release = threading.Event(), threading.Event()

    def stuck(_item: int) -> None:
        inside.set()
        release.wait(10)

    s = _Sender[int]("test", stuck, size=8)
    s.offer(0)
    assert inside.wait(5)
    for i in range(1, 8 + 5 + 1):
        s.offer(i)
    assert s.dropped == 5  # 8 queued behind the stuck one, 5 dropped
    release.set()
    s.stop()
    assert s.sent == 1 + 8 and s.errors == 0


def test_the_frame_pipe_never_waits_for_its_reader():
    """Nobody reads the pipe: every put returns (a blocking write would hang here), the
    pipe takes what fits and the rest is dropped and counted, a write at a time."""
    r, w = os.pipe()
    try:
        p = FramePipe(w)
        msg = can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False)
        for _ in range(20_000):  # 440 kB of records into a 64 kB pipe
            p.put(msg)
        p.flush()
        assert p.frames == 20_000 and p.dropped > 0 and p.written > 0
        assert p.written + p.dropped == p.frames
        assert p.written * _RECORD.size <= 1 << 20
    finally:
        os.close(r)
        os.close(w)


def test_records_carry_the_frames_whole():
    r, w = os.pipe()
    sent = [
        can.Message(timestamp=1.25, arbitration_id=0x100, data=b"\x01\x02", is_extended_id=False),
        can.Message(timestamp=2.5, arbitration_id=0x1ABCDE, data=bytes(8), is_rx=True),
        can.Message(arbitration_id=0x155, is_remote_frame=True, dlc=3, is_extended_id=False),
        can.Message(arbitration_id=0x7FF, is_error_frame=True, is_extended_id=False),
    ]
    try:
        p = FramePipe(w)
        for m in sent:
            p.put(m)
        p.flush()
        got, rest = _records(os.read(r, 65536))
    finally:
        os.close(r)
        os.close(w)
    assert rest == b""
    for a, b in zip(got, sent, strict=True):
        assert a.equals(b, timestamp_delta=None, check_direction=True), (a, b)
        assert a.timestamp == b.timestamp
    assert p.skipped == 0 and p.written == len(sent)


def test_a_frame_a_record_cannot_carry_is_counted():
    r, w = os.pipe()
    try:
        p = FramePipe(w)
        p.put(can.Message(arbitration_id=0x100, data=bytes(12), is_fd=True))
        p.flush()
    finally:
        os.close(r)
        os.close(w)
    assert (p.frames, p.skipped, p.written) == (1, 1, 0)


def test_send_errors_are_counted_not_raised():
    def failing(_item: int) -> None:
        raise OSError("network is unreachable")

    s = _Sender[int]("test", failing, size=4)
    for i in range(3):
        s.offer(i)
    s.stop()
    assert s.stats() == {"sent": 0, "dropped": 0, "errors": 3}


def test_tee_order_and_single_listener():
    seen: list[str] = []

    class Rec(can.Listener):
        def __init__(self, name: str) -> None:
            self.name = name

        def on_message_received(self, msg: can.Message) -> None:
            seen.append(self.name)

    a, b = Rec("log"), Rec("live")
    assert tee(None, None) is None and tee(a, None) is a
    both = tee(a, b)
    assert isinstance(both, Tee)
    both.on_message_received(can.Message())
    assert seen == ["log", "live"]


def test_live_tee_on_a_free_port_and_its_queue():
    t = LiveTee(_group(3), _free_port())
    try:
        for _ in range(10):
            t.on_message_received(can.Message(arbitration_id=0x100, data=bytes(8)))
    finally:
        t.stop()
    st = t.stats()
    assert st["frames"] == 10 and st["sent"] + st["dropped"] == 10 and st["errors"] == 0
    assert QUEUE_FRAMES >= 1000  # a second of PlotJuggler's rows fits


def test_plotjuggler_rows_are_the_trace_rows(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(10)
        port = s.getsockname()[1]
        trace = tmp_path / "t.csv"
        argv = [*NO_CHECKS, "--mode", "lockstep", "--duration", "0.02", "--quiet"]
        argv += ["--trace", str(trace)]
        assert run_main([*argv, "--plotjuggler", f"127.0.0.1:{port}"]) == 0
        rows = [json.loads(s.recv(65536)) for _ in range(20)]
    header, *lines = trace.read_text().splitlines()
    for doc, line in zip(rows, lines, strict=True):
        csv = dict(zip(header.split(","), line.split(","), strict=True))
        assert doc["tick"] == int(csv["tick"])
        for k in ("t", "th1", "th1_dot", "ph2", "u1", "u2"):
            assert repr(float(doc[k])) == csv[k], k
        assert doc["raw"][6] == int(csv["u1_raw"])


def test_plotjuggler_sink_counts_rows():
    sink = PlotJugglerSink("127.0.0.1", _free_port(), 1e-3)
    sink.row([0.0] * 8, [0] * 8)
    sink.stop()
    assert sink.stats()["sent"] + sink.stats()["dropped"] == 1


@pytest.fixture
def rig(run_module):
    return lambda *args: run_module("rig.run", *args)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--live", "10.0.0.1"], ["--live 10.0.0.1", "not a multicast group"]),
        (["--live", "nonsense"], ["not a multicast group"]),
        (["--live", "239.201.9.9", "--live-port", "0"], ["live.port = 0", "1..65535"]),
        (["--plotjuggler", "localhost"], ["live.plotjuggler = 'localhost'", "HOST:PORT"]),
        (
            ["-i", "udp_multicast", "-c", "239.201.9.8", "--live", "239.201.9.9"],
            ["udp_multicast on port 43113", "--live-port"],
        ),
    ],
)
def test_bad_live_options_are_one_line_exit_2(rig, one_line_error, tmp_path, args, words):
    m = tmp_path / "m.json"
    one_line_error(rig("--mode", "lockstep", "--metrics", str(m), *args), *words)
    assert not m.exists()


def test_ctrl_c_to_the_process_group_lets_the_view_send_what_it_has(tmp_path):
    """Ctrl-C reaches the view process too: it ignores it and ends when the rig, having
    stopped, closes its input."""
    m = tmp_path / "m.json"
    argv = ["--duration", "30", "--spin-us", "0", "--quiet", "--metrics", str(m)]
    argv += ["--live", _group(4), "--live-port", str(_free_port())]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen(
        [sys.executable, "-m", "rig.run", *argv], start_new_session=True, env=env, cwd=REPO
    )
    try:
        while not (m.exists() and json.loads(m.read_text() or "{}").get("ticks", 0) >= 200):
            assert p.poll() is None
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGINT)
        assert p.wait(60) == 130
    finally:
        if p.poll() is None:
            p.kill()
    met = json.loads(m.read_text())
    live = met["live"]["udp_multicast"]
    assert met["interrupted"] and live["frames"] > 0
    assert live["sent"] == live["frames"] - live["dropped"] and live["errors"] == 0
