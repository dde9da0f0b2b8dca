"""rig.hil.clocks, rig.hil.port and rig.hil.loops: the schedule's sleep/poll split, the GC
guard, the fast-copying message, the Port's virtual-bus fast path, the loops' stops."""

import copy
import gc
import threading

import can
import numpy as np
import pytest

from rig.hil import clocks, loops
from rig.hil.buses import FaultyBus
from rig.hil.clocks import PERIOD_NS, Schedule, no_gc_pauses
from rig.hil.fault_spec import FaultSpec
from rig.hil.port import Port, TxMessage
from rig.hil.recorder import Recorder


class FakeClock:
    """perf_counter_ns advancing 1 us a read; sleep advancing by what it was asked."""

    def __init__(self) -> None:
        self.now = 0
        self.sleeps: list[float] = []
        self.woke: list[int] = []  # the clock at the end of each sleep

    def perf_counter_ns(self) -> int:
        self.now += 1_000
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += int(s * 1e9)
        self.woke.append(self.now)


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock()
    monkeypatch.setattr(clocks.time, "perf_counter_ns", c.perf_counter_ns)
    monkeypatch.setattr(clocks.time, "sleep", c.sleep)
    return c


@pytest.mark.parametrize(
    ("spin_ns", "sleeps"),
    [(0, True), (200_000, True), (PERIOD_NS, False)],
)
def test_schedule_sleeps_until_the_spin_window_then_polls(clock, spin_ns, sleeps):
    sched = Schedule(PERIOD_NS, catch_up=True, spin_ns=spin_ns)
    stop = threading.Event()
    for n in range(5):
        due = sched.due
        n_sleeps = len(clock.woke)
        late = sched.wait(stop)
        assert 0 <= late <= 2_000  # woke on the deadline (to the fake clock's 1 us step)
        assert sched.due == (n + 2) * PERIOD_NS  # advanced by exactly one period
        # Every sleep of this wait ended at or before the spin window opened.
        assert all(t <= due - spin_ns for t in clock.woke[n_sleeps:])
    assert bool(clock.sleeps) is sleeps


def test_schedule_stop_ends_the_spin(clock):
    sched = Schedule(10 * PERIOD_NS, catch_up=True, spin_ns=PERIOD_NS)
    stop = threading.Event()
    stop.set()
    sched.wait(stop)
    assert clock.now < 10 * PERIOD_NS  # returned without waiting for the deadline


@pytest.mark.parametrize("spin_ns", [0, PERIOD_NS])
def test_schedule_catch_up_or_skip_after_an_overrun(clock, spin_ns):
    for catch_up, due_after in ((True, 2 * PERIOD_NS), (False, 6 * PERIOD_NS)):
        sched = Schedule(PERIOD_NS, catch_up=catch_up, spin_ns=spin_ns)
        clock.now = 5 * PERIOD_NS + 10_000  # a stall: four deadlines behind
        sched.wait(threading.Event())
        assert sched.overruns == 1
        assert sched.due == due_after
        assert sched.skipped == (0 if catch_up else 4)


def test_no_gc_pauses_freezes_disables_and_restores():
    assert gc.isenabled()
    with no_gc_pauses():
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0
    with pytest.raises(RuntimeError), no_gc_pauses():
        raise RuntimeError
    assert gc.isenabled() and gc.get_freeze_count() == 0
    gc.disable()
    try:
        with no_gc_pauses():
            pass
        assert not gc.isenabled()  # a caller's disabled collector stays disabled
    finally:
        gc.enable()
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        with no_gc_pauses():
            pass
        assert gc.get_freeze_count() == frozen  # a caller's frozen heap stays frozen
    finally:
        gc.unfreeze()


FLAGS = (
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "is_fd",
    "is_rx",
    "bitrate_switch",
    "error_state_indicator",
)


