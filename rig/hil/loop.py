"""The one module that owns the clock and the bus.

Every loop here composes the same steps: receive -> decode/check (the node)
-> step (the node) -> encode (the node) -> send. Nodes never see a bus or a
clock; this module never computes physics or control.

Lock-step (deterministic): the plant publishes tick n, the firmware answers
it, the plant integrates with that answer. In one process the loop drives
both nodes in turn. Across processes (the lock-step protocol, README "The
lock-step protocol"): the plant repeats RigControl START until the firmware
answers it with one FwStatus; then each tick it sends the sensor frames of tick
n and an end-of-tick marker (RigControl NOP, Mode LOCKSTEP, Seq n mod 65536),
the firmware ticks once per new marker whatever arrived (as in one process: a
lost sensor frame is a stale link, not a missing tick), and the plant waits
until the firmware's TorqueCmd for that marker (valid CRC, alive counter n mod
16) has come off the wire. The
marker and the START answer are the rig's clock, not traffic under test: faults
never touch them, so fault injection against a firmware in another process or
on a board gives the trace of the same faults in one process.

Real-time: each node runs its own 1 kHz schedule on absolute deadlines
(``due += period``, sleep until ``due``, as python-can's cyclic tasks do),
records how late it woke, counts deadline misses and overruns, and never
stretches dt: a late tick still integrates exactly 1 ms and the schedule
catches up. The firmware runs half a period after the plant, so with no
misses every torque answers the sensor frames of the same tick.
"""

__all__ = [
    "DEADLINE_MISS_NS",
    "FW_PHASE_NS",
    "PERIOD_NS",
    "VIRTUAL_CHANNEL",
    "BusOpenError",
    "Clock",
    "NoEchoBus",
    "Port",
    "Recorder",
    "RowSink",
    "Schedule",
    "TickClock",
    "TxMessage",
    "WallClock",
    "is_rig_protocol",
    "is_start",
    "is_start_answer",
    "lockstep_both",
    "lockstep_firmware",
    "lockstep_plant",
    "marker_frame",
    "marker_seq",
    "no_gc_pauses",
    "open_bus",
    "realtime_both",
    "realtime_firmware",
    "realtime_plant",
    "start_handshake",
]

import contextlib
import ctypes
import gc
import importlib
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import can
import numpy as np
from can.interfaces.virtual import VirtualBus
from can.typechecking import Channel

from firmware_model import codec
from firmware_model.formats import U_LSB_NM
from firmware_model.fw_node import FirmwareNode
from firmware_model.supervisor import FW_INIT, control_valid
from rig.hil.faults import FaultyBus
from rig.hil.histogram import Tally, UsHistogram
from rig.hil.plant_node import PlantNode
from rig.plant.physics import DT

PERIOD_NS = 1_000_000  # the 1 kHz tick
DEADLINE_MISS_NS = 500_000  # a tick that starts more than half a period late is a miss
FW_PHASE_NS = PERIOD_NS // 2  # firmware deadlines sit between the plant's
HANDSHAKE_RESEND_S = 0.1  # the plant repeats START this often until answered
_PR_SET_TIMERSLACK = 29


class Clock(Protocol):
    """Run time in seconds: what fault windows, delays and babble rates are measured on."""

    def now(self) -> float: ...


class WallClock:
    """Real time: seconds of ``time.monotonic`` since the clock was made."""

    def __init__(self) -> None:
        self.origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self.origin


class TickClock:
    """Simulated time: plant tick n is n ms, so lock-step faults land on whole ticks."""

    def __init__(self, plant: PlantNode) -> None:
        self.sim = plant.sim  # read on every frame: one attribute, no property

    def now(self) -> float:
        return self.sim.tick * DT


def _tight_timer_slack() -> None:
    # Linux lets a sleep overshoot by the thread's timer slack (50 us by default); 1 ns
    # makes time.sleep wake within ~20-40 us here, well inside the 150 us p99 target.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6").prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)


