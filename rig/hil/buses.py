"""The rig's python-can buses: opening one, and the wrappers a node's bus may wear.

`open_bus` opens any python-can interface, turning every failure into one
`rig.hil.bus_errors.BusOpenError` line. `NoEchoBus` keeps a node from hearing its
own frames (udp_multicast loops them back). `FaultyBus` wraps any python-can bus and
damages the frames through it, as a `rig.hil.fault_spec.FaultSpec` says: drops,
duplicates, single-bit corruption, fixed and jittered latency, reordering and
outages; a babbling node adds frames to its receive path.

Send path of a `FaultyBus`, in order, for every frame passed to ``send``::

    outage?  -> lost (kind "outage")
    drop?    -> lost (kind "drop")
    corrupt? -> one random data bit flipped (kind "corrupt", recorded in ``corrupted``)
    reorder  -> held back and sent right after the next frame (kind "reorder")
    delay    -> due = now + delay_s + U(0, jitter_s); held in a heap if due is later
                than now (kind "delay"), else sent at once
    duplicate? -> a second copy follows the first through reorder and delay

Held frames go to the inner bus when the clock has reached their due time,
checked ("pumped") on every ``send`` and every receive call; a frame due
inside an outage window is lost then. Jitter delays each frame on its own,
so it can swap frames sent closer together than the jitter.

Receive path: the babbling node's frames (``babble_id``, random 8-byte data,
one every ``1 / babble_hz`` s of the clock from the wrapper's creation) come
first, then the inner bus's frames; frames the inner bus delivers while the
clock is inside an outage are discarded, so outages cut both directions even
when only one node's bus is wrapped. No babble frame is made inside an outage.

Time is whatever the injected ``clock`` says: simulated time (tick * 1 ms) in
lock-step, so a 2 ms delay lands exactly two ticks later on every run;
``time.monotonic`` offsets in real time, where a held frame leaves at the
first send or receive call of its node after its due time (within one
1 kHz tick). Clock readings within `CLOCK_EPS_S` of a due time or a window
edge count as reaching it, so ``tick * 1e-3`` rounding never shifts a frame
by a tick.

Randomness: one `random.Random` for the send path and one for the babbler per
wrapper, seeded by SHA-256 of ``(spec.seed, stream, purpose)`` (no ``hash()``,
so reproducible across processes): the plant's wrapper (stream 0) and the
firmware's (stream 1) draw different, reproducible streams. The send path
draws only for the faults whose probability is non-zero, in the order above.
"""

__all__ = [
    "CLOCK_EPS_S",
    "VIRTUAL_CHANNEL",
    "FaultyBus",
    "NoEchoBus",
    "open_bus",
]

import contextlib
import gc
import hashlib
import heapq
import logging
import math
import random
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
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
from rig.hil.fault_spec import BABBLE_DLC, FAULT_KINDS, FaultSpec

CLOCK_EPS_S = 1e-9  # clock readings this close to a due time or window edge have reached it
_wait_clock: Callable[[], float] = time.monotonic  # recv's timeout arithmetic (tests: a fake)
_E2E_IDS = frozenset((codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID))
VIRTUAL_CHANNEL = "tlfm"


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


def _open(
    interface: str, channel: str | None, bitrate: int | None, extra: Mapping[str, Any]
) -> can.BusABC:
    kwargs = _bus_kwargs(interface, channel, bitrate, extra)
    if interface == "virtual":
        channel = channel or VIRTUAL_CHANNEL
    err: BusOpenError
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
        return NoEchoBus(bus) if interface == "udp_multicast" else bus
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
    first received frame equal to a remembered one is dropped as its echo.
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
            self._forget(key)
            self._order.remove(key)  # the oldest equal one: echoes come back in order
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


