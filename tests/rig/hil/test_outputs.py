"""rig.hil.outputs: path checks without side effects, files written as the run goes, write
errors as one line and exit 3, and what a SIGKILL leaves behind."""

import contextlib
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import can
import pytest

from firmware_model import codec
from rig.analysis.trace import RAW_COLUMNS, TRACE_COLUMNS
from rig.hil import roles
from rig.hil.can_internals import asammdf_loaded
from rig.hil.clocks import TickClock
from rig.hil.config import RunConfig
from rig.hil.output_paths import OutputPathError, check_paths
from rig.hil.outputs import FLUSH_TICKS, Outputs
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.plant.simulator import PlantSim
from rig.replay import read_log

REPO = Path(__file__).resolve().parents[3]
N_COLUMNS = len(TRACE_COLUMNS) + len(RAW_COLUMNS)


def rig(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rig.run", *args], capture_output=True, text=True,
        timeout=timeout, cwd=REPO,
    )  # fmt: skip


def one_error_line(r: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


# -- refusals: exit 2, nothing created or truncated ---------------------------------------


def test_two_outputs_on_one_path_are_refused(tmp_path):
    x = tmp_path / "x.csv"
    r = rig("--mode", "lockstep", "--duration", "0.1", "--log", str(x), "--trace", str(x))
    assert r.returncode == 2
    line = one_error_line(r)
    assert "--log" in line and "--trace" in line
    assert not x.exists()


def test_two_outputs_on_one_file_by_another_name_are_refused(tmp_path):
    (tmp_path / "d").mkdir()
    a = tmp_path / "m.json"
    with pytest.raises(OutputPathError, match="--metrics and --trace"):
        check_paths([("--metrics", a), ("--trace", tmp_path / "d" / ".." / "m.json")], False)
    a.write_text("{}")
    os.link(a, tmp_path / "hard.json")
    with pytest.raises(OutputPathError, match="--metrics and --trace"):
        check_paths([("--metrics", a), ("--trace", tmp_path / "hard.json")], True)


def test_refused_run_creates_and_truncates_nothing(tmp_path):
    """The firmware role's bus does not open: no log appears, a forced one keeps its bytes."""
    new_log, old_log = tmp_path / "new.log", tmp_path / "old.log"
    old_log.write_text("precious\n")
    for log in (new_log, old_log):
        r = rig("--role", "firmware", "-i", "socketcan", "-c", "tlfmnosuch0", "--force",
                "--log", str(log), "--metrics", str(tmp_path / "m.json"))  # fmt: skip
        assert r.returncode == 2, r.stderr
        one_error_line(r)
    assert not new_log.exists() and not (tmp_path / "m.json").exists()
    assert old_log.read_text() == "precious\n"


def test_output_that_cannot_be_created_removes_what_the_run_created(tmp_path):
    """Outputs are created together once the bus is up; one that fails (in /proc, which
    root's permission checks pass) undoes the others: no file left, none truncated."""
    log, trace = tmp_path / "run.log", tmp_path / "t.csv"
    trace.write_text("precious\n")
    r = rig("--mode", "lockstep", "--duration", "0.1", "--force", "--log", str(log),
            "--trace", str(trace), "--metrics", "/proc/tlfm-outputs-test.json")  # fmt: skip
    assert r.returncode == 2
    assert "cannot be written" in one_error_line(r)
    assert not log.exists() and trace.read_text() == "precious\n"


def test_fifo_is_written_into_never_replaced(tmp_path):
    fifo = tmp_path / "m.fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    r = rig("--mode", "lockstep", "--duration", "0.2", "--quiet", "--force", "--metrics", str(fifo))
    reader.join(30)
    assert r.returncode == 0, r.stderr
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)  # still the FIFO
    m = json.loads(got[0])  # one document: the final metrics, not the snapshots
    assert m["complete"] is True and m["ticks"] == 200


# -- streaming: flushed every FLUSH_TICKS ticks, whole lines -------------------------------


def _outputs(tmp_path: Path, planned: int) -> Outputs:
    outs = Outputs(tmp_path / "run.log", tmp_path / "t.csv", tmp_path / "m.json", planned)
    outs.open()
    outs.snapshot = lambda: {"ticks": outs.stats.ticks}
    outs.begin({"ticks": 0})
    return outs


