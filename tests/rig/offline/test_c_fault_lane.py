"""The C fault lane (rig/offline/c/fault_lane.c, mt19937.c) against the Python model
(rig.hil.fault_model) and CPython's random.Random: the same draws, frames, ticks and
counts, bit for bit."""

import functools
import json
import math
import random
import subprocess
from collections import Counter
from collections.abc import Sequence
from typing import Any

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from firmware_model import codec
from rig.hil.fault_model import (
    CLOCK_EPS_S,
    Babbler,
    Delivered,
    FaultLane,
    Frame,
    in_outage,
    stream_seed,
)
from rig.hil.fault_spec import FAULT_KINDS, FaultSpec
from rig.native import twin as c_twin
from rig.native.twin import CTwinError, find_compiler
from rig.offline import c_fault_lane as cfl
from rig.offline.c_fault_lane import (
    CBabbler,
    CLane,
    CRandom,
    FrameTuple,
    InjectionTuple,
    fault_spec_c,
    seed_words,
)

pytestmark = pytest.mark.skipif(find_compiler() is not None, reason="needs make and a C compiler")

TICK_S = 1e-3
# The C under -fsanitize=undefined (aborts on undefined behaviour), built once.
LIB = functools.partial(cfl.library, cfl.LIBRARY_UBSAN)
E2E_IDS = frozenset((codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID))
SEEDS = [0, 1, 7, 2**32 - 1, 2**32, 2**63, 2**64 - 1, 12345678901234567890, -1, -(2**40), 3**200]

Out = tuple[list[FrameTuple], list[InjectionTuple]]


def t_of(n: int) -> float:
    return n * TICK_S  # as rig.hil.clocks.TickClock reads tick n


def e2e(can_id: int, extended: bool) -> bool:
    """rig.hil.buses.FaultyBus's rule for injected_e2e."""
    return can_id in E2E_IDS and not extended


def py_frame(f: FrameTuple) -> Frame[int]:
    return Frame(f.can_id, f.extended, f.data, f.exempt, f.tag)


def from_py(f: Frame[Any]) -> FrameTuple:
    """The C's view of a Python frame: a babble frame (no tag) has tag 0 and no e2e flag."""
    if f.tag is None:
        return FrameTuple(f.can_id, f.extended, f.data, f.exempt, False, 0)
    return FrameTuple(f.can_id, f.extended, f.data, f.exempt, e2e(f.can_id, f.extended), f.tag)


def py_out(got: Delivered[Any]) -> Out:
    frames = [from_py(f) for f in got.frames]
    injected = [InjectionTuple(x.kind, from_py(x.frame), x.damaged) for x in got.injected]
    return frames, injected


def test_the_tests_load_the_ubsan_build() -> None:
    path = c_twin.cached_library(cfl.C_DIR, c_twin.cache_dir().parent / "c-fault-lane",
                                 cfl.LIBRARY_UBSAN)  # fmt: skip
    LIB()
    r = subprocess.run(["nm", "-D", str(path)], capture_output=True, text=True, check=False)
    assert "__ubsan_handle" in r.stdout


