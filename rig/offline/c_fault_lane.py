"""The bus fault model in C (``rig/offline/c/fault_lane.c``, ``mt19937.c``) through ctypes.

``fault_lane.c`` is ``rig/hil/fault_model.py``'s `FaultLane` and `Babbler` statement for
statement, and ``mt19937.c`` CPython's ``random.Random``, so the C draws, times and frames
are the Python model's bit for bit (``tests/rig/offline/test_c_fault_lane.py``).

What a caller of the C needs from Python lives here, with plain numbers only (this
floor may not import ``rig.hil``):

- `fault_spec_c`: a ``fault_spec_c_t`` from anything with `rig.hil.fault_spec.FaultSpec`'s
  fields (a `FaultSpec` itself): the outage windows as ``_windows`` makes them;
- `seed_words`: a stream seed (`rig.hil.fault_model.stream_seed`'s int) as the 32-bit
  words CPython seeds ``random.Random`` with;
- the struct mirrors (`FaultFrameC`, `FaultSpecC`, `FaultLaneC`, `FaultCountsC` (the
  counts by kind, which the SIL batch's result embeds too), ...), their sizes checked
  against the library's at load; `by_kind` names a count array's entries.

`CLane`, `CBabbler` and `CRandom` run one lane, one babbler or one generator from Python
(the tests; the SIL batch runs the C itself). The library is built with the folder's
Makefile into the C twin's cache mechanism (`rig.native.twin.cached_library`, under
``.../tlfm-hil/c-fault-lane/<digest>/``) on first use.
"""

__all__ = [
    "FAULT_KINDS_C",
    "FAULT_OUTAGES_MAX",
    "LIBRARY",
    "LIBRARY_UBSAN",
    "BabblerC",
    "CBabbler",
    "CLane",
    "CRandom",
    "FaultCountsC",
    "FaultFrameC",
    "FaultHeldC",
    "FaultInjectionC",
    "FaultLaneC",
    "FaultOutC",
    "FaultSpecC",
    "FaultSpecFields",
    "FrameTuple",
    "InjectionTuple",
    "Mt19937C",
    "bench_path",
    "by_kind",
    "fault_spec_c",
    "frame_c",
    "library",
    "seed_words",
]

import ctypes
import functools
from collections.abc import Sequence
from ctypes import (
    POINTER,
    Structure,
    c_double,
    c_int,
    c_int32,
    c_size_t,
    c_uint8,
    c_uint32,
    c_uint64,
)
from pathlib import Path
from typing import NamedTuple, Protocol

from rig.native import twin as c_twin
from rig.native.twin import CTwinError

C_DIR = Path(__file__).resolve().parent / "c"
LIBRARY = "libtlfm_fault_lane.so"
LIBRARY_UBSAN = "libtlfm_fault_lane_ubsan.so"  # the same under -fsanitize=undefined (tests)
BENCH = "bench_fault_lane"
FAULT_OUTAGES_MAX = 8  # fault_lane.h
FAULT_DATA_MAX = 8
MT19937_N = 624
# fault_kind_t's order: rig.hil.fault_spec.FAULT_KINDS (a test keeps them equal)
FAULT_KINDS_C = ("drop", "duplicate", "corrupt", "delay", "reorder", "outage", "babble")
_STATUS = {1: "a frame to hold for delay found the held array full", 2: "the output was full"}


class FaultFrameC(Structure):
    _fields_ = [
        ("can_id", c_uint32),
        ("tag", c_uint32),
        ("extended", c_uint8),
        ("exempt", c_uint8),
        ("e2e", c_uint8),
        ("dlc", c_uint8),
        ("data", c_uint8 * FAULT_DATA_MAX),
    ]


class FaultInjectionC(Structure):
    _fields_ = [
        ("kind", c_uint32),
        ("frame", FaultFrameC),
        ("damaged", c_uint8 * FAULT_DATA_MAX),
    ]


# FaultSpec's probabilities and times, fault_spec_c_t's first fields: copied as floats
_SPEC_FLOATS = ("drop", "duplicate", "corrupt", "delay_s", "jitter_s", "reorder")