def test_files_hold_every_row_up_to_the_last_flush(tmp_path):
    outs = _outputs(tmp_path, 1000)
    msg = can.Message(arbitration_id=codec.TORQUE_ID, data=bytes(8), is_extended_id=False)
    x = tuple(float(i) for i in range(8))
    raw = tuple(range(8))
    for n in range(1, 351):
        outs.log.on_message_received(msg)  # type: ignore[union-attr]
        outs.row(x, raw)
        if n in (99, 100, 150, 300, 350):
            lines = (tmp_path / "t.csv").read_text().splitlines(keepends=True)
            flushed = n // FLUSH_TICKS * FLUSH_TICKS
            assert len(lines) == 1 + flushed and all(ln.endswith("\n") for ln in lines)
            assert len(list(can.LogReader(str(tmp_path / "run.log")))) == flushed
            m = json.loads((tmp_path / "m.json").read_text())
            assert m["complete"] is False and m["ticks"] == flushed
    err = outs.finish({"ticks": 350})
    assert err is None
    assert json.loads((tmp_path / "m.json").read_text()) == {"ticks": 350, "complete": True}
    assert len((tmp_path / "t.csv").read_text().splitlines()) == 351


def test_metrics_snapshots_are_written_in_place_not_renamed(tmp_path):
    # A rename over the file makes ext4 write the data back then and there, which cost
    # the real-time loop its p99 lateness: snapshots go over the same inode, one page.
    sizes = iter([50, 3000, 10, 10])
    outs = Outputs(None, None, tmp_path / "m.json", 1000)
    outs.open()
    outs.snapshot = lambda: {"ticks": outs.stats.ticks, "pad": "x" * next(sizes)}
    outs.begin({"ticks": 0})
    inode = os.stat(tmp_path / "m.json").st_ino
    for n in range(1, 401):
        outs.row(tuple(float(i) for i in range(8)), tuple(range(8)))
        if n % FLUSH_TICKS == 0:
            assert os.stat(tmp_path / "m.json").st_ino == inode
            text = (tmp_path / "m.json").read_bytes()
            assert len(text) <= 4096
            m = json.loads(text)
            assert m["ticks"] == n and m["complete"] is False
    # the shorter snapshots after the 3000-byte one are padded, and still parse
    assert len(json.loads((tmp_path / "m.json").read_bytes())["pad"]) == 10
    assert outs.finish({"ticks": 400}) is None
    assert json.loads((tmp_path / "m.json").read_text()) == {"ticks": 400, "complete": True}


def test_a_metrics_snapshot_larger_than_a_page_is_renamed_whole(tmp_path):
    outs = Outputs(None, None, tmp_path / "m.json", 1000)
    outs.open()
    outs.snapshot = lambda: {"ticks": outs.stats.ticks, "pad": "x" * 5000}
    outs.begin({"ticks": 0})
    inode = os.stat(tmp_path / "m.json").st_ino
    for _ in range(FLUSH_TICKS):
        outs.row(tuple(float(i) for i in range(8)), tuple(range(8)))
    assert os.stat(tmp_path / "m.json").st_ino != inode  # a new file, never half of one
    assert json.loads((tmp_path / "m.json").read_text())["ticks"] == FLUSH_TICKS
    assert outs.finish({"ticks": 100}) is None


def test_a_large_first_metrics_document_does_not_stop_the_snapshots_in_place(tmp_path):
    # The first document (written by rename) is compact, like the snapshots it is padded
    # for; a snapshot after one larger than a page goes in place again.
    sizes = iter([5000, 100, 100])
    outs = Outputs(None, None, tmp_path / "m.json", 1000)
    outs.open()
    outs.snapshot = lambda: {"ticks": outs.stats.ticks, "pad": "x" * next(sizes)}
    outs.begin({"ticks": 0, "pad": "x" * 3900})  # indented, this would be over a page
    first = os.stat(tmp_path / "m.json")
    assert first.st_size <= 4096
    inodes = []
    for n in range(1, 301):
        outs.row(tuple(float(i) for i in range(8)), tuple(range(8)))
        if n % FLUSH_TICKS == 0:
            inodes.append(os.stat(tmp_path / "m.json").st_ino)
            assert json.loads((tmp_path / "m.json").read_bytes())["ticks"] == n
    # 5000 bytes: renamed; 100: renamed (the file was longer than a page); 100: in place
    assert inodes[0] != first.st_ino and inodes[1] != inodes[0] and inodes[2] == inodes[1]
    assert outs.finish({"ticks": 300}) is None


def test_recorder_without_keep_holds_no_rows():
    class Count:
        rows = 0

        def row(self, x, raw):
            self.rows += 1

    sink = Count()
    rec = Recorder(sink, keep=False)
    plant = PlantNode(PlantSim())
    for _ in range(10):
        sensed = plant.sensor_frames() and plant.sensed
        rec.row(plant, plant.step(), sensed)
    assert rec.ticks == sink.rows == 10 and rec.x == [] and rec.raw == []