@pytest.mark.parametrize("flag", [None, *FLAGS])
def test_tx_message_deep_copy_is_whole_and_independent(flag):
    # One flag set at a time (and a DLC that is not len(data)): a copy that drops a
    # field, or swaps two, fails for one of these.
    m = TxMessage(
        timestamp=12.5,
        arbitration_id=0x1ABCDEF,
        data=bytes(range(8)),
        dlc=9,
        channel="tlfm",
        check=False,
        **dict.fromkeys(FLAGS, False),
    )
    if flag is not None:
        setattr(m, flag, True)
    c = copy.deepcopy(m)
    assert c is not m and c.data is not m.data
    for slot in can.Message.__slots__:
        if slot != "__weakref__":
            assert getattr(c, slot) == getattr(m, slot), slot
    c.data[0] = 0xFF
    assert m.data[0] == 0


@pytest.mark.parametrize("data", [b"", bytes(range(8)), bytearray(b"\x01\x02\x03")])
def test_tx_message_standard_is_the_keyword_constructor_field_for_field(data):
    m = TxMessage.standard(0x110, data, 3.25, "tlfm")
    ref = can.Message(
        arbitration_id=0x110,
        data=data,
        is_extended_id=False,
        check=False,
        timestamp=3.25,
        channel="tlfm",
        is_rx=False,
    )
    for slot in can.Message.__slots__:
        if slot != "__weakref__":
            assert getattr(m, slot) == getattr(ref, slot), slot
            assert type(getattr(m, slot)) is type(getattr(ref, slot)), slot
    assert m.data is not data  # its own copy: the caller's buffer may change


def test_virtual_bus_delivers_tx_messages_intact():
    with (
        can.Bus(interface="virtual", channel="test-tx-message") as a,
        can.Bus(interface="virtual", channel="test-tx-message") as b,
    ):
        port = Port(a, None, "test-tx-message")
        port.send(0x101, bytes([1, 2, 3, 4, 5, 6, 7, 8]))
        got = b.recv(1.0)
    assert got is not None and got.is_rx
    assert (got.arbitration_id, bytes(got.data), got.dlc) == (0x101, bytes(range(1, 9)), 8)


class _CountingRecv:
    """Counts the receives that reach the bus."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus, self.calls = bus, 0
        self.recv_orig = bus.recv

    def __call__(self, timeout: float | None = None) -> can.Message | None:
        self.calls += 1
        return self.recv_orig(timeout)


class _VirtualCalls:
    """Counts, per bus, the receives and sends that reach python-can's VirtualBus (its
    ``_recv_internal`` and its deep copy of a sent frame), patched on the class: a bus
    patched itself is one Port always asks (test_port_asks_a_patched_virtual_bus)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        from can.interfaces import virtual

        self.recv: dict[int, int] = {}
        self.copies = 0
        recv_internal, deepcopy = virtual.VirtualBus._recv_internal, virtual.deepcopy

        def counting_recv(bus: can.BusABC, timeout: float | None) -> object:
            self.recv[id(bus)] = self.recv.get(id(bus), 0) + 1
            return recv_internal(bus, timeout)

        def counting_copy(x: object, memo: object = None) -> object:
            self.copies += 1
            return deepcopy(x, memo)

        monkeypatch.setattr(virtual.VirtualBus, "_recv_internal", counting_recv)
        monkeypatch.setattr(virtual, "deepcopy", counting_copy)

    def of(self, bus: can.BusABC) -> int:
        return self.recv.get(id(bus), 0)


def test_port_answers_an_empty_virtual_bus_without_asking_it_and_loses_no_frame(monkeypatch):
    calls = _VirtualCalls(monkeypatch)
    with (
        can.Bus(interface="virtual", channel="test-port-waiting") as a,
        can.Bus(interface="virtual", channel="test-port-waiting") as b,
    ):
        rx, tx = Port(a), Port(b)
        assert rx.recv(0) is None and calls.of(a) == 0  # nothing waiting: the bus is not asked
        for i in range(3):
            tx.send(0x100 + i, bytes([i, i]))
        # waiting frames are taken from the queue, in order, a wait (0.5 s) for one too
        got = [rx.recv(0.5), rx.recv(0), rx.recv(0), rx.recv(0)]
        assert [(m.arbitration_id, bytes(m.data)) for m in got[:3] if m is not None] == [
            (0x100 + i, bytes([i, i])) for i in range(3)
        ]
        assert got[3] is None and calls.of(a) == 0 and rx.frames_rx == 3  # taken from its queue
        assert rx.recv(0.01) is None and calls.of(a) == 1  # a wait with nothing waiting asks
        assert calls.copies == 0  # nor was python-can's send (its deep copy) called


