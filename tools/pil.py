"""Processor in the loop: the firmware image on an emulated Cortex-M4, driven by the rig.

Usage::

    python -m tools.pil [--elf FILE] [--icount] [--port N] [--] RIG_RUN_ARGS...

Builds ``firmware_model/c`` ``make target`` (unless ``--elf``), starts
``qemu-system-arm -machine mps2-an386`` with the image's SLCAN UART on
``tcp:127.0.0.1:PORT`` (a free port unless ``--port``), waits until the
port accepts, then runs ``python -m rig.run -i slcan -c
socket://127.0.0.1:PORT RIG_RUN_ARGS...`` from this checkout and returns its
exit status. QEMU is stopped (SIGTERM, then SIGKILL after 5 s) when the rig
ends, on an error, and on SIGINT/SIGTERM (forwarded to the rig first); it
also gets SIGKILL from the kernel if this process dies (PR_SET_PDEATHSIG),
so no QEMU outlives it. ``--icount`` adds ``-icount shift=0``: one guest
instruction per virtual nanosecond, so the target's FwProfile frames count
instructions (40 per SysTick count) instead of host time.

Example, the paper's 15 s run, trace compared with the offline model::

    python -m tools.pil --role plant --mode lockstep --trace pil.csv
    python -m rig.simulate --controller q15 --trace sim.csv && cmp pil.csv sim.csv
"""

import argparse
import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO

import can

from firmware_model import codec
from rig.hil.buses import open_bus
from rig.hil.loops import lockstep_plant, start_handshake
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.hil.roles import ANSWER_TIMEOUT_S
from rig.hil.xcp_master import PlantXcp

PROG = "python -m tools.pil"
REPO = Path(__file__).resolve().parent.parent
C_DIR = REPO / "firmware_model" / "c"
QEMU = "qemu-system-arm"
ELF_NAME = "tlfm_fw_cm4.elf"
PORT_TIMEOUT_S = 10.0  # QEMU opens its listening socket well within this
# The DAQ list of the XCP profile (tools/port_report.py --pil, tests/firmware_model/
# test_pil_xcp.py): link 1's values of a tick, which the rig's master packs into 4 DTOs of
# at most 7 bytes, the image's max_dto (XCP_MAX_DTO_DEFAULT).
DAQ_PROFILE = ("ticks", "s1", "u_eq1", "u_sw1", "u1", "u2", "state", "sat1")
STOP_TIMEOUT_S = 5.0  # SIGTERM, then SIGKILL
_PR_SET_PDEATHSIG = 1


class PilError(Exception):
    """QEMU or the image could not be brought up; the message says why."""