def test_deferred_recorder_hands_rows_over_a_batch_a_slack_in_order():
    """Real time: rows wait for the loop's slack and go over ``deferred`` at a time, in
    order, one at a time to ``row``; the end of the run hands over the rest."""
    got: list[tuple[int, float]] = []  # (the Recorder's tick at the hand-over, row's theta1)

    class Spy:
        def row(self, x, raw):
            got.append((rec.ticks, x[0]))

    rec = Recorder(Spy(), keep=False, deferred=10)
    plant = PlantNode(PlantSim())
    thetas = []
    for _ in range(25):
        sensed = plant.sensor_frames() and plant.sensed
        x = plant.step()
        thetas.append(x[0])
        rec.row(plant, x, sensed)
        rec.slack()
    assert [t for t, _ in got] == [10] * 10 + [20] * 10  # five rows still held
    rec.drain()
    assert [th for _, th in got] == thetas and [t for t, _ in got][20:] == [25] * 5


def test_deferred_outputs_flush_at_the_tick_they_would_row_by_row(tmp_path):
    """The metrics snapshot every FLUSH_TICKS rows is taken in the slack of that very
    tick: the batch divides the flush interval."""
    outs = Outputs(None, None, tmp_path / "m.json", 300)
    taken: list[int] = []
    rec = Recorder(outs, keep=False, deferred=roles.SLACK_BATCH_TICKS)
    outs.open()
    outs.snapshot = lambda: taken.append(rec.ticks) or {"ticks": rec.ticks}
    outs.begin({"ticks": 0})
    plant = PlantNode(PlantSim())
    for _ in range(300):
        sensed = plant.sensor_frames() and plant.sensed
        rec.row(plant, plant.step(), sensed)
        rec.slack()
    assert FLUSH_TICKS % roles.SLACK_BATCH_TICKS == 0
    assert taken == [100, 200, 300]
    assert outs.finish({"ticks": 300}) is None


# -- every sent frame is in the log ------------------------------------------------------


def test_close_logs_the_frames_the_firmware_sent_last():
    """A run that stops between the firmware's send and the plant's next read (SIGINT, in
    real time) still logs that torque frame: the plant's port is drained at close."""
    cfg = RunConfig.layered({"run.mode": "lockstep", "bus.channel": "test-outputs-drain"})
    plant = PlantNode(PlantSim())
    buses = roles.RunBuses(cfg, TickClock(plant))
    logged: list[can.Message] = []

    class Log(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            logged.append(msg)

    pport = Port(buses.open(), Log(), "test-outputs-drain")
    run = roles._PlantRun(
        cfg, roles.Stopper(), plant, buses, pport, Outputs(None, None, None), Recorder()
    )
    with can.Bus(interface="virtual", channel="test-outputs-drain") as fw_bus:
        Port(fw_bus).send(codec.TORQUE_ID, bytes(8))
        roles._close(run)
    assert [m.arbitration_id for m in logged] == [codec.TORQUE_ID]
    assert pport.frames_rx == 1


# -- write errors: one line, exit 3, the other outputs written ------------------------------


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 256 KiB tmpfs (root only): a disk that fills during the run."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or 'not root'})")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_disk_full_stops_the_run_with_one_line_exit_3(tmp_path, small_tmpfs):
    trace, log, met = small_tmpfs / "t.csv", tmp_path / "run.log", tmp_path / "m.json"
    r = rig("--mode", "lockstep", "--duration", "15", "--quiet", "--trace", str(trace),
            "--log", str(log), "--metrics", str(met))  # fmt: skip
    assert r.returncode == 3
    line = one_error_line(r)
    assert "--trace" in line and str(trace) in line and "No space left on device" in line
    m = json.loads(met.read_text())
    assert m["complete"] is True and "--trace" in m["error"] and "No space" in m["error"]
    assert 0 < m["ticks"] < 15000  # the run stopped
    msgs = list(can.LogReader(str(log)))  # the log is whole
    assert len(msgs) == m["logged_frames"] == m["frames_tx"]


@pytest.mark.parametrize("option", ["--trace", "--metrics", "--log"])
def test_dev_full_is_one_line_exit_3(tmp_path, option):
    target = "/dev/full" if option != "--log" else str(tmp_path / "full.log")
    if option == "--log":
        os.symlink("/dev/full", target)
    met = ["--metrics", str(tmp_path / "m.json")] if option != "--metrics" else []
    r = rig("--mode", "lockstep", "--duration", "2", "--quiet", "--force", option, target, *met)
    assert r.returncode == 3
    line = one_error_line(r)
    assert option in line and "No space left on device" in line
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    if met:
        m = json.loads((tmp_path / "m.json").read_text())
        assert option in m["error"]


def test_simulate_dev_full_is_one_line_exit_3():
    r = subprocess.run([sys.executable, "-m", "rig.simulate", "--force", "--trace", "/dev/full",
                        "--quiet", "--duration", "1"], capture_output=True, text=True,
                       cwd=REPO, timeout=120)  # fmt: skip
    assert r.returncode == 3
    assert "--trace /dev/full" in one_error_line(r)


