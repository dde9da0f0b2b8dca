"""The bus fault model in tick time: frames in at tick n, frames out at tick n.

No bus, no clock, no threads: the caller says what time it is. `FaultLane` is one
direction of a bus: given the frames sent at time ``t``, in order, ``step(t, frames)``
returns what the lane delivers at ``t`` and what it injected. `Babbler` is a babbling
node: ``step(t)`` returns the frames it has sent by ``t``. `rig.hil.buses.FaultyBus`
feeds both from a python-can bus; a C mirror of this module can be written against it.

In lock-step ``t`` is tick n's time, ``n * 1 ms`` (`rig.hil.clocks.TickClock`): a tick
is one instant, so what the lane delivers at tick n depends only on the frames sent up
to tick n, however the calls are split (``step(t, [a, b])`` delivers what ``step(t,
[a])`` then ``step(t, [b])`` do, and ``step(t, [])`` adds nothing to a tick already
stepped). In real time ``t`` is each call's clock reading.

One step at ``t``, in order:

1. release: the held frames due by ``t`` leave, earliest due first (in the order held
   among equal dues); one due inside an outage window is lost (kind ``outage``);
2. each frame sent, in order, through the send path::

       exempt?  -> delivered as it is: no draw, no outage (the rig's own frames)
       outage?  -> lost (kind "outage")
       drop?    -> lost (kind "drop")
       corrupt? -> one random data bit flipped (kind "corrupt")
       reorder  -> held back and delivered right after the next frame (kind "reorder")
       delay    -> due = t + delay_s + U(0, jitter_s); held if due is later than t
                   (kind "delay"), else delivered at once
       duplicate? -> a second copy follows the first through reorder and delay

Times within `CLOCK_EPS_S` of a due time or a window edge count as reaching it, so
``n * 1e-3`` rounding never shifts a frame by a tick: a 2 ms delay lands exactly two
ticks later. The babbler's frame k is due at ``t0 + k / babble_hz``; none is made
inside an outage.

Randomness: one `random.Random` per lane and one per babbler, seeded by SHA-256 of
``(spec.seed, stream, purpose)`` (`stream_seed`: no ``hash()``, so reproducible across
processes). A lane draws only for the faults whose probability is non-zero, in the
order above; an exempt frame draws nothing.
"""

__all__ = [
    "CLOCK_EPS_S",
    "Babbler",
    "Delivered",
    "FaultLane",
    "Frame",
    "Injection",
    "in_outage",
    "stream_seed",
]

import hashlib
import heapq
import math
import random
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Generic, NamedTuple, TypeVar

from rig.hil.fault_spec import BABBLE_DLC, FaultSpec

CLOCK_EPS_S = 1e-9  # times this close to a due time or window edge have reached it
T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Frame(Generic[T]):
    """One CAN frame through a lane.

    Attributes
    ----------
    can_id : int
        Arbitration ID.
    extended : bool
        29-bit ID.
    data : bytes
        Payload, 0..8 bytes (a corrupted frame is a new `Frame` with other data).
    exempt : bool
        Not traffic under test (the rig's own protocol): passes untouched.
    tag : T or None
        The caller's, carried through untouched (`FaultyBus`: the python-can Message).
    """

    can_id: int
    extended: bool
    data: bytes
    exempt: bool = False
    tag: T | None = None


class Injection(NamedTuple, Generic[T]):
    """One fault applied: its kind (`rig.hil.fault_spec.FAULT_KINDS`), the frame it hit
    (as it was before), and for ``corrupt`` the data after."""

    kind: str
    frame: Frame[T]
    damaged: bytes = b""


class Delivered(NamedTuple, Generic[T]):
    """What one step delivered, in order, and the faults it applied, in order."""

    frames: tuple[Frame[T], ...] = ()
    injected: tuple[Injection[T], ...] = ()


_NOTHING: Delivered[Any] = Delivered()  # a step that delivered and injected nothing


