"""Fault injection on the rig's CAN traffic: a spec, its parser and a python-can bus wrapper.

`FaultyBus` wraps any python-can bus and damages the frames sent through it:
drops, duplicates, single-bit corruption, fixed and jittered latency,
reordering and outages; a babbling node adds frames to its receive path.
`parse_fault_spec` reads the ``--fault`` text (``drop=0.05,delay=2ms,...``)
into a `FaultSpec`, and `fault_report` builds the metrics section that sets
what was injected beside what the nodes' checks detected.

Send path, in order, for every frame passed to ``send``::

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
    "FAULT_KINDS",
    "FaultSpec",
    "FaultSpecError",
    "FaultyBus",
    "detected_from_counters",
    "fault_report",
    "format_fault_spec",
    "parse_fault_spec",
]

import hashlib
import heapq
import math
import random
import re
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from typing import Any

import can

from firmware_model import codec

FAULT_KINDS = ("drop", "duplicate", "corrupt", "delay", "reorder", "outage", "babble")
CLOCK_EPS_S = 1e-9  # clock readings this close to a due time or window edge have reached it
BABBLE_HZ_MAX = 1_000_000  # one frame per microsecond: far beyond any CAN bus; catches typos
STD_ID_MAX = 0x7FF
BABBLE_DLC = 8


_wait_clock: Callable[[], float] = time.monotonic  # recv's timeout arithmetic (tests: a fake)

_E2E_IDS = frozenset((codec.TORQUE_ID, codec.SENSOR1_ID, codec.SENSOR2_ID))


class FaultSpecError(ValueError):
    """A fault spec that cannot be used; the message is one line naming the bad item."""


def _is_real(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class FaultSpec:
    """What `FaultyBus` does to the frames through it. The default injects nothing.

    Attributes
    ----------
    drop : float
        Probability, per frame sent, that it is lost.
    duplicate : float
        Probability, per frame sent, that a second copy follows it.
    corrupt : float
        Probability, per frame sent, that exactly one random bit of its data
        is flipped (a single-bit error; frames without data are left alone).
    delay_s : float
        Fixed extra latency, s of the clock, >= 0.
    jitter_s : float
        Extra latency drawn uniformly from [0, jitter_s] per frame, s, >= 0.
    reorder : float
        Probability, per frame sent, that it is held back and sent right
        after the next frame.
    outages : tuple of (start_s, length_s)
        Windows [start, start + length) of the clock in which every frame is
        lost, both directions. start >= 0, length > 0.
    babble_id : int or None
        11-bit ID of a babbling node that floods the receive path.
    babble_hz : float
        Its rate, frames/s: > 0 exactly when ``babble_id`` is set.
    seed : int
        Seed of every random draw, >= 0.
    """

    drop: float = 0
    duplicate: float = 0
    corrupt: float = 0
    delay_s: float = 0
    jitter_s: float = 0
    reorder: float = 0
    outages: tuple[tuple[float, float], ...] = ()
    babble_id: int | None = None
    babble_hz: float = 0
    seed: int = 0

    def __post_init__(self) -> None:
        self._check_rates()
        object.__setattr__(self, "outages", _checked_outages(self.outages))
        _check_babble(self.babble_id, self.babble_hz)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise FaultSpecError(f"FaultSpec.seed = {self.seed!r}: must be an integer >= 0")

    def _check_rates(self) -> None:
        for name in ("drop", "duplicate", "corrupt", "reorder"):
            p = getattr(self, name)
            if not _is_real(p) or not 0 <= p <= 1:
                raise FaultSpecError(f"FaultSpec.{name} = {p!r}: must be a probability in [0, 1]")
        for name in ("delay_s", "jitter_s"):
            t = getattr(self, name)
            if not _is_real(t) or t < 0:
                raise FaultSpecError(f"FaultSpec.{name} = {t!r}: must be a time >= 0, s")


def _checked_outages(
    given: tuple[tuple[float, float], ...],
) -> tuple[tuple[float, float], ...]:
    # Checked at run time too: a FaultSpec may be built by hand with anything in it.
    try:
        outages = tuple((start, length) for start, length in given)
    except (TypeError, ValueError):
        raise FaultSpecError(
            f"FaultSpec.outages = {given!r}: must be (start_s, length_s) pairs"
        ) from None
    for start, length in outages:
        if not (_is_real(start) and _is_real(length) and start >= 0 and length > 0):
            raise FaultSpecError(
                f"FaultSpec.outages has ({start!r}, {length!r}): needs start >= 0 and length > 0, s"
            )
    return outages


def _check_babble(bid: int | None, hz: float) -> None:
    if bid is not None and (
        not isinstance(bid, int) or isinstance(bid, bool) or not 0 <= bid <= STD_ID_MAX
    ):
        raise FaultSpecError(f"FaultSpec.babble_id = {bid!r}: must be an 11-bit ID or None")
    if not _is_real(hz) or not 0 <= hz <= BABBLE_HZ_MAX:
        raise FaultSpecError(
            f"FaultSpec.babble_hz = {hz!r}: must be in [0, {BABBLE_HZ_MAX}] frames/s"
        )
    if (bid is None) != (hz == 0):
        raise FaultSpecError(
            f"FaultSpec.babble_id = {bid!r}, babble_hz = {hz!r}: "
            "give both (an ID and a rate > 0) or neither"
        )


# -- parsing -------------------------------------------------------------------------------


class _Bad(Exception):
    """Raised by an item parser; the caller wraps it into the one-line FaultSpecError."""


_NUM = r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
_TIME_RE = re.compile(rf"({_NUM})(s|ms|us|µs)?")
_TIME_SCALE = {None: Decimal(1), "s": Decimal(1), "ms": Decimal(1000), "us": Decimal(10**6)}
_TIME_SCALE["µs"] = _TIME_SCALE["us"]
_TIME_NEED = "a time >= 0 with unit s, ms or us (a bare number is s)"


def _parse_prob(text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        raise _Bad from None
    if not 0 <= p <= 1:  # also rejects nan
        raise _Bad
    return p


def _parse_time(text: str) -> float:
    m = _TIME_RE.fullmatch(text)
    if m is None:
        raise _Bad
    try:
        # Decimal, then one rounding: "500us" is exactly the float 0.0005.
        t = float(Decimal(m.group(1)) / _TIME_SCALE[m.group(2)])
    except InvalidOperation:
        raise _Bad from None
    if not math.isfinite(t):
        raise _Bad
    return t


def _parse_outage(text: str) -> tuple[float, float]:
    start, plus, length = text.partition("+")
    if not plus:
        raise _Bad
    s = _parse_time(start.strip())
    n = _parse_time(length.strip())
    if n <= 0:
        raise _Bad
    return s, n


def _parse_babble(text: str) -> tuple[int, float]:
    ident, at, rate = text.partition("@")
    if not at:
        raise _Bad
    try:
        can_id = int(ident.strip(), 0)
        hz = float(rate.strip())
    except ValueError:
        raise _Bad from None
    if not 0 <= can_id <= STD_ID_MAX or not 0 < hz <= BABBLE_HZ_MAX:  # also rejects nan
        raise _Bad
    return can_id, hz


def _parse_seed(text: str) -> int:
    if not text.isascii() or not text.isdigit():
        raise _Bad
    return int(text)


# key: (FaultSpec field, parser, what the value must be, example item)
_KEYS: dict[str, tuple[str, Callable[[str], Any], str, str]] = {
    "drop": ("drop", _parse_prob, "a probability in [0, 1]", "drop=0.05"),
    "dup": ("duplicate", _parse_prob, "a probability in [0, 1]", "dup=0.01"),
    "duplicate": ("duplicate", _parse_prob, "a probability in [0, 1]", "duplicate=0.01"),
    "corrupt": ("corrupt", _parse_prob, "a probability in [0, 1]", "corrupt=0.01"),
    "delay": ("delay_s", _parse_time, _TIME_NEED, "delay=2ms"),
    "jitter": ("jitter_s", _parse_time, _TIME_NEED, "jitter=500us"),
    "reorder": ("reorder", _parse_prob, "a probability in [0, 1]", "reorder=0.01"),
    "outage": (
        "outages",
        _parse_outage,
        "START+LENGTH, times in s, ms or us, LENGTH > 0",
        "outage=5.0s+0.2s",
    ),
    "babble": (
        "babble",
        _parse_babble,
        f"ID@HZ: an 11-bit ID (hex 0x.. or decimal) and a rate 0 < HZ <= {BABBLE_HZ_MAX}",
        "babble=0x123@2000",
    ),
    "seed": ("seed", _parse_seed, "an integer >= 0", "seed=7"),
}
_KNOWN = "drop, dup (or duplicate), corrupt, delay, jitter, reorder, outage, babble, seed"


def parse_fault_spec(text: str) -> FaultSpec:
    """Read a ``--fault`` spec such as ``drop=0.05,delay=2ms,outage=5s+0.2s,seed=7``.

    Parameters
    ----------
    text : str
        Comma-separated ``key=value`` items: ``drop``, ``dup`` (``duplicate``),
        ``corrupt``, ``reorder`` take a probability in [0, 1]; ``delay`` and
        ``jitter`` a time; ``outage=START+LENGTH`` (times; may repeat);
        ``babble=ID@HZ`` (11-bit ID, hex ``0x..`` or decimal, rate in frames/s);
        ``seed`` an integer >= 0. Times take ``s``, ``ms`` or ``us`` (bare: s).
        Whitespace around items is ignored; an empty text is no faults.

    Returns
    -------
    FaultSpec

    Raises
    ------
    FaultSpecError
        One line naming the first bad item and the expected form, e.g.
        ``fault spec item 'drop=abc': drop needs a probability in [0, 1], e.g. drop=0.05``.
    """
    if not text.strip():
        return FaultSpec()
    fields: dict[str, Any] = {}
    outages: list[tuple[float, float]] = []
    seen: set[str] = set()
    for raw in text.split(","):
        item = raw.strip()
        key, eq, value = item.partition("=")
        key = key.strip()
        value = value.strip()
        where = f"fault spec item {item!r}"
        if not item:
            raise FaultSpecError(
                f"{where}: empty item; give key=value items separated by commas, "
                "e.g. drop=0.05,delay=2ms"
            )
        entry = _KEYS.get(key)
        if entry is None:
            raise FaultSpecError(f"{where}: unknown key {key!r}; known keys: {_KNOWN}")
        field, parse, need, example = entry
        if not eq or not value:
            raise FaultSpecError(f"{where}: {key} needs {need}, e.g. {example}")
        if field in seen and field != "outages":
            raise FaultSpecError(f"{where}: {key} given twice; only outage may repeat")
        seen.add(field)
        try:
            parsed = parse(value)
        except _Bad:
            raise FaultSpecError(f"{where}: {key} needs {need}, e.g. {example}") from None
        if field == "outages":
            outages.append(parsed)
        elif field == "babble":
            fields["babble_id"], fields["babble_hz"] = parsed
        else:
            fields[field] = parsed
    return FaultSpec(outages=tuple(outages), **fields)


def format_fault_spec(spec: FaultSpec) -> str:
    """The spec as ``parse_fault_spec`` text (defaults left out): parse(format(s)) == s."""
    items = []
    for key, name in (("drop", "drop"), ("dup", "duplicate"), ("corrupt", "corrupt")):
        if getattr(spec, name):
            items.append(f"{key}={getattr(spec, name)!r}")
    if spec.delay_s:
        items.append(f"delay={float(spec.delay_s)!r}s")
    if spec.jitter_s:
        items.append(f"jitter={float(spec.jitter_s)!r}s")
    if spec.reorder:
        items.append(f"reorder={spec.reorder!r}")
    for start, length in spec.outages:
        items.append(f"outage={float(start)!r}s+{float(length)!r}s")
    if spec.babble_id is not None:
        items.append(f"babble=0x{spec.babble_id:03X}@{float(spec.babble_hz)!r}")
    if spec.seed:
        items.append(f"seed={spec.seed}")
    return ",".join(items)


# -- the bus -------------------------------------------------------------------------------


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
    exempt : callable or None
        Frames for which it returns True pass both ways untouched, draw nothing and
        ignore outages: the rig's own protocol (the lock-step end-of-tick marker, the
        answer to START), which is not the traffic under test.
    rx_clock : callable returning float
        The time a received frame counts as sent at, for outages and the receive lane:
        ``clock`` unless set (lock-step across processes: the tick the firmware answered).
    rx_tap : callable or None
        Called with every frame the inner bus delivers, before any fault touches it.
    paused : bool
        While True, every frame passes untouched (the start-up handshake: the faults
        begin with tick 0, whenever the peer joins).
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
        self.exempt: Callable[[can.Message], bool] | None = None
        self.rx_clock = clock
        self.rx_tap: Callable[[can.Message], None] | None = None
        self.rx_ids = rx_ids if rx_stream is not None else None
        self.paused = False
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
        return self.paused or (self.exempt is not None and self.exempt(msg))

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
            if self.rx_tap is not None:
                self.rx_tap(msg)
            if self._passes(msg) or not self._from_peer(msg):
                return msg, False
            if not (self._windows and self._in_outage(self.rx_clock())):
                break
            self.injected["outage"] += 1
            msg = self.inner.recv(0)
        if msg is not None and self._rx_lane is not None:
            self._damage(self._rx_lane, msg, self.rx_clock(), None)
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


# -- the report ----------------------------------------------------------------------------


def fault_report(
    spec: FaultSpec, buses: list[FaultyBus], detected: Mapping[str, int | None]
) -> dict[str, Any]:
    """The metrics JSON section ``"faults"``: per kind, what was injected and detected.

    Parameters
    ----------
    spec : FaultSpec
        The faults of the run.
    buses : list of FaultyBus
        Every wrapper of the run (plant's and firmware's); ``injected`` is summed.
    detected : mapping of str to int or None
        Per kind, what the receivers' own checks counted (None or absent: no
        counter tells), normally from `detected_from_counters`. What each
        kind's number means:

        ``corrupt``
            Frames rejected as ``bad_crc`` or ``wrong_length`` by either
            receiver (firmware: sensor frames; plant: torque frames). Only
            E2E-protected frames can be caught: a corrupted FwStatus or
            RigControl frame passes (or is ignored), so detected < injected
            by their share. Babble on a protected ID lands in the same counters.
        ``drop``
            Frames the receivers counted as lost from alive-counter jumps
            (firmware + plant ``lost_frames``). The 4-bit counter aliases: 16
            or more consecutive losses of one link show as k mod 16. Drops of
            unprotected frames are invisible. Outage and reorder losses
            raise the same counters.
        ``outage``
            Firmware watchdog trips. A window of at least ``watchdog_ticks``
            ticks trips it once; with a latching FAULT only the first trip counts.
        ``duplicate``
            ``stale_counter`` rejects at either receiver.
        ``babble``
            Rejects the babble ID earns: ``wrong_id`` at the firmware for an ID
            it does not consume; ``bad_crc`` at the firmware for 0x110/0x111 and
            at the plant for 0x100 (shared with corrupt); 0 for RigControl 0x010
            (no E2E: accepted, 1 in 256 is a RESET) and FwStatus 0x300 (ignored).
            A receiver that ignores the ID (the plant, for all but 0x100)
            discards babble without a count; that is correct, not a miss.
        ``delay``, ``reorder``
            None: the nodes have no check for either. Delay shows as latency
            (``latency_us_*``) and late Tick fields; a reordered frame whose
            successor has the same ID is taken as a 14-frame counter jump (drop).

    Returns
    -------
    dict
        ``{"spec": text, "in_flight": frames still held at the end,
        kind: {"injected": int, "injected_e2e": int, "detected": int or None}, ...}``;
        ``injected_e2e`` counts the drops, corruptions and duplicates that hit an
        E2E-protected frame, the ones a receiver can detect.
    """
    report: dict[str, Any] = {
        "spec": format_fault_spec(spec),
        "in_flight": sum(b.pending for b in buses),
    }
    for kind in FAULT_KINDS:
        report[kind] = {
            "injected": sum(b.injected[kind] for b in buses),
            "injected_e2e": sum(b.injected_e2e[kind] for b in buses),
            "detected": detected.get(kind),
        }
    return report


def detected_from_counters(
    spec: FaultSpec,
    firmware: Mapping[str, Any] | None,
    plant: Mapping[str, Any] | None,
) -> dict[str, int | None]:
    """Per kind, the receivers' counters that detect it, as `fault_report` defines them.

    Parameters
    ----------
    spec : FaultSpec
        The run's faults (the babble ID picks the counter babble lands in).
    firmware : mapping or None
        The firmware's counters in rig.run's metrics layout: ``"rejected"``
        (reason name -> count, as ``FirmwareNode.rejects()``), ``"lost_frames"``
        and ``"watchdog_trips"``. None when no firmware counters are known.
    plant : mapping or None
        ``"rx"`` (``PlantRxReason`` name in lower case -> count, as rig.run's
        ``plant_rx``) and ``"lost_frames"`` (``PlantNode.lost_frames``). None
        when unknown.

    Returns
    -------
    dict of str to int or None
        None for a kind when no given counter tells.
    """
    fw_rej = firmware["rejected"] if firmware is not None else None
    p_rx = plant["rx"] if plant is not None else None

    def total(*parts: int | None) -> int | None:
        known = [p for p in parts if p is not None]
        return sum(known) if known else None

    det: dict[str, int | None] = dict.fromkeys(FAULT_KINDS)
    det["corrupt"] = total(
        fw_rej["bad_crc"] + fw_rej["wrong_length"] if fw_rej is not None else None,
        p_rx["bad_crc"] + p_rx["wrong_length"] if p_rx is not None else None,
    )
    det["drop"] = total(
        firmware["lost_frames"] if firmware is not None else None,
        plant["lost_frames"] if plant is not None else None,
    )
    det["outage"] = firmware["watchdog_trips"] if firmware is not None else None
    det["duplicate"] = total(
        fw_rej["stale_counter"] if fw_rej is not None else None,
        p_rx["stale"] if p_rx is not None else None,
    )
    bid = spec.babble_id
    if bid is None or bid in (codec.CONTROL_ID, codec.STATUS_ID):
        det["babble"] = 0
    elif bid in (codec.SENSOR1_ID, codec.SENSOR2_ID):
        det["babble"] = fw_rej["bad_crc"] if fw_rej is not None else None
    elif bid == codec.TORQUE_ID:
        det["babble"] = p_rx["bad_crc"] if p_rx is not None else None
    else:
        det["babble"] = fw_rej["wrong_id"] if fw_rej is not None else None
    return det