@contextlib.contextmanager
def no_gc_pauses() -> Iterator[None]:
    """Hold the cyclic garbage collector off for a timed loop.

    Measured here, a 10 s real-time run triggered ~100 young collections
    (~0.1 ms each), ~10 middle ones (~1 ms: each a deadline miss) and a full
    one of ~18 ms. A tick's garbage (messages, tuples, byte strings) has no
    cycles, so reference counting frees all of it with the collector off;
    everything alive before the loop is frozen out of later collections.
    """
    was_enabled = gc.isenabled()
    freeze = gc.get_freeze_count() == 0  # a caller's own frozen heap stays the caller's
    gc.collect()
    if freeze:
        gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if freeze:
            gc.unfreeze()
        if was_enabled:
            gc.enable()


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
        m.timestamp = timestamp
        m.arbitration_id = can_id
        m.is_extended_id = False
        m.is_remote_frame = False
        m.is_error_frame = False
        m.channel = channel
        m.dlc = len(data)
        m.data = bytearray(data)
        m.is_fd = False
        m.is_rx = False
        m.bitrate_switch = False
        m.error_state_indicator = False
        return m

    def __deepcopy__(self, memo: dict[int, object] | None) -> "TxMessage":
        m = TxMessage.__new__(TxMessage)
        m.timestamp = self.timestamp
        m.arbitration_id = self.arbitration_id
        m.is_extended_id = self.is_extended_id
        m.is_remote_frame = self.is_remote_frame
        m.is_error_frame = self.is_error_frame
        m.channel = self.channel
        m.dlc = self.dlc
        m.data = bytearray(self.data)
        m.is_fd = self.is_fd
        m.is_rx = self.is_rx
        m.bitrate_switch = self.bitrate_switch
        m.error_state_indicator = self.error_state_indicator
        return m


# What `_virtual_send` and `Port.recv` use of python-can's VirtualBus (4.x); a bus
# without them is asked through its own send and recv.
_VIRTUAL_SEND, _BUS_RECV = VirtualBus.send, VirtualBus.recv
_VIRTUAL_ATTRS = (
    "channel",
    "channel_id",
    "queue",
    "receive_own_messages",
    "preserve_timestamps",
    "_open",
)


def _plain_virtual(bus: can.BusABC) -> bool:
    """An open virtual bus whose send and recv are python-can's own: one that a test or
    a user has wrapped or patched (a send that fails, a spy) is asked, always."""
    d = bus.__dict__
    return (
        bus._open  # type: ignore[attr-defined]
        and "send" not in d
        and "recv" not in d
        and VirtualBus.send is _VIRTUAL_SEND
        and VirtualBus.recv is _BUS_RECV
    )


def _virtual_send(bus: VirtualBus, msg: TxMessage) -> None:
    """``VirtualBus.send(msg)``: every other queue on its channel gets a copy stamped as
    python-can stamps it, built field by field instead of through ``copy.deepcopy``.

    A frame through python-can's virtual bus costs ~3.6 us sent and received, three a
    tick; ~1.4 us this way (`Port.recv` takes it from the queue as its ``get`` does).
    The queues' own ``put`` keeps their lock, a bounded queue's wait and the wake-up of
    a receiver waiting in another thread.
    """
    ts = msg.timestamp if bus.preserve_timestamps else time.time()
    own = bus.queue
    for q in bus.channel:
        if q is own and not bus.receive_own_messages:
            continue
        rx = TxMessage.standard(msg.arbitration_id, msg.data, ts, bus.channel_id)
        rx.is_rx = q is not own
        q.put(rx)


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
        # (`recv`, `_virtual_send`). Any other bus (a FaultyBus too) is asked.
        virtual = type(bus) is VirtualBus and all(hasattr(bus, a) for a in _VIRTUAL_ATTRS)
        self._virtual: VirtualBus | None = bus if virtual else None  # type: ignore[assignment]
        self._waiting: deque[can.Message] | None = (
            bus.queue.queue if virtual else None  # type: ignore[attr-defined]
        )
        # popleft is the queue's get only when no sender can wait for room in it
        self._popleft = virtual and bus.queue.maxsize == 0  # type: ignore[attr-defined]
        self.frames_tx = 0
        self.frames_rx = 0
        self.bits = 0  # worst-case stuffed bits of every frame through this port

    def send(self, can_id: int, data: bytes) -> None:
        msg = TxMessage.standard(can_id, data, self.now(), self.channel)
        if self._virtual is not None and _plain_virtual(self._virtual):
            _virtual_send(self._virtual, msg)
        else:
            self.bus.send(msg)
        self.frames_tx += 1
        self.bits += 55 + 10 * len(data)
        if self.logger is not None:
            self.logger.on_message_received(msg)

    def recv(self, timeout: float) -> can.Message | None:
        waiting = self._waiting
        own_queue = waiting is not None and _plain_virtual(self.bus)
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
        """Receive (count and log) every frame already waiting, and any that follows within
        ``quiet_s`` s of the last, feeding no node: at the end of a run the log then holds
        the last frames the other side sent. Returns how many."""
        n = 0
        while self.recv(quiet_s) is not None:
            n += 1
        return n


