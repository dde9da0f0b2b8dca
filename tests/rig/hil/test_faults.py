"""The faults: the spec parser (rig.hil.fault_spec), FaultyBus (rig.hil.buses) on
python-can's virtual bus, the report (rig.hil.fault_report)."""

import dataclasses
import itertools
import math
import threading

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import codec
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import smc_init_q15
from rig.hil import buses
from rig.hil.buses import FaultyBus
from rig.hil.fault_report import detected_from_counters, fault_report
from rig.hil.fault_spec import (
    FAULT_KINDS,
    FaultSpec,
    FaultSpecError,
    format_fault_spec,
    parse_fault_spec,
)
from rig.hil.loops import BothNodes, lockstep_both
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.hil.port import NoFaults, Port
from rig.hil.recorder import Recorder
from rig.plant.simulator import PlantSim
from tests.rig.hil.one_process import faulty_lockstep

N_RATE = 20_000  # frames for the rate tests
SIGMA = 5  # binomial tolerance: 5 standard deviations (a false failure ~ 6e-7 per test)
TICK_S = 1e-3
E2E_IDS = (codec.SENSOR1_ID, codec.SENSOR2_ID, codec.TORQUE_ID)
_channels = itertools.count()


class Clock:
    """A fake clock: the test sets ``t``."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def rig():
    """``make(spec, stream)`` -> (FaultyBus on the sender, plain receiver, clock)."""
    opened: list[can.BusABC] = []

    def make(spec: FaultSpec, stream: int = 0, clock: Clock | None = None):
        channel = f"test-faults-{next(_channels)}"
        rx = can.Bus(interface="virtual", channel=channel)
        clock = clock or Clock()
        tx = FaultyBus(can.Bus(interface="virtual", channel=channel), spec, clock, stream)
        opened.extend((rx, tx))
        return tx, rx, clock

    yield make
    for bus in opened:
        bus.shutdown()


def frame(i: int, can_id: int = 0x123) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=False, data=i.to_bytes(8, "little"))


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0)) is not None:
        out.append(msg)
    return out


def index(msg: can.Message) -> int:
    return int.from_bytes(msg.data, "little")


def send_ticks(tx: FaultyBus, clock: Clock, n: int, dt: float = TICK_S) -> list[can.Message]:
    sent = []
    for i in range(n):
        clock.t = i * dt
        msg = frame(i)
        tx.send(msg)
        sent.append(msg)
    return sent


def binomial_ok(k: int, n: int, p: float) -> bool:
    """k within SIGMA standard deviations of n p (Binomial(n, p))."""
    return abs(k - n * p) <= SIGMA * math.sqrt(n * p * (1 - p))


# -- the spec ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("", FaultSpec()),
        ("  ", FaultSpec()),
        ("drop=0", FaultSpec()),
        ("drop=0.05", FaultSpec(drop=0.05)),
        ("dup=0.01", FaultSpec(duplicate=0.01)),
        ("duplicate=1", FaultSpec(duplicate=1.0)),
        ("corrupt=0.01", FaultSpec(corrupt=0.01)),
        ("reorder=0.01", FaultSpec(reorder=0.01)),
        ("delay=2ms", FaultSpec(delay_s=0.002)),
        ("delay=2", FaultSpec(delay_s=2.0)),
        ("delay=0.5s", FaultSpec(delay_s=0.5)),
        ("jitter=500us", FaultSpec(jitter_s=0.0005)),
        ("jitter=0.1ms", FaultSpec(jitter_s=0.0001)),
        ("delay=1e-3", FaultSpec(delay_s=0.001)),
        ("outage=5.0s+0.2s", FaultSpec(outages=((5.0, 0.2),))),
        ("outage=5+200ms,outage=7s+1", FaultSpec(outages=((5.0, 0.2), (7.0, 1.0)))),
        ("babble=0x123@2000", FaultSpec(babble_id=0x123, babble_hz=2000.0)),
        ("babble=291@2000", FaultSpec(babble_id=0x123, babble_hz=2000.0)),
        ("babble=0x7FF@0.5", FaultSpec(babble_id=0x7FF, babble_hz=0.5)),
        ("seed=7", FaultSpec(seed=7)),
        (
            "drop=0.05,corrupt=0.01,delay=2ms,jitter=500us,outage=5.0s+0.2s,seed=7",
            FaultSpec(
                drop=0.05,
                corrupt=0.01,
                delay_s=0.002,
                jitter_s=0.0005,
                outages=((5.0, 0.2),),
                seed=7,
            ),
        ),
        (" drop = 0.1 , seed = 3 ", FaultSpec(drop=0.1, seed=3)),
    ],
)
def test_parse_good_specs(text, spec):
    assert parse_fault_spec(text) == spec


@pytest.mark.parametrize(
    ("text", "item", "hint"),
    [
        ("drop=abc", "drop=abc", "drop needs a probability in [0, 1], e.g. drop=0.05"),
        ("drop=1.5", "drop=1.5", "e.g. drop=0.05"),
        ("drop=-0.1", "drop=-0.1", "e.g. drop=0.05"),
        ("drop=nan", "drop=nan", "e.g. drop=0.05"),
        ("drop", "drop", "e.g. drop=0.05"),
        ("drop=", "drop=", "e.g. drop=0.05"),
        ("corrupt=0.1,dup=2", "dup=2", "e.g. dup=0.01"),
        ("loss=0.1", "loss=0.1", "known keys: drop, dup"),
        ("delay=2 ms", "delay=2 ms", "e.g. delay=2ms"),
        ("delay=2min", "delay=2min", "e.g. delay=2ms"),
        ("delay=-1ms", "delay=-1ms", "e.g. delay=2ms"),
        ("jitter=1e999", "jitter=1e999", "e.g. jitter=500us"),
        ("outage=5s", "outage=5s", "e.g. outage=5.0s+0.2s"),
        ("outage=5s+0", "outage=5s+0", "LENGTH > 0"),
        ("outage=x+1", "outage=x+1", "e.g. outage=5.0s+0.2s"),
        ("babble=0x123", "babble=0x123", "e.g. babble=0x123@2000"),
        ("babble=0x800@100", "babble=0x800@100", "11-bit ID"),
        ("babble=0x123@0", "babble=0x123@0", "e.g. babble=0x123@2000"),
        ("babble=zz@10", "babble=zz@10", "e.g. babble=0x123@2000"),
        ("seed=-1", "seed=-1", "e.g. seed=7"),
        ("seed=1.5", "seed=1.5", "e.g. seed=7"),
        ("drop=0.1,drop=0.2", "drop=0.2", "given twice"),
        ("drop=0.1,,seed=1", "", "empty item"),
        ("drop=0.1,", "", "empty item"),
    ],
)
def test_parse_bad_specs_name_the_item_in_one_line(text, item, hint):
    with pytest.raises(FaultSpecError) as info:
        parse_fault_spec(text)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"fault spec item {item!r}: ")
    assert hint in msg
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"drop": 1.5},
        {"corrupt": -0.1},
        {"reorder": math.nan},
        {"delay_s": -1e-3},
        {"jitter_s": math.inf},
        {"outages": ((1.0, 0.0),)},
        {"outages": ((-1.0, 1.0),)},
        {"outages": (1.0, 2.0)},
        {"babble_id": 0x800, "babble_hz": 10.0},
        {"babble_id": 0x100},
        {"babble_hz": 10.0},
        {"seed": -1},
    ],
)
def test_fault_spec_checks_its_fields(kwargs):
    with pytest.raises(FaultSpecError, match=r"^FaultSpec\."):
        FaultSpec(**kwargs)


probabilities = st.one_of(st.just(0.0), st.floats(0, 1))
times = st.one_of(st.just(0.0), st.floats(0, 1e3))


@given(
    spec=st.builds(
        FaultSpec,
        **dict.fromkeys(("drop", "duplicate", "corrupt", "reorder"), probabilities),
        **dict.fromkeys(("delay_s", "jitter_s"), times),
        outages=st.lists(
            st.tuples(st.floats(0, 1e3), st.floats(1e-6, 1e3, exclude_min=False)), max_size=3
        ).map(tuple),
        seed=st.integers(0, 2**64),
    ),
    babble=st.one_of(st.none(), st.tuples(st.integers(0, 0x7FF), st.floats(1e-3, 1e6))),
)
def test_format_then_parse_is_the_identity(spec, babble):
    if babble:  # the ID and its rate come together or not at all
        spec = dataclasses.replace(spec, babble_id=babble[0], babble_hz=babble[1])
    assert parse_fault_spec(format_fault_spec(spec)) == spec


# -- FaultyBus: pass-through ---------------------------------------------------------------


def test_no_faults_pass_every_frame_unchanged_in_order(rig):
    tx, rx, clock = rig(FaultSpec())
    sent = send_ticks(tx, clock, 1000)
    got = drain(rx)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
    assert tx.injected == dict.fromkeys(FAULT_KINDS, 0)
    assert tx.corrupted == [] and tx.pending == 0 and tx.frames_offered == 1000


def test_paused_faults_pass_every_frame_then_resume(rig):
    tx, rx, _ = rig(FaultSpec(drop=1.0))
    with tx.paused():  # the start-up handshake: the faults begin with tick 0
        for i in range(3):
            tx.send(frame(i))
    tx.send(frame(3))
    assert [index(m) for m in drain(rx)] == [0, 1, 2]
    assert tx.injected["drop"] == 1 and tx.frames_offered == 1


def test_tap_rx_sees_every_frame_before_the_faults_and_sets_when_it_was_sent():
    with (
        can.Bus(interface="virtual", channel="test-faults-tap") as peer,
        FaultyBus(
            can.Bus(interface="virtual", channel="test-faults-tap"),
            FaultSpec(outages=((0.0, 1.0),)), Clock(5.0), rx_stream=1,
        ) as bus,
    ):  # fmt: skip
        seen: list[int] = []
        sent_at = Clock(0.5)  # inside the outage, though the bus's clock is past it
        assert bus.tap_rx(lambda m: seen.append(index(m)), sent_at)
        peer.send(frame(7))
        assert bus.recv(0.5) is None and seen == [7]  # tapped, then cut by the outage
        sent_at.t = 2.0
        peer.send(frame(8))
        got = bus.recv(0.5)
        assert got is not None and index(got) == 8 and seen == [7, 8]


def test_a_port_offers_the_same_fault_control_on_a_bus_without_faults(rig):
    tx, rx, _ = rig(FaultSpec())
    assert Port(tx).faults is tx
    plain = Port(rx).faults
    assert isinstance(plain, NoFaults)
    assert plain.tap_rx(lambda m: None, Clock()) is False  # the caller sees frames itself
    with plain.paused():
        pass


def test_frame_kinds_pass_through(rig):
    tx, rx, _ = rig(FaultSpec())
    tx.send(can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\x01\x02"))
    tx.send(can.Message(arbitration_id=0x55, is_extended_id=False, is_remote_frame=True, dlc=3))
    ext, rtr = drain(rx)
    assert ext.is_extended_id and ext.arbitration_id == 0x1ABCDEF0 and ext.data == b"\x01\x02"
    assert rtr.is_remote_frame and rtr.dlc == 3 and not rtr.is_extended_id


def test_bus_basics(rig):
    tx, _, _ = rig(FaultSpec())
    assert isinstance(tx, can.BusABC)
    assert tx.channel_info.startswith("faulty(") and str(tx) == tx.channel_info
    inner = tx.inner
    tx.shutdown()
    tx.shutdown()  # twice is harmless, as for any python-can bus
    with pytest.raises(can.CanOperationError):
        inner.send(frame(0))


# -- FaultyBus: each fault -----------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drop_rate_within_binomial_tolerance(rig, seed):
    p = 0.05
    tx, rx, clock = rig(FaultSpec(drop=p, seed=seed))
    send_ticks(tx, clock, N_RATE)
    got = drain(rx)
    dropped = N_RATE - len(got)
    assert tx.injected["drop"] == dropped
    assert binomial_ok(dropped, N_RATE, p), dropped
    indices = [index(m) for m in got]
    assert indices == sorted(indices)  # survivors keep their order


def test_every_corrupt_frame_differs_in_exactly_one_bit(rig):
    p = 0.1
    tx, rx, clock = rig(FaultSpec(corrupt=p, seed=3))
    originals = [bytes(range(i % 200, i % 200 + 8)) for i in range(N_RATE)]
    sent = []
    for i, data in enumerate(originals):
        clock.t = i * TICK_S
        msg = can.Message(arbitration_id=0x100 + i % 3, is_extended_id=False, data=data)
        tx.send(msg)
        sent.append(msg)
    got = drain(rx)
    assert len(got) == N_RATE
    flipped = []
    for orig, msg in zip(sent, got, strict=True):
        bits = bin(int.from_bytes(bytes(orig.data), "little") ^ int.from_bytes(msg.data, "little"))
        assert bits.count("1") in (0, 1)
        if bits.count("1"):
            flipped.append((orig.arbitration_id, bytes(orig.data), bytes(msg.data)))
    assert flipped == tx.corrupted
    assert len(flipped) == tx.injected["corrupt"]
    assert binomial_ok(len(flipped), N_RATE, p)
    assert [bytes(m.data) for m in sent] == originals  # the caller's Messages untouched


def test_corrupt_leaves_frames_without_data_alone(rig):
    tx, rx, _ = rig(FaultSpec(corrupt=1.0))
    tx.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=b""))
    (msg,) = drain(rx)
    assert msg.data == b"" and tx.injected["corrupt"] == 0


def test_duplicates_arrive_twice(rig):
    p = 0.1
    tx, rx, clock = rig(FaultSpec(duplicate=p, seed=4))
    send_ticks(tx, clock, N_RATE)
    indices = [index(m) for m in drain(rx)]
    runs = [len(list(g)) for _, g in itertools.groupby(indices)]
    assert [k for k, _ in itertools.groupby(indices)] == list(range(N_RATE))
    assert set(runs) == {1, 2}
    assert runs.count(2) == tx.injected["duplicate"]
    assert binomial_ok(runs.count(2), N_RATE, p)


def test_delay_holds_a_frame_until_the_clock_passes_its_due_time(rig):
    tx, rx, clock = rig(FaultSpec(delay_s=0.002))
    clock.t = 0.005
    tx.send(frame(1))
    assert drain(rx) == [] and tx.pending == 1 and tx.injected["delay"] == 1
    clock.t = 0.0069
    tx.pump()
    assert tx.recv(0) is None  # the sender's receive path pumps too
    assert drain(rx) == []
    clock.t = 0.007
    assert tx.recv(0) is None
    (msg,) = drain(rx)
    assert index(msg) == 1 and tx.pending == 0


def test_lockstep_clock_delay_is_an_exact_number_of_ticks(rig):
    """tick * 1e-3 rounding never moves a 2 ms delay off two ticks."""
    tx, rx, clock = rig(FaultSpec(delay_s=0.002))
    arrival = {}
    for tick in range(1000):
        clock.t = tick * TICK_S
        tx.send(frame(tick))
        for msg in drain(rx):
            arrival[index(msg)] = tick
    assert all(arrival[i] == i + 2 for i in range(998))


def test_jitter_stays_within_delay_plus_jitter(rig):
    delay, jitter, dt = 0.001, 0.001, 1e-5
    tx, rx, clock = rig(FaultSpec(delay_s=delay, jitter_s=jitter, seed=5))
    sent_at, lateness = {}, []
    for step in range(20_000):
        clock.t = step * dt
        if step % 100 == 0:
            sent_at[step] = clock.t
            tx.send(frame(step))
        tx.pump()
        for msg in drain(rx):
            lateness.append(clock.t - sent_at[index(msg)])
    assert len(lateness) == len(sent_at) - tx.pending
    assert min(lateness) >= delay - 1e-9
    assert max(lateness) <= delay + jitter + dt + 1e-9
    assert max(lateness) - min(lateness) > jitter / 2  # it does jitter


def test_reorder_always_swaps_neighbours(rig):
    tx, rx, clock = rig(FaultSpec(reorder=1.0))
    send_ticks(tx, clock, 10)
    assert [index(m) for m in drain(rx)] == [1, 0, 3, 2, 5, 4, 7, 6, 9, 8]
    assert tx.injected["reorder"] == 5 and tx.pending == 0


def test_reorder_sends_a_held_frame_right_after_the_next(rig):
    p = 0.05
    tx, rx, clock = rig(FaultSpec(reorder=p, seed=6))
    send_ticks(tx, clock, N_RATE)
    indices = [index(m) for m in drain(rx)]
    assert len(indices) == N_RATE - tx.pending
    swaps = [i for i in range(len(indices) - 1) if indices[i] > indices[i + 1]]
    assert all(indices[i] == indices[i + 1] + 1 for i in swaps)
    assert len(swaps) == tx.injected["reorder"] - tx.pending
    assert binomial_ok(tx.injected["reorder"], N_RATE, p / (1 + p))  # a released frame waits
    missing = set(range(N_RATE)) - set(indices)
    assert len(set(indices)) == len(indices) and len(missing) == tx.pending  # the last held


def test_outage_drops_everything_in_its_window_and_nothing_outside(rig):
    tx, rx, clock = rig(FaultSpec(outages=((0.1, 0.05), (0.2, 0.001))))
    send_ticks(tx, clock, 300)
    got = {index(m) for m in drain(rx)}
    lost = set(range(100, 150)) | {200}
    assert got == set(range(300)) - lost
    assert tx.injected["outage"] == len(lost)


def test_outage_cuts_the_receive_direction_too():
    clock = Clock()
    with (
        can.Bus(interface="virtual", channel="test-faults-rxcut") as peer,  # not wrapped
        FaultyBus(
            can.Bus(interface="virtual", channel="test-faults-rxcut"),
            FaultSpec(outages=((0.1, 0.05),)),
            clock,
        ) as faulty,
    ):
        for tick in range(300):
            clock.t = tick * TICK_S
            peer.send(frame(tick))
            peer.send(frame(tick))
            got = drain(faulty)
            assert len(got) == (0 if 100 <= tick < 150 else 2)
        assert faulty.injected["outage"] == 100


def test_delayed_frame_due_inside_an_outage_is_lost(rig):
    tx, rx, clock = rig(FaultSpec(delay_s=0.01, outages=((0.1, 0.05),)))
    send_ticks(tx, clock, 300)
    clock.t = 1.0
    tx.pump()
    got = {index(m) for m in drain(rx)}
    # frames sent in [0.09, 0.14) are due in the window; those sent in [0.14, 0.15) are sent in it
    assert got == set(range(300)) - set(range(90, 150))
    assert tx.injected["outage"] == 60


@pytest.mark.parametrize("hz", [2000.0, 333.0])
def test_babble_rate_and_frames(rig, hz):
    tx, _, clock = rig(FaultSpec(babble_id=0x123, babble_hz=hz, seed=8))
    got = []
    for tick in range(1, 1001):
        clock.t = tick * TICK_S
        got += drain(tx)
    assert abs(len(got) - hz * 1.0) <= 1
    assert len(got) == tx.injected["babble"]
    assert all(m.arbitration_id == 0x123 and not m.is_extended_id for m in got)
    assert all(len(m.data) == 8 and m.dlc == 8 for m in got)
    assert len({bytes(m.data) for m in got}) > 0.99 * len(got)  # random data


def test_babble_reaches_the_receive_path_only(rig):
    tx, rx, clock = rig(FaultSpec(babble_id=0x7FF, babble_hz=1000.0))
    clock.t = 0.01
    tx.send(frame(0))
    assert [index(m) for m in drain(rx)] == [0]  # the wire carries only what was sent
    assert len(drain(tx)) == 10


def test_no_babble_inside_an_outage(rig):
    tx, _, clock = rig(FaultSpec(babble_id=0x7FF, babble_hz=1000.0, outages=((0.2, 0.3),)))
    n = 0
    for tick in range(1, 1001):
        clock.t = tick * TICK_S
        n += len(drain(tx))
    assert n == 700 == tx.injected["babble"]


EVERYTHING = FaultSpec(
    drop=0.05, duplicate=0.05, corrupt=0.05, reorder=0.05, delay_s=0.002, jitter_s=0.0005,
    outages=((0.5, 0.1),), babble_id=0x123, babble_hz=500.0, seed=11,
)  # fmt: skip


def _run_sequence(rig, spec: FaultSpec, stream: int) -> list[tuple[int, int, bytes]]:
    tx, rx, clock = rig(spec, stream)
    seen = []
    for tick in range(2000):
        clock.t = tick * TICK_S
        tx.send(frame(tick))
        seen += [(tick, m.arbitration_id, bytes(m.data)) for m in drain(rx)]
        seen += [(tick, m.arbitration_id, bytes(m.data)) for m in drain(tx)]
    return seen


def test_same_seed_gives_the_identical_frame_sequence(rig):
    assert _run_sequence(rig, EVERYTHING, 0) == _run_sequence(rig, EVERYTHING, 0)


def test_streams_and_seeds_differ(rig):
    a = _run_sequence(rig, EVERYTHING, 0)
    assert a != _run_sequence(rig, EVERYTHING, 1)
    other = dataclasses.replace(EVERYTHING, seed=12)
    assert a != _run_sequence(rig, other, 0)


# -- single-bit errors against the E2E check -----------------------------------------------


def _protected_frames() -> list[tuple[int, bytes]]:
    frames = []
    for c in range(16):
        for th, thd, ph in ((0, 0, 0), (-32768, 32767, 1), (1234, -5678, 91)):
            frames.append((codec.SENSOR1_ID, codec.encode_sensor(1, c, th, thd, ph)))
            frames.append((codec.SENSOR2_ID, codec.encode_sensor(2, c, th, thd, ph, sat=True)))
            frames.append((codec.TORQUE_ID, codec.encode_torque(c, th, thd, c & 1, 0, 1, 65535)))
    return frames


def test_every_single_bit_error_in_a_protected_frame_fails_check_e2e():
    for can_id, data in _protected_frames():
        assert codec.check_e2e(can_id, data)
        for bit in range(64):
            bad = bytearray(data)
            bad[bit >> 3] ^= 1 << (bit & 7)
            assert not codec.check_e2e(can_id, bad), (hex(can_id), data.hex(), bit)


def test_faultybus_corrupted_sensor_and_torque_frames_fail_check_e2e(rig):
    tx, rx, clock = rig(FaultSpec(corrupt=1.0, seed=9))
    frames = _protected_frames() * 20
    for i, (can_id, data) in enumerate(frames):
        clock.t = i * TICK_S
        tx.send(can.Message(arbitration_id=can_id, is_extended_id=False, data=data))
    got = drain(rx)
    assert len(got) == len(frames) == tx.injected["corrupt"]
    assert not any(codec.check_e2e(m.arbitration_id, m.data) for m in got)


# -- a blocking recv, on a fake clock -------------------------------------------------------


class SleepyBus:
    """An inner bus on a fake clock: ``recv(timeout)`` sleeps the clock that long and gets
    nothing; ``send`` records the clock's time."""

    channel_info = "sleepy"

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, can.Message]] = []
        self.waits: list[float | None] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.t, msg))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        assert timeout is not None  # a blocking recv never blocks for ever
        self.waits.append(timeout)
        self.clock.t += timeout
        return None

    def shutdown(self) -> None:
        pass


