"""One table of exit codes (``rig.cli``), in every command's --help, and each code for
what it means: 2 a refused set-up, 3 a run that could not complete.

Interrupts (130, 143) are tested in ``tests/rig/test_shutdown.py``; bad input (2) row
by row in ``tests/rig/test_bad_input.py``.
"""

import contextlib
import importlib.util
import itertools
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import pytest

from rig import cli
from rig import run as rig_run
from rig.hil import roles
from rig.hil.bus_errors import BusOpenError

REPO = Path(__file__).resolve().parents[2]
needs_msgpack = pytest.mark.skipif(
    importlib.util.find_spec("msgpack") is None,
    reason="python-can's udp_multicast needs msgpack",
)


def test_the_table() -> None:
    assert (cli.EXIT_OK, cli.EXIT_FAILED_EXPECTATION, cli.EXIT_USAGE, cli.EXIT_RUN_FAILED) == (
        0, 1, 2, 3,
    )  # fmt: skip
    assert (cli.EXIT_SIGINT, cli.EXIT_SIGTERM) == (128 + signal.SIGINT, 128 + signal.SIGTERM)


@pytest.mark.parametrize(
    "command",
    [
        ["-m", "rig.run"],
        ["-m", "rig.simulate"],
        ["-m", "tools.export_gains"],
        ["-m", "tools.export_vectors"],
        ["-m", "tools.reproduce_paper"],
        ["-m", "tools.bench"],
        ["-m", "tools.bench_logs"],
        ["-m", "tools.busload"],
        ["-m", "tools.fuzz"],
        ["-m", "tools.port_report"],
    ],
)
def test_help_ends_with_the_exit_code_table(command: list[str]) -> None:
    r = subprocess.run(
        [sys.executable, *command, "--help"], capture_output=True, text=True, timeout=60,
        cwd=REPO,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stdout.rstrip().endswith(cli.EXIT_CODES_HELP), r.stdout


@pytest.fixture
def no_signal_handlers(monkeypatch: pytest.MonkeyPatch) -> None:
    """In-process runs: keep pytest's SIGINT handler."""
    monkeypatch.setattr(roles.Stopper, "install", lambda self: None)


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = cli.run_main(rig_run.PROG, rig_run.main, [*argv, "--quiet"])
    return code, capsys.readouterr().err.strip().splitlines()


def test_run_failed_is_exit_3_and_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    def main(_argv: list[str] | None) -> int:
        raise cli.RunFailed("the peer went away")

    assert cli.run_main("prog", main, []) == cli.EXIT_RUN_FAILED
    assert capsys.readouterr().err == "prog: error: the peer went away\n"


@pytest.mark.usefixtures("no_signal_handlers")
def test_a_bus_that_does_not_open_is_a_refused_set_up(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def refuse(*_args: Any) -> can.BusABC:
        raise BusOpenError("can0: interface is down; bring it up")

    monkeypatch.setattr(roles, "open_bus", refuse)
    code, err = _main(["--duration", "0.01"], capsys)
    assert code == cli.EXIT_USAGE
    assert err == [f"{rig_run.PROG}: error: can0: interface is down; bring it up"]


@pytest.mark.usefixtures("no_signal_handlers")
def test_a_bus_error_during_the_run_is_exit_3(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    real_open = roles.open_bus

    def failing_bus(*args: Any) -> can.BusABC:
        bus = real_open(*args)
        sent = itertools.count()
        send = bus.send

        def send_until_bus_off(msg: can.Message, timeout: float | None = None) -> None:
            if next(sent) == 40:
                raise can.CanOperationError("bus off")
            send(msg, timeout)

        bus.send = send_until_bus_off  # type: ignore[method-assign]
        return bus

    monkeypatch.setattr(roles, "open_bus", failing_bus)
    trace = tmp_path / "t.csv"
    code, err = _main(["--mode", "lockstep", "--duration", "0.1", "--trace", str(trace)], capsys)
    assert code == cli.EXIT_RUN_FAILED
    assert err == [f"{rig_run.PROG}: error: bus error during the run: bus off"]
    assert trace.exists()  # what ran before the error is kept


@needs_msgpack
@pytest.mark.usefixtures("no_signal_handlers")
def test_a_firmware_child_that_does_not_start_is_exit_3(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], udp_port: str
) -> None:
    monkeypatch.setattr(sys, "executable", "/bin/false")  # the child exits at once
    bus = ["-i", "udp_multicast", "-c", "239.74.163.61", "--bus-kwargs", f"port={udp_port}"]
    code, err = _main([*bus, "--duration", "0.05"], capsys)
    assert code == cli.EXIT_RUN_FAILED
    assert err == [f"{rig_run.PROG}: error: the firmware process did not start: exited with "
                   "code 1"]  # fmt: skip


@needs_msgpack
@pytest.mark.usefixtures("no_signal_handlers")
def test_the_report_of_a_dead_child_carries_its_last_line(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    udp_port: str,
) -> None:
    fake = tmp_path / "python"
    fake.write_text("#!/bin/sh\necho 'first line' >&2\necho 'fw: the last word' >&2\nexit 4\n")
    fake.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(fake))
    bus = ["-i", "udp_multicast", "-c", "239.74.163.66", "--bus-kwargs", f"port={udp_port}"]
    code, err = _main([*bus, "--duration", "0.05"], capsys)
    assert code == cli.EXIT_RUN_FAILED
    assert err[-1] == (
        f"{rig_run.PROG}: error: the firmware process did not start: exited with code 4: "
        "fw: the last word"
    )


def _exit_3_stderr(*args: str) -> list[str]:
    """Run ``python ARGS`` in the repo; it must exit 3 (EXIT_RUN_FAILED): its stderr lines."""
    r = subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=60, cwd=REPO
    )
    assert r.returncode == cli.EXIT_RUN_FAILED, r.stderr
    return r.stderr.splitlines()