class Schedule:
    """Absolute 1 kHz deadlines on ``perf_counter_ns``.

    ``wait`` sleeps until the next deadline and returns how late it woke; the
    deadline then advances by exactly one period, whatever the lateness.

    Parameters
    ----------
    start_ns : int
        First deadline, ``perf_counter_ns`` time.
    catch_up : bool
        After an overrun (a deadline already a full period past), True runs
        the missed ticks back to back, as the plant must to keep simulated
        time equal to wall time; False skips them, as a timer interrupt does:
        the firmware then runs once, late, and resumes on the grid.
    spin_ns : int
        Sleep until this long before each deadline, then poll the clock. A
        sleeping (virtual) CPU wakes with cold caches and some wake-up jitter;
        polling trades CPU time for both. 0: sleep all the way.
    """

    def __init__(
        self, start_ns: int, catch_up: bool, period_ns: int = PERIOD_NS, spin_ns: int = 0
    ) -> None:
        _tight_timer_slack()
        self.due = start_ns
        self.period = period_ns
        self.spin_ns = spin_ns
        self.catch_up = catch_up
        # ns late each deadline woke, in 1 us bins: bounded however long the run
        self.lateness = UsHistogram(over_ns=DEADLINE_MISS_NS)
        self.overruns = 0  # deadlines that had passed a full period before the tick began
        self.skipped = 0  # deadlines dropped (catch_up=False)

    def wait(self, stop: threading.Event) -> int:
        now = time.perf_counter_ns()
        if now > self.due + self.period:
            self.overruns += 1
            if not self.catch_up:
                missed = (now - self.due) // self.period
                self.skipped += missed
                self.due += missed * self.period
        wake = self.due - self.spin_ns
        while now < wake and not stop.is_set():
            time.sleep(min(wake - now, 50_000_000) / 1e9)
            now = time.perf_counter_ns()
        while now < self.due and not stop.is_set():
            now = time.perf_counter_ns()  # the last spin_ns: poll, the CPU stays awake
        late = now - self.due
        self.lateness.add_ns(late)
        self.due += self.period
        return late

    def stats(self) -> dict[str, float | int]:
        lat = self.lateness
        return {
            "lateness_us_p50": lat.percentile_us(50),
            "lateness_us_p99": lat.percentile_us(99),
            "lateness_us_max": lat.max_us,
            "deadline_misses": lat.over,
            "overruns": self.overruns,
            "skipped_ticks": self.skipped,
        }


class RowSink(Protocol):
    """Takes each trace row as the run makes it (rig.hil.outputs: the CSV, the metrics).

    A sink may also have ``rows(xs, raws, x, u)``, which takes a block of rows at once
    (the tuples, the states as an (n, 8) array and the torques in N m as (n, 2)) and
    must leave the sink as ``row`` on each would: the `Recorder` then hands it blocks.
    """

    def row(self, x: Sequence[float], raw: Sequence[int]) -> None: ...


