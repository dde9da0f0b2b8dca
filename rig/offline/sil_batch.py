"""The SIL batch backend: N whole lock-step rigs in C, tick-major, frames as bytes.

Each instance is what ``rig.run --mode lockstep`` runs in one process
(`rig.hil.loops.lockstep_both` on two `rig.hil.buses.FaultyBus` wrappers of one
virtual bus), in C (``rig/offline/c/sil_batch.c``):

* the plant (``rig/plant/c``: ``quantise``, the hold, ``rk4_link``) behind the C
  twin of the plant node (``rig/offline/c/plant_node.c``: the torque clamp, the fault
  flag, the CRC, counter and Tick checks and their counters);
* the firmware as the SIL node runs it (``firmware_model/c``: ``fw_node.c``, ``fw.c``,
  ``e2e_p2.c``, the generated codec, ``smc_q15.c``);
* between them the frames as bytes, through the bus fault model in tick time (the C
  mirror of `rig.hil.fault_model`: a send lane, an outage-only receive lane and a
  babbler per node, streams 0 (plant) and 1 (firmware)), fed in the order
  ``FaultyBus`` feeds them.

This module is bus-free and clock-free (``rig.offline`` imports no ``rig.hil``): an
instance is plain data. ``rig.hil.sil_config`` builds one from a `RunConfig` and turns
a result into the rig's metrics document and verdict.

The library is built with ``rig/offline/c``'s Makefile into the C batch backend's
cache (`rig.offline.c_batch`), on first use.
"""

__all__ = [
    "LIBRARY",
    "SIL_CHUNK",
    "SilBatchResult",
    "SilFaults",
    "SilInstance",
    "SilInstanceResult",
    "library",
    "library_path",
    "refusal",
    "run_sil_batch",
]

import ctypes
import functools
import math
from collections.abc import Sequence
from ctypes import (
    POINTER,
    Structure,
    c_double,
    c_int32,
    c_int64,
    c_size_t,
    c_uint32,
    c_uint64,
    c_void_p,
)
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.formats import PH_LSB_RAD, TH_LSB_RAD, THD_LSB_RAD_S, U_LSB_NM
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import smc_init_q15
from firmware_model.supervisor import FwConfig
from rig.analysis.control_metrics import LinkRunning
from rig.analysis.trace import MEAN_COLUMNS, ControlSpec, pairwise_plan, trace_values
from rig.analysis.verdict import SettleWatch
from rig.native import twin as c_twin
from rig.native.twin import FwConfigC, SmcC, smc_c
from rig.offline import c_batch
from rig.offline.c_batch import C_DIR, LinkCoeffsC, LinkStateC
from rig.offline.c_fault_lane import (
    FAULT_OUTAGES_MAX,
    FaultCountsC,
    FaultHeldC,
    FaultSpecC,
    FaultSpecFields,
    by_kind,
    fault_spec_c,
    seed_words,
)
from rig.plant.physics import DT, PlantParams, link_coeffs

SIL_CHUNK = 32  # instances per C call: their states and lanes stay in cache over a tick


@dataclass(frozen=True)
class SilFaults:
    """A fault spec with its streams' seeds.

    Attributes
    ----------
    spec : FaultSpecFields
        The faults (a `rig.hil.fault_spec.FaultSpec`), as `fault_spec_c` reads them.
    send_seeds : (int, int)
        ``stream_seed(seed, stream, "send")`` of streams 0 (plant) and 1 (firmware).
    babble_seeds : (int, int)
        ``stream_seed(seed, stream, "babble")`` of the same streams.
    """

    spec: FaultSpecFields
    send_seeds: tuple[int, int] = (0, 0)
    babble_seeds: tuple[int, int] = (0, 0)