@needs_msgpack
@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_plant_with_no_firmware_on_the_bus_is_exit_3(mode: str, udp_port: str) -> None:
    stderr = _exit_3_stderr("-m", "rig.run", "-i", "udp_multicast", "-c", "239.74.163.62",
                            "--bus-kwargs", f"port={udp_port}",
                            "--role", "plant", "--mode", mode, "--duration", "0.003", "--quiet",
                            "--start-timeout", "0.3")  # fmt: skip
    assert stderr == [
        "python -m rig.run: error: no firmware answered on udp_multicast channel "
        "239.74.163.62 within 0.3 s (--start-timeout); start the firmware on that bus, "
        "or check the bus"
    ]


@needs_msgpack
def test_a_firmware_with_no_plant_on_the_bus_is_exit_3(udp_port: str) -> None:
    # The firmware waits 6 idle timeouts for a plant; shorten them for the test.
    code = (
        "import sys; from rig.hil import firmware_role; firmware_role.IDLE_TIMEOUT_S = 0.05; "
        "from rig import cli, run; sys.exit(cli.run_main(run.PROG, run.main, sys.argv[1:]))"
    )
    stderr = _exit_3_stderr("-c", code, "-i", "udp_multicast", "-c", "239.74.163.63",
                            "--bus-kwargs", f"port={udp_port}",
                            "--role", "firmware", "--quiet")  # fmt: skip
    assert stderr == [
        "python -m rig.run: error: no plant started a run on udp_multicast 239.74.163.63; "
        "start one on the same bus (python -m rig.run --role plant ...)"
    ]


def _children(pid: int) -> list[int]:
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(c) for c in text.split()]


def _has_socket(pids: list[int]) -> bool:
    for pid in pids:
        fds = Path(f"/proc/{pid}/fd")
        with contextlib.suppress(OSError):
            if any(os.readlink(fd).startswith("socket:") for fd in fds.iterdir()):
                return True
    return False


@needs_msgpack
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_a_firmware_child_that_dies_is_exit_3(udp_port: str) -> None:
    p = subprocess.Popen(
        [sys.executable, "-m", "rig.run", "-i", "udp_multicast", "-c", "239.74.163.64",
         "--bus-kwargs", f"port={udp_port}",
         "--duration", "4", "--spin-us", "0", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip
    try:
        end = time.monotonic() + 30
        while not _children(p.pid) and time.monotonic() < end:
            time.sleep(0.05)
        while not _has_socket(_children(p.pid)) and time.monotonic() < end:
            time.sleep(0.05)  # the child has imported and opened its bus
        time.sleep(1.0)  # the child is running the firmware
        for child in _children(p.pid):
            os.kill(child, signal.SIGKILL)
        _out, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == cli.EXIT_RUN_FAILED, err
    assert err.splitlines() == [
        "python -m rig.run: error: the firmware process was killed by SIGKILL"
    ]


def test_the_documented_table_is_the_table() -> None:
    text = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    section = text.split("## Exit codes and bad input", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| (\d+) \| `(EXIT_\w+)` \|", section, flags=re.M)
    assert {name: int(code) for code, name in rows} == {
        name: getattr(cli, name) for name in cli.__all__ if name.startswith("EXIT_")
        and name != "EXIT_CODES_HELP"
    }  # fmt: skip