def _stream_seed(seed: int, stream: int, purpose: str) -> int:
    digest = hashlib.sha256(f"rig.faults:{seed}:{stream}:{purpose}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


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


@dataclass
class _Lane:
    """One direction through a FaultyBus: its random stream, its held frames, where they go."""

    rng: random.Random
    deliver: Callable[[can.Message, float | None], None]
    heap: list[tuple[float, int, can.Message]] = field(default_factory=list)  # (due s, order)
    held: can.Message | None = None  # reordered: waits for the next frame


class FaultyBus(can.BusABC):
    """A python-can bus that damages the frames sent through it (see the module docstring).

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
        self._tx_lane = _Lane(random.Random(_stream_seed(spec.seed, stream, "send")), self._out)
        # A peer elsewhere (another process, a board): its frames are damaged on receipt,
        # drawing from the stream its own FaultyBus would have used in one process.
        self._rx_lane = (
            None
            if rx_stream is None
            else _Lane(random.Random(_stream_seed(spec.seed, rx_stream, "send")), self._in)
        )
        self._babble_rng = random.Random(_stream_seed(spec.seed, stream, "babble"))
        self._windows = tuple((start, start + length) for start, length in spec.outages)
        self._order = 0
        self._babble_t0 = clock()
        self._babble_k = 1  # frame k is due at t0 + k / babble_hz
        self._babble_due = (
            self._babble_t0 + 1 / spec.babble_hz if spec.babble_id is not None else math.inf
        )
        self.channel_info = f"faulty({inner.channel_info})"
        super().__init__(channel=inner.channel_info, can_filters=None)

    def _out(self, msg: can.Message, timeout: float | None) -> None:
        self.inner.send(msg, timeout)

    def _in(self, msg: can.Message, _timeout: float | None) -> None:
        self._rx.append(msg)

    def _lanes(self) -> tuple["_Lane", ...]:
        return (self._tx_lane,) if self._rx_lane is None else (self._tx_lane, self._rx_lane)

    @property
    def pending(self) -> int:
        """Frames held for delay or reorder, not yet delivered."""
        return sum(len(lane.heap) + (lane.held is not None) for lane in self._lanes())

    def _in_outage(self, t: float) -> bool:
        return any(start - CLOCK_EPS_S <= t < end - CLOCK_EPS_S for start, end in self._windows)

    def pump(self) -> None:
        """Release the frames due by now and make the babble due by now (send and recv do)."""
        self._pump(self.clock(), None)

    def _pump(self, now: float, timeout: float | None) -> None:
        for lane in self._lanes():
            heap = lane.heap
            while heap and heap[0][0] <= now + CLOCK_EPS_S:
                due, _, msg = heapq.heappop(heap)
                if self._windows and self._in_outage(due):
                    self.injected["outage"] += 1
                else:
                    lane.deliver(msg, timeout)
        self._babble(now)

    def _babble(self, now: float) -> None:
        babble_id = self.spec.babble_id
        while babble_id is not None and self._babble_due <= now + CLOCK_EPS_S:
            t = self._babble_due
            self._babble_k += 1
            self._babble_due = self._babble_t0 + self._babble_k / self.spec.babble_hz
            if self._windows and self._in_outage(t):
                continue  # the bus is down: the babbler is not heard either
            self._rx.append(
                can.Message(
                    timestamp=time.time(),
                    arbitration_id=babble_id,
                    is_extended_id=False,
                    data=self._babble_rng.randbytes(BABBLE_DLC),
                    is_rx=True,
                    check=False,
                )
            )
            self.injected["babble"] += 1

    def _from_peer(self, msg: can.Message) -> bool:
        # With a receive lane, only the peer's frames are the traffic under test; our own
        # echoes (udp_multicast loops them back) and other nodes' frames pass as they are.
        return self.rx_ids is None or (msg.arbitration_id in self.rx_ids and not msg.is_extended_id)

    def _passes(self, msg: can.Message) -> bool:
        return self._paused or (self._exempt is not None and self._exempt(msg))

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
        if self._passes(msg):
            self.inner.send(msg, timeout)
            return
        now = self.clock()
        self._pump(now, timeout)
        self.frames_offered += 1
        if self._windows and self._in_outage(now):
            self.injected["outage"] += 1
            return
        self._damage(self._tx_lane, msg, now, timeout)

    def _damage(self, lane: "_Lane", msg: can.Message, now: float, timeout: float | None) -> None:
        """Drop, corrupt, duplicate, then reorder and delay one frame on its way."""
        spec = self.spec
        rng = lane.rng
        e2e = msg.arbitration_id in _E2E_IDS and not msg.is_extended_id
        if spec.drop and rng.random() < spec.drop:
            self.injected["drop"] += 1
            self.injected_e2e["drop"] += e2e
            return
        data: bytes | bytearray = msg.data
        if spec.corrupt and rng.random() < spec.corrupt and len(data):
            bit = rng.randrange(8 * len(data))
            bad = bytearray(data)
            bad[bit >> 3] ^= 1 << (bit & 7)
            self.corrupted.append((msg.arbitration_id, bytes(data), bytes(bad)))
            self.injected["corrupt"] += 1
            self.injected_e2e["corrupt"] += e2e
            data = bad
        self._reorder_stage(lane, _copy(msg, data), now, timeout)
        if spec.duplicate and rng.random() < spec.duplicate:
            self.injected["duplicate"] += 1
            self.injected_e2e["duplicate"] += e2e
            self._reorder_stage(lane, _copy(msg, data), now, timeout)

    def _reorder_stage(
        self, lane: "_Lane", msg: can.Message, now: float, timeout: float | None
    ) -> None:
        held = lane.held
        if held is not None:
            lane.held = None
            self._delay_stage(lane, msg, now, timeout)
            self._delay_stage(lane, held, now, timeout)
            return
        if self.spec.reorder and lane.rng.random() < self.spec.reorder:
            lane.held = msg
            self.injected["reorder"] += 1
            return
        self._delay_stage(lane, msg, now, timeout)

    def _delay_stage(
        self, lane: "_Lane", msg: can.Message, now: float, timeout: float | None
    ) -> None:
        due = now + self.spec.delay_s
        if self.spec.jitter_s:
            due += lane.rng.uniform(0, self.spec.jitter_s)
        if due > now + CLOCK_EPS_S:
            heapq.heappush(lane.heap, (due, self._order, msg))
            self._order += 1
            self.injected["delay"] += 1
        else:
            lane.deliver(msg, timeout)

    def _next_due(self) -> float:
        heads = [lane.heap[0][0] for lane in self._lanes() if lane.heap]
        return min([*heads, self._babble_due])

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
            if self._passes(msg) or not self._from_peer(msg):
                return msg, False
            if not (self._windows and self._in_outage(self._rx_clock())):
                break
            self.injected["outage"] += 1
            msg = self.inner.recv(0)
        if msg is not None and self._rx_lane is not None:
            self._damage(self._rx_lane, msg, self._rx_clock(), None)
            msg = self._rx.popleft() if self._rx else None
        return msg, False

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
