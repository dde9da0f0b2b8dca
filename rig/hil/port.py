"""One node's side of a python-can bus (`Port`), and the message that crosses it fast.

`Port` sends and receives a node's frames, counts them and their bits, stamps them
with the run's clock and hands them to the log. On python-can's own virtual bus in
this process it fills the channel's queues and takes waiting frames itself (what
``VirtualBus.send`` and ``recv`` do, without the generic deep copy); every other bus
is asked through its own ``send`` and ``recv`` (python-can's internals are reached
through `rig.hil.can_internals`, and without them every bus is asked). `TxMessage` is
a ``can.Message`` that is built and copied field by field. ``Port.faults`` is how a loop
pauses and taps the faults of a `rig.hil.buses.FaultyBus` (`FaultControl`), and the
same do-nothing methods on any other bus (`NoFaults`).
"""

__all__ = ["FaultControl", "NoFaults", "Port", "TxMessage"]

import contextlib
import time
from collections import deque
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import can
from can.typechecking import Channel

from rig.hil.can_internals import plain_virtual, virtual_bus, virtual_send, waiting_frames

# Message's slots whose values a copy shares (numbers, flags, the channel's name): all but
# the data, which a copy gets its own of.
_SHARED_SLOTS = tuple(s for s in can.Message.__slots__ if s not in ("__weakref__", "data"))


class TxMessage(can.Message):
    """A ``can.Message`` that copies itself in ~1 us instead of ~6.

    python-can's virtual bus deep-copies every sent message once per receiver;
    ``Message.__deepcopy__`` re-runs the checked constructor and deep-copies
    the data through the generic ``copy`` machinery, which was a third of a
    rig tick. The copy is just as deep here (fresh object, fresh data), only
    direct. Other interfaces never copy; to them this is a plain Message.
    """

    __slots__ = ()

    @classmethod
    def standard(
        cls, can_id: int, data: bytes | bytearray, timestamp: float, channel: Channel | None
    ) -> "TxMessage":
        """A sent data frame with an 11-bit ID: what ``Message(arbitration_id=can_id,
        data=data, is_extended_id=False, timestamp=timestamp, channel=channel,
        is_rx=False)`` makes, field for field, in ~0.3 us instead of ~0.7 (the keyword
        constructor; three a lock-step tick)."""
        m = cls.__new__(cls)
        m.timestamp, m.arbitration_id, m.channel = timestamp, can_id, channel
        m.dlc, m.data = len(data), bytearray(data)
        # A classic data frame, sent: every flag of Message's slots off.
        m.is_extended_id = m.is_remote_frame = m.is_error_frame = False
        m.is_fd = m.is_rx = m.bitrate_switch = m.error_state_indicator = False
        return m

    def __deepcopy__(self, memo: dict[int, object] | None) -> "TxMessage":
        m = TxMessage.__new__(TxMessage)
        for slot in _SHARED_SLOTS:
            setattr(m, slot, getattr(self, slot))
        m.data = bytearray(self.data)
        return m


@runtime_checkable
class FaultControl(Protocol):
    """What a bus that injects faults (`rig.hil.buses.FaultyBus`) lets a loop do: pause
    its faults, and see each received frame before any fault touches it."""

    def paused(self) -> contextlib.AbstractContextManager[None]:
        """While in this context every frame passes untouched."""
        ...

    def tap_rx(self, tap: Callable[[can.Message], None], sent_at: Callable[[], float]) -> bool:
        """Call ``tap`` with every received frame before any fault touches it, and count
        a received frame as sent at ``sent_at()`` (for outages and the receive lane).
        True: the bus taps its frames (False: the caller sees them as they arrive)."""
        ...


class NoFaults:
    """`FaultControl` of a bus without faults: nothing to pause, no receive path before
    the faults (every frame arrives as it was sent)."""

    def paused(self) -> contextlib.AbstractContextManager[None]:
        return contextlib.nullcontext()

    def tap_rx(self, tap: Callable[[can.Message], None], sent_at: Callable[[], float]) -> bool:
        return False


class Port:
    """One node's side of a python-can bus: frames in and out, counted and logged.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus (virtual, socketcan, pcan, ...).
    logger : can.Listener or None
        Receives every frame sent and received through this port.
    channel : str or None
        Channel name written into the log for the frames this port sends.
    clock : callable or None
        Simulated time (lock-step: `TickClock.now`): every frame through the port, sent or
        received, is stamped with it, so the log, the status line and the latency are in
        tick time and a lock-step log replays at the real rate. None: wall time
        (``time.time``; a received frame keeps the bus's own stamp).

    Attributes
    ----------
    faults : FaultControl
        The bus itself when it injects faults (a `rig.hil.buses.FaultyBus`), else a
        `NoFaults`: the loops pause and tap the faults through it, whatever the bus.
    """

    def __init__(
        self,
        bus: can.BusABC,
        logger: can.Listener | None = None,
        channel: str | None = None,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.bus = bus
        self.logger = logger
        self.channel = channel
        self.clock = clock
        self.now: Callable[[], float] = clock or time.time
        # python-can's virtual bus, in this process: its queues are read and filled here
        # (`recv`, `virtual_send`). Any other bus (a FaultyBus too), or a python-can
        # without the internals, is asked.
        self._virtual = virtual_bus(bus)
        self._waiting: deque[can.Message] | None = None
        self._popleft = False  # popleft is the queue's get: no sender waits for room
        if self._virtual is not None:
            self._waiting, self._popleft = waiting_frames(self._virtual)
        self.faults: FaultControl = bus if isinstance(bus, FaultControl) else NoFaults()
        self.frames_tx = 0
        self.frames_rx = 0
        self.bits = 0  # worst-case stuffed bits of every frame through this port

    def send(self, can_id: int, data: bytes) -> None:
        msg = TxMessage.standard(can_id, data, self.now(), self.channel)
        if self._virtual is not None and plain_virtual(self._virtual):
            virtual_send(self._virtual, msg, TxMessage.standard)
        else:
            self.bus.send(msg)
        self.frames_tx += 1
        self.bits += 55 + 10 * len(data)
        if self.logger is not None:
            self.logger.on_message_received(msg)

    def recv(self, timeout: float) -> can.Message | None:
        waiting = self._waiting
        own_queue = waiting is not None and plain_virtual(self.bus)
        if own_queue and not waiting and timeout == 0:
            return None  # what the bus returns, without asking it
        msg: can.Message | None
        if own_queue and waiting and self._popleft and self.bus.filters is None:
            msg = waiting.popleft()  # what the bus's recv returns, at once
        else:
            msg = self.bus.recv(timeout)
        if msg is None:
            return None
        self.frames_rx += 1
        self.bits += (80 if msg.is_extended_id else 55) + 10 * len(msg.data)
        if self.clock is not None:
            msg.timestamp = self.clock()
        if self.logger is not None:
            self.logger.on_message_received(msg)
        return msg

    def drain(self, quiet_s: float = 0.0) -> int:
        """Receive (count and log) every frame already waiting and, for ``quiet_s`` s from
        now, any that follows, feeding no node: at the end of a run the log then holds the
        last frames the other side sent. Bounded by ``quiet_s`` (0: only what waits), not
        by a quiet bus: a flooded one (a babbler, cangen) never falls quiet. Returns how
        many."""
        n = 0
        end = time.monotonic() + quiet_s
        while self.recv(max(0.0, end - time.monotonic())) is not None:
            n += 1
            if quiet_s and time.monotonic() >= end:
                break
        return n