class FaultSpecC(Structure):
    _fields_ = [(name, c_double) for name in _SPEC_FLOATS] + [
        ("outage_start", c_double * FAULT_OUTAGES_MAX),
        ("outage_end", c_double * FAULT_OUTAGES_MAX),
        ("n_outages", c_uint32),
        ("babble_id", c_int32),
        ("babble_hz", c_double),
    ]


class FaultHeldC(Structure):
    _fields_ = [("due", c_double), ("order", c_uint64), ("frame", FaultFrameC)]


class FaultOutC(Structure):
    _fields_ = [
        ("frames", POINTER(FaultFrameC)),
        ("frames_cap", c_uint32),
        ("n_frames", c_uint32),
        ("injected", POINTER(FaultInjectionC)),
        ("injected_cap", c_uint32),
        ("n_injected", c_uint32),
    ]


class Mt19937C(Structure):
    _fields_ = [("state", c_uint32 * MT19937_N), ("index", c_uint32)]


class FaultCountsC(Structure):
    _fields_ = [
        ("injected", c_uint64 * len(FAULT_KINDS_C)),
        ("injected_e2e", c_uint64 * len(FAULT_KINDS_C)),
    ]


class FaultLaneC(Structure):
    _fields_ = [
        ("spec", FaultSpecC),
        ("rng", Mt19937C),
        ("held", POINTER(FaultHeldC)),
        ("held_cap", c_uint32),
        ("n_held", c_uint32),
        ("has_reordered", c_uint8),
        ("reordered", FaultFrameC),
        ("order", c_uint64),
        ("counts", FaultCountsC),
    ]


class BabblerC(Structure):
    _fields_ = [
        ("spec", FaultSpecC),
        ("rng", Mt19937C),
        ("t0", c_double),
        ("k", c_uint64),
        ("due", c_double),
        ("injected", c_uint64),
    ]


_P_LANE = POINTER(FaultLaneC)
_P_BABBLER = POINTER(BabblerC)
_P_SPEC = POINTER(FaultSpecC)
_P_OUT = POINTER(FaultOutC)
_P_MT = POINTER(Mt19937C)
_P_KEY = POINTER(c_uint32)
_SIGNATURES = {
    "mt19937_seed_by_array": (None, [_P_MT, _P_KEY, c_size_t]),
    "mt19937_seed_u64": (None, [_P_MT, c_uint64]),
    "mt19937_genrand_uint32": (c_uint32, [_P_MT]),
    "mt19937_random": (c_double, [_P_MT]),
    "mt19937_getrandbits": (c_uint64, [_P_MT, c_uint32]),
    "mt19937_randbelow": (c_uint64, [_P_MT, c_uint64]),
    "mt19937_uniform": (c_double, [_P_MT, c_double, c_double]),
    "mt19937_randbytes": (None, [_P_MT, POINTER(c_uint8), c_size_t]),
    "fault_in_outage": (c_int, [_P_SPEC, c_double]),
    "fault_lane_init": (
        None,
        [_P_LANE, _P_SPEC, _P_KEY, c_size_t, POINTER(FaultHeldC), c_uint32],
    ),
    "fault_lane_step": (c_int, [_P_LANE, c_double, POINTER(FaultFrameC), c_uint32, _P_OUT]),
    "fault_lane_release": (c_int, [_P_LANE, c_double, _P_OUT]),
    "fault_lane_offer": (c_int, [_P_LANE, c_double, POINTER(FaultFrameC), _P_OUT]),
    "fault_lane_passes_all": (c_int, [_P_LANE]),
    "fault_lane_pending": (c_uint32, [_P_LANE]),
    "fault_lane_next_due": (c_double, [_P_LANE]),
    "fault_lane_held_bound": (c_uint32, [_P_SPEC, c_double, c_uint32]),
    "babbler_init": (None, [_P_BABBLER, _P_SPEC, _P_KEY, c_size_t, c_double]),
    "babbler_step": (c_int, [_P_BABBLER, c_double, _P_OUT]),
}
_SIZES = {
    "fault_lane_sizeof_lane": FaultLaneC,
    "fault_lane_sizeof_babbler": BabblerC,
    "fault_lane_sizeof_spec": FaultSpecC,
    "fault_lane_sizeof_frame": FaultFrameC,
    "fault_lane_sizeof_injection": FaultInjectionC,
    "fault_lane_sizeof_held": FaultHeldC,
    "fault_lane_sizeof_counts": FaultCountsC,
}


