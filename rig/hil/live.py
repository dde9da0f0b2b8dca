"""The live view: every frame of the rig's bus republished on python-can's ``udp_multicast``
(``rig.run --live``), and optionally the trace rows as JSON over UDP for PlotJuggler
(``--plotjuggler HOST:PORT``).

Watch from another terminal with ``python -m can.viewer -i udp_multicast`` or
``cantools monitor -b udp_multicast dbc/tlfm.dbc`` (``-c GROUP`` and ``port=``
as given to ``--live`` and ``--live-port``).

The rig never waits for the view: `LiveTee` is a ``can.Listener`` beside the run's log
on the plant's (or the firmware's) `Port`, which sees every frame sent and received on
the bus once; it packs each frame into a record and writes the records, 32 at a time,
into a non-blocking pipe to a process of its own that sends them. A full pipe drops the
records and counts them; a send that fails is counted and the view goes on. The
PlotJuggler rows (1 kHz, small) go through a bounded queue to a thread. Nothing here
touches a frame, a node or the trace.
"""

__all__ = [
    "LIVE_DEFAULT_GROUP",
    "LIVE_PORT",
    "QUEUE_FRAMES",
    "FramePipe",
    "LiveError",
    "LiveTee",
    "LiveView",
    "PlotJugglerSink",
    "Tee",
    "check_group",
    "parse_host_port",
    "tee",
]

import contextlib
import importlib.util
import ipaddress
import json
import os
import queue
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from typing import IO, Any, Generic, TypeVar, cast

import can

from firmware_model.formats import U_LSB_NM
from rig.analysis.trace import TRACE_COLUMNS

# python-can's udp_multicast defaults (UdpMulticastBus): what can.viewer listens on.
LIVE_DEFAULT_GROUP = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"
LIVE_PORT = 43113
QUEUE_FRAMES = 4096  # PlotJuggler rows waiting for its thread: 4 s of the 1 kHz trace
_STOP = object()
_T = TypeVar("_T")


class LiveError(Exception):
    """The live view cannot start (a bad group, msgpack missing): exit 2."""


class _Sender(Generic[_T]):
    """A bounded queue and the daemon thread that empties it through ``send``.

    `offer` never blocks: a full queue drops the item and counts it. ``send`` runs in
    the thread only; what it raises (OSError, can.CanError) is counted, never raised.
    """

    def __init__(self, name: str, send: Callable[[_T], None], size: int) -> None:
        self._send = send
        self._q: queue.Queue[Any] = queue.Queue(maxsize=size)
        self.sent = 0
        self.dropped = 0
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item: _T) -> None:
        try:
            self._q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while (item := self._q.get()) is not _STOP:
            try:
                self._send(item)
                self.sent += 1
            except (OSError, can.CanError):
                self.errors += 1

    def stop(self, timeout: float = 2.0) -> None:
        """Send what is queued (for at most ``timeout`` s), then end the thread."""
        while self._thread.is_alive():
            try:
                self._q.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join(timeout)

    def stats(self) -> dict[str, int]:
        return {"sent": self.sent, "dropped": self.dropped, "errors": self.errors}


def check_group(group: str) -> None:
    """Refuse a group that is not a multicast address (`LiveError`)."""
    try:
        ok = ipaddress.ip_address(group).is_multicast
    except ValueError:
        ok = False
    if not ok:
        raise LiveError(
            f"--live {group}: not a multicast group; give an IPv4 address in 224.0.0.0/4 "
            "(e.g. 239.74.163.2) or an IPv6 one in ff00::/8, or no GROUP for python-can's default"
        )


_RECORD = struct.Struct("<dIBB8s")  # timestamp s, ID, flags, DLC, data (zero-padded)
_FLUSH_FRAMES = 32  # 32 records (704 B) a write: below PIPE_BUF, so a write is all or nothing
_EXT, _REMOTE, _ERROR, _RX = 1, 2, 4, 8
READY_TIMEOUT_S = 10.0  # how long the view process may take to open its bus