def test_blocking_recv_still_releases_held_frames_on_time(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(buses, "_wait_clock", clock)  # FaultyBus.recv's timeout arithmetic
    inner = SleepyBus(clock)
    tx = FaultyBus(inner, FaultSpec(delay_s=0.02), clock)  # type: ignore[arg-type]
    try:
        tx.send(frame(1))
        assert inner.sent == []  # held for its delay
        assert tx.recv(0.2) is None  # waits the whole 0.2 s, releasing the frame on the way
    finally:
        tx.shutdown()
    ((released_at, msg),) = inner.sent
    assert index(msg) == 1
    assert released_at == pytest.approx(0.02)  # when it fell due, not when the wait ended
    assert inner.waits[0] == pytest.approx(0.02)  # the first wait ends at the due frame
    assert clock.t == pytest.approx(0.2)


# -- in the rig's lock-step loop -----------------------------------------------------------


def _lockstep(spec: FaultSpec, n_ticks: int = 1000):
    return faulty_lockstep(spec, n_ticks, f"test-faults-{next(_channels)}")


def _counters(plant: PlantNode, fw: FirmwareNode) -> tuple[dict, dict]:
    firmware = {
        "rejected": fw.rejects(),
        "lost_frames": fw.fw.lost_frames,
        "watchdog_trips": fw.fw.trips,
    }
    return firmware, {
        "rx": {r.name.lower(): plant.rx[r] for r in PlantRxReason},
        "lost_frames": plant.lost_frames,
    }


def test_lockstep_without_faults_is_the_unwrapped_run():
    _, _, rec, _ = _lockstep(FaultSpec())
    ref_plant = PlantNode(PlantSim())
    ref_fw = FirmwareNode(smc_init_q15(PAPER_PARAMS))
    ref = Recorder()
    with (
        can.Bus(interface="virtual", channel="test-faults-ref") as a,
        can.Bus(interface="virtual", channel="test-faults-ref") as b,
    ):
        nodes = BothNodes(ref_plant, ref_fw, Port(a), Port(b), ref)
        lockstep_both(nodes, 1000, threading.Event())
    assert rec.x == ref.x and rec.raw == ref.raw


def test_lockstep_delay_lands_whole_ticks_later():
    plant, fw, _, _ = _lockstep(FaultSpec(delay_s=0.002))
    # The firmware sends a torque every tick (zero in INIT, from its first tick); each one
    # reaches the plant 2 ticks after it was sent, so from tick 2 on every torque answers
    # an older tick. In lock-step a torque must answer the current tick: every one is
    # refused as WRONG_TICK, and the driver is off once the watchdog runs out.
    assert plant.rx[PlantRxReason.WRONG_TICK] == plant.tick - 2
    assert plant.rx[PlantRxReason.OK] == 0
    assert plant.driver_off_ticks == plant.tick - (plant.watchdog_ticks - 1)  # ages 1, 2, 3...
    assert fw.fw.lost_frames == 0 and fw.rejects()["bad_crc"] == 0


def test_lockstep_runs_are_reproducible():
    a = _lockstep(EVERYTHING)
    b = _lockstep(EVERYTHING)
    assert a[2].x == b[2].x and a[2].raw == b[2].raw
    assert [bus.injected for bus in a[3]] == [bus.injected for bus in b[3]]


def test_lockstep_corrupt_attribution():
    """Every corrupted E2E frame is caught; the unprotected FwStatus ones cannot be."""
    spec = FaultSpec(corrupt=0.02, seed=13)
    plant, fw, _, buses = _lockstep(spec, 3000)
    corrupted = [c for bus in buses for c in bus.corrupted]
    protected = sum(1 for can_id, _, _ in corrupted if can_id in E2E_IDS)
    assert protected > 20
    det = detected_from_counters(spec, *_counters(plant, fw))
    assert det["corrupt"] == protected
    report = fault_report(spec, buses, det)
    assert report["corrupt"] == {
        "injected": len(corrupted),
        "injected_e2e": protected,
        "detected": protected,
    }


def test_lockstep_duplicates_are_stale_rejects():
    spec = FaultSpec(duplicate=0.02, seed=14)
    plant, fw, _, buses = _lockstep(spec, 3000)
    det = detected_from_counters(spec, *_counters(plant, fw))
    dup_e2e = sum(bus.injected["duplicate"] for bus in buses)
    assert 0 < det["duplicate"] <= dup_e2e  # all but FwStatus copies


# -- the report ----------------------------------------------------------------------------


def test_fault_report_layout(rig):
    spec = FaultSpec(drop=0.5, babble_id=0x222, babble_hz=1000.0, seed=1)
    tx, _, clock = rig(spec)
    send_ticks(tx, clock, 100)
    drain(tx)
    det = dict.fromkeys(FAULT_KINDS, 0)
    det["delay"] = None
    report = fault_report(spec, [tx], det)
    assert report["spec"] == format_fault_spec(spec)
    assert report["in_flight"] == 0
    assert set(report) == {"spec", "in_flight", *FAULT_KINDS}
    assert report["drop"]["injected"] == tx.injected["drop"] > 0
    assert report["babble"]["injected"] == tx.injected["babble"] == 99
    assert report["delay"] == {"injected": 0, "injected_e2e": 0, "detected": None}


FW = {
    "rejected": {
        "wrong_id": 7,
        "wrong_length": 1,
        "bad_crc": 5,
        "stale_counter": 3,
        "out_of_range": 2,
    },
    "lost_frames": 11,
    "watchdog_trips": 2,
}
PLANT = {
    "rx": {"ok": 100, "not_for_plant": 9, "wrong_length": 0, "bad_crc": 4, "stale": 1},
    "lost_frames": 6,
}


@pytest.mark.parametrize(
    ("babble_id", "babble"),
    [(None, 0), (0x123, 7), (0x110, 5), (0x111, 5), (0x100, 4), (0x010, 0), (0x300, 0)],
)
def test_detected_from_counters(babble_id, babble):
    spec = FaultSpec(babble_id=babble_id, babble_hz=10.0 if babble_id is not None else 0)
    det = detected_from_counters(spec, FW, PLANT)
    assert det == {
        "drop": 17,
        "duplicate": 4,
        "corrupt": 10,
        "delay": None,
        "reorder": None,
        "outage": 2,
        "babble": babble,
    }


def test_detected_from_counters_with_one_side_unknown():
    det = detected_from_counters(FaultSpec(), None, PLANT)
    assert det["corrupt"] == 4 and det["drop"] == 6 and det["outage"] is None
    det = detected_from_counters(FaultSpec(babble_id=0x100, babble_hz=1.0), FW, None)
    assert det["corrupt"] == 6 and det["babble"] is None
    assert set(detected_from_counters(FaultSpec(), None, None).values()) <= {None, 0}