@dataclass(frozen=True)
class SilInstance:
    """One lock-step rig: what `rig.hil.roles.run_plant_role` takes of its `RunConfig`.

    One process has no exemptions: the rig's own protocol frames (START, the
    end-of-tick marker) are sent only to a firmware in another process, so every frame
    of an instance goes through the faults.

    Attributes
    ----------
    controller : SmcParams
        The controller's parameters (``controller.*``).
    plant : PlantParams
        The plant's (``plant.*``).
    x0 : tuple of 8 floats
        Initial state (``plant.x0``).
    watchdog_ticks : int
        ``supervisor.watchdog``: the firmware's and the plant's watchdog, ticks.
    latch : bool
        ``supervisor.latch``.
    faults : SilFaults or None
        None: no fault wrapper at all (``faults.spec`` unset).
    control : ControlSpec
        The controller metrics' zeta and u_max (``controller.zeta``, ``controller.u_max``).
    band_rad : float
        The verdict's settling band (``expect.band_rad``), rad: `SettleWatch`'s.
    limit_nm : float
        The plant node's actuator limit, N m (`rig.hil.plant_node.ACTUATOR_LIMIT_NM`).
    """

    controller: SmcParams
    plant: PlantParams
    x0: tuple[float, ...]
    watchdog_ticks: int = 3
    latch: bool = True
    faults: SilFaults | None = None
    control: ControlSpec = field(default_factory=ControlSpec)
    band_rad: float = 0.02
    limit_nm: float = 0.5


@dataclass
class SilInstanceResult:
    """What one instance counted, in the rig's names (`rig.hil.measure`'s sources).

    Attributes
    ----------
    ticks : int
        Plant ticks run.
    x : ndarray (ticks, 8) or None
        The trace's states (``trace=True``): the rig's ``Recorder`` rows.
    raw : ndarray of int64 (ticks, 8) or None
        The trace's raw columns: the six sensed values and the applied torques.
    x_final : tuple of 8 floats
        The state after the last tick.
    plant : dict of str to int
        `rig.hil.plant_node.PlantNode`'s counters by attribute name (``rx`` as
        ``rx_<reason>``), ``fw_state`` -1 for None.
    firmware : dict of str to int
        ``fw_t``'s state, fault code and counters (`rig.hil.measure.firmware_metrics`'
        sources) and ``sat_count``.
    rejects : tuple of int
        ``fw_t.rejects`` by reason (index 0 unused).
    transitions : list of (int, int)
        ``FirmwareNode.transitions``: (firmware tick, new state), the first `TRANS_CAP`
        (the outage windows read them: an instance with outages and more is refused).
    ports : dict of str to int
        ``frames_tx``, ``frames_rx`` and ``bits`` of the plant's port, ``fw_frames_tx``
        and ``fw_frames_rx`` of the firmware's.
    latency_count : int
        Answers whose latency the rig measured (each is 0 ns in one process).
    injected, injected_e2e : dict of str to int
        Per fault kind (`rig.hil.fault_spec.FAULT_KINDS`), summed over both wrappers.
    in_flight : int
        Frames still held for delay or reorder at the end.
    trace_metrics : dict
        `rig.analysis.trace.RunningMetrics.values` of the run's rows.
    settle : dict
        `rig.analysis.verdict.SettleWatch.values` of the run's rows.
    """

    ticks: int
    x_final: tuple[float, ...]
    plant: dict[str, int]
    firmware: dict[str, int]
    rejects: tuple[int, ...]
    transitions: list[tuple[int, int]]
    ports: dict[str, int]
    latency_count: int
    injected: dict[str, int]
    injected_e2e: dict[str, int]
    in_flight: int
    trace_metrics: dict[str, Any] = field(default_factory=dict)
    settle: dict[str, Any] = field(default_factory=dict)
    x: np.ndarray | None = None
    raw: np.ndarray | None = None


@dataclass
class SilBatchResult:
    """Every instance's result, in the order given."""

    duration: float
    instances: list[SilInstanceResult]