def build_image(build: Path) -> Path:
    """``make -C firmware_model/c target BUILD=build``; returns the ELF."""
    r = subprocess.run(
        ["make", "-C", str(C_DIR), "target", f"BUILD={build}"],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        raise PilError(f"make target failed:\n{r.stdout}{r.stderr}")
    return build / ELF_NAME


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def qemu_command(elf: Path, port: int, icount: bool = False) -> list[str]:
    """The QEMU command line: mps2-an386, UART0 on a TCP server socket without Nagle."""
    cmd = [QEMU, "-machine", "mps2-an386", "-nographic", "-monitor", "none"]
    if icount:
        cmd += ["-icount", "shift=0"]
    return [*cmd, "-kernel", str(elf), "-serial", f"tcp:127.0.0.1:{port},server,nowait,nodelay"]


def _die_with_parent() -> None:
    # Runs in the child between fork and exec: the kernel kills QEMU if we die.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


@dataclass
class Qemu:
    """A running QEMU: the process, its SLCAN port and its captured stderr."""

    proc: subprocess.Popen[bytes]
    port: int
    log: IO[bytes]

    def stderr(self) -> str:
        with contextlib.suppress(OSError, ValueError):
            self.log.seek(0)
            return self.log.read().decode(errors="replace").strip()
        return ""


def start_qemu(elf: Path, port: int, icount: bool = False) -> Qemu:
    """Start QEMU in a session of its own (a terminal's Ctrl-C reaches only the rig)."""
    if not elf.is_file():
        raise PilError(f"{elf}: no such image (make -C firmware_model/c target)")
    log = tempfile.TemporaryFile()  # noqa: SIM115 (lives as long as QEMU; stop_qemu closes it)
    try:
        proc = subprocess.Popen(
            qemu_command(elf, port, icount),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=log,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
    except FileNotFoundError:
        log.close()
        raise PilError(f"{QEMU} not found (apt-get install qemu-system-arm)") from None
    return Qemu(proc, port, log)


def wait_port(q: Qemu, timeout: float = PORT_TIMEOUT_S) -> None:
    """Wait until QEMU's server socket accepts a connection (then close it again)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if q.proc.poll() is not None:
            raise PilError(f"{QEMU} exited with {q.proc.returncode}: {q.stderr()}")
        try:
            with socket.create_connection(("127.0.0.1", q.port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.02)
    raise PilError(f"{QEMU} did not open 127.0.0.1:{q.port} within {timeout:g} s")


def stop_qemu(q: Qemu) -> None:
    """SIGTERM, wait, SIGKILL if it lingers; always reaps it."""
    if q.proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            q.proc.terminate()
        try:
            q.proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                q.proc.kill()
            q.proc.wait()
    q.log.close()


@contextlib.contextmanager
def qemu_target(elf: Path, port: int | None = None, icount: bool = False) -> Iterator[Qemu]:
    """QEMU running the image with its SLCAN port accepting; stopped on leaving.

    With ``port`` None a free port is picked, and picked again (twice) if another
    process takes it between the pick and QEMU's bind.
    """
    for attempt in range(3):
        q = start_qemu(elf, free_port() if port is None else port, icount)
        try:
            wait_port(q)
            break
        except PilError:
            stop_qemu(q)
            if port is not None or attempt == 2:
                raise
    try:
        yield q
    finally:
        stop_qemu(q)


def slcan_channel(port: int) -> str:
    """The python-can slcan channel of the target's UART (pyserial's socket:// URL)."""
    return f"socket://127.0.0.1:{port}"


class FrameLog(can.Listener):
    """Every frame through a Port, in order (the Port's logger)."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


def _control(command: codec.RigCommand) -> bytes:
    return codec.encode_control(command, codec.RigMode.LOCKSTEP, 0)


def run_lockstep(
    port: int,
    plant: PlantNode,
    n_ticks: int,
    log: can.Listener | None = None,
    xcp: PlantXcp | None = None,
) -> tuple[Recorder, int]:
    """In-process lock-step plant against the target on ``port``, as ``rig.run --role plant
    --mode lockstep`` runs it: ``start_handshake``, ``lockstep_plant`` (with ``xcp``, the
    plant's XCP master: its session and DAQ list, as ``--daq``), STOP.

    Returns the recorder (trace rows) and the ticks left unanswered.
    """
    bus = open_bus("slcan", slcan_channel(port), 1_000_000)
    pport = Port(bus, log)
    rec = Recorder()
    stop = threading.Event()
    try:
        if not start_handshake(plant, pport, rec, stop, 30.0, lockstep=True):
            raise PilError(f"the target on port {port} did not answer START within 30 s")
        _, missing = lockstep_plant(plant, pport, n_ticks, stop, rec, ANSWER_TIMEOUT_S, xcp=xcp)
        pport.send(codec.CONTROL_ID, _control(codec.RigCommand.STOP))
    finally:
        bus.shutdown()
    return rec, missing


def profile_summary(frames: list[can.Message]) -> dict[str, dict[str, float]]:
    """Aggregate FwProfile frames per section: smallest min, sample-weighted mean, largest max
    (SysTick counts), samples and windows."""
    acc: dict[str, list[tuple[int, int, int, int]]] = {}
    for msg in frames:
        if msg.arbitration_id != codec.PROFILE_ID or len(msg.data) != codec.DLC:
            continue
        section, samples, lo, mean_x16, hi = codec.decode_profile(bytes(msg.data))
        if samples and section in tuple(codec.ProfileSection):
            acc.setdefault(codec.ProfileSection(section).name.lower(), []).append(
                (samples, lo, mean_x16, hi)
            )
    out: dict[str, dict[str, float]] = {}
    for name, rows in acc.items():
        n = sum(r[0] for r in rows)
        out[name] = {
            "windows": len(rows),
            "samples": n,
            "min": min(r[1] for r in rows),
            "mean": sum(r[0] * r[2] for r in rows) / n / 16,
            "max": max(r[3] for r in rows),
        }
    return out


def rig_command(port: int, rig_args: list[str]) -> list[str]:
    """``python -m rig.run`` on the target's SLCAN port."""
    return [sys.executable, "-m", "rig.run", "-i", "slcan", "-c", slcan_channel(port), *rig_args]


def rig_env() -> dict[str, str]:
    """This checkout's rig and firmware_model first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    return env


def run_pil(elf: Path, rig_args: list[str], port: int | None = None, icount: bool = False) -> int:
    """Bring the target up, run the rig against it, bring it down; the rig's exit status."""
    with qemu_target(elf, port, icount) as q:
        print(f"{PROG}: {QEMU} pid {q.proc.pid} on 127.0.0.1:{q.port}", file=sys.stderr, flush=True)
        rig = subprocess.Popen(rig_command(q.port, rig_args), cwd=REPO, env=rig_env())

        def forward(signum: int, _frame: FrameType | None) -> None:
            with contextlib.suppress(ProcessLookupError):
                rig.send_signal(signum)

        old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            rc = rig.wait()
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            if rig.poll() is None:
                rig.kill()
                rig.wait()
        if q.proc.poll() is not None:
            print(f"{PROG}: {QEMU} died during the run: {q.stderr()}", file=sys.stderr)
            return rc or 1
    return rc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        epilog="Every other argument goes to python -m rig.run.",
    )
    p.add_argument("--elf", type=Path, help=f"image to run (default: build {ELF_NAME})")
    p.add_argument("--build", type=Path, help="build directory (default: a temporary one)")
    p.add_argument("--port", type=int, help="TCP port for the SLCAN UART (default: a free one)")
    p.add_argument("--icount", action="store_true", help="-icount shift=0 (cycle profile)")
    return p


def main(argv: list[str] | None = None) -> int:
    args, rig_args = build_parser().parse_known_args(argv)
    if rig_args[:1] == ["--"]:
        rig_args = rig_args[1:]
    try:
        if args.elf is not None:
            return run_pil(args.elf, rig_args, args.port, args.icount)
        if args.build is not None:
            return run_pil(build_image(args.build), rig_args, args.port, args.icount)
        with tempfile.TemporaryDirectory(prefix="tlfm-pil-") as tmp:
            return run_pil(build_image(Path(tmp)), rig_args, args.port, args.icount)
    except PilError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