class Recorder:
    """Per-tick trace rows of the plant, in rig.analysis.trace.Trace's layout.

    Each row goes to every sink (``keep`` also holds them all in ``x`` and ``raw``: the
    memory then grows with the run; tests, ``--plot``): at once, or held and handed
    over by `drain`, in the same order.

    Parameters
    ----------
    keep : bool
        Hold every row.
    deferred : int
        Real time: hold the rows, and hand them over in the loop's slack after a tick's
        work (`slack`) ``deferred`` rows at a time, so the sinks (the trace CSV, the
        running metrics, the flush every 100 ticks) take the slack, not the tick.
        ``sink_ns`` is the CPU they take. Ten rows at once cost about half of ten one
        a tick: the sinks' code and data stay in the caches from one row to the next.
        A batch ends on a multiple of ``deferred`` rows, so with one that divides the
        flush interval every flush comes at the tick it would. 0: not deferred.
    block : int
        Lock-step: hold rows until ``block`` are held, then hand them over as one block
        (numpy, to sinks with ``rows``): a quarter of the per-row cost. A block ends on a
        multiple of ``block`` rows, so a sink that flushes every ``block`` rows flushes
        where it would row by row. 0: no blocks.
    """

    def __init__(
        self, *sinks: RowSink, keep: bool = True, deferred: int = 0, block: int = 0
    ) -> None:
        self.sinks = sinks
        self.keep = keep
        self.hold = deferred > 0 or block > 0
        self.deferred = deferred
        self.block = block
        self.ticks = 0
        self.x: list[tuple[float, ...]] = []
        self.raw: list[tuple[int, ...]] = []
        self.latency = UsHistogram()  # sensor frames out -> torque in, 1 us bins
        self.sent_s: dict[int, float] = {}  # Port.now() each tick's sensor frames went out
        self.sink_ns = Tally()  # CPU of the held rows' sinks, one entry per drain
        self._xs: list[tuple[float, ...]] = []
        self._raws: list[tuple[int, ...]] = []

    def row(self, plant: PlantNode, x: tuple[float, ...], sensed: tuple[int, ...]) -> None:
        raw = (*sensed, *plant.applied)
        self.ticks += 1
        if self.keep:
            self.x.append(x)
            self.raw.append(raw)
        if not self.hold:
            for sink in self.sinks:
                sink.row(x, raw)
            return
        self._xs.append(x)
        self._raws.append(raw)
        if self.block and not self.deferred and len(self._xs) >= self.block:
            self.drain()

    def slack(self) -> None:
        """The loop's slack after a tick (``deferred``): hand over a full batch."""
        if self.deferred and len(self._xs) >= self.deferred:
            self.drain()

    def drain(self) -> None:
        """Hand every held row to the sinks (taken first: a sink that raises does not
        see them again): a full block or batch, or the end of the run."""
        xs, raws = self._xs, self._raws
        if not xs:
            return
        c0 = time.thread_time_ns()
        self._xs, self._raws = [], []
        if self.block:
            x = np.array(xs, dtype=float)
            u = np.array([r[6:8] for r in raws], dtype=np.int64) * U_LSB_NM  # as Trace.u
        for sink in self.sinks:
            rows = getattr(sink, "rows", None) if self.block else None
            if rows is not None:
                rows(xs, raws, x, u)
            else:
                for xr, rr in zip(xs, raws, strict=True):
                    sink.row(xr, rr)
        self.sink_ns.append(time.thread_time_ns() - c0)


def _feed_plant(plant: PlantNode, msg: can.Message, rec: Recorder) -> int:
    r = plant.on_frame(
        msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.data, msg.is_error_frame
    )
    if r == 0:
        sent = rec.sent_s.pop(plant.cmd_tick, None)
        if sent is not None:
            # The bus's receive timestamp (the kernel's, on SocketCAN): when the answer
            # arrived, not when the plant's next deadline got round to reading it.
            rec.latency.add_ns(round((msg.timestamp - sent) * 1e9))  # add_s, one call fewer
    return r


def _feed_fw(fw: FirmwareNode, msg: can.Message) -> int:
    return fw.on_frame(
        msg.arbitration_id,
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.is_error_frame,
        bytes(msg.data),
    )


def _publish(plant: PlantNode, port: Port, rec: Recorder) -> tuple[int, ...]:
    frames = plant.sensor_frames()
    rec.sent_s[plant.tick & 0xFFFF] = port.now()
    for can_id, data in frames:
        port.send(can_id, data)
    return plant.sensed


def lockstep_both(
    plant: PlantNode,
    fw: FirmwareNode,
    pport: Port,
    fport: Port,
    n_ticks: int,
    stop: threading.Event,
    rec: Recorder,
    progress: Callable[[int], None] | None = None,
) -> int:
    """Both nodes in this process, driven in turn: bit-identical to rig.simulate.

    Returns the number of ticks run (fewer than n_ticks if stopped).
    """
    for n in range(n_ticks):
        if stop.is_set():
            return n
        sensed = _publish(plant, pport, rec)
        while (msg := fport.recv(0)) is not None:
            _feed_fw(fw, msg)
        for can_id, data in fw.tick():
            fport.send(can_id, data)
        plant.expect_tick = n & 0xFFFF
        while (msg := pport.recv(0)) is not None:
            _feed_plant(plant, msg, rec)
        rec.row(plant, plant.step(), sensed)
        if progress is not None and n % 100 == 0:
            progress(n)
    return n_ticks