def run_sil_batch(
    duration: float,
    instances: Sequence[SilInstance],
    trace: bool = False,
) -> SilBatchResult:
    """Run every instance for ``duration`` s of lock-step, in C, `SIL_CHUNK` at a time.

    Parameters
    ----------
    duration : float
        Simulated time, s (``round(duration / DT)`` ticks, as the rig).
    instances : sequence of SilInstance
        The rigs to run.
    trace : bool
        Keep each instance's trace rows (``x``, ``raw``).

    Returns
    -------
    SilBatchResult
        Per instance, what the lock-step rig's metrics are made of, bit for bit.
    """
    n_ticks = round(duration / DT)
    if duration <= 0 or n_ticks < 1:
        raise ValueError(f"duration {duration!r} s: give at least one tick ({DT} s)")
    for k, inst in enumerate(instances):
        why = refusal(inst)
        if why is not None:
            raise ValueError(f"instance {k}: {why}")
    lib = library()
    out: list[SilInstanceResult] = []
    for a in range(0, len(instances), SIL_CHUNK):
        out += _run_chunk(lib, n_ticks, instances[a : a + SIL_CHUNK], trace)
    return SilBatchResult(duration, out)


def refusal(inst: SilInstance) -> str | None:
    """Why the SIL batch cannot run this instance as the rig would (None: it can)."""
    if inst.faults is None:
        return None
    f = inst.faults.spec
    if len(f.outages) > FAULT_OUTAGES_MAX:
        return f"{len(f.outages)} outage windows: the SIL batch takes at most {FAULT_OUTAGES_MAX}"
    if f.babble_id is not None and f.babble_hz > MAX_BABBLE_HZ:
        return f"babble at {f.babble_hz:g} Hz: the SIL batch takes at most {MAX_BABBLE_HZ:g}"
    return None


# -- the C library ---------------------------------------------------------------------------

LIBRARY = "libtlfm_sil.so"
# Babble a tick, at most: a node's receive queue (SIL_QUEUE, 4096 frames) must hold a tick's.
MAX_BABBLE_HZ = 1e6
N_REASONS = 6  # fw.h
PRX_REASONS = 8  # plant_node.h: PlantRxReason
TRANS_CAP = 4096  # firmware state transitions kept per instance
_PLANT_RX = (
    "ok", "not_for_plant", "wrong_length", "bad_crc", "stale", "error_frame", "remote_frame",
    "wrong_tick",
)  # fmt: skip
_ERRORS = {1: "more frames for one node in one tick than the SIL batch holds",
           2: "the fault lane ran out of room for held frames"}  # fmt: skip


class SilConfigC(Structure):
    _fields_ = [
        ("dt", c_double),
        ("ticks", c_uint32),
        ("plan_len", c_uint32),
        ("plan", POINTER(c_int32)),
    ]


class PlantSimC(Structure):
    _fields_ = [
        ("c", LinkCoeffsC * 2),
        ("x", LinkStateC * 2),
        ("inv_lsb", c_double * 3),
        ("u_lsb", c_double),
        ("dt", c_double),
        ("tick", c_uint32),
        ("sat_count", c_uint32),
    ]


class SilSeedsC(Structure):
    _fields_ = [("key", (c_uint32 * 2) * 4), ("key_len", c_uint32 * 4)]


class SilFiguresC(Structure):
    _fields_ = [
        ("zeta", c_double),
        ("band", c_double),
        ("sat_at", c_double),
        ("settle_band", c_double),
    ]


class LinkRunningC(Structure):
    _fields_ = [
        ("peak", c_double),
        ("up", c_double),
        ("down", c_double),
        ("s_sum", c_double),
        ("first_sign", c_int32),
        ("u_sign", c_int32),
        ("last_out", c_int64),
        ("n", c_uint32),
        ("changes", c_uint32),
        ("saturated", c_uint32),
    ]


class SilPortsC(Structure):
    _fields_ = [
        ("pport_tx", c_uint32),
        ("pport_rx", c_uint32),
        ("pport_bits", c_uint64),
        ("fport_tx", c_uint32),
        ("fport_rx", c_uint32),
        ("latency_count", c_uint32),
    ]