def _slots(m: can.Message) -> dict[str, object]:
    return {k: getattr(m, k) for k in can.Message.__slots__ if k != "__weakref__"}


@pytest.mark.parametrize("own", [False, True])
@pytest.mark.parametrize("preserve", [False, True])
def test_port_fills_virtual_queues_as_python_can_does(own, preserve, monkeypatch):
    # Port sends into python-can's virtual queues itself (~1.4 us a frame, not ~3.6):
    # every receiver must get what VirtualBus.send gives it, slot for slot and type for type.
    ch = f"test-port-fast-{own}-{preserve}"
    kw = {"receive_own_messages": own, "preserve_timestamps": preserve}
    with (
        can.Bus(interface="virtual", channel=ch, **kw) as a,
        can.Bus(interface="virtual", channel=ch) as b,
        can.Bus(interface="virtual", channel=ch) as c,
    ):
        calls = _VirtualCalls(monkeypatch)
        port = Port(a, None, ch)
        port.send(0x101, bytes([1, 2, 3]))
        assert calls.copies == 0  # the fast path: python-can's send is not called
        fast = [b.recv(0), c.recv(0), a.recv(0) if own else None]
        msg = TxMessage.standard(0x101, bytes([1, 2, 3]), port.now(), ch)
        a.send(msg)  # python-can's own send, for reference
        assert calls.copies == 2 + own
        ref = [b.recv(0), c.recv(0), a.recv(0) if own else None]
    for got, want in zip(fast, ref, strict=True):
        if want is None:
            assert got is None
            continue
        assert got is not None and got is not msg
        g, w = _slots(got), _slots(want)
        assert abs(g.pop("timestamp") - w.pop("timestamp")) < 5.0  # both time.time(), or msg's
        assert g == w and {k: type(v) for k, v in g.items()} == {k: type(v) for k, v in w.items()}
    if preserve:
        assert fast[0].timestamp < msg.timestamp  # the sender's stamp, kept


def test_port_leaves_filters_and_bounded_queues_to_the_bus(monkeypatch):
    calls = _VirtualCalls(monkeypatch)
    with (
        can.Bus(interface="virtual", channel="test-port-filter") as a,
        can.Bus(interface="virtual", channel="test-port-filter", rx_queue_size=4) as b,
        can.Bus(interface="virtual", channel="test-port-filter") as c,
    ):
        a.set_filters([{"can_id": 0x200, "can_mask": 0x7FF}])
        pa, pb, pc = Port(a), Port(b), Port(c)
        pc.send(0x100, b"\x01")
        pc.send(0x200, b"\x02")
        got_a = [m.arbitration_id for _ in range(3) if (m := pa.recv(0)) is not None]
        assert got_a == [0x200] and calls.of(a) == 2  # a filter is the bus's to apply
        got_b = [m.arbitration_id for _ in range(3) if (m := pb.recv(0)) is not None]
        assert got_b == [0x100, 0x200] and calls.of(b) == 2  # a bounded queue: its get


def test_port_send_wakes_a_receiver_waiting_in_another_thread():
    with (
        can.Bus(interface="virtual", channel="test-port-wake") as a,
        can.Bus(interface="virtual", channel="test-port-wake") as b,
    ):
        got: list[can.Message | None] = []
        waiter = threading.Thread(target=lambda: got.append(b.recv(30.0)))
        waiter.start()
        while not b.queue.not_empty._waiters:  # type: ignore[attr-defined]
            threading.Event().wait(0.001)  # the receiver waits on the queue
        Port(a).send(0x123, b"\x07")
        waiter.join(30.0)
    assert got and got[0] is not None and got[0].arbitration_id == 0x123


