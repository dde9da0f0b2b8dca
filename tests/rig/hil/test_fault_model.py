"""The fault model in tick time (rig.hil.fault_model): FaultLane and Babbler alone, no bus,
and FaultyBus delivering exactly what the model returns."""

import itertools
import random

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rig.hil.buses import FaultyBus
from rig.hil.fault_model import (
    CLOCK_EPS_S,
    Babbler,
    Delivered,
    FaultLane,
    Frame,
    Injection,
    in_outage,
)
from rig.hil.fault_spec import FAULT_KINDS, FaultSpec

TICK_S = 1e-3
N_TICKS = 60  # ticks a property runs: long enough for delays, reorders and two outages
_channels = itertools.count()

Tick = list[Frame[int]]  # the frames sent at one tick, in order


def t_of(n: int) -> float:
    return n * TICK_S  # as rig.hil.clocks.TickClock reads tick n


probability = st.sampled_from([0.0, 0.0, 0.1, 0.5, 1.0]) | st.floats(0, 1)
specs = st.builds(
    FaultSpec,
    drop=probability,
    duplicate=probability,
    corrupt=probability,
    reorder=probability,
    delay_s=st.sampled_from([0.0, 0.001, 0.002, 0.0105]) | st.floats(0, 0.01),
    jitter_s=st.sampled_from([0.0, 0.0005, 0.003]) | st.floats(0, 0.005),
    outages=st.lists(
        st.tuples(st.integers(0, N_TICKS).map(t_of), st.integers(1, 20).map(t_of)), max_size=2
    ).map(tuple),
    seed=st.integers(0, 2**32),
)


@st.composite
def traffic(draw: st.DrawFn) -> list[Tick]:
    """Per tick, the frames sent: some ticks none, a few frames the rig's own (exempt);
    each frame tagged with its running number."""
    numbers = itertools.count()
    ticks = []
    for _ in range(N_TICKS):
        kinds = draw(st.lists(st.sampled_from(["s1", "s2", "tq", "rig", "ext"]), max_size=4))
        frames = []
        for kind in kinds:
            i = next(numbers)
            can_id = {"s1": 0x110, "s2": 0x111, "tq": 0x100, "rig": 0x010, "ext": 0x1ABCDE}[kind]
            data = draw(st.binary(min_size=0, max_size=8))
            frames.append(Frame(can_id, kind == "ext", data, kind == "rig", i))
        ticks.append(frames)
    return ticks


def run_whole(spec: FaultSpec, ticks: list[Tick]) -> list[Delivered[int]]:
    """One step a tick, with all its frames."""
    lane: FaultLane[int] = FaultLane(spec, 0)
    return [lane.step(t_of(n), frames) for n, frames in enumerate(ticks)]


def run_split(spec: FaultSpec, ticks: list[Tick], cuts: random.Random) -> list[Delivered[int]]:
    """Each tick's frames over several calls, as the loops make them: an empty step (a
    receive's pump) or none first, then the frames in random slices, released and offered
    one by one or stepped together, with empty steps between."""
    lane: FaultLane[int] = FaultLane(spec, 0)
    out = []
    for n, frames in enumerate(ticks):
        t = t_of(n)
        parts: list[Delivered[int]] = []
        if cuts.random() < 0.5:
            parts.append(lane.step(t))
        i = 0
        while i < len(frames):
            j = i + cuts.randint(1, len(frames) - i)
            if cuts.random() < 0.5:
                parts.append(lane.release(t))
                parts += [lane.offer(t, f) for f in frames[i:j]]
            else:
                parts.append(lane.step(t, frames[i:j]))
            if cuts.random() < 0.3:
                parts.append(lane.step(t))
            i = j
        parts.append(lane.step(t))
        out.append(
            Delivered(
                tuple(f for p in parts for f in p.frames),
                tuple(x for p in parts for x in p.injected),
            )
        )
    return out


@given(spec=specs, ticks=traffic(), split_seed=st.integers(0, 2**32))
def test_what_comes_out_at_a_tick_is_a_function_of_what_went_in_and_the_tick(
    spec: FaultSpec, ticks: list[Tick], split_seed: int
) -> None:
    whole = run_whole(spec, ticks)
    assert run_whole(spec, ticks) == whole  # the same spec and seed: the same faults
    assert run_split(spec, ticks, random.Random(split_seed)) == whole  # however it is called