class SilOutC(Structure):
    _fields_ = [
        ("error", c_uint32),
        ("ticks", c_uint32),
        ("x_final", c_double * 8),
        ("plant_rx", c_uint32 * PRX_REASONS),
        ("clamped_ticks", c_uint32),
        ("fault_flag_ticks", c_uint32),
        ("late_ticks", c_uint32),
        ("late_run_max", c_uint32),
        ("lost_frames", c_uint32),
        ("driver_off_ticks", c_uint32),
        ("sensor_sat_frames", c_uint32),
        ("no_fresh_torque_ticks", c_uint32),
        ("fw_state_seen", c_int32),
        ("fw_reached_run", c_uint32),
        ("fw_fault_reports", c_uint32),
        ("fw_state", c_uint32),
        ("fw_fault_code", c_uint32),
        ("fw_rx_ok", c_uint32),
        ("fw_rejects", c_uint32 * N_REASONS),
        ("fw_lost_frames", c_uint32),
        ("fw_trips", c_uint32),
        ("fw_ticks", c_uint32),
        ("fw_sat_count", c_uint32),
        ("n_transitions", c_uint32),
        ("ports", SilPortsC),
        ("faults", FaultCountsC),
        ("in_flight", c_uint32),
        ("sums", c_double * len(MEAN_COLUMNS)),
        ("phi_abs_max", c_double),
        ("links", LinkRunningC * 2),
        ("settle_last_out", c_int64),
        ("u_abs_max", c_double),
        ("phi_abs_final", c_double),
    ]


_SIGNATURES: dict[str, tuple[Any, list[Any]]] = {
    "sil_init": (c_int32, [
        c_void_p, POINTER(FwConfigC), POINTER(SmcC), POINTER(PlantSimC), c_uint32, c_int32,
        c_void_p, c_void_p, c_void_p, c_uint32, POINTER(SilFiguresC), c_void_p, c_void_p,
        c_void_p, c_uint32,
    ]),
    "fault_lane_held_bound": (c_uint32, [POINTER(FaultSpecC), c_double, c_uint32]),
    "sil_run": (None, [POINTER(SilConfigC), c_void_p, c_size_t]),
    "sil_collect": (None, [c_void_p, POINTER(SilOutC)]),
}  # fmt: skip


def library_path() -> Path:
    """Where the cached ``libtlfm_sil.so`` of these sources is (or will be)."""
    return c_twin.library_path(C_DIR, c_batch.cache_root(), LIBRARY, c_batch.SOURCES)


@functools.cache
def library() -> ctypes.CDLL:
    """The SIL batch's library, built on first use and loaded by `rig.native.twin.load_sized`:
    a `CTwinError` if it cannot be built or loaded, or its structs differ from the mirrors."""
    path = c_twin.cached_library(C_DIR, c_batch.cache_root(), LIBRARY, c_batch.SOURCES)
    return c_twin.load_sized(
        path, "the SIL batch's library", _SIGNATURES, _SIZES, "rig.offline.sil_batch"
    )


_SIZES = {
    "sil_sizeof_out": SilOutC,
    "sil_sizeof_ports": SilPortsC,
    "sil_sizeof_seeds": SilSeedsC,
    "sil_sizeof_sim": PlantSimC,
}


def _inverse_lsb(lsb: float) -> float:
    # x * (1/lsb) equals x / lsb only for a power-of-two lsb (rig/plant/c/sensors.h).
    if math.frexp(lsb)[0] != 0.5:
        raise ValueError(f"LSB {lsb!r} is not a power of two: the C quantiser needs one")
    return 1.0 / lsb


def _sim(inst: SilInstance) -> PlantSimC:
    p = inst.plant
    sim = PlantSimC()
    for k in (0, 1):
        c = link_coeffs(p.b_eq, p.k_stiff, p.j_eq[k], p.j_link[k])  # PlantSim's own
        sim.c[k] = LinkCoeffsC(c.b_je, c.k_je, c.inv_je, c.k_sum)
        sim.x[k] = LinkStateC(*(float(v) for v in inst.x0[4 * k : 4 * k + 4]))
    sim.inv_lsb[:] = [_inverse_lsb(TH_LSB_RAD), _inverse_lsb(THD_LSB_RAD_S),
                      _inverse_lsb(PH_LSB_RAD)]  # fmt: skip
    sim.u_lsb = U_LSB_NM
    sim.dt = DT
    return sim