def test_port_send_on_a_closed_virtual_bus_is_python_cans_error():
    bus = can.Bus(interface="virtual", channel="test-port-closed")
    port = Port(bus)
    bus.shutdown()
    with pytest.raises(can.CanOperationError):
        port.send(0x100, b"")


def test_port_asks_a_patched_virtual_bus():
    # A send that fails (bus off), a spy: a bus patched on itself is always asked.
    with (
        can.Bus(interface="virtual", channel="test-port-patched") as a,
        can.Bus(interface="virtual", channel="test-port-patched") as b,
    ):
        port = Port(a)
        spy = _CountingRecv(a)  # any callable: the Port must call what it finds
        asked: list[can.Message] = []
        a.send = lambda msg, timeout=None: asked.append(msg)  # type: ignore[method-assign]
        port.send(0x100, b"\x01")
        assert [m.arbitration_id for m in asked] == [0x100] and b.recv(0) is None
        a.recv = spy  # type: ignore[method-assign]
        assert port.recv(0) is None and spy.calls == 1


def test_port_asks_any_other_bus_even_when_nothing_waits():
    # A FaultyBus holds frames of its own (delays, reordering): only the bus can tell.
    with FaultyBus(
        can.Bus(interface="virtual", channel="test-port-other"), FaultSpec(), lambda: 0.0, 0
    ) as faulty:
        port = Port(faulty)
        spy = _CountingRecv(faulty)
        faulty.recv = spy  # type: ignore[method-assign]
        assert port.recv(0) is None and spy.calls == 1


def test_realtime_firmware_ends_when_the_plant_goes_quiet():
    from firmware_model.fw_node import FirmwareNode
    from firmware_model.params import PAPER_PARAMS
    from firmware_model.smc_q15 import smc_init_q15

    with can.Bus(interface="virtual", channel="test-fw-idle") as bus:
        port = Port(bus)
        sched = Schedule(clocks.time.perf_counter_ns(), catch_up=False, spin_ns=PERIOD_NS)
        cpu: list[int] = []
        fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
        ended = loops.realtime_firmware(fw, port, None, threading.Event(), sched, cpu, 20)
    assert ended == "idle"
    assert len(cpu) == 20  # exactly idle_ticks deadlines with nothing received


# -- a stop (SIGINT/SIGTERM sets it) ends every loop between two ticks -----------------------

STOP_AT = 5  # the stop comes during this wait (1-based), as a signal during a sleep does


class StopDuringWait:
    """A schedule whose ``STOP_AT``-th wait sets ``stop``: no clock, only the order of
    events, so the check cannot depend on how fast the machine is."""

    def __init__(self) -> None:
        self.due = 0
        self.waits = 0

    def wait(self, stop: threading.Event) -> int:
        self.waits += 1
        self.due += PERIOD_NS
        if self.waits == STOP_AT:
            stop.set()
        return 0


class StopAfterChecks(threading.Event):
    """An event that becomes set at its ``STOP_AT``-th ``is_set()`` (lock-step loops
    have no schedule: they check the event once a tick)."""

    def __init__(self) -> None:
        super().__init__()
        self.checks = 0

    def is_set(self) -> bool:
        self.checks += 1
        if self.checks == STOP_AT:
            self.set()
        return super().is_set()


@pytest.fixture
def nodes():
    from firmware_model.fw_node import FirmwareNode
    from firmware_model.params import PAPER_PARAMS
    from firmware_model.smc_q15 import smc_init_q15
    from rig.hil.plant_node import PlantNode
    from rig.plant.simulator import PlantSim

    with (
        can.Bus(interface="virtual", channel="test-stop") as a,
        can.Bus(interface="virtual", channel="test-stop") as b,
    ):
        plant = PlantNode(PlantSim())
        fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
        yield plant, fw, Port(a), Port(b)