@given(spec=specs, ticks=traffic())
def test_the_rig_frames_pass_untouched_at_their_tick_and_draw_nothing(
    spec: FaultSpec, ticks: list[Tick]
) -> None:
    whole = run_whole(spec, ticks)
    for frames, got in zip(ticks, whole, strict=True):
        exempt_in = [f for f in frames if f.exempt]
        exempt_out = [f for f in got.frames if f.exempt]
        assert exempt_out == exempt_in  # each once, at its tick
        assert all(out is f for out, f in zip(exempt_out, exempt_in, strict=True))  # as it was
        assert not any(x.frame.exempt for x in got.injected)
    # Without them the other frames meet exactly the same faults.
    without = run_whole(spec, [[f for f in frames if not f.exempt] for frames in ticks])
    for got, ref in zip(whole, without, strict=True):
        assert tuple(f for f in got.frames if not f.exempt) == ref.frames
        assert got.injected == ref.injected


@given(spec=specs, ticks=traffic())
def test_every_frame_is_delivered_lost_or_held(spec: FaultSpec, ticks: list[Tick]) -> None:
    lane: FaultLane[int] = FaultLane(spec, 0)
    sent_at: dict[int, int] = {}
    delivered: list[int] = []
    kinds = dict.fromkeys(FAULT_KINDS, 0)
    for n, frames in enumerate(ticks):
        got = lane.step(t_of(n), frames)
        sent_at.update((f.tag, n) for f in frames if f.tag is not None)
        for f in got.frames:
            assert f.tag is not None and sent_at[f.tag] <= n  # never before it was sent
            delivered.append(f.tag)
        for x in got.injected:
            kinds[x.kind] += 1
    offered = sum(len(frames) for frames in ticks)
    lost = kinds["drop"] + kinds["outage"]
    assert len(delivered) + lost + lane.pending == offered + kinds["duplicate"]
    assert kinds["babble"] == 0  # a lane babbles not: the Babbler does


def test_no_faults_deliver_every_frame_at_its_tick_as_it_was() -> None:
    lane: FaultLane[int] = FaultLane(FaultSpec(seed=3), 0)
    state = lane.rng.getstate()
    for n in range(100):
        frames = [Frame(0x110, False, bytes([n]), tag=n), Frame(0x100, False, b"", tag=-n)]
        got = lane.step(t_of(n), frames)
        assert got.frames == tuple(frames) and got.frames[0] is frames[0]
        assert got.injected == ()
    assert lane.rng.getstate() == state and lane.pending == 0  # nothing drawn, nothing held


def test_a_lane_of_outages_only_cuts_draws_nothing_and_holds_nothing() -> None:
    lane: FaultLane[int] = FaultLane(FaultSpec(outages=((0.010, 0.005),), seed=4), 1)
    state = lane.rng.getstate()
    passed = []
    for n in range(30):
        got = lane.step(t_of(n), [Frame(0x100, False, b"\x00" * 8, tag=n)])
        passed += [f.tag for f in got.frames]
        assert [x.kind for x in got.injected] == ([] if got.frames else ["outage"])
    assert passed == [n for n in range(30) if not 10 <= n < 15]
    assert lane.rng.getstate() == state and lane.pending == 0


def test_delay_lands_whole_ticks_later_and_a_due_time_in_an_outage_loses_the_frame() -> None:
    lane: FaultLane[int] = FaultLane(FaultSpec(delay_s=0.002, outages=((0.1, 0.01),)), 0)
    arrival: dict[int, int] = {}
    lost: list[int] = []
    for n in range(200):
        got = lane.step(t_of(n), [Frame(0x110, False, b"x", tag=n)])
        arrival.update((f.tag, n) for f in got.frames if f.tag is not None)
        lost += [
            x.frame.tag for x in got.injected if x.kind == "outage" and x.frame.tag is not None
        ]
    # sent at 98 and 99: due inside the window; sent at 100..109: sent inside it
    assert sorted(lost) == list(range(98, 110))
    assert all(arrival[i] == i + 2 for i in range(198) if i not in lost)


def test_reorder_delivers_the_held_frame_right_after_the_next() -> None:
    lane: FaultLane[int] = FaultLane(FaultSpec(reorder=1.0), 0)
    out = []
    for n in range(6):
        got = lane.step(t_of(n), [Frame(0x110, False, b"x", tag=n)])
        out.append([f.tag for f in got.frames])
        assert [x.kind for x in got.injected] == (["reorder"] if n % 2 == 0 else [])
    assert out == [[], [1, 0], [], [3, 2], [], [5, 4]] and lane.pending == 0