def _seeds(f: SilFaults) -> SilSeedsC:
    c = SilSeedsC()
    for k, seed in enumerate((*f.send_seeds, *f.babble_seeds)):
        words = seed_words(seed)
        if len(words) > 2:
            raise ValueError(f"stream seed {seed} is wider than 64 bits")
        c.key[k][: len(words)] = words
        c.key_len[k] = len(words)
    return c


@dataclass
class _Buffers:
    x: np.ndarray | None  # (ticks, 8) float64: the trace, when kept
    raw: np.ndarray | None  # (ticks, 8) int32
    trans: np.ndarray  # (TRANS_CAP, 2) uint32
    held: Any = None  # FaultHeldC * (2 * held_cap): both send lanes' held frames
    held_cap: int = 0


def _init(lib: ctypes.CDLL, addr: int, inst: SilInstance, buf: _Buffers) -> None:
    if len(inst.x0) != 8:
        raise ValueError(f"x0 has {len(inst.x0)} values; the plant has 8 states")
    fw_cfg = FwConfig(watchdog_ticks=inst.watchdog_ticks, latch=inst.latch)
    cfg = FwConfigC(fw_cfg.watchdog_ticks, fw_cfg.latch, fw_cfg.clear_ticks, fw_cfg.xcp_max_dto)
    smc = smc_c(smc_init_q15(inst.controller))
    spec = seeds = None
    if inst.faults is not None:
        spec_c = fault_spec_c(inst.faults.spec)
        cap = lib.fault_lane_held_bound(ctypes.byref(spec_c), DT, 2)  # 2 frames a tick a lane
        if cap == 0xFFFFFFFF:
            raise ValueError("delay and jitter too long for the SIL batch's held frames")
        buf.held, buf.held_cap = (FaultHeldC * max(2 * cap, 1))(), cap
        spec, seeds = ctypes.byref(spec_c), ctypes.byref(_seeds(inst.faults))
    limit = int(inst.limit_nm / U_LSB_NM)  # PlantNode.limit
    band = inst.control.settling_band
    figures = SilFiguresC(
        inst.control.zeta, -1.0 if band is None else band, inst.control.saturated_at,
        inst.band_rad,
    )  # fmt: skip
    x = None if buf.x is None else buf.x.ctypes.data
    raw = None if buf.raw is None else buf.raw.ctypes.data
    rc = lib.sil_init(
        addr, ctypes.byref(cfg), ctypes.byref(smc), ctypes.byref(_sim(inst)),
        inst.watchdog_ticks, limit, spec, seeds, buf.held, buf.held_cap,
        ctypes.byref(figures), x, raw, buf.trans.ctypes.data, TRANS_CAP,
    )  # fmt: skip
    if rc != 0:
        raise ValueError(f"fw_init refused {fw_cfg}")


def _run_chunk(
    lib: ctypes.CDLL, n_ticks: int, chunk: Sequence[SilInstance], keep: bool
) -> list[SilInstanceResult]:
    size = c_uint32.in_dll(lib, "sil_sizeof_instance").value
    mem = np.zeros(len(chunk) * size + 64, dtype=np.uint8)
    base = mem.ctypes.data + (-mem.ctypes.data) % 64  # cache-line aligned
    bufs = [
        _Buffers(np.empty((n_ticks, 8)) if keep else None,
                 np.empty((n_ticks, 8), dtype=np.int32) if keep else None,
                 np.zeros((TRANS_CAP, 2), dtype=np.uint32))
        for _ in chunk
    ]  # fmt: skip
    for j, inst in enumerate(chunk):
        _init(lib, base + j * size, inst, bufs[j])
    plan = list(pairwise_plan(n_ticks))
    c_plan = (c_int32 * len(plan))(*plan)
    cfg = SilConfigC(DT, n_ticks, len(plan), c_plan)
    lib.sil_run(ctypes.byref(cfg), base, len(chunk))
    results = []
    for j, inst in enumerate(chunk):
        o = SilOutC()
        lib.sil_collect(base + j * size, ctypes.byref(o))
        results.append(_result(o, inst, bufs[j]))
    return results