class FaultSpecFields(Protocol):
    """What `fault_spec_c` reads: `rig.hil.fault_spec.FaultSpec`'s fields (SI units)."""

    @property
    def drop(self) -> float: ...
    @property
    def duplicate(self) -> float: ...
    @property
    def corrupt(self) -> float: ...
    @property
    def delay_s(self) -> float: ...
    @property
    def jitter_s(self) -> float: ...
    @property
    def reorder(self) -> float: ...
    @property
    def outages(self) -> tuple[tuple[float, float], ...]: ...
    @property
    def babble_id(self) -> int | None: ...
    @property
    def babble_hz(self) -> float: ...


def fault_spec_c(spec: FaultSpecFields) -> FaultSpecC:
    """The ``fault_spec_c_t`` of a spec: its numbers as the Python model computes with them.

    Each window is ``(float(start), float(start + length))``: the sum taken first, as
    ``rig.hil.fault_model._windows`` does (for int fields the sum is exact, then rounded).

    Raises
    ------
    ValueError
        More than `FAULT_OUTAGES_MAX` outage windows (one line, with the fix).
    """
    windows = [(start, start + length) for start, length in spec.outages]
    if len(windows) > FAULT_OUTAGES_MAX:
        raise ValueError(
            f"fault spec has {len(windows)} outage windows; the C fault lane takes at most "
            f"{FAULT_OUTAGES_MAX}: give fewer outage= items"
        )
    c = FaultSpecC(
        *(float(getattr(spec, name)) for name in _SPEC_FLOATS),
        n_outages=len(windows),
        babble_id=-1 if spec.babble_id is None else spec.babble_id,
        babble_hz=float(spec.babble_hz),
    )
    for k, (start, end) in enumerate(windows):
        c.outage_start[k] = float(start)
        c.outage_end[k] = float(end)
    return c


def by_kind(counts: Sequence[int]) -> dict[str, int]:
    """A ``fault_counts_t`` array (``injected`` or ``injected_e2e``) by kind name."""
    return {kind: int(n) for kind, n in zip(FAULT_KINDS_C, counts, strict=True)}


