"""The rig's python-can buses: opening one, and the wrappers a node's bus may wear.

`open_bus` opens any python-can interface, turning every failure into one
`rig.hil.bus_errors.BusOpenError` line. `NoEchoBus` keeps a node from hearing its
own frames (udp_multicast loops them back). `FaultyBus` wraps any python-can bus and
damages the frames through it, as a `rig.hil.fault_spec.FaultSpec` says: drops,
duplicates, single-bit corruption, fixed and jittered latency, reordering and
outages; a babbling node adds frames to its receive path.

`FaultyBus` holds no fault logic of its own: it feeds the fault model in tick time
(`rig.hil.fault_model`: a `FaultLane` per direction, a `Babbler`) and delivers what
the model returns. Each ``send`` and each receive call reads the clock and steps the
model at that time ("pumps"): the held frames due by then go to the inner bus (the
send lane's) or to this node's receive path (the receive lane's), then the babble due
by then, then the frame sent goes through the send lane. A frame the inner bus
delivers goes through the receive lane at the time it counts as sent (`tap_rx`): with
a peer elsewhere (``rx_stream``) that lane damages it as the peer's own wrapper would;
otherwise it only cuts it inside an outage, so outages cut both directions even when
only one node's bus is wrapped. The babble (``babble_id``, one frame every
``1 / babble_hz`` s of the clock from the wrapper's creation) comes before the inner
bus's frames.

Time is whatever the injected ``clock`` says: simulated time (tick * 1 ms) in
lock-step, so a tick is one instant and what the model delivers at tick n depends only
on the frames sent up to tick n, however the loops split their calls; a 2 ms delay
lands exactly two ticks later on every run. In real time, ``time.monotonic`` offsets:
a held frame leaves at the first send or receive call of its node after its due time
(within one 1 kHz tick).

Randomness (`rig.hil.fault_model.stream_seed`): the plant's wrapper (stream 0) and the
firmware's (stream 1) draw different, reproducible streams.
"""

__all__ = [
    "UDP_RCVBUF",
    "VIRTUAL_CHANNEL",
    "FaultyBus",
    "NoEchoBus",
    "open_bus",
]

import contextlib
import gc
import logging
import math
import socket
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import can

from firmware_model import codec
from rig.hil.bus_errors import (
    DRIVERS,
    BusOpenError,
    driver_precheck,
    from_os_error,
    hold_can_logs,
    missing_driver,
    socketcan_precheck,
)
from rig.hil.can_internals import udp_socket
from rig.hil.fault_model import CLOCK_EPS_S, Babbler, Delivered, FaultLane, Frame, Injection
from rig.hil.fault_spec import FAULT_KINDS, FaultSpec

_wait_clock: Callable[[], float] = time.monotonic  # recv's timeout arithmetic (tests: a fake)
_E2E_IDS = frozenset((codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID))
_E2E_KINDS = frozenset(("drop", "corrupt", "duplicate"))  # `injected_e2e`: what E2E can catch
VIRTUAL_CHANNEL = "tlfm"
UDP_RCVBUF = 4 << 20  # bytes: a udp_multicast socket's receive buffer, asked for


def _bus_kwargs(
    interface: str, channel: str | None, bitrate: int | None, extra: Mapping[str, Any]
) -> dict[str, Any]:
    if interface not in can.interfaces.VALID_INTERFACES:
        known = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
        raise BusOpenError(f"unknown interface {interface!r}; python-can knows: {known}")
    if interface != "virtual" and not channel:
        raise BusOpenError(
            f"interface {interface} needs a channel: give -c/--channel (e.g. can0, PCAN_USBBUS1)"
        )
    kwargs: dict[str, Any] = {"receive_own_messages": False}
    if bitrate is not None and interface not in ("virtual", "socketcan"):
        kwargs["bitrate"] = bitrate  # socketcan takes its bitrate from `ip link`
    if interface == "slcan":
        # python-can sleeps 2 s after opening the port by default (for boards that reset on
        # open); an SLCAN device that is ready when its port is (a USB CDC adapter, the
        # emulated target's TCP socket) needs none.
        kwargs["sleep_after_open"] = 0.0
    if interface == "socketcan":
        socketcan_precheck(str(channel))
    driver_precheck(interface)
    kwargs.update(extra)  # --bus-kwargs: the driver's own options, as given
    return kwargs