def start_handshake(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    stop: threading.Event,
    timeout: float,
    lockstep: bool,
    resend: float = HANDSHAKE_RESEND_S,
) -> bool:
    """Repeat RigControl START until a firmware answers: with a FwStatus in lock-step
    (the run then begins at tick 0), with a valid torque frame in real time (a
    real-time firmware ticks on its own timer once started; the plant's first
    deadline follows at once, so the firmware sees no gap in its samples).

    Whichever side starts first, and however late the other joins within
    ``timeout`` s, the lock-step trace is the same. Faults on the plant's bus are
    paused meanwhile: they begin with the run. Returns False if no firmware
    answered (or ``stop`` was set).
    """
    mode = codec.RigMode.LOCKSTEP if lockstep else codec.RigMode.REALTIME
    start = codec.encode_control(codec.RigCommand.START, mode, 0)
    faulty = port.bus if isinstance(port.bus, FaultyBus) else None
    if faulty is not None:
        faulty.paused = True
    try:
        return _repeat_start(plant, port, rec, stop, timeout, lockstep, start, resend)
    finally:
        if faulty is not None:
            faulty.paused = False


def _repeat_start(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    stop: threading.Event,
    timeout: float,
    lockstep: bool,
    start: bytes,
    resend: float,
) -> bool:
    end = time.monotonic() + timeout
    due = 0.0
    while not stop.is_set():
        now = time.monotonic()
        if now >= end:
            return False
        if now >= due:
            port.send(codec.CONTROL_ID, start)
            if not lockstep:
                rec.sent_s[0] = port.now()
            due = now + resend
        msg = port.recv(min(due, end) - now)
        if msg is None:
            continue
        if lockstep and is_start_answer(msg):
            return True
        if not lockstep and _feed_plant(plant, msg, rec) == 0:
            return True
    return False


class _Answers:
    """The firmware's answers to the end-of-tick markers, seen as they come off the wire.

    The firmware's alive counter steps once per tick, so the answer to tick n is the
    TorqueCmd with a valid CRC and counter n mod 16. It is seen before any fault touches
    it (a FaultyBus's ``rx_tap``), so the plant stops waiting when the answer came,
    whether the faults then delivered, dropped or held it; on a bus without faults, as
    the frames arrive. Other traffic on the torque's ID (a flood, a babbler, a late
    answer) does not count, however much of it there is.
    """

    def __init__(self, port: Port) -> None:
        self.want = 0  # the tick whose answer the plant waits for
        self.tick = -1  # the latest tick answered
        self.faulty = port.bus if isinstance(port.bus, FaultyBus) else None
        if self.faulty is not None:
            self.faulty.rx_tap = self.see
            # A received frame counts as sent at the tick its firmware answered, however
            # late the link delivers it: in one process a tick's frames leave at that tick.
            self.faulty.rx_clock = lambda: max(self.tick, 0) * DT

    def see(self, msg: can.Message) -> None:
        if msg.arbitration_id != codec.TORQUE_ID or msg.is_extended_id:
            return
        data = bytes(msg.data)
        if (
            len(data) == codec.DLC
            and data[1] & 0x0F == self.want & 0x0F
            and codec.check_e2e(codec.TORQUE_ID, data)
        ):
            self.tick = self.want

    def delivered(self, msg: can.Message) -> None:
        if self.faulty is None:
            self.see(msg)

    @property
    def answered(self) -> bool:
        return self.tick == self.want