def _link_running(i: int, c: LinkRunningC, control: ControlSpec) -> LinkRunning:
    """The `LinkRunning` whose state the C's rows left (its attributes, the C's fields)."""
    k = LinkRunning(i, control)
    k.n, k.peak, k.up, k.down = int(c.n), c.peak, c.up, c.down
    k.first_sign, k.last_out, k.s_sum = int(c.first_sign), int(c.last_out), c.s_sum
    k.u_sign, k.changes, k.saturated = int(c.u_sign), int(c.changes), int(c.saturated)
    return k


def _trace_figures(o: SilOutC, control: ControlSpec) -> dict[str, Any]:
    """`RunningMetrics.values` of the run's rows, every figure as the C kept it a row at a
    time: the means along numpy's pairwise tree, |phi| max, each link's `LinkRunning`."""
    if not o.ticks:
        return {}
    n = max(o.ticks, 1)
    means = {name: o.sums[k] / n for k, (name, _) in enumerate(MEAN_COLUMNS)}
    links = (_link_running(1, o.links[0], control), _link_running(2, o.links[1], control))
    return trace_values(o.x_final, o.phi_abs_max, means, links, DT)


def _settle(o: SilOutC, band_rad: float) -> dict[str, Any]:
    """`SettleWatch.values` of the run's rows, as the C kept them."""
    watch = SettleWatch(band_rad, DT)
    watch.ticks, watch.last_out = int(o.ticks), int(o.settle_last_out)
    watch.u_abs_max, watch.phi_abs_final = o.u_abs_max, o.phi_abs_final
    return watch.values()


def _result(o: SilOutC, inst: SilInstance, buf: _Buffers) -> SilInstanceResult:
    if o.error:
        raise RuntimeError(f"SIL batch: {_ERRORS.get(o.error, f'error {o.error}')}")
    if o.n_transitions > TRANS_CAP and inst.faults is not None and inst.faults.spec.outages:
        raise RuntimeError(
            f"SIL batch: {o.n_transitions} firmware state changes, more than the {TRANS_CAP} kept"
        )
    plant = {f"rx_{name}": int(o.plant_rx[k]) for k, name in enumerate(_PLANT_RX)}
    plant.update({name: int(getattr(o, name)) for name in (
        "clamped_ticks", "fault_flag_ticks", "late_ticks", "late_run_max", "lost_frames",
        "driver_off_ticks", "sensor_sat_frames", "no_fresh_torque_ticks", "fw_reached_run",
        "fw_fault_reports",
    )})  # fmt: skip
    plant["fw_state"] = int(o.fw_state_seen)
    firmware = {
        "state": int(o.fw_state), "fault_code": int(o.fw_fault_code), "rx_ok": int(o.fw_rx_ok),
        "lost_frames": int(o.fw_lost_frames), "trips": int(o.fw_trips),
        "ticks": int(o.fw_ticks), "sat_count": int(o.fw_sat_count),
    }  # fmt: skip
    n_tr = int(o.n_transitions)
    return SilInstanceResult(
        ticks=int(o.ticks),
        x_final=tuple(float(v) for v in o.x_final),
        plant=plant,
        firmware=firmware,
        rejects=tuple(int(v) for v in o.fw_rejects),
        transitions=[(int(a), int(b)) for a, b in buf.trans[:n_tr].tolist()],
        ports={
            "frames_tx": int(o.ports.pport_tx),
            "frames_rx": int(o.ports.pport_rx),
            "bits": int(o.ports.pport_bits),
            "fw_frames_tx": int(o.ports.fport_tx),
            "fw_frames_rx": int(o.ports.fport_rx),
        },
        latency_count=int(o.ports.latency_count),
        injected=by_kind(o.faults.injected),
        injected_e2e=by_kind(o.faults.injected_e2e),
        in_flight=int(o.in_flight),
        trace_metrics=_trace_figures(o, inst.control),
        settle=_settle(o, inst.band_rad),
        x=buf.x,
        raw=None if buf.raw is None else buf.raw.astype(np.int64),
    )