def _widen_receive_buffer(bus: can.BusABC) -> None:
    """Ask for `UDP_RCVBUF` bytes of receive buffer (the kernel caps it at
    ``net.core.rmem_max``). Every node on a group reads every frame, its own too; the
    default (~200 kB, a few hundred datagrams, some 60 ms of a 1 kHz run with DAQ) is
    full after a short pause of a loaded process, and what comes then is dropped: an XCP
    command so lost costs its master a timeout, and pyxcp, while DTOs flow, a hang. A
    larger buffer turns such a pause into frames read late."""
    sock = udp_socket(bus)
    if sock is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF)


def _open(
    interface: str, channel: str | None, bitrate: int | None, extra: Mapping[str, Any]
) -> can.BusABC:
    kwargs = _bus_kwargs(interface, channel, bitrate, extra)
    if interface == "virtual":
        channel = channel or VIRTUAL_CHANNEL
    err: BusOpenError
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
        if interface == "udp_multicast":
            _widen_receive_buffer(bus)
            return NoEchoBus(bus)
        return bus
    except OSError as e:
        err = from_os_error(e, interface, channel)
    except ImportError as e:  # neovi: python-ics
        err = missing_driver(interface, e)
    except NameError as e:  # kvaser without CANlib, when driver_precheck could not tell
        if interface not in DRIVERS:
            raise
        err = missing_driver(interface, e)
    except can.CanInterfaceNotImplementedError as e:
        err = BusOpenError(f"interface {interface}: {e} (is its driver/library installed?)")
    except (can.CanError, ValueError, TypeError) as e:
        err = BusOpenError(f"interface {interface} channel {channel}: {e}")
    # Raised outside the handler, so it carries no context: the half-built bus in the
    # failed constructor's frames is freed here, while its warnings are still held.
    gc.collect()
    raise err


class NoEchoBus(can.BusABC):
    """A bus that does not hear its own frames, as SocketCAN and python-can's virtual bus
    do not by default.

    python-can's ``udp_multicast`` loops every frame back to its sender (its
    ``receive_own_messages=False`` is not implemented), so a node would log each frame it
    sent twice and take its own sensor or torque frames for another node's. Each frame
    sent is remembered until it comes back (at most ``ECHO_WINDOW`` of them), and the
    first received frame equal to a remembered one is dropped as its echo; the ones sent
    before it whose echoes did not come are forgotten then (their echoes were lost).
    """

    ECHO_WINDOW = 4096

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self._pending: Counter[tuple[int, bool, bytes]] = Counter()
        self._order: deque[tuple[int, bool, bytes]] = deque()
        self.echoes = 0  # own frames dropped on receipt
        self.channel_info = inner.channel_info
        super().__init__(channel=inner.channel_info, can_filters=None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        key = (msg.arbitration_id, msg.is_extended_id, bytes(msg.data))
        self._pending[key] += 1
        self._order.append(key)
        if len(self._order) > self.ECHO_WINDOW:  # never came back: forget the oldest
            self._forget(self._order.popleft())

    def _forget(self, key: tuple[int, bool, bytes]) -> None:
        self._pending[key] -= 1
        if self._pending[key] <= 0:
            del self._pending[key]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        if msg is None:
            return None, False
        key = (msg.arbitration_id, msg.is_extended_id, bytes(msg.data))
        if key in self._pending:
            # Echoes come back in the order sent, so the frames remembered before this one
            # lost theirs (a full receive buffer): forget them. Kept, every later echo would
            # search past them (up to ECHO_WINDOW a frame: the CPU a loaded node lacks, so
            # it drops more), and a peer's frame equal to one would be taken for its echo.
            while (old := self._order.popleft()) != key:
                self._forget(old)
            self._forget(key)
            self.echoes += 1
            return None, False
        return msg, False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def open_bus(
    interface: str,
    channel: str | None,
    bitrate: int | None,
    extra: Mapping[str, Any] | None = None,
) -> can.BusABC:
    """Open a python-can bus, turning every failure into one clear BusOpenError line.

    ``extra``: further keyword arguments for ``can.Bus`` (``--bus-kwargs``), such as
    udp_multicast's ``port`` or a driver's ``fd``.

    python-can's log records during the open (import-time warnings about missing
    driver libraries, "was not properly shut down" from a half-built bus) are held:
    replayed if the bus opens, dropped if it does not, so a failure is one line.
    """
    with hold_can_logs() as held:
        bus = _open(interface, channel, bitrate, extra or {})
    for record in held.records:
        logging.getLogger(record.name).handle(record)
    return bus


def _copy(msg: can.Message, data: bytes | bytearray) -> can.Message:
    """A new Message like ``msg`` carrying ``data``: the caller's object is never touched."""
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        channel=msg.channel,
        dlc=msg.dlc,
        data=bytearray(data),
        is_fd=msg.is_fd,
        is_rx=msg.is_rx,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        check=False,
    )