def test_realtime_plant_stops_between_ticks(nodes):
    plant, _fw, pport, _fport = nodes
    cpu: list[int] = []
    n = loops.realtime_plant(
        plant, pport, 60_000, threading.Event(), Recorder(), StopDuringWait(), cpu
    )
    # Ticks 1..4 ran; the stop came in the 5th wait and no tick ran after it.
    assert n == STOP_AT - 1 and len(cpu) == STOP_AT - 1 and plant.tick == STOP_AT - 1


def test_realtime_firmware_stops_between_ticks(nodes):
    _plant, fw, _pport, fport = nodes
    cpu: list[int] = []
    ended = loops.realtime_firmware(fw, fport, None, threading.Event(), StopDuringWait(), cpu)
    assert ended == "interrupted" and len(cpu) == STOP_AT - 1


def test_realtime_both_stops_between_ticks(nodes):
    plant, fw, pport, fport = nodes
    psched, fsched = StopDuringWait(), StopDuringWait()
    cpu_p: list[int] = []
    cpu_f: list[int] = []
    both = loops.BothNodes(plant, fw, pport, fport, Recorder())
    n = loops.realtime_both(both, 60_000, threading.Event(), psched, fsched, cpu_p, cpu_f)
    # Whichever schedule saw the stop, nothing ran after it: one wait more than ticks run.
    assert psched.waits + fsched.waits == len(cpu_p) + len(cpu_f) + 1
    assert n == len(cpu_p) == plant.tick < STOP_AT


def test_lockstep_both_stops_between_ticks(nodes):
    plant, fw, pport, fport = nodes
    stop = StopAfterChecks()
    n = loops.lockstep_both(loops.BothNodes(plant, fw, pport, fport, Recorder()), 60_000, stop)
    assert n == STOP_AT - 1 and plant.tick == STOP_AT - 1


def test_lateness_histogram_is_bounded_and_exact_at_the_max():
    from rig.hil.histogram import HIST_BINS_US, UsHistogram

    h = UsHistogram(over_ns=500_000)
    values = [i * 997 for i in range(5000)] + [123_456_789]
    for v in values:
        h.add_ns(v)
    a = np.asarray(values, dtype=float) / 1000.0
    assert len(h.bins) == HIST_BINS_US + 1  # however many values
    assert h.count == len(values) and h.max_ns == 123_456_789
    assert h.over == int((a > 500.0).sum())
    for q in (50, 99):
        assert abs(h.percentile_us(q) - np.percentile(a, q)) <= 1.0
    both = UsHistogram.merged([h, h])
    assert both.count == 2 * h.count and both.percentile_us(50) == h.percentile_us(50)


class _EchoPort:
    """A port whose bus hands back every frame the firmware sent (its own echoes, as some
    interfaces do), plus a stranger's frame: nothing a plant sends."""

    def __init__(self) -> None:
        self.queue: list[can.Message] = []
        self.frames_tx = 0

    def send(self, can_id: int, data: bytes) -> None:
        self.frames_tx += 1
        self.queue.append(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        self.queue.append(can.Message(arbitration_id=0x7FF, data=b"\0", is_extended_id=False))

    def recv(self, timeout: float) -> can.Message | None:
        return self.queue.pop(0) if self.queue else None


def test_realtime_firmware_idles_out_on_its_own_echoes():
    # Before, any received frame reset the idle count: a firmware that hears its own
    # torque frames (or other traffic) never noticed that its plant had died.
    from firmware_model.fw_node import FirmwareNode
    from firmware_model.params import PAPER_PARAMS
    from firmware_model.smc_q15 import smc_init_q15

    sched = StopDuringWait()  # never stops before the idle rule does: STOP_AT > idle
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    cpu: list[int] = []
    ended = loops.realtime_firmware(fw, _EchoPort(), None, threading.Event(), sched, cpu, 3)
    assert ended == "idle" and len(cpu) == 3