class FramePipe:
    """The rig's side of the view: frames packed into records and written, a few at a
    time, into a non-blocking pipe. A full pipe (the view fell behind) or a closed one
    drops the records of that write; nothing waits."""

    def __init__(self, fd: int) -> None:
        os.set_blocking(fd, False)
        self.fd = fd
        self.buf = bytearray()
        self.pending = 0
        self.frames = 0  # every frame offered
        self.written = 0
        self.dropped = 0
        self.skipped = 0  # frames a record cannot carry (CAN FD, more than 8 bytes)
        self.broken = False

    def put(self, msg: can.Message) -> None:
        self.frames += 1
        data = msg.data
        if msg.is_fd or len(data) > 8:
            self.skipped += 1
            return
        flags = (
            _EXT * msg.is_extended_id
            | _REMOTE * msg.is_remote_frame
            | _ERROR * msg.is_error_frame
            | _RX * msg.is_rx
        )
        self.buf += _RECORD.pack(msg.timestamp, msg.arbitration_id, flags, msg.dlc, bytes(data))
        self.pending += 1
        if self.pending >= _FLUSH_FRAMES:
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        ok = False
        if not self.broken:
            try:
                ok = os.write(self.fd, self.buf) == len(self.buf)
            except BlockingIOError:
                pass
            except OSError:  # EPIPE: the view process is gone
                self.broken = True
        if ok:
            self.written += self.pending
        else:
            self.dropped += self.pending
        self.buf.clear()
        self.pending = 0


def _records(chunk: bytes) -> tuple[list[can.Message], bytes]:
    """The whole records at the start of ``chunk`` as messages, and what is left over."""
    n = len(chunk) // _RECORD.size * _RECORD.size
    out = []
    for ts, can_id, flags, dlc, data in _RECORD.iter_unpack(chunk[:n]):
        out.append(
            can.Message(
                timestamp=ts,
                arbitration_id=can_id,
                is_extended_id=bool(flags & _EXT),
                is_remote_frame=bool(flags & _REMOTE),
                is_error_frame=bool(flags & _ERROR),
                is_rx=bool(flags & _RX),
                dlc=dlc,
                data=data[: min(dlc, 8)],
                check=False,
            )
        )
    return out, chunk[n:]


class LiveTee(can.Listener):
    """Republishes every frame it is given on a ``udp_multicast`` bus, never blocking.

    The sending is another process's (``python -m rig.hil.live GROUP PORT``): packing and
    sending 3,000 frames a second (45,000 in lock-step) in a thread of the rig's would
    take the GIL from its loop. The rig writes records into a non-blocking pipe
    (`FramePipe`, about a microsecond a frame); the view process reads them, sends each
    on its bus and, at the end of its input, reports what it sent.

    Parameters
    ----------
    group : str
        The multicast group (python-can's ``channel``; `LIVE_DEFAULT_GROUP` is its default).
    port : int
        The UDP port.
    """

    def __init__(self, group: str = LIVE_DEFAULT_GROUP, port: int = LIVE_PORT) -> None:
        check_group(group)
        if importlib.util.find_spec("msgpack") is None:
            raise LiveError("--live: python-can's udp_multicast needs msgpack; pip install msgpack")
        self.group = group
        self.port = port
        self._err: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115 (closed by stop)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "rig.hil.live", group, str(port)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._err,
        )
        self._out = cast(IO[bytes], self.proc.stdout)  # both pipes, as asked
        if self._line(READY_TIMEOUT_S) != "ready":
            why = self._stop_process() or "no ready line"
            raise LiveError(f"--live {group} --live-port {port}: the view did not start: {why}")
        self.pipe = FramePipe(cast(IO[bytes], self.proc.stdin).fileno())
        self.child: dict[str, int] = {}

    def _line(self, timeout: float) -> str:
        ready, _, _ = select.select([self._out], [], [], timeout)
        return self._out.readline().decode(errors="replace").strip() if ready else ""

    def on_message_received(self, msg: can.Message) -> None:
        # The rig's frames are not changed after they are sent or received.
        self.pipe.put(msg)

    def _stop_process(self) -> str:
        """End the view process (EOF on its input); return its last stderr line."""
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        try:
            self.proc.wait(READY_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._err.seek(0)
        lines = self._err.read().decode(errors="replace").strip().splitlines()
        self._err.close()
        return lines[-1] if lines else ""

    def stop(self) -> None:
        """Send what is left, let the view process finish and collect its counts. Once."""
        if self._err.closed:
            return
        self.pipe.flush()
        self._stop_process()
        with contextlib.suppress(ValueError):
            self.child = json.loads(self._out.read().decode() or "{}")
        self._out.close()

    def stats(self) -> dict[str, Any]:
        """Frames offered, dropped by the rig (the view fell behind), sent by the view,
        and failed (not sendable, or a send that failed)."""
        p = self.pipe
        return {
            "group": self.group,
            "port": self.port,
            "frames": p.frames,
            "dropped": p.dropped,
            "sent": self.child.get("sent", 0),
            "errors": p.skipped + self.child.get("errors", 0),
        }


def _view_main(argv: Sequence[str]) -> int:
    """The view process: records on stdin, frames on the bus, counts on stdout."""
    # Ctrl-C reaches the whole process group: the rig stops, then closes our input, and
    # we end there, having sent what it wrote.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    group, port = argv[0], int(argv[1])
    bus = can.Bus(interface="udp_multicast", channel=group, port=port)
    print("ready", flush=True)
    sent = errors = 0
    rest = b""
    try:
        while chunk := os.read(sys.stdin.fileno(), 65536):
            msgs, rest = _records(rest + chunk)
            for msg in msgs:
                try:
                    bus.send(msg)
                    sent += 1
                except can.CanError:
                    errors += 1
    finally:
        bus.shutdown()
    print(json.dumps({"sent": sent, "errors": errors}), flush=True)
    return 0


class Tee(can.Listener):
    """Hands each frame to several listeners, in order (the log first: its write errors
    stop the run as before)."""

    def __init__(self, listeners: Sequence[can.Listener]) -> None:
        self.listeners = tuple(listeners)

    def on_message_received(self, msg: can.Message) -> None:
        for listener in self.listeners:
            listener.on_message_received(msg)


def tee(*listeners: can.Listener | None) -> can.Listener | None:
    """One listener for a Port from those given (None when none is)."""
    present = [x for x in listeners if x is not None]
    if len(present) <= 1:
        return present[0] if present else None
    return Tee(present)


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) as (host, port); ValueError naming the form."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r}: give HOST:PORT, e.g. 127.0.0.1:9870")
    return host, int(port)