def stream_seed(seed: int, stream: int, purpose: str) -> int:
    """The seed of one random stream: the plant's bus is stream 0, the firmware's 1."""
    digest = hashlib.sha256(f"rig.faults:{seed}:{stream}:{purpose}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def in_outage(windows: tuple[tuple[float, float], ...], t: float) -> bool:
    """``t`` inside one of the ``(start, end)`` windows, edges within `CLOCK_EPS_S`."""
    return any(start - CLOCK_EPS_S <= t < end - CLOCK_EPS_S for start, end in windows)


def _windows(spec: FaultSpec) -> tuple[tuple[float, float], ...]:
    return tuple((start, start + length) for start, length in spec.outages)


class FaultLane(Generic[T]):
    """One direction of a bus with faults (see the module docstring).

    Parameters
    ----------
    spec : FaultSpec
        The faults. A spec with only outages makes a lane that only cuts: no draw, no
        frame held (a receiver's side of a bus whose sender's own lane damages).
    stream : int
        Selects the random stream: the sender's (plant 0, firmware 1).
    """

    def __init__(self, spec: FaultSpec, stream: int) -> None:
        self.spec = spec
        self.rng = random.Random(stream_seed(spec.seed, stream, "send"))
        self.windows = _windows(spec)
        self._heap: list[tuple[float, int, Frame[T]]] = []  # (due s, order held, frame)
        self._held: Frame[T] | None = None  # reordered: waits for the next frame
        self._order = 0

    @property
    def passes_all(self) -> bool:
        """The spec applies nothing: every frame passes untouched at once, nothing drawn."""
        return self.spec == FaultSpec(seed=self.spec.seed)

    @property
    def pending(self) -> int:
        """Frames held for delay or reorder, not yet delivered."""
        return len(self._heap) + (self._held is not None)

    @property
    def next_due(self) -> float:
        """When the earliest frame held for delay falls due, s (inf: none held)."""
        return self._heap[0][0] if self._heap else math.inf

    def step(self, t: float, frames: Iterable[Frame[T]] = ()) -> Delivered[T]:
        """The frames sent at ``t``, in order: what the lane delivers at ``t`` (the held
        frames due by then, then what the frames sent become) and what it injected."""
        out: list[Frame[T]] = []
        injected: list[Injection[T]] = []
        self._release(t, out, injected)
        for frame in frames:
            self._offer(t, frame, out, injected)
        return Delivered(tuple(out), tuple(injected))

    def release(self, t: float) -> Delivered[T]:
        """``step(t, [])``: the held frames due by ``t``."""
        if not self._heap or self._heap[0][0] > t + CLOCK_EPS_S:
            return _NOTHING
        return self.step(t)

    def offer(self, t: float, frame: Frame[T]) -> Delivered[T]:
        """One frame sent at ``t``, without releasing what is due by then: a step's
        second half, for a caller that released at ``t`` (or later) already."""
        out: list[Frame[T]] = []
        injected: list[Injection[T]] = []
        self._offer(t, frame, out, injected)
        if not injected and len(out) == 1 and out[0] is frame:
            return Delivered((frame,))  # the usual case: through untouched, at once
        return Delivered(tuple(out), tuple(injected))

    def _release(self, t: float, out: list[Frame[T]], injected: list[Injection[T]]) -> None:
        heap = self._heap
        while heap and heap[0][0] <= t + CLOCK_EPS_S:
            due, _, frame = heapq.heappop(heap)
            if self.windows and in_outage(self.windows, due):
                injected.append(Injection("outage", frame))
            else:
                out.append(frame)

    def _offer(
        self, t: float, frame: Frame[T], out: list[Frame[T]], injected: list[Injection[T]]
    ) -> None:
        if frame.exempt:
            out.append(frame)
        elif self.windows and in_outage(self.windows, t):
            injected.append(Injection("outage", frame))
        else:
            self._damage(t, frame, out, injected)

    def _damage(
        self, t: float, frame: Frame[T], out: list[Frame[T]], injected: list[Injection[T]]
    ) -> None:
        """Drop, corrupt, duplicate, then reorder and delay one frame on its way."""
        spec = self.spec
        rng = self.rng
        if spec.drop and rng.random() < spec.drop:
            injected.append(Injection("drop", frame))
            return
        sent = frame
        data = frame.data
        if spec.corrupt and rng.random() < spec.corrupt and len(data):
            bit = rng.randrange(8 * len(data))
            bad = bytearray(data)
            bad[bit >> 3] ^= 1 << (bit & 7)
            injected.append(Injection("corrupt", frame, bytes(bad)))
            sent = Frame(frame.can_id, frame.extended, bytes(bad), frame.exempt, frame.tag)
        self._reorder_stage(t, sent, out, injected)
        if spec.duplicate and rng.random() < spec.duplicate:
            injected.append(Injection("duplicate", frame))
            self._reorder_stage(t, sent, out, injected)

    def _reorder_stage(
        self, t: float, frame: Frame[T], out: list[Frame[T]], injected: list[Injection[T]]
    ) -> None:
        held = self._held
        if held is not None:
            self._held = None
            self._delay_stage(t, frame, out, injected)
            self._delay_stage(t, held, out, injected)
            return
        if self.spec.reorder and self.rng.random() < self.spec.reorder:
            self._held = frame
            injected.append(Injection("reorder", frame))
            return
        self._delay_stage(t, frame, out, injected)

    def _delay_stage(
        self, t: float, frame: Frame[T], out: list[Frame[T]], injected: list[Injection[T]]
    ) -> None:
        due = t + self.spec.delay_s
        if self.spec.jitter_s:
            due += self.rng.uniform(0, self.spec.jitter_s)
        if due > t + CLOCK_EPS_S:
            heapq.heappush(self._heap, (due, self._order, frame))
            self._order += 1
            injected.append(Injection("delay", frame))
        else:
            out.append(frame)


class Babbler:
    """A babbling node (``spec.babble_id`` at ``spec.babble_hz``): frame k, random
    8-byte data, is due at ``t0 + k / babble_hz``; none is made inside an outage.

    Parameters
    ----------
    spec : FaultSpec
        Without a ``babble_id`` the babbler is silent.
    stream : int
        Selects the random stream (the node whose receive path it floods).
    t0 : float
        When it starts, s.
    """

    def __init__(self, spec: FaultSpec, stream: int, t0: float) -> None:
        self.spec = spec
        self.rng = random.Random(stream_seed(spec.seed, stream, "babble"))
        self.windows = _windows(spec)
        self.t0 = t0
        self._k = 1  # the next frame's number
        self.due = t0 + 1 / spec.babble_hz if spec.babble_id is not None else math.inf

    def step(self, t: float) -> Delivered[None]:
        """The frames due by ``t`` (each an injection of kind ``babble``)."""
        babble_id = self.spec.babble_id
        if babble_id is None or self.due > t + CLOCK_EPS_S:
            return _NOTHING
        out: list[Frame[None]] = []
        while self.due <= t + CLOCK_EPS_S:
            due = self.due
            self._k += 1
            self.due = self.t0 + self._k / self.spec.babble_hz
            if self.windows and in_outage(self.windows, due):
                continue  # the bus is down: the babbler is not heard either
            out.append(Frame(babble_id, False, self.rng.randbytes(BABBLE_DLC)))
        frames = tuple(out)
        return Delivered(frames, tuple(Injection("babble", f) for f in frames))