def seed_words(seed: int) -> list[int]:
    """The 32-bit words ``random.Random(seed)`` seeds MT19937 with: ``abs(seed)``, least
    significant first, ``(bit_length - 1) // 32 + 1`` of them (one, 0, for seed 0)."""
    n = abs(seed)
    count = max(1, (n.bit_length() + 31) // 32)
    return [(n >> (32 * k)) & 0xFFFFFFFF for k in range(count)]


def _key(seed: int) -> tuple[ctypes.Array[c_uint32], int]:
    words = seed_words(seed)
    return (c_uint32 * len(words))(*words), len(words)


def _cache_root() -> Path:
    return c_twin.cache_dir().parent / "c-fault-lane"


def bench_path() -> Path:
    """``bench_fault_lane`` (the lane's speed at the rig's load), built into the cache."""
    return c_twin.cached_library(C_DIR, _cache_root(), BENCH)


@functools.cache
def library(name: str = LIBRARY) -> ctypes.CDLL:
    """The fault lane's library (or `LIBRARY_UBSAN`), built on first use, bound and its
    struct sizes checked.

    Raises
    ------
    CTwinError
        If it cannot be built or loaded, or its structs differ from the mirrors here.
    """
    path = c_twin.cached_library(C_DIR, _cache_root(), name)
    return c_twin.load_sized(
        path, "the fault lane's library", _SIGNATURES, _SIZES, "rig.offline.c_fault_lane"
    )


# -- running the C from Python (tests) -----------------------------------------------------


class FrameTuple(NamedTuple):
    """One frame as plain values: `rig.hil.fault_model.Frame`'s fields, the e2e flag, a tag."""

    can_id: int
    extended: bool
    data: bytes
    exempt: bool = False
    e2e: bool = False
    tag: int = 0


class InjectionTuple(NamedTuple):
    """One injection: its kind (`FAULT_KINDS_C`), the frame before, corrupt's data after."""

    kind: str
    frame: FrameTuple
    damaged: bytes = b""


def frame_c(f: FrameTuple) -> FaultFrameC:
    """A ``fault_frame_t`` of a frame (0..8 data bytes)."""
    c = FaultFrameC(
        can_id=f.can_id,
        tag=f.tag,
        extended=f.extended,
        exempt=f.exempt,
        e2e=f.e2e,
        dlc=len(f.data),
    )
    ctypes.memmove(c.data, f.data, len(f.data))
    return c


def _frame(c: FaultFrameC) -> FrameTuple:
    data = bytes(c.data)[: c.dlc]
    return FrameTuple(c.can_id, bool(c.extended), data, bool(c.exempt), bool(c.e2e), c.tag)


class _Out:
    """A ``fault_out_t`` with room for ``cap`` frames and injections."""

    def __init__(self, cap: int) -> None:
        self.frames = (FaultFrameC * cap)()
        self.injected = (FaultInjectionC * cap)()
        self.c = FaultOutC(self.frames, cap, 0, self.injected, cap, 0)

    def take(self, status: int) -> tuple[list[FrameTuple], list[InjectionTuple]]:
        if status != 0:
            raise CTwinError(f"fault lane: {_STATUS.get(status, f'status {status}')}")
        frames = [_frame(self.frames[k]) for k in range(self.c.n_frames)]
        injected = []
        for k in range(self.c.n_injected):
            rec = self.injected[k]
            kind = FAULT_KINDS_C[rec.kind]
            dlc = rec.frame.dlc
            damaged = bytes(rec.damaged)[:dlc] if kind == "corrupt" else b""
            injected.append(InjectionTuple(kind, _frame(rec.frame), damaged))
        self.c.n_frames = 0
        self.c.n_injected = 0
        return frames, injected


class _CFaults:
    """What `CLane` and `CBabbler` share: the library, the spec as C, the stream seed's key
    words and the room for one call's frames and injections (`OUT_CAP` of each)."""

    OUT_CAP = 256

    def __init__(self, spec: FaultSpecFields, seed: int, lib: ctypes.CDLL | None) -> None:
        self.lib = lib or library()
        self.c_spec = fault_spec_c(spec)
        self.key, self.key_len = _key(seed)
        self._out = _Out(self.OUT_CAP)


class CLane(_CFaults):
    """One C ``fault_lane_t`` with its held array (`rig.hil.fault_model.FaultLane`'s API).

    Parameters
    ----------
    spec : FaultSpecFields
        The faults.
    seed : int
        The stream seed (``stream_seed(spec.seed, stream, "send")``).
    held_cap : int
        Room for frames held for delay.
    lib : ctypes.CDLL or None
        The library (`library`'s by default).
    """

    def __init__(
        self, spec: FaultSpecFields, seed: int, held_cap: int, lib: ctypes.CDLL | None = None
    ) -> None:
        super().__init__(spec, seed, lib)
        self.held = (FaultHeldC * max(held_cap, 1))()
        self.lane = FaultLaneC()
        lane, c_spec = ctypes.byref(self.lane), ctypes.byref(self.c_spec)
        self.lib.fault_lane_init(lane, c_spec, self.key, self.key_len, self.held, held_cap)

    def step(
        self, t: float, frames: Sequence[FrameTuple] = ()
    ) -> tuple[list[FrameTuple], list[InjectionTuple]]:
        """``FaultLane.step``: delivered frames and injections, in order."""
        arr = (FaultFrameC * max(len(frames), 1))(*[frame_c(f) for f in frames])
        st = self.lib.fault_lane_step(
            ctypes.byref(self.lane), t, arr, len(frames), ctypes.byref(self._out.c)
        )
        return self._out.take(st)

    def release(self, t: float) -> tuple[list[FrameTuple], list[InjectionTuple]]:
        """``FaultLane.release``."""
        st = self.lib.fault_lane_release(ctypes.byref(self.lane), t, ctypes.byref(self._out.c))
        return self._out.take(st)

    def offer(self, t: float, frame: FrameTuple) -> tuple[list[FrameTuple], list[InjectionTuple]]:
        """``FaultLane.offer``."""
        c = frame_c(frame)
        st = self.lib.fault_lane_offer(
            ctypes.byref(self.lane), t, ctypes.byref(c), ctypes.byref(self._out.c)
        )
        return self._out.take(st)

    @property
    def passes_all(self) -> bool:
        return bool(self.lib.fault_lane_passes_all(ctypes.byref(self.lane)))

    @property
    def pending(self) -> int:
        return int(self.lib.fault_lane_pending(ctypes.byref(self.lane)))

    @property
    def next_due(self) -> float:
        return float(self.lib.fault_lane_next_due(ctypes.byref(self.lane)))

    @property
    def injected(self) -> dict[str, int]:
        """Injections so far, by kind."""
        return by_kind(self.lane.counts.injected)

    @property
    def injected_e2e(self) -> dict[str, int]:
        """Injections so far of frames with the e2e flag, by kind."""
        return by_kind(self.lane.counts.injected_e2e)

    def held_bound(self, dt: float, frames_per_tick: int) -> int:
        """``fault_lane_held_bound`` of this lane's spec."""
        return int(self.lib.fault_lane_held_bound(ctypes.byref(self.c_spec), dt, frames_per_tick))


class CBabbler(_CFaults):
    """One C ``babbler_t`` (`rig.hil.fault_model.Babbler`'s API), started at ``t0`` s."""

    OUT_CAP = 4096  # a babbler stepped late catches up every frame due

    def __init__(
        self, spec: FaultSpecFields, seed: int, t0: float, lib: ctypes.CDLL | None = None
    ) -> None:
        super().__init__(spec, seed, lib)
        self.babbler = BabblerC()
        babbler, c_spec = ctypes.byref(self.babbler), ctypes.byref(self.c_spec)
        self.lib.babbler_init(babbler, c_spec, self.key, self.key_len, t0)

    @property
    def due(self) -> float:
        return float(self.babbler.due)

    def step(self, t: float) -> tuple[list[FrameTuple], list[InjectionTuple]]:
        """``Babbler.step``: the babble frames due by ``t`` and their injections."""
        st = self.lib.babbler_step(ctypes.byref(self.babbler), t, ctypes.byref(self._out.c))
        return self._out.take(st)


class CRandom:
    """The C ``mt19937_t``, as ``random.Random(seed)`` (the draws the fault model makes)."""

    def __init__(self, seed: int, lib: ctypes.CDLL | None = None) -> None:
        self.lib = lib or library()
        self.mt = Mt19937C()
        key, n = _key(seed)
        self.lib.mt19937_seed_by_array(ctypes.byref(self.mt), key, n)

    def seed_u64(self, seed: int) -> None:
        """Reseed through ``mt19937_seed_u64`` (0 <= seed < 2**64)."""
        self.lib.mt19937_seed_u64(ctypes.byref(self.mt), seed)

    def genrand_uint32(self) -> int:
        return int(self.lib.mt19937_genrand_uint32(ctypes.byref(self.mt)))

    def random(self) -> float:
        return float(self.lib.mt19937_random(ctypes.byref(self.mt)))

    def getrandbits(self, k: int) -> int:
        return int(self.lib.mt19937_getrandbits(ctypes.byref(self.mt), k))

    def randrange(self, n: int) -> int:
        return int(self.lib.mt19937_randbelow(ctypes.byref(self.mt), n))

    def uniform(self, a: float, b: float) -> float:
        return float(self.lib.mt19937_uniform(ctypes.byref(self.mt), a, b))

    def randbytes(self, n: int) -> bytes:
        buf = (c_uint8 * max(n, 1))()
        self.lib.mt19937_randbytes(ctypes.byref(self.mt), buf, n)
        return bytes(buf)[:n]

    def getstate(self) -> tuple[int, ...]:
        """``random.Random.getstate()[1]``: the 624 words and the index."""
        return (*self.mt.state, self.mt.index)