def _await_answer(
    plant: PlantNode,
    port: Port,
    rec: Recorder,
    stop: threading.Event,
    timeout: float,
    answers: _Answers,
) -> bool:
    """Feed the plant until the current tick is answered (True), then every frame the bus
    already holds; False after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not answers.answered and not stop.is_set():
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        msg = port.recv(min(left, 0.05))
        if msg is not None:
            answers.delivered(msg)
            _feed_plant(plant, msg, rec)
    while (msg := port.recv(0)) is not None:
        answers.delivered(msg)
        _feed_plant(plant, msg, rec)
    return True


def lockstep_plant(
    plant: PlantNode,
    port: Port,
    n_ticks: int,
    stop: threading.Event,
    rec: Recorder,
    answer_timeout: float,
    progress: Callable[[int], None] | None = None,
) -> tuple[int, int]:
    """The plant alone, against a firmware elsewhere: publish, mark, wait for the answer,
    step (the lock-step protocol of the module docstring).

    Returns (ticks run, ticks whose answer did not come within answer_timeout s).
    """
    missing = 0
    answers = _Answers(port)
    for n in range(n_ticks):
        if stop.is_set():
            return n, missing
        sensed = _publish(plant, port, rec)
        plant.expect_tick = n & 0xFFFF
        answers.want = n
        port.send(codec.CONTROL_ID, marker_frame(n))
        if not _await_answer(plant, port, rec, stop, answer_timeout, answers):
            missing += 1
        rec.row(plant, plant.step(), sensed)
        if progress is not None and n % 100 == 0:
            progress(n)
    return n_ticks, missing


def marker_frame(n: int) -> bytes:
    """The end-of-tick marker of tick n: RigControl NOP, Mode LOCKSTEP, Seq n mod 65536."""
    return codec.encode_control(codec.RigCommand.NOP, codec.RigMode.LOCKSTEP, n & 0xFFFF)


def _control(msg: can.Message, command: int) -> bool:
    # The firmware's own rule for taking a command from an unprotected RigControl frame.
    return (
        msg.arbitration_id == codec.CONTROL_ID
        and not msg.is_extended_id
        and not msg.is_remote_frame
        and len(msg.data) == codec.DLC
        and bool(control_valid(bytes(msg.data)))
        and msg.data[0] == command
    )


def marker_seq(msg: can.Message) -> int | None:
    """The Seq of an end-of-tick marker, None for any other frame."""
    if _control(msg, codec.RigCommand.NOP) and msg.data[1] == codec.RigMode.LOCKSTEP:
        return msg.data[2] | msg.data[3] << 8
    return None


def is_start_answer(msg: can.Message) -> bool:
    """A FwStatus from a firmware that has not ticked yet (state INIT, Ticks 0): what a
    lock-step firmware sends for each START."""
    if msg.arbitration_id != codec.STATUS_ID or msg.is_extended_id or len(msg.data) != 8:
        return False
    state, _fault, _ok, _rej, ticks, _sat = codec.decode_status(bytes(msg.data))
    return state == FW_INIT and ticks == 0


def is_rig_protocol(msg: can.Message) -> bool:
    """The rig's own frames, which faults never touch: RigControl (START, STOP, the
    end-of-tick marker), the lock-step answer to START (a late one may come after the
    run began) and a target's FwProfile (instrumentation, which a firmware in this
    process does not send)."""
    i = msg.arbitration_id
    if msg.is_extended_id:
        return False
    return i == codec.CONTROL_ID or i == codec.PROFILE_ID or is_start_answer(msg)


def lockstep_firmware(
    fw: FirmwareNode, port: Port, stop: threading.Event, idle_timeout: float
) -> str:
    """The firmware alone, event-driven, by the lock-step protocol: every frame but the
    markers to the firmware's checks; a START answered with one FwStatus; one tick per
    new end-of-tick marker, whatever arrived before it.

    Runs until a RigControl STOP, ``stop``, or ``idle_timeout`` s without a frame.
    Returns why it ended: "stop", "interrupted" or "idle".
    """
    last = time.monotonic()
    ticked: int | None = None  # Seq of the marker of the latest tick
    while not stop.is_set():
        msg = port.recv(0.05)
        if msg is None:
            if time.monotonic() - last > idle_timeout:
                return "idle"
            continue
        if _from_plant(msg):
            last = time.monotonic()  # the firmware's own echoes and other traffic do not count
        if _control(msg, codec.RigCommand.STOP):
            return "stop"
        seq = marker_seq(msg)
        if seq is not None:  # the clock, not input for the firmware's checks
            if seq != ticked:
                for can_id, data in fw.tick():
                    port.send(can_id, data)
            ticked = seq
            continue
        _feed_fw(fw, msg)
        if _control(msg, codec.RigCommand.START):
            port.send(*fw.status_frame())
    return "interrupted"


def _from_plant(msg: can.Message) -> bool:
    """A frame a plant sends (sensors, RigControl): what keeps an idle firmware alive."""
    i = msg.arbitration_id
    return not msg.is_extended_id and (
        i == codec.SENSOR1_ID or i == codec.SENSOR2_ID or i == codec.CONTROL_ID
    )


def _is_stop(msg: can.Message) -> bool:
    return _control(msg, codec.RigCommand.STOP)


def is_start(msg: can.Message) -> bool:
    """RigControl START, by the firmware's rule for unprotected commands."""
    return _control(msg, codec.RigCommand.START)


