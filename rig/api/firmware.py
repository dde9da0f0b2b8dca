"""What the rig runs against: the Python firmware model, a firmware process the run
starts and stops (a command line, the C SIL node), or a board already on a named bus."""

__all__ = ["Board", "FirmwareCommand", "FirmwareEnd", "PythonFirmware", "Target", "sil_node"]

import select
import shutil
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from rig.api.scenario import SetupError
from rig.native.twin import C_DIR, CTwinError, cached_library

SIL_NODE = "sil_node"  # firmware_model/c/sil_node.c: the C twin behind a SocketCAN socket


@dataclass(frozen=True)
class PythonFirmware:
    """The firmware model (``firmware_model.fw_node``): in this process on python-can's
    ``virtual`` bus, in a child process on any other bus (``rig.run --role both``)."""

    def bus(self) -> dict[str, Any]:
        return {"run.role": "both"}


@dataclass(frozen=True)
class Board:
    """A firmware already on a bus (a board behind an adapter, a node started elsewhere):
    the rig is the plant (``rig.run --role plant``) and starts nothing.

    Parameters
    ----------
    interface, channel : str or None
        The python-can bus the board is on (None: the scenario's).
    bitrate : int or None
        Bus bit rate, bit/s (None: the scenario's).
    """

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None

    def bus(self) -> dict[str, Any]:
        given = {
            "bus.interface": self.interface, "bus.channel": self.channel,
            "bus.bitrate": self.bitrate,
        }  # fmt: skip
        return {"run.role": "plant", **{k: v for k, v in given.items() if v is not None}}


@dataclass(frozen=True)
class FirmwareEnd:
    """How a started firmware process ended: its exit code and what it printed."""

    returncode: int | None
    stdout: str
    stderr: str


@dataclass(frozen=True)
class FirmwareCommand:
    """A firmware process the run starts before the plant and stops after it.

    Parameters
    ----------
    argv : tuple of str
        The command line (the firmware speaks the rig's lock-step protocol on the bus).
    interface, channel : str or None
        The bus the process is on (None: the scenario's).
    ready_line : str or None
        The line the process prints on stdout once it listens (None: do not wait).
    ready_timeout, stop_timeout : float
        How long to wait for the ready line, and for the process to end after the run, s.
    """

    argv: tuple[str, ...]
    interface: str | None = None
    channel: str | None = None
    ready_line: str | None = "ready"
    ready_timeout: float = 60.0
    stop_timeout: float = 30.0

    def bus(self) -> dict[str, Any]:
        return Board(self.interface, self.channel).bus()

    def start(self) -> "_Process":
        try:
            proc = subprocess.Popen(
                list(self.argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
        except OSError as e:
            raise SetupError(f"firmware command {self.argv[0]}: cannot start it ({e})") from None
        p = _Process(proc, self.argv[0], self.stop_timeout)
        if self.ready_line is not None:
            p.wait_ready(self.ready_line, self.ready_timeout)
        p.drain()
        return p


class _Process:
    """A started firmware process: its output read in the background, ended at the end."""

    def __init__(self, proc: subprocess.Popen[str], name: str, stop_timeout: float) -> None:
        self.proc = proc
        self.name = name
        self.stop_timeout = stop_timeout
        self.out: list[str] = []
        self.err: list[str] = []
        self._readers: list[threading.Thread] = []

    def wait_ready(self, line: str, timeout: float) -> None:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        first = self.proc.stdout.readline() if ready else ""
        if first.strip() != line:
            end = self.end(grace_s=2.0)
            raise SetupError(
                f"firmware command {self.name}: no {line!r} line within {timeout:g} s "
                f"(it printed {first.strip()!r}, exit {end.returncode}: {end.stderr.strip()})"
            )
        self.out.append(first)

    def drain(self) -> None:
        for stream, into in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            t = threading.Thread(target=_read_all, args=(stream, into), daemon=True)
            t.start()
            self._readers.append(t)

    def end(self, grace_s: float | None = None) -> FirmwareEnd:
        """Wait for the process to end (the plant's STOP ends it; ``grace_s``, default
        the stop timeout), else kill it."""
        try:
            self.proc.wait(self.stop_timeout if grace_s is None else grace_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if not self._readers:
            self.drain()
        for t in self._readers:
            t.join(5)
        return FirmwareEnd(self.proc.returncode, "".join(self.out), "".join(self.err))


def _read_all(stream: IO[str] | None, into: list[str]) -> None:
    if stream is not None:
        into.extend(stream)


Target = PythonFirmware | Board | FirmwareCommand


def sil_node(channel: str = "vcan0", start_timeout: float = 600.0) -> FirmwareCommand:
    """The C twin's SIL node (``firmware_model/c/sil_node.c``) on SocketCAN ``channel``,
    built with the C directory's Makefile into the C twin's cache on first use.

    Raises
    ------
    SetupError
        No C compiler or ``make``, or the build failed.
    """
    if shutil.which("make") is None or shutil.which("gcc") is None:
        raise SetupError("the SIL node needs gcc and make to build; install them")
    try:
        exe: Path = cached_library(C_DIR, library=SIL_NODE)
    except CTwinError as e:
        raise SetupError(str(e)) from None
    argv = (str(exe), channel, "--start-timeout", f"{start_timeout:g}")
    return FirmwareCommand(argv, interface="socketcan", channel=channel)