def _frame(msg: can.Message, exempt: bool) -> Frame[can.Message]:
    return Frame(msg.arbitration_id, msg.is_extended_id, bytes(msg.data), exempt, msg)


def _babble_message(frame: Frame[Any]) -> can.Message:
    return can.Message(
        timestamp=time.time(),
        arbitration_id=frame.can_id,
        is_extended_id=False,
        data=frame.data,
        is_rx=True,
        check=False,
    )


def _cut(got: Delivered[can.Message]) -> bool:
    """The frame offered was lost to an outage (an offer's only outage injection)."""
    return bool(got.injected) and got.injected[0].kind == "outage"


class FaultyBus(can.BusABC):
    """A python-can bus that damages the frames through it, by the fault model of
    `rig.hil.fault_model` (see the module docstring).

    Parameters
    ----------
    inner : can.BusABC
        The bus to wrap (virtual, socketcan, pcan, ...). `shutdown` shuts it too.
    spec : FaultSpec
        The faults.
    clock : callable returning float
        Current time, s: simulated (``tick * 1e-3``) in lock-step, a
        ``time.monotonic`` offset in real time. Read on every send and receive.
    stream : int
        Selects this wrapper's random streams: give each wrapped node its own
        (plant 0, firmware 1).
    rx_stream : int or None
        The peer is elsewhere (another process, a board): its frames are damaged on
        receipt too, from the stream its own wrapper would draw in one process.
    rx_ids : frozenset of int or None
        With ``rx_stream``: the standard IDs the peer sends, the only received frames the
        receive lane damages or an outage cuts. None: every received frame.
    simulated : bool
        The clock is simulated (lock-step): it does not move while a receive waits, so
        a wait is never cut short to release held frames.
    exempt : callable or None
        Frames for which it returns True pass both ways untouched, draw nothing and
        ignore outages: the rig's own protocol
        (`rig.hil.lockstep_protocol.is_rig_protocol`: the end-of-tick marker, the answer
        to START), which is not the traffic under test.

    Attributes
    ----------
    injected : dict of str to int
        Faults applied so far, by kind (`FAULT_KINDS`): frames dropped,
        duplicate copies added, frames corrupted, frames held for delay,
        frames held back for reorder, frames lost to outages (either
        direction), babble frames received.
    corrupted : list of (int, bytes, bytes)
        ``(arbitration_id, original data, corrupted data)`` of every
        corrupted frame, in order.
    frames_offered : int
        Frames passed to ``send``.
    raw_rx_ids : collections.Counter of int
        Frames the inner bus delivered, by arbitration ID, before any fault touched
        them (outage losses included): what the peer actually sent.

    `paused` and `tap_rx` (`rig.hil.port.FaultControl`) are how a loop pauses the faults
    for the start-up handshake and sees the peer's answers before any fault.
    """

    def __init__(
        self,
        inner: can.BusABC,
        spec: FaultSpec,
        clock: Callable[[], float],
        stream: int = 0,
        rx_stream: int | None = None,
        rx_ids: frozenset[int] | None = None,
        simulated: bool = False,
        exempt: Callable[[can.Message], bool] | None = None,
    ) -> None:
        self.inner = inner
        self.simulated = simulated
        self.spec = spec
        self.clock = clock
        self.stream = stream
        self.injected: dict[str, int] = dict.fromkeys(FAULT_KINDS, 0)
        # The same, for the E2E-protected 1 kHz frames only: the receivers can catch these;
        # FwStatus and RigControl carry no CRC or counter.
        self.injected_e2e: dict[str, int] = dict.fromkeys(FAULT_KINDS, 0)
        self.corrupted: list[tuple[int, bytes, bytes]] = []
        self.frames_offered = 0
        self.raw_rx_ids: Counter[int] = Counter()
        self.rx_ids = rx_ids if rx_stream is not None else None
        self._exempt = exempt
        self._rx_clock = clock  # when a received frame counts as sent: `tap_rx`
        self._rx_tap: Callable[[can.Message], None] | None = None
        self._paused = False
        self._rx: deque[can.Message] = deque()  # frames ready to be received
        self._tx: FaultLane[can.Message] = FaultLane(spec, stream)
        # A peer elsewhere (another process, a board): its frames are damaged on receipt,
        # drawing from the stream its own FaultyBus would have used in one process. A peer
        # in this process damaged them itself: receiving only cuts them in an outage, so
        # outages cut both directions even when only one node's bus is wrapped.
        self._rx_damages = rx_stream is not None
        self._rx_lane: FaultLane[can.Message] = (
            FaultLane(spec, rx_stream)
            if rx_stream is not None
            else FaultLane(FaultSpec(outages=spec.outages), stream)
        )
        self._rx_passes = self._rx_lane.passes_all  # no outage, no receive lane: no model
        self._babbler = Babbler(spec, stream, clock())
        self.channel_info = f"faulty({inner.channel_info})"
        super().__init__(channel=inner.channel_info, can_filters=None)

    @property
    def pending(self) -> int:
        """Frames held for delay or reorder, not yet delivered."""
        return self._tx.pending + self._rx_lane.pending

    def _count(self, injected: tuple[Injection[Any], ...]) -> None:
        for inj in injected:
            kind = inj.kind
            frame = inj.frame
            self.injected[kind] += 1
            if kind in _E2E_KINDS:
                self.injected_e2e[kind] += frame.can_id in _E2E_IDS and not frame.extended
            if kind == "corrupt":
                self.corrupted.append((frame.can_id, frame.data, inj.damaged))

    def _send_out(self, got: Delivered[can.Message], timeout: float | None) -> None:
        if got.injected:
            self._count(got.injected)
        for frame in got.frames:
            assert frame.tag is not None  # a lane delivers only the frames it was given
            self.inner.send(frame.tag if frame.exempt else _copy(frame.tag, frame.data), timeout)

    def _take_in(self, got: Delivered[Any]) -> None:
        """Frames for this node's receive path: the receive lane's, the babbler's."""
        if got.injected:
            self._count(got.injected)
        for frame in got.frames:
            msg = frame.tag
            if msg is None:
                self._rx.append(_babble_message(frame))
            elif self._rx_damages and not frame.exempt:
                self._rx.append(_copy(msg, frame.data))
            else:
                self._rx.append(msg)

    def pump(self) -> None:
        """Release the frames due by now and make the babble due by now (send and recv do)."""
        self._pump(self.clock(), None)

    def _pump(self, now: float, timeout: float | None) -> None:
        due = now + CLOCK_EPS_S  # what the model releases: asked only when something is due
        if self._tx.next_due <= due:
            self._send_out(self._tx.release(now), timeout)
        if self._rx_lane.next_due <= due:
            self._take_in(self._rx_lane.release(now))
        if self._babbler.due <= due:
            self._take_in(self._babbler.step(now))

    def _rx_exempt(self, msg: can.Message) -> bool:
        # The rig's own frames, and with a receive lane everything but the peer's frames:
        # our own echoes (udp_multicast loops them back) and other nodes' frames pass.
        if self._exempt is not None and self._exempt(msg):
            return True
        rx_ids = self.rx_ids
        return rx_ids is not None and (msg.arbitration_id not in rx_ids or msg.is_extended_id)

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """While in this context every frame passes untouched (the start-up handshake:
        the faults begin with tick 0, whenever the peer joins)."""
        self._paused = True
        try:
            yield
        finally:
            self._paused = False

    def tap_rx(self, tap: Callable[[can.Message], None], sent_at: Callable[[], float]) -> bool:
        """Call ``tap`` with every frame the inner bus delivers, before any fault touches
        it, and count a received frame as sent at ``sent_at()`` for outages and the
        receive lane (lock-step across processes: the tick the firmware answered, however
        late the link delivers it). Returns True: this bus taps its frames."""
        self._rx_tap = tap
        self._rx_clock = sent_at
        return True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._paused:
            self.inner.send(msg, timeout)
            return
        frame = _frame(msg, self._exempt is not None and self._exempt(msg))
        now = self.clock()
        if not frame.exempt:  # an exempt frame releases nothing: it is not traffic
            self._pump(now, timeout)
            self.frames_offered += 1
        self._send_out(self._tx.offer(now, frame), timeout)

    def _next_due(self) -> float:
        return min(self._tx.next_due, self._rx_lane.next_due, self._babbler.due)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        now = self.clock()
        self._pump(now, None)
        if self._rx:
            return self._rx.popleft(), False
        # Wait no longer than the next due frame or babble, so a blocking recv still pumps;
        # BusABC.recv calls again with the time left. Simulated time stands still meanwhile.
        due = math.inf if self.simulated else self._next_due()
        wait = timeout
        if due != math.inf:
            left = max(due - now, 0.0)
            wait = left if wait is None else min(wait, left)
        msg = self.inner.recv(wait)
        while msg is not None:
            self.raw_rx_ids[msg.arbitration_id] += 1
            if self._rx_tap is not None:
                self._rx_tap(msg)
            if self._paused or self._rx_passes:
                return msg, False
            got = self._rx_lane.offer(self._rx_clock(), _frame(msg, self._rx_exempt(msg)))
            if not _cut(got):
                self._take_in(got)
                break
            self._count(got.injected)
            msg = self.inner.recv(0)  # lost to an outage: the next one, if any is waiting
        return (self._rx.popleft() if self._rx else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As ``BusABC.recv``, but a frame the faults consumed (dropped, held, lost to an
        outage) also ends the wait, with None: a caller waiting for the peer's answer
        sees at once that it came (``raw_rx_ids``) instead of waiting out ``timeout``."""
        # BusABC.recv's loop (no filters here).
        start = _wait_clock()
        left = timeout
        while True:
            seen = self.raw_rx_ids.total()
            msg, _ = self._recv_internal(left)
            if msg is not None or self.raw_rx_ids.total() != seen:
                return msg
            if timeout is not None:
                left = timeout - (_wait_clock() - start)
                if left <= 0:
                    return None

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()