def _plant_deadline(
    plant: PlantNode, port: Port, rec: Recorder, sensed: tuple[int, ...], publish: bool
) -> tuple[int, ...]:
    """One plant deadline: drain the bus, integrate one tick, publish the new sensors."""
    while (msg := port.recv(0)) is not None:
        _feed_plant(plant, msg, rec)
    rec.row(plant, plant.step(), sensed)
    return _publish(plant, port, rec) if publish else sensed


def _firmware_deadline(fw: FirmwareNode, port: Port) -> int:
    """One firmware deadline: drain the bus, tick, send.

    Returns the number of plant frames received, or -1 on a RigControl STOP.
    """
    n = 0
    while (msg := port.recv(0)) is not None:
        if _is_stop(msg):
            return -1
        _feed_fw(fw, msg)
        n += _from_plant(msg)
    for can_id, data in fw.tick():
        port.send(can_id, data)
    return n


def realtime_plant(
    plant: PlantNode,
    port: Port,
    n_ticks: int,
    stop: threading.Event,
    rec: Recorder,
    sched: Schedule,
    cpu_ns: Tally,
) -> int:
    """The plant on its own 1 kHz schedule: each deadline drains the bus, integrates one
    tick with the latest valid torque and publishes the new state's sensors."""
    sensed = _publish(plant, port, rec)
    for n in range(n_ticks):
        sched.wait(stop)
        if stop.is_set():
            return n
        c0 = time.thread_time_ns()
        sensed = _plant_deadline(plant, port, rec, sensed, n + 1 < n_ticks)
        cpu_ns.append(time.thread_time_ns() - c0)
        rec.slack()  # the outputs, once the sensors are out
    return n_ticks


def realtime_firmware(
    fw: FirmwareNode,
    port: Port,
    n_ticks: int | None,
    stop: threading.Event,
    sched: Schedule,
    cpu_ns: Tally,
    idle_ticks: int | None = None,
) -> str:
    """The firmware on its own 1 kHz schedule: drain the bus, tick, send the torque.

    Runs n_ticks ticks (None: until a RigControl STOP or ``stop``), or until
    ``idle_ticks`` deadlines in a row received nothing: a plant that died
    without its STOP must not leave a polling firmware holding a core.
    Returns why it ended: "done", "stop", "interrupted" or "idle".
    """
    n = 0
    quiet = 0
    while n_ticks is None or n < n_ticks:
        sched.wait(stop)
        if stop.is_set():
            return "interrupted"
        c0 = time.thread_time_ns()
        got = _firmware_deadline(fw, port)
        if got < 0:
            return "stop"
        cpu_ns.append(time.thread_time_ns() - c0)
        quiet = 0 if got else quiet + 1
        if idle_ticks is not None and quiet >= idle_ticks:
            return "idle"
        n += 1
    return "done"


def realtime_both(
    plant: PlantNode,
    fw: FirmwareNode,
    pport: Port,
    fport: Port,
    n_ticks: int,
    stop: threading.Event,
    rec: Recorder,
    psched: Schedule,
    fsched: Schedule,
    cpu_plant: Tally,
    cpu_fw: Tally,
) -> int:
    """Both nodes in this process, each on its own schedule, served by one thread.

    The thread sleeps until the earlier of the two next deadlines and runs that
    node's tick: two threads would add GIL hand-overs and cold caches to every
    tick for nothing, since the in-process bus delivers synchronously anyway.
    """
    sensed = _publish(plant, pport, rec)
    n_p = n_f = 0
    while n_p < n_ticks:
        if n_f < n_ticks and fsched.due <= psched.due:
            fsched.wait(stop)
            if stop.is_set():
                return n_p
            c0 = time.thread_time_ns()
            _firmware_deadline(fw, fport)
            cpu_fw.append(time.thread_time_ns() - c0)
            n_f += 1
        else:
            psched.wait(stop)
            if stop.is_set():
                return n_p
            c0 = time.thread_time_ns()
            sensed = _plant_deadline(plant, pport, rec, sensed, n_p + 1 < n_ticks)
            cpu_plant.append(time.thread_time_ns() - c0)
            n_p += 1
            rec.slack()  # the outputs, in the half period before the firmware's tick
    return n_ticks


