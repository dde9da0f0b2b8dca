"""The rig's time: the 1 kHz schedule and the clocks that faults are measured on.

This module owns the clock the control runs on. `Schedule` keeps a node's absolute
deadlines on ``perf_counter_ns`` (``due += period``, sleep until ``due``, as
python-can's cyclic tasks do), records how late each wake-up was and counts deadline
misses and overruns; a late tick still integrates exactly 1 ms (``dt`` is never
stretched) and the schedule catches up. `WallClock` (real time) and `TickClock`
(lock-step: tick n is n ms) are the `Clock` that fault windows, delays and babble
rates are read on. `no_gc_pauses` keeps the garbage collector out of a timed loop.

Other modules read the time only to stamp frames (`rig.hil.port.Port`, as python-can
stamps them), for timeouts (the loops' answer and idle timeouts, a `FaultyBus`
receive's wait) and to measure (CPU and wall time for the metrics).
"""

__all__ = [
    "DEADLINE_MISS_NS",
    "FW_PHASE_NS",
    "PERIOD_NS",
    "Clock",
    "Schedule",
    "TickClock",
    "WallClock",
    "no_gc_pauses",
]

import contextlib
import ctypes
import gc
import threading
import time
from collections.abc import Iterator
from typing import Protocol

from rig.hil.histogram import UsHistogram
from rig.hil.plant_node import PlantNode
from rig.plant.physics import DT

PERIOD_NS = 1_000_000  # the 1 kHz tick
DEADLINE_MISS_NS = 500_000  # a tick that starts more than half a period late is a miss
FW_PHASE_NS = PERIOD_NS // 2  # firmware deadlines sit between the plant's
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