def test_corrupt_flips_one_bit_of_a_new_frame_and_reports_both_datas() -> None:
    lane: FaultLane[int] = FaultLane(FaultSpec(corrupt=1.0, seed=2), 0)
    sent = Frame(0x100, False, bytes(range(8)), tag=7)
    got = lane.step(0.0, [sent])
    ((out,), (inj,)) = got
    assert inj == Injection("corrupt", sent, out.data) and out.tag == 7
    diff = int.from_bytes(out.data, "little") ^ int.from_bytes(sent.data, "little")
    assert diff.bit_count() == 1 and sent.data == bytes(range(8))


def test_in_outage_counts_edges_within_the_clock_epsilon() -> None:
    windows = ((0.1, 0.2),)
    assert in_outage(windows, 0.1 - CLOCK_EPS_S / 2) and in_outage(windows, 0.1)
    assert not in_outage(windows, 0.2 - CLOCK_EPS_S / 2) and not in_outage(windows, 0.0999)


@given(
    hz=st.sampled_from([333.0, 1000.0, 2500.0]) | st.floats(1.0, 20_000.0),
    outages=st.lists(st.tuples(st.floats(0, 0.1), st.floats(0.001, 0.05)), max_size=2),
    steps=st.lists(st.integers(0, 3), min_size=100, max_size=100),
)
def test_babble_at_a_tick_is_a_function_of_the_tick(
    hz: float, outages: list[tuple[float, float]], steps: list[int]
) -> None:
    spec = FaultSpec(babble_id=0x123, babble_hz=hz, outages=tuple(outages), seed=5)
    once, often = Babbler(spec, 0, 0.0), Babbler(spec, 0, 0.0)
    made = 0
    for n, extra in enumerate(steps):
        t = t_of(n)
        a = once.step(t)
        b = [often.step(t) for _ in range(1 + extra)]
        assert a.frames == tuple(f for d in b for f in d.frames)
        assert [x.kind for x in a.injected] == ["babble"] * len(a.frames)
        made += len(a.frames)
    blocked = sum(1 for k in range(1, int(0.099 * hz) + 1) if in_outage(once.windows, k / hz))
    assert abs(made - (int(0.099 * hz) - blocked)) <= 1


def test_a_babbler_without_an_id_is_silent() -> None:
    quiet = Babbler(FaultSpec(), 0, 0.0)
    assert quiet.step(1e6) == Delivered() and quiet.due == float("inf")


# -- FaultyBus delivers the model's output --------------------------------------------------

EVERYTHING = FaultSpec(
    drop=0.05, duplicate=0.05, corrupt=0.05, reorder=0.05, delay_s=0.002, jitter_s=0.0005,
    outages=((0.5, 0.1),), seed=11,
)  # fmt: skip


@pytest.mark.parametrize("stream", [0, 1])
def test_faultybus_puts_on_the_wire_what_the_lane_delivers(stream: int) -> None:
    now = [0.0]
    channel = f"test-fault-model-{next(_channels)}"
    lane: FaultLane[int] = FaultLane(EVERYTHING, stream)
    with (
        can.Bus(interface="virtual", channel=channel) as rx,
        FaultyBus(
            can.Bus(interface="virtual", channel=channel), EVERYTHING, lambda: now[0], stream
        ) as tx,
    ):
        wire, model = [], []
        for n in range(2000):
            now[0] = t_of(n)
            frames = [Frame(0x110 + (i & 1), False, (n * 4 + i).to_bytes(8, "little")) for i in
                      range(n % 3)]  # fmt: skip
            for f in frames:
                tx.send(can.Message(arbitration_id=f.can_id, is_extended_id=False, data=f.data))
            tx.pump()  # a tick without frames still releases
            model += [(n, f.can_id, f.data) for f in lane.step(t_of(n), frames).frames]
            while (m := rx.recv(0)) is not None:
                wire.append((n, m.arbitration_id, bytes(m.data)))
        assert wire == model and len(wire) > 1500
        assert tx.pending == lane.pending


@pytest.mark.parametrize(
    ("spec", "passes"),
    [
        (FaultSpec(), True),
        (FaultSpec(seed=9), True),
        (FaultSpec(drop=0.01), False),
        (FaultSpec(delay_s=0.001), False),
        (FaultSpec(outages=((1.0, 0.1),)), False),
    ],
)
def test_a_lane_that_applies_nothing_says_so(spec: FaultSpec, passes: bool) -> None:
    # FaultyBus skips the model for such a lane: it must be exactly the spec without faults
    assert FaultLane(spec, 0).passes_all is passes