class BusOpenError(Exception):
    """The bus could not be opened; the message names the problem and the fix."""


VIRTUAL_CHANNEL = "tlfm"


def _socketcan_precheck(channel: str) -> None:
    sysfs = f"/sys/class/net/{channel}"
    try:
        flags = int(Path(f"{sysfs}/flags").read_text(), 16)
    except FileNotFoundError:
        raise BusOpenError(
            f"{channel}: no such CAN interface; create it with tools/vcan-up {channel}"
        ) from None
    except (OSError, ValueError):
        return  # no sysfs to ask: let the socket say what is wrong
    if not flags & 0x1:  # IFF_UP
        raise BusOpenError(
            f"{channel}: interface is down; bring it up with "
            f"`ip link set up {channel}` (or tools/vcan-up {channel})"
        )


# What to install when python-can cannot load an interface's driver library.
_DRIVERS = {
    "kvaser": "Kvaser's CANlib (libcanlib.so, the linuxcan package from kvaser.com)",
    "neovi": "python-ics (pip install python-ics) and Intrepid's libicsneo",
    "pcan": "PEAK's PCAN-Basic (libpcanbasic.so, from peak-system.com)",
    "vector": "Vector's XL Driver Library (Windows only)",
}


def _missing_driver(interface: str, detail: object) -> BusOpenError:
    what = _DRIVERS.get(interface, "the interface's driver library")
    said = str(detail).rstrip(".")
    return BusOpenError(f"interface {interface}: driver library not found ({said}); install {what}")


def _driver_precheck(interface: str) -> None:
    # python-can's kvaser module loads CANlib at import and, without it, fails later in
    # the bus constructor with a NameError; ask the module what it loaded instead.
    if interface == "kvaser":
        canlib = importlib.import_module("can.interfaces.kvaser.canlib")
        if getattr(canlib, "__canlib", None) is None:
            raise _missing_driver(interface, "libcanlib.so did not load")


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
        _socketcan_precheck(str(channel))
    _driver_precheck(interface)
    kwargs.update(extra)  # --bus-kwargs: the driver's own options, as given
    return kwargs


def _os_error(e: OSError, interface: str, channel: str | None) -> BusOpenError:
    if e.errno == 97:  # EAFNOSUPPORT
        return BusOpenError(
            "this kernel has no SocketCAN (AF_CAN not supported); use --interface virtual, "
            "or run in a guest kernel: tools/vcan-vm -- python -m rig.run --iface vcan0"
        )
    if e.errno == 19:  # ENODEV
        return BusOpenError(
            f"{channel}: no such CAN interface; create it with tools/vcan-up {channel}"
        )
    if e.errno == 1 or e.errno == 13:  # EPERM, EACCES
        return BusOpenError(
            f"{channel}: permission denied opening the CAN socket; run as root or grant CAP_NET_RAW"
        )
    if e.errno is None and "library" in str(e) and interface in _DRIVERS:  # pcan
        return _missing_driver(interface, e)
    return BusOpenError(f"{interface} {channel}: {e.strerror or e}")


class _HeldLogs(logging.Handler):
    """Holds python-can's log records while a bus opens."""

    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@contextlib.contextmanager
def _hold_can_logs() -> Iterator[_HeldLogs]:
    log = logging.getLogger("can")
    held, propagate = _HeldLogs(), log.propagate
    log.addHandler(held)
    log.propagate = False
    try:
        yield held
    finally:
        log.removeHandler(held)
        log.propagate = propagate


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
        err = _os_error(e, interface, channel)
    except ImportError as e:  # neovi: python-ics
        err = _missing_driver(interface, e)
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
    with _hold_can_logs() as held:
        bus = _open(interface, channel, bitrate, extra or {})
    for record in held.records:
        logging.getLogger(record.name).handle(record)
    return bus