class PlotJugglerSink:
    """A `rig.hil.recorder.RowSink`: each trace row as one JSON object in a UDP datagram, for
    PlotJuggler's UDP server with its JSON parser (timestamp field ``t``, s).

    The row is queued (never blocking; dropped when the queue is full) and a thread
    formats and sends it; the keys are `rig.analysis.trace.TRACE_COLUMNS` plus the raw
    sensor and torque values under ``raw``.
    """

    def __init__(self, host: str, port: int, dt: float) -> None:
        try:
            info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except OSError as e:
            raise LiveError(f"--plotjuggler {host}:{port}: {e.strerror or e}") from None
        self.sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self.dest = info[4]
        self.host, self.port = host, port
        self.dt = dt
        self.ticks = 0
        self._sender = _Sender[tuple[int, Sequence[float], Sequence[int]]](
            "plotjuggler", self._send, QUEUE_FRAMES
        )

    def row(self, x: Sequence[float], raw: Sequence[int]) -> None:
        self._sender.offer((self.ticks, x, raw))
        self.ticks += 1

    def _send(self, item: tuple[int, Sequence[float], Sequence[int]]) -> None:
        n, x, raw = item
        values = [n, (n + 1) * self.dt, *x, raw[6] * U_LSB_NM, raw[7] * U_LSB_NM]
        doc: dict[str, Any] = dict(zip(TRACE_COLUMNS, values, strict=True))
        doc["raw"] = list(raw)
        self.sock.sendto(json.dumps(doc).encode(), self.dest)

    def stop(self) -> None:
        self._sender.stop()
        with contextlib.suppress(OSError):
            self.sock.close()

    def stats(self) -> dict[str, Any]:
        return {"to": f"{self.host}:{self.port}", **self._sender.stats()}


class LiveView:
    """The run's live outputs: the frame tee (``--live``) and the row stream
    (``--plotjuggler``), either or both; `listener` and `sinks` plug into the run's
    `Port` and `Recorder`."""

    def __init__(self, tee_: LiveTee | None, plotjuggler: PlotJugglerSink | None) -> None:
        self.tee = tee_
        self.plotjuggler = plotjuggler

    @classmethod
    def open(cls, group: str | None, port: int, plotjuggler: str | None, dt: float) -> "LiveView":
        """Open what is asked for; a `LiveError` (nothing left open) names the problem."""
        pj = None
        if plotjuggler is not None:
            host, pj_port = parse_host_port(plotjuggler)
            pj = PlotJugglerSink(host, pj_port, dt)
        try:
            return cls(None if group is None else LiveTee(group, port), pj)
        except LiveError:
            if pj is not None:
                pj.stop()
            raise

    @property
    def listener(self) -> can.Listener | None:
        return self.tee

    @property
    def sinks(self) -> tuple[PlotJugglerSink, ...]:
        return () if self.plotjuggler is None else (self.plotjuggler,)

    def stop(self) -> None:
        for part in (self.tee, self.plotjuggler):
            if part is not None:
                part.stop()

    def stats(self) -> dict[str, Any]:
        """The metrics' ``live`` section: frames and rows sent, dropped and failed."""
        out: dict[str, Any] = {}
        if self.tee is not None:
            out["udp_multicast"] = self.tee.stats()
        if self.plotjuggler is not None:
            out["plotjuggler"] = self.plotjuggler.stats()
        return out


if __name__ == "__main__":
    sys.exit(_view_main(sys.argv[1:]))
