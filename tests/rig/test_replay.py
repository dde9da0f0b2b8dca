"""``python -m rig.replay LOG``: recorded lock-step logs replay exactly through the Python
firmware model and the C twin; one altered frame is named by tick, field and values;
bad input is one line, exit 2.

The logs come from ``python -m rig.run --mode lockstep --duration 2 --log X`` (run
in-process, once per format). The C twin is built into a temporary cache
(``XDG_CACHE_HOME``), so the tests neither read nor fill the user's.
"""

import importlib.util
import os
import select
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from firmware_model import codec, e2e_p2
from rig import cli
from rig.native import twin as c_twin
from rig.replay import PROG, main
from rig.run import main as run_main
from tests.conftest import NO_CHECKS

REPO = Path(__file__).resolve().parents[2]
TICKS = 2000
ALTERED_TICK = 417
FORMATS = (".asc", ".blf", ".csv")
HAVE_CC = c_twin.find_compiler() is None


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A fresh build cache for this module: the C twin is built once, here."""
    root = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_CACHE_HOME", str(root))
        yield root


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("logs")
    made = {}
    for suffix in FORMATS:
        path = out / f"lockstep{suffix}"
        argv = ["--mode", "lockstep", *NO_CHECKS, "--duration", "2", "--log", str(path), "--quiet"]
        assert run_main(argv) == cli.EXIT_OK
        made[suffix] = path
    return made


def replay(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    try:
        code = cli.run_main(PROG, main, [str(a) for a in argv])
    except SystemExit as e:  # argparse's own errors
        code = int(e.code or 0)
    got = capsys.readouterr()
    return code, got.out, got.err


def rewrite(src: Path, dst: Path, frame_id: int, k: int, edit) -> None:
    """Copy a log, passing the k-th frame of ``frame_id`` through ``edit(bytearray)``."""
    msgs = list(can.LogReader(str(src)))
    seen = 0
    with can.Logger(str(dst)) as log:
        for m in msgs:
            if m.arbitration_id == frame_id:
                if seen == k:
                    data = bytearray(m.data)
                    edit(data)
                    m.data = data
                seen += 1
            log.on_message_received(m)


def bump_u1(data: bytearray, fix_crc: bool) -> None:
    u1 = int.from_bytes(data[2:4], "little", signed=True)
    data[2:4] = (u1 + 100).to_bytes(2, "little", signed=True)
    if fix_crc:
        data[0] = e2e_p2.e2e_p2_crc(bytes(data), e2e_p2.TORQUE_DATA_IDS)


def recorded_u1(log: Path, k: int) -> int:
    torques = [m for m in can.LogReader(str(log)) if m.arbitration_id == codec.TORQUE_ID]
    return codec.decode_torque(bytes(torques[k].data))[1]


def sides() -> list[str]:
    return ["python model", "C twin"] if HAVE_CC else ["python model"]


# -- lock-step logs replay exactly ------------------------------------------------------------


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_lockstep_log_replays_exactly(logs, capsys, suffix):
    code, out, err = replay(capsys, logs[suffix])
    assert code == cli.EXIT_OK, out + err
    assert f"recorded {TICKS} TorqueCmd, {TICKS // 100} FwStatus" in out
    assert f"ticks compared: {TICKS}" in out
    for side in sides():
        assert f"{side}: {TICKS} of {TICKS} ticks agree\n" in out, out
    if HAVE_CC:
        assert f"C twin: {c_twin.library_path()}" in out


def test_the_c_twin_is_built_into_the_cache(logs, capsys, cache):
    if not HAVE_CC:
        pytest.skip("no C compiler here")
    replay(capsys, logs[".asc"])
    lib = c_twin.library_path()
    assert lib.is_file() and lib.is_relative_to(cache / "tlfm-hil" / "c-twin")
    assert [p.name for p in lib.parent.iterdir()] == [c_twin.LIBRARY]  # no build leftovers


def test_a_rigcontrol_frame_is_fed_and_counted(logs, capsys, tmp_path):
    """A NOP command in the middle changes nothing but the count of commands."""
    src, dst = logs[".asc"], tmp_path / "nop.asc"
    msgs = list(can.LogReader(str(src)))
    nop = can.Message(arbitration_id=codec.CONTROL_ID, is_extended_id=False, data=bytes(8))
    with can.Logger(str(dst)) as log:
        for i, m in enumerate(msgs):
            if i == len(msgs) // 2:
                log.on_message_received(nop)
            log.on_message_received(m)
    code, out, _ = replay(capsys, dst)
    assert code == cli.EXIT_OK, out
    assert "1 RigControl" in out


# -- one altered frame --------------------------------------------------------------------------


@pytest.mark.parametrize("fix_crc", [True, False], ids=["crc-recomputed", "crc-broken"])
def test_one_altered_torque_is_named(logs, capsys, tmp_path, fix_crc):
    src, dst = logs[".asc"], tmp_path / "altered.asc"
    good = recorded_u1(src, ALTERED_TICK)
    rewrite(src, dst, codec.TORQUE_ID, ALTERED_TICK, lambda d: bump_u1(d, fix_crc))
    code, out, err = replay(capsys, dst)
    assert code == cli.EXIT_FAILED_EXPECTATION, out + err
    assert err == ""
    for side in sides():
        (line,) = [ln for ln in out.splitlines() if ln.startswith(f"{side}: {TICKS - 1} of")]
        assert line.startswith(f"{side}: {TICKS - 1} of {TICKS} ticks agree, 1 differs;"), line
        assert f"the first at tick {ALTERED_TICK} (log frame " in line, line
        assert f"TorqueCmd_U1 recorded {good + 100}, replayed {good}" in line, line
        assert ("TorqueCmd_CRC recorded" in line) is fix_crc, line
        assert ("TorqueCmd E2E check recorded fails" in line) is not fix_crc, line


def test_an_altered_status_is_named(logs, capsys, tmp_path):
    src, dst = logs[".blf"], tmp_path / "status.blf"

    def edit(d: bytearray) -> None:
        d[1] ^= 1  # RxOk's low byte

    rewrite(src, dst, codec.STATUS_ID, 0, edit)
    code, out, _ = replay(capsys, dst)
    assert code == cli.EXIT_FAILED_EXPECTATION
    assert "the first at tick 99 (log frame " in out  # FwStatus goes out on tick 100
    assert "FwStatus_RxOk recorded " in out


def test_a_missing_torque_at_the_end_is_a_difference(logs, capsys, tmp_path):
    src, dst = logs[".csv"], tmp_path / "short.csv"
    msgs = list(can.LogReader(str(src)))
    last = max(i for i, m in enumerate(msgs) if m.arbitration_id == codec.TORQUE_ID)
    with can.Logger(str(dst)) as log:
        for i, m in enumerate(msgs):
            if i != last:
                log.on_message_received(m)
    code, out, _ = replay(capsys, dst)
    assert code == cli.EXIT_FAILED_EXPECTATION
    assert f"the first at tick {TICKS - 1} " in out
    assert "TorqueCmd recorded none, replayed a frame" in out


def test_a_firmware_configured_differently_differs(logs, capsys):
    code, out, _ = replay(capsys, logs[".asc"], "--k-sw", "0.02")
    assert code == cli.EXIT_FAILED_EXPECTATION
    assert "k_sw 0.02" in out and "TorqueCmd_U1 recorded" in out


# -- without the C twin -------------------------------------------------------------------------


def test_python_only_on_request(logs, capsys):
    code, out, _ = replay(capsys, logs[".asc"], "--python-only")
    assert code == cli.EXIT_OK
    assert "--python-only: comparing against the Python model alone\n" in out
    assert f"python model: {TICKS} of {TICKS} ticks agree" in out
    assert "C twin" not in out


def test_without_a_compiler_python_only_says_so(logs, capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # nothing cached
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    code, out, _ = replay(capsys, logs[".asc"])
    assert code == cli.EXIT_OK
    lines = [ln for ln in out.splitlines() if "Python model alone" in ln]
    assert lines == [f"no C compiler ({tmp_path / 'no-such-cc'} not found): "
                     "comparing against the Python model alone"]  # fmt: skip
    assert "C twin" not in out
    assert not any(tmp_path.iterdir())


def test_a_failing_build_is_exit_3(logs, capsys, tmp_path, monkeypatch):
    if shutil.which("false") is None or shutil.which("make") is None:
        pytest.skip("needs make and false")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("CC", "false")  # a "compiler" that fails
    code, _, err = replay(capsys, logs[".asc"])
    assert code == cli.EXIT_RUN_FAILED
    (line,) = err.splitlines()
    assert "make libtlfm_fw.so failed" in line and "--python-only" in line


# -- bad input: one line, exit 2 ----------------------------------------------------------------


def _garbage(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


BAD_INPUTS = {
    "missing": (lambda t: t / "nope.asc", "no such file"),
    "directory": (lambda t: t, "is a directory"),
    "unknown format": (lambda t: _garbage(t, "x.xyz", b"hi"), "unknown log format '.xyz'"),
    "no suffix": (lambda t: _garbage(t, "log", b"hi"), "unknown log format (no suffix)"),
    "garbage blf": (lambda t: _garbage(t, "x.blf", os.urandom(256)), "not a readable .blf"),
    "binary trc": (lambda t: _garbage(t, "x.trc", b"\xff\xfe" * 64), "not a readable .trc"),
    "empty asc": (lambda t: _garbage(t, "x.asc", b""), "no SensorLink frames"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, case):
    make, words = BAD_INPUTS[case]
    code, out, err = replay(capsys, make(tmp_path), "--python-only")
    assert code == cli.EXIT_USAGE
    assert out == ""
    (line,) = err.splitlines()
    assert line.startswith(f"{PROG}: error: ") and words in line, line


def test_a_log_without_torque_frames_is_bad_input(logs, capsys, tmp_path):
    dst = tmp_path / "plant-only.asc"
    with can.Logger(str(dst)) as log:
        for m in can.LogReader(str(logs[".asc"])):
            if m.arbitration_id in (codec.SENSOR1_ID, codec.SENSOR2_ID):
                log.on_message_received(m)
    code, _, err = replay(capsys, dst)
    assert code == cli.EXIT_USAGE and "no TorqueCmd frames" in err


def test_mf4_without_asammdf_is_one_line(capsys, tmp_path):
    if importlib.util.find_spec("asammdf") is not None:
        pytest.skip("asammdf is installed")
    code, _, err = replay(capsys, _garbage(tmp_path, "x.mf4", b""))
    assert code == cli.EXIT_USAGE and "needs the asammdf package" in err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--watchdog", "0"], "supervisor.watchdog = 0: must be an integer in 1..255"),
        (["--watchdog", "abc"], "argument --watchdog: invalid int value"),
        (["--zeta", "-1"], "controller.zeta = -1: must be > 0"),
    ],
)
def test_bad_options_are_one_line_exit_2(logs, capsys, argv, words):
    code, out, err = replay(capsys, logs[".asc"], *argv)
    assert code == cli.EXIT_USAGE and out == ""
    assert words in err and len(err.splitlines()) == 1


def test_as_a_command(logs, run_module, one_line_error, tmp_path):
    """``python -m rig.replay``: the same from a shell, help listing the exit codes."""
    r = run_module(
        "rig.replay", str(logs[".asc"]), env={**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    )
    assert r.returncode == cli.EXIT_OK, r.stdout + r.stderr
    one_line_error(run_module("rig.replay", str(tmp_path / "nope.blf")), "nope.blf", "no such file")
    h = run_module("rig.replay", "--help")
    assert "exit codes:" in h.stdout and "--python-only" in h.stdout and "--no-latch" in h.stdout


# -- the SIL node's log (SocketCAN only) --------------------------------------------------------

IFACE = "vcan0"


@pytest.mark.socketcan
def test_a_sil_node_log_replays_exactly(tmp_path, capsys, sil_node_exe):
    """The C firmware on its own (sil_node.c over vcan0) against the plant: its log replays."""
    sil = subprocess.Popen(
        [str(sil_node_exe), IFACE, "--start-timeout", "600"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    log = tmp_path / "sil.blf"
    try:
        assert sil.stdout is not None
        ready, _, _ = select.select([sil.stdout], [], [], 60)
        assert ready and sil.stdout.readline().strip() == "ready"
        plant = subprocess.run(
            [sys.executable, "-m", "rig.run", "--iface", IFACE, "--role", "plant",
             "--mode", "lockstep", *NO_CHECKS, "--duration", "2", "--log", str(log), "--quiet"],
            cwd=REPO, capture_output=True, text=True, timeout=1800, check=False,
        )  # fmt: skip
        sil.communicate(timeout=60)
    finally:
        if sil.poll() is None:
            sil.kill()
            sil.communicate()
    assert plant.returncode == 0, plant.stdout + plant.stderr
    code, out, err = replay(capsys, log)
    assert code == cli.EXIT_OK, out + err
    assert f"C twin: {TICKS} of {TICKS} ticks agree" in out