# -- SIGKILL: every file parses and holds all but the last second ---------------------------


def _wait_for_ticks(met: Path, ticks: int, p: subprocess.Popen[str]) -> None:
    # Waits on the run's own progress (the metrics it writes), not on a time.
    while p.poll() is None:
        with contextlib.suppress(OSError, ValueError):
            if json.loads(met.read_text())["ticks"] >= ticks:
                return
        time.sleep(0.05)
    raise AssertionError(f"the run ended first: {p.communicate()}")


def _whole_lines(path: Path) -> str:
    """The file up to its last newline (see the write(2) note in the SIGKILL test)."""
    text = path.read_text()
    return text[: text.rfind("\n") + 1]


def _read_gzipped(log: Path) -> list[can.Message]:
    """A killed run's gzipped log: a deflate stream that stops at a sync flush, without
    the gzip trailer; decompressed, every line up to it is whole."""
    stream = zlib.decompressobj(wbits=31)  # gzip framing
    text = stream.decompress(log.read_bytes())
    assert not stream.eof  # the trailer is written by a clean close only
    whole = log.with_name("whole" + Path(log.stem).suffix)
    whole.write_bytes(text[: text.rfind(b"\n") + 1])
    got = list(can.LogReader(str(whole)))
    assert len(read_log(log)) == len(got)  # rig.replay reads the cut file up to the cut
    return got


def _read_log(log: Path) -> list[can.Message]:
    if log.suffix == ".blf":
        got = []
        with contextlib.suppress(Exception):  # a container cut by the kill ends the read
            for msg in can.BLFReader(str(log)):
                got.append(msg)
        return got
    if log.suffix == ".gz":
        return _read_gzipped(log)
    whole = log.with_name("whole" + log.suffix)
    whole.write_text(_whole_lines(log))
    return list(can.LogReader(str(whole)))


def _kill_after(ticks: int, *outputs: str, env: dict[str, str] | None = None) -> None:
    """A 30 s lock-step run with these outputs (--metrics first), SIGKILLed once the
    metrics count ``ticks``."""
    p = subprocess.Popen(
        [sys.executable, "-m", "rig.run", "--mode", "lockstep", "--duration", "30", "--quiet",
         *outputs],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        _wait_for_ticks(Path(outputs[1]), ticks, p)
    finally:
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)


@pytest.mark.skipif(not asammdf_loaded(), reason="asammdf (the mf4 extra) is missing")
def test_sigkill_leaves_an_empty_mf4_and_asammdfs_temporary_file(tmp_path):
    # asammdf keeps the frames in a temporary file of its own and writes the log when
    # the run closes it: a killed run's .mf4 is empty and that file stays in $TMPDIR,
    # as docs/cli.md says (Outputs).
    log, met, tmp = tmp_path / "run.mf4", tmp_path / "m.json", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    _kill_after(1000, "--metrics", str(met), "--log", str(log), env=env)
    assert json.loads(met.read_text())["ticks"] >= 1000
    assert log.stat().st_size == 0
    left = list(tmp.iterdir())
    assert len(left) == 1 and left[0].name.startswith("tmp") and left[0].stat().st_size > 0


@pytest.mark.parametrize("ext", [".log", ".asc", ".csv", ".blf", ".log.gz", ".csv.gz"])
def test_sigkill_leaves_every_file_parseable(tmp_path, ext):
    trace, log, met = tmp_path / "t.csv", tmp_path / f"run{ext}", tmp_path / "m.json"
    _kill_after(3000, "--metrics", str(met), "--trace", str(trace), "--log", str(log))
    m = json.loads(met.read_text())  # whole JSON: written by rename
    assert m["complete"] is False and m["ticks"] >= 3000
    # Whole lines, but for one case: a kill that lands inside a flush's write(2) stops
    # the copy at a page boundary (the kernel checks for a fatal signal per page), which
    # can cut the last line. Every line before it is whole.
    text = _whole_lines(trace)
    rows = text.splitlines()[1:]
    assert all(len(r.split(",")) == N_COLUMNS for r in rows)
    assert [int(r.split(",", 1)[0]) for r in rows] == list(range(len(rows)))
    if trace.read_text() == text:  # not cut: whole flushes of FLUSH_TICKS rows
        assert len(rows) % FLUSH_TICKS == 0
    # the metrics lag the trace by less than a second of run (1000 ticks)
    assert 0 <= len(rows) - m["ticks"] < 1000
    msgs = _read_log(log)
    # the plant's 2 sensor frames and the torque of every row reached the log
    assert len(msgs) >= 3 * len(rows) - 3 * FLUSH_TICKS
    ids = {msg.arbitration_id for msg in msgs}
    assert codec.SENSOR1_ID in ids and codec.TORQUE_ID in ids