def test_the_speed_check_runs_and_prints_its_line() -> None:
    r = subprocess.run(
        [str(cfl.bench_path()), "4", "50", "all"], capture_output=True, text=True, check=True
    )
    line = json.loads(r.stdout)
    assert (line["preset"], line["n"], line["ticks"]) == ("all", 4, 50)
    assert line["lane_steps_per_cpu_s"] > 0 and line["checksum"] > 0
    bad = subprocess.run([str(cfl.bench_path()), "4"], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and bad.stderr.startswith("usage: bench_fault_lane N TICKS")


# -- the generator ---------------------------------------------------------------------------


def test_the_kinds_are_the_python_models_in_its_order() -> None:
    assert cfl.FAULT_KINDS_C == FAULT_KINDS


# A spec that injects exactly one kind into the first frame sent at tick 0.
ONE_KIND = {
    "drop": FaultSpec(drop=1),
    "duplicate": FaultSpec(duplicate=1),
    "corrupt": FaultSpec(corrupt=1),
    "delay": FaultSpec(delay_s=0.005),
    "reorder": FaultSpec(reorder=1),
    "outage": FaultSpec(outages=((0, 1),)),
}


@pytest.mark.parametrize("kind", ONE_KIND)
def test_each_c_fault_kinds_number_is_its_place_in_fault_kinds(kind: str) -> None:
    # fault_kind_t's enumerators are numbered by their order alone: a kind moved in the C
    # (or in FAULT_KINDS) names another kind here.
    lane = CLane(ONE_KIND[kind], 1, held_cap=4, lib=LIB())
    _, injected = lane.step(0.0, [FrameTuple(0x110, False, b"\x01", e2e=True)])
    assert [x.kind for x in injected] == [kind]
    assert lane.injected == lane.injected_e2e == {k: int(k == kind) for k in FAULT_KINDS}


def test_the_c_babblers_frames_are_of_the_last_kind() -> None:
    babbler = CBabbler(FaultSpec(babble_id=0x100, babble_hz=1000), 1, 0.0, lib=LIB())
    _, injected = babbler.step(0.0025)
    assert [x.kind for x in injected] == [FAULT_KINDS[-1]] * 2 == ["babble"] * 2


@pytest.mark.parametrize("seed", SEEDS)
def test_seed_words_are_cpythons_split_and_seed_the_same_state(seed: int) -> None:
    words = seed_words(seed)
    n = abs(seed)
    assert sum(w << (32 * k) for k, w in enumerate(words)) == n
    assert len(words) == (1 if n == 0 else (n.bit_length() - 1) // 32 + 1)
    assert CRandom(seed, lib=LIB()).getstate() == random.Random(seed).getstate()[1]


@pytest.mark.parametrize("seed", [s for s in SEEDS if 0 <= s < 2**64])
def test_a_64_bit_seed_split_in_c_seeds_the_same_state(seed: int) -> None:
    c = CRandom(1, lib=LIB())
    c.seed_u64(seed)
    assert c.getstate() == random.Random(seed).getstate()[1]


def check_draws(seed: int, ks: Sequence[int], ns: Sequence[int]) -> None:
    """Every draw the fault model makes, interleaved, through both generators."""
    py = random.Random(seed)
    c = CRandom(seed, lib=LIB())
    for _ in range(700):  # past one regeneration of the 624 words
        assert c.random() == py.random()
    for k in ks:
        assert c.getrandbits(k) == py.getrandbits(k), k
    for n in ns:
        assert c.randrange(n) == py.randrange(n), n
    for width in (0.0, 0.0005, 0.003, 1.0, 7):
        assert c.uniform(0, width) == py.uniform(0, width)
    for n in range(13):
        assert c.randbytes(n) == py.randbytes(n), n
    assert c.getstate() == py.getstate()[1]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_c_generator_is_random_random(seed: int) -> None:
    check_draws(seed, range(65), [1, 2, 3, 7, 8, 9, 63, 64, 2**32 + 1, 2**63 + 5, 2**64 - 1])


@given(
    seed=st.integers(-(2**200), 2**200),
    ks=st.lists(st.integers(0, 64), max_size=40),
    ns=st.lists(st.integers(1, 2**64 - 1) | st.integers(1, 64), max_size=40),
)
def test_the_c_generator_is_random_random_for_any_seed(
    seed: int, ks: list[int], ns: list[int]
) -> None:
    check_draws(seed, ks, ns)


# -- the spec --------------------------------------------------------------------------------


def test_the_spec_struct_carries_the_windows_as_the_model_computes_them() -> None:
    spec = FaultSpec(drop=1, delay_s=2, outages=((1, 2), (0.1, 0.2)), babble_id=0x7F, babble_hz=3)
    c = fault_spec_c(spec)
    assert (c.drop, c.delay_s, c.n_outages, c.babble_id, c.babble_hz) == (1.0, 2.0, 2, 0x7F, 3.0)
    assert (c.outage_start[0], c.outage_end[0]) == (1.0, 3.0)
    assert (c.outage_start[1], c.outage_end[1]) == (0.1, 0.1 + 0.2)  # the sum, then float
    assert fault_spec_c(FaultSpec()).babble_id == -1


def test_more_outage_windows_than_the_c_holds_are_refused_in_one_line() -> None:
    spec = FaultSpec(outages=tuple((float(k), 0.1) for k in range(cfl.FAULT_OUTAGES_MAX + 1)))
    with pytest.raises(ValueError, match=r"9 outage windows; .* at most 8: give fewer") as e:
        fault_spec_c(spec)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "t",
    [
        s + d
        for s in (0.1, 0.2, 1.0, 0.3)
        for d in (-2 * CLOCK_EPS_S, -CLOCK_EPS_S, -0.5 * CLOCK_EPS_S, 0.0, 0.5 * CLOCK_EPS_S)
    ]
    + [t_of(n) for n in range(95, 105)]
    + [t_of(n) for n in range(295, 305)],
)
def test_outage_edges_within_the_clock_epsilon_are_the_models(t: float) -> None:
    windows = ((0.1, 0.2), (0.2, 0.3), (1.0, 1.0 + 1e-9))
    spec = FaultSpec(outages=tuple((a, b - a) for a, b in windows))
    c_spec = fault_spec_c(spec)
    expected = in_outage(tuple((a, a + (b - a)) for a, b in windows), t)
    assert bool(LIB().fault_in_outage(c_spec, t)) is expected


# -- lanes: the property ---------------------------------------------------------------------

probability = st.sampled_from([0, 0.0, 0.0, 0.02, 0.5, 1, 1.0]) | st.floats(0, 1)
outage = st.tuples(
    st.integers(0, 2500).map(t_of) | st.floats(0, 2.5),
    st.integers(1, 300).map(t_of) | st.floats(1e-6, 0.3),
)


@st.composite
def fault_specs(draw: st.DrawFn) -> FaultSpec:
    babble = draw(st.none() | st.tuples(st.integers(0, 0x7FF), st.floats(0.5, 20_000)))
    return FaultSpec(
        drop=draw(probability),
        duplicate=draw(probability),
        corrupt=draw(probability),
        reorder=draw(probability),
        delay_s=draw(st.sampled_from([0, 0.0, 0.001, 0.002, 0.003, 0.0105]) | st.floats(0, 0.01)),
        jitter_s=draw(st.sampled_from([0, 0.0, 0.0005, 0.003]) | st.floats(0, 0.005)),
        outages=tuple(draw(st.lists(outage, max_size=cfl.FAULT_OUTAGES_MAX))),
        babble_id=None if babble is None else babble[0],
        babble_hz=0 if babble is None else babble[1],
        seed=draw(st.integers(0, 2**64)),
    )


IDS = [codec.SENSOR1_ID, codec.SENSOR2_ID, codec.TORQUE_ID, codec.STATUS_ID, 0x010, 0x1ABCDE]


def traffic(
    gen: random.Random, ticks: int, per_tick: int, direction: int
) -> list[list[FrameTuple]]:
    """Per tick, up to ``per_tick`` frames: the rig's IDs, some exempt (the rig's own
    protocol), some extended, 0..8 data bytes; each tagged with its running number."""
    out: list[list[FrameTuple]] = []
    number = 0
    for _ in range(ticks):
        frames = []
        for _ in range(gen.randint(0, per_tick)):
            can_id = gen.choice(IDS)
            extended = can_id > 0x7FF
            data = gen.randbytes(gen.choice([0, 1, 2, 8, 8, 8, gen.randint(0, 8)]))
            exempt = can_id == 0x010 or gen.random() < 0.05
            tag = (direction << 31) | number
            frames.append(FrameTuple(can_id, extended, data, exempt, e2e(can_id, extended), tag))
            number += 1
        out.append(frames)
    return out


class Pair:
    """The Python lane and the C lane of one direction, driven alike."""

    def __init__(self, spec: FaultSpec, stream: int, held_cap: int, lib: str = "") -> None:
        seed = stream_seed(spec.seed, stream, "send")
        self.py: FaultLane[int] = FaultLane(spec, stream)
        self.c = CLane(spec, seed, held_cap, lib=cfl.library(lib) if lib else LIB())
        self.kinds: Counter[str] = Counter()
        self.kinds_e2e: Counter[str] = Counter()

    def count(self, got: Out) -> Out:
        for x in got[1]:
            self.kinds[x.kind] += 1
            self.kinds_e2e[x.kind] += x.frame.e2e
        return got

    def step(self, t: float, frames: list[FrameTuple]) -> tuple[Out, Out]:
        return self.count(py_out(self.py.step(t, [py_frame(f) for f in frames]))), self.c.step(
            t, frames
        )

    def release(self, t: float) -> tuple[Out, Out]:
        return self.count(py_out(self.py.release(t))), self.c.release(t)

    def offer(self, t: float, frame: FrameTuple) -> tuple[Out, Out]:
        return self.count(py_out(self.py.offer(t, py_frame(frame)))), self.c.offer(t, frame)

    def check_state(self) -> None:
        assert self.c.pending == self.py.pending
        assert self.c.next_due == self.py.next_due
        assert self.c.passes_all == self.py.passes_all


def drive(pair: Pair, t: float, frames: list[FrameTuple], calls: random.Random) -> None:
    """One tick through both lanes, split into calls as FaultyBus makes them: a step of
    them all, or a release then each frame offered, with empty steps between."""
    if calls.random() < 0.5:
        py, c = pair.step(t, frames)
        assert c == py
    else:
        py, c = pair.release(t)
        assert c == py
        for f in frames:
            py, c = pair.offer(t, f)
            assert c == py
            if calls.random() < 0.2:
                py, c = pair.step(t, [])
                assert c == py


def check_lanes_and_babbler(spec: FaultSpec, traffic_seed: int, ticks: int, per_tick: int) -> None:
    """Both directions' lanes (streams 0 and 1) and the babbler, C against Python, tick by
    tick: every call's frames (bytes, order, tick) and injections, the lanes' pending,
    next due and counts; the held array sized by the proven bound."""
    gen = random.Random(traffic_seed)
    both = [traffic(gen, ticks, per_tick, d) for d in (0, 1)]
    bound = LIB().fault_lane_held_bound(fault_spec_c(spec), TICK_S, per_tick)
    lanes = [Pair(spec, stream, bound) for stream in (0, 1)]  # the proven bound as room
    t0 = gen.choice([0.0, t_of(gen.randint(0, 5))])
    py_babbler = Babbler(spec, 1, t0)
    c_babbler = CBabbler(spec, stream_seed(spec.seed, 1, "babble"), t0, lib=LIB())
    calls = random.Random(traffic_seed + 1)
    babble = 0
    for n in range(ticks):
        t = t_of(n)
        for pair, sent in zip(lanes, both, strict=True):
            drive(pair, t, sent[n], calls)
            pair.check_state()
        if calls.random() < 0.8:  # a babbler stepped late catches up: every frame due
            py = py_out(py_babbler.step(t))
            assert c_babbler.step(t) == py
            assert c_babbler.due == py_babbler.due
            babble += len(py[0])
    for pair in lanes:
        for k in FAULT_KINDS:
            if pair.kinds[k]:
                event(f"injected {k}")
        assert pair.c.injected == {k: pair.kinds[k] for k in FAULT_KINDS}
        assert pair.c.injected_e2e == {k: pair.kinds_e2e[k] for k in FAULT_KINDS}
        assert pair.c.lane.order == pair.py._order  # frames held for delay, all told
    if babble:
        event("injected babble")
    assert c_babbler.babbler.injected == babble
    assert c_babbler.babbler.k == py_babbler._k


QUICK_EXAMPLES = 25  # the default profile's: ~40 ms an example (CI_EXAMPLES has the CI's)


def test_the_c_lanes_and_babbler_deliver_and_inject_what_the_model_does(ci_examples: int) -> None:
    quick = ci_examples <= settings.get_profile("default").max_examples

    @settings(max_examples=QUICK_EXAMPLES if quick else ci_examples)
    @given(
        spec=fault_specs(),
        traffic_seed=st.integers(0, 2**32),
        ticks=st.integers(1, 50) | st.integers(1000, 3000),
        per_tick=st.integers(0, 4),
    )
    def check(spec: FaultSpec, traffic_seed: int, ticks: int, per_tick: int) -> None:
        check_lanes_and_babbler(spec, traffic_seed, ticks, per_tick)

    check()


# -- lanes: edge cases ------------------------------------------------------------------------


def frame(can_id: int, tag: int, data: bytes = b"\x01\x02", exempt: bool = False) -> FrameTuple:
    return FrameTuple(can_id, False, data, exempt, e2e(can_id, False), tag)


def run_ticks(spec: FaultSpec, sent: dict[int, list[FrameTuple]], ticks: int) -> list[Out]:
    """Both lanes over ``ticks`` ticks with ``sent[n]`` at tick n; C's output, checked
    equal to Python's tick by tick."""
    pair = Pair(spec, 0, 64)
    out = []
    for n in range(ticks):
        py, c = pair.step(t_of(n), sent.get(n, []))
        assert c == py, n
        pair.check_state()
        out.append(c)
    return out


def delivered_at(out: list[Out]) -> dict[int, list[int]]:
    return {n: [f.tag for f in got[0]] for n, got in enumerate(out) if got[0]}


def test_equal_dues_leave_in_the_order_held() -> None:
    spec = FaultSpec(delay_s=0.002, duplicate=1)
    out = run_ticks(spec, {0: [frame(0x110, 1), frame(0x111, 2), frame(0x100, 3)]}, 4)
    assert delivered_at(out) == {2: [1, 1, 2, 2, 3, 3]}


def test_a_delay_of_exactly_n_ticks_lands_n_ticks_later() -> None:
    for n_ticks in (1, 2, 3, 10):
        spec = FaultSpec(delay_s=n_ticks * 1e-3)
        sent = {n: [frame(0x110, n)] for n in range(20)}
        out = run_ticks(spec, sent, 40)
        assert delivered_at(out) == {n + n_ticks: [n] for n in range(20)}


def test_outage_edges_at_whole_ticks_cut_from_the_first_tick_to_the_last() -> None:
    spec = FaultSpec(outages=((0.005, 0.003),))  # ticks 5, 6 and 7 are out
    sent = {n: [frame(0x110, n)] for n in range(12)}
    out = run_ticks(spec, sent, 12)
    assert sorted(delivered_at(out)) == [0, 1, 2, 3, 4, 8, 9, 10, 11]


def test_a_delayed_frame_due_inside_an_outage_is_lost() -> None:
    spec = FaultSpec(delay_s=0.002, outages=((0.005, 0.002),))
    sent = {n: [frame(0x110, n)] for n in range(10)}
    out = run_ticks(spec, sent, 14)
    # sent at 3, 4: due at 5, 6, lost; sent at 5, 6: lost at once
    assert delivered_at(out) == {2: [0], 3: [1], 4: [2], 9: [7], 10: [8], 11: [9]}
    assert [x.kind for got in out for x in got[1]].count("outage") == 4


def test_reorder_at_the_last_frame_keeps_it_held() -> None:
    spec = FaultSpec(reorder=1)
    pair = Pair(spec, 0, 0)
    for n in range(5):
        py, c = pair.step(t_of(n), [frame(0x110, n)])
        assert c == py
    assert c[0] == []  # tick 4 delivered none: it holds 4 back for a next frame
    assert pair.c.pending == pair.py.pending == 1
    py, c = pair.step(t_of(5), [])
    assert c == py == ([], [])  # an empty step releases nothing held for reorder


def test_duplicate_reorder_and_delay_together() -> None:
    spec = FaultSpec(duplicate=1, reorder=0.5, delay_s=0.001, jitter_s=0.0015, seed=11)
    sent = {n: [frame(0x110, 2 * n), frame(0x111, 2 * n + 1, exempt=n % 3 == 0)] for n in range(50)}
    out = run_ticks(spec, sent, 60)
    kinds = Counter(x.kind for got in out for x in got[1])
    assert kinds["duplicate"] and kinds["reorder"] and kinds["delay"]


def test_a_corrupted_frame_and_its_duplicate_carry_the_damaged_data() -> None:
    spec = FaultSpec(corrupt=1, duplicate=1, seed=3)
    out = run_ticks(spec, {0: [frame(0x110, 1, b"\x00" * 8)], 1: [frame(0x110, 2, b"")]}, 2)
    (a, b), injected = out[0]
    assert (
        a == b and a.data != b"\x00" * 8 and bin(int.from_bytes(a.data, "little")).count("1") == 1
    )
    assert [x.kind for x in injected] == ["corrupt", "duplicate"]
    assert injected[0].damaged == a.data and injected[1].frame.data == b"\x00" * 8
    assert [f.data for f in out[1][0]] == [b"", b""]  # no data: nothing to flip


def test_a_full_held_array_is_an_error_not_a_lost_frame() -> None:
    lane = CLane(FaultSpec(delay_s=0.005), 1, held_cap=3, lib=LIB())
    with pytest.raises(CTwinError, match="held array full"):
        for n in range(10):
            lane.step(t_of(n), [frame(0x110, n)])


def test_the_held_bound_covers_a_long_delay_at_the_rigs_rate() -> None:
    spec = FaultSpec(delay_s=0.1, jitter_s=0.02, duplicate=1, reorder=0.3, seed=5)
    lane = CLane(spec, stream_seed(5, 0, "send"), 0, lib=LIB())
    bound = lane.held_bound(TICK_S, 3)
    assert bound == (math.ceil((0.1 + 0.02) / TICK_S) + 2) * (2 * 3 + 1)
    lane = CLane(spec, stream_seed(5, 0, "send"), bound, lib=LIB())
    most = 0
    for n in range(1000):
        lane.step(t_of(n), [frame(0x110, 3 * n), frame(0x111, 3 * n + 1), frame(0x100, 3 * n + 2)])
        most = max(most, lane.lane.n_held)
    assert 0 < most <= bound
    assert CLane(FaultSpec(drop=0.5), 1, 0, lib=LIB()).held_bound(TICK_S, 3) == 0


@pytest.mark.parametrize(
    ("hz", "t0", "outages"),
    [
        (2000, 0.0, ()),
        (5000, 0.003, ((0.5, 0.1), (1.0005, 0.0003))),
        (333.3, 0.0, ((0.25, 0.25),)),
        (1, 0.0, ()),
    ],
)
def test_a_babbler_over_seconds_makes_the_models_frames(
    hz: float, t0: float, outages: tuple[tuple[float, float], ...]
) -> None:
    spec = FaultSpec(babble_id=0x100, babble_hz=hz, outages=outages, seed=9)
    py = Babbler(spec, 0, t0)
    c = CBabbler(spec, stream_seed(9, 0, "babble"), t0, lib=LIB())
    made = 0
    for n in range(2000):
        got = py_out(py.step(t_of(n)))
        assert c.step(t_of(n)) == got, n
        made += len(got[0])
    assert c.babbler.injected == made and c.babbler.k == py._k and c.due == py.due


@pytest.mark.parametrize("library", [cfl.LIBRARY, cfl.LIBRARY_UBSAN])  # -O2 as the SIL's
@pytest.mark.parametrize("stream", [0, 1])
def test_every_fault_at_once_at_the_rigs_load_for_two_seconds(stream: int, library: str) -> None:
    spec = FaultSpec(
        drop=0.02, duplicate=0.02, corrupt=0.02, reorder=0.02, delay_s=0.002, jitter_s=0.0005,
        outages=((0.5, 0.05), (1.2, 0.003)), seed=23,
    )  # fmt: skip
    pair = Pair(spec, stream, LIB().fault_lane_held_bound(fault_spec_c(spec), TICK_S, 3), library)
    for n in range(2000):
        data = n.to_bytes(8, "little")
        sent = [frame(0x110, 3 * n, data), frame(0x111, 3 * n + 1, data[:6])]
        if n % 100 == 0:
            sent.append(frame(0x010, 3 * n + 2, b"\x00", exempt=True))
        py, c = pair.step(t_of(n), sent)
        assert c == py, n
        pair.check_state()
    assert all(pair.kinds[k] for k in FAULT_KINDS if k != "babble")
    assert pair.c.injected == {k: pair.kinds[k] for k in FAULT_KINDS}
