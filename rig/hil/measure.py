"""The metrics records (`rig.hil.metrics`) of a run, built from its objects.

A plant-side run is read through `PlantSide` (what `rig.hil.roles` holds of it): once
at its end (`plant_metrics`, with the verdict) and, while it goes, as a cheap snapshot
(`plant_snapshot`). A firmware child's metrics are merged into its parent's here.
"""

__all__ = [
    "Ending",
    "PlantSide",
    "faults_record",
    "firmware_metrics",
    "firmware_role_metrics",
    "outage_windows",
    "plant_metrics",
    "plant_snapshot",
    "run_fields",
    "schedule_cost",
    "schedule_stats",
    "trace_figures",
    "trace_of",
]

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from firmware_model import codec
from firmware_model.formats import U_LSB_NM
from firmware_model.fw_node import FirmwareNode
from firmware_model.supervisor import FW_FAULT, FW_RUN, FwConfig
from rig.analysis.trace import Trace
from rig.analysis.verdict import SettleWatch, evaluate, fault_reaction_ticks
from rig.hil.buses import FaultyBus
from rig.hil.clocks import Schedule
from rig.hil.config import RunConfig
from rig.hil.fault_report import detected_from_counters, fault_report
from rig.hil.fault_spec import FAULT_KINDS, FaultSpec
from rig.hil.histogram import Tally, UsHistogram
from rig.hil.metrics import (
    FaultCount,
    FaultsReport,
    FirmwareMetrics,
    OutageWindow,
    PlantMetrics,
    PlantRx,
    PlantSnapshot,
    Rejected,
    ScheduleStats,
    TraceFigures,
    XcpReport,
    as_json,
)
from rig.hil.outputs import Outputs
from rig.hil.plant_node import PlantNode
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.hil.xcp_master import PlantXcp
from rig.plant.physics import DT
from rig.wire.frame_bits import frame_bits


class PlantSide(Protocol):
    """What the metrics read of a plant-side run (`rig.hil.roles`' run state)."""

    cfg: RunConfig
    plant: PlantNode
    pport: Port
    outs: Outputs
    rec: Recorder
    fw: FirmwareNode | None
    fport: Port | None
    psched: Schedule | None
    fsched: Schedule | None
    cpu_plant: Tally
    cpu_fw: Tally
    missing: int
    dbc_load: float
    xcp: PlantXcp | None


def xcp_report(xcp: PlantXcp | None, bitrate: int) -> XcpReport | None:
    """The XCP master's record (None: the run used none)."""
    if xcp is None:
        return None
    rec, master = xcp.recorder, xcp.master
    per_tick = xcp.layout.dtos_per_tick if xcp.layout is not None else 0
    return XcpReport(
        ctos=master.ctos if master is not None else 0,
        commits=master.commits if master is not None else 0,
        daq_dtos_per_tick=per_tick,
        daq_ticks=xcp.ticks if rec is not None else 0,
        daq_samples=len(rec.samples) if rec is not None else 0,
        daq_dtos=rec.dtos if rec is not None else 0,
        daq_broken=rec.broken if rec is not None else 0,
        daq_bus_load_percent=100.0 * per_tick * 1000 * frame_bits(8)[0] / bitrate,
        close_error=xcp.close_error,
    )


@dataclass(frozen=True)
class Ending:
    """How a plant-side run ended, and what came back from outside its loops."""

    interrupted: bool
    stop_latency_ms: float | None
    error: str | None
    live: Mapping[str, Any] | None  # the live view's stats
    child: Mapping[str, Any] | None  # the firmware child's metrics JSON
    fault_spec: FaultSpec | None
    faulty: tuple[FaultyBus, ...]
    watch: SettleWatch


def firmware_metrics(fw: FirmwareNode) -> FirmwareMetrics:
    f = fw.fw
    return FirmwareMetrics(
        state=codec.FwState(f.state).name,
        fault_code=codec.FaultCode(f.fault_code).name,
        rx_ok=f.rx_ok,
        rejected=Rejected(**fw.rejects()),
        lost_frames=f.lost_frames,
        watchdog_trips=f.trips,
        ticks=f.ticks,
        output_saturations=f.smc.sat_count,
    )


def _firmware_from_json(d: Mapping[str, Any]) -> FirmwareMetrics:
    return FirmwareMetrics(**{**d, "rejected": Rejected(**d["rejected"])})


def schedule_stats(s: Schedule) -> ScheduleStats:
    stats: dict[str, Any] = s.stats()
    return ScheduleStats(**stats)


def schedule_cost(cfg: RunConfig, cpu_s: float, wall: float) -> tuple[int, float]:
    """What a real-time schedule cost this process (``spin_us``, ``process_cpu_percent``):
    with --spin-us at a full period it holds a core for the whole run, whatever the CPU
    per tick says."""
    return cfg.run.spin_us, 100.0 * cpu_s / wall if wall > 0 else 0.0


def outage_windows(
    outages: tuple[tuple[float, float], ...],
    transitions: Sequence[tuple[int, int]],
    cfg: FwConfig,
) -> tuple[OutageWindow, ...]:
    """Per outage (lock-step, one process): when the watchdog tripped and when RUN came back.

    ``transitions``: the firmware's state changes (``FirmwareNode.transitions``). Firmware
    tick k answers plant tick k - 1, and the outage swallows the frames of
    plant ticks [start, end); reaction_ticks counts the ticks from the first one without
    frames to the trip, both included, so a prompt watchdog shows exactly N.
    """
    out = []
    for start_s, length_s in outages:
        first = round(start_s / DT)
        end = round((start_s + length_s) / DT)
        trip = next((t - 1 for t, st in transitions if st == FW_FAULT and t - 1 >= first), None)
        back = None
        if trip is not None:
            back = next((t - 1 for t, st in transitions if st == FW_RUN and t - 1 > trip), None)
        out.append(
            OutageWindow(
                start_tick=first,
                ticks=end - first,
                tripped=trip is not None and trip < end + cfg.watchdog_ticks,
                reaction_ticks=None if trip is None else trip - first + 1,
                recovered_after_end_ticks=None if back is None else back - end + 1,
            )
        )
    return tuple(out)


def trace_of(rec: Recorder) -> Trace:
    """The rows a ``Recorder(keep=True)`` held, as a Trace (for --plot)."""
    n = len(rec.x)
    raw = np.array(rec.raw, dtype=np.int64).reshape(n, 8)
    return Trace(
        controller="q15",
        dt=DT,
        x=np.array(rec.x, dtype=float).reshape(n, 8),
        u=raw[:, 6:8] * U_LSB_NM,
        raw=raw,
    )


def trace_figures(tm: Mapping[str, Any]) -> TraceFigures | None:
    """The trace's figures from its statistics' values (None: no trace was kept)."""
    if not tm:
        return None
    return TraceFigures(**{f.name: tm[f.name] for f in dataclasses.fields(TraceFigures)})


def run_fields(cfg: RunConfig, ticks: int, wall: float) -> dict[str, Any]:
    """The snapshot's first fields: what ran, on which bus, for how long.

    Shared with `rig.hil.sil_config`, whose SIL-batch metrics carry the rig's fields.
    """
    sim_s = ticks * DT
    return {
        "mode": cfg.run.mode,
        "role": cfg.run.role,
        "interface": cfg.bus.interface,
        "channel": cfg.bus.channel or "tlfm",
        "bitrate": cfg.bus.bitrate,
        "bus_kwargs": dict(cfg.bus.kwargs),
        "duration_s": cfg.run.duration,
        "ticks": ticks,
        "wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else 0.0,
    }


def _counters(src: PlantSide, wall: float) -> dict[str, Any]:
    """The snapshot's fields: the counters of both nodes, this process's schedules."""
    cfg, plant, pport, fport, fw = src.cfg, src.plant, src.pport, src.fport, src.fw
    ticks = src.rec.ticks
    sim_s = ticks * DT
    rej = fw.rejects() if fw is not None else {"bad_crc": 0, "stale_counter": 0}
    scheds = [s for s in (src.psched, src.fsched) if s is not None]
    return run_fields(cfg, ticks, wall) | {
        "frames_tx": pport.frames_tx + (fport.frames_tx if fport else 0),
        "frames_rx": pport.frames_rx + (fport.frames_rx if fport else 0),
        "e2e_errors": plant.e2e_errors + rej["bad_crc"] + rej["stale_counter"],
        "lost_frames": plant.lost_frames + src.missing + (fw.fw.lost_frames if fw else 0),
        "unanswered_ticks": src.missing,
        "logged_frames": pport.frames_tx + pport.frames_rx if pport.logger is not None else 0,
        "driver_off_ticks": plant.driver_off_ticks,
        # The plant's defences and the firmware's timeliness (docs/wire.md, "The plant defends
        # itself"): torque clamped to the actuator limit, zeroed by the fault flag, and
        # ticks whose torque answered an older tick than the last one.
        "torque_clamped_ticks": plant.clamped_ticks,
        "fault_flag_ticks": plant.fault_flag_ticks,
        "late_answer_ticks": plant.late_ticks,
        "late_answer_run_max": plant.late_run_max,
        "sensor_saturated_frames": plant.sensor_sat_frames,
        "no_fresh_torque_ticks": plant.no_fresh_torque_ticks,
        "firmware_reached_run": plant.fw_reached_run,
        "firmware_fault_reports": plant.fw_fault_reports,
        "firmware_ran": plant.fresh_torque_share() if plant.fw_reached_run else 0.0,
        "deadline_misses": sum(s.lateness.over for s in scheds),
        "overruns": sum(s.overruns for s in scheds),
        "lateness_us_max": 0.0,
        # The load this traffic puts on a bus at --bitrate when it runs at 1 kHz.
        "bus_load_percent": 100.0 * pport.bits / sim_s / cfg.bus.bitrate if sim_s else 0.0,
        "bus_load_dbc_percent": src.dbc_load,
        "plant_rx": PlantRx(**dict(zip(_PLANT_RX_FIELDS, plant.rx, strict=True))),
        "firmware": firmware_metrics(fw) if fw is not None else None,
        "trace": trace_figures(src.outs.stats.values()),
    }


_PLANT_RX_FIELDS = tuple(f.name for f in dataclasses.fields(PlantRx))  # PlantRxReason's order


def plant_snapshot(src: PlantSide, wall: float) -> PlantSnapshot:
    """The metrics so far, while the run goes: counters and trace figures, no lateness or
    latency percentiles (their histograms cost a deadline; the final metrics have them)."""
    return PlantSnapshot(**_counters(src, wall))


def _timing(src: PlantSide, cpu_s: float, wall: float) -> dict[str, Any]:
    """The final metrics' timing: percentiles, schedules, CPU."""
    rec, psched, fsched = src.rec, src.psched, src.fsched
    out: dict[str, Any] = {
        "lateness_us_p50": 0.0,
        "lateness_us_p99": 0.0,
        "latency_us_p50": rec.latency.percentile_us(50),
        "latency_us_p99": rec.latency.percentile_us(99),
    }
    lat = UsHistogram.merged(s.lateness for s in (psched, fsched) if s is not None)
    if lat.count:
        out["lateness_us_p50"] = lat.percentile_us(50)
        out["lateness_us_p99"] = lat.percentile_us(99)
        out["lateness_us_max"] = lat.max_us
    if psched is not None:
        out["plant_schedule"] = schedule_stats(psched)
        out["cpu_us_per_tick_plant"] = src.cpu_plant.mean() / 1000
        # the outputs' work, after each tick (real time: `Recorder` deferred)
        ticks = max(src.cpu_plant.count, 1)
        out["cpu_us_per_tick_plant_outputs"] = rec.sink_ns.total / ticks / 1000
    if fsched is not None:
        out["firmware_schedule"] = schedule_stats(fsched)
        out["cpu_us_per_tick_firmware"] = src.cpu_fw.mean() / 1000
    if src.cfg.run.mode == "realtime":
        out["spin_us"], out["process_cpu_percent"] = schedule_cost(src.cfg, cpu_s, wall)
    return out


def _merge_child(m: dict[str, Any], cm: Mapping[str, Any]) -> None:
    """A firmware child's counters into its parent's (the fields being gathered)."""
    m["frames_tx"] += cm.get("frames_tx", 0)
    m["frames_rx"] += cm.get("frames_rx", 0)
    fwm = cm.get("firmware") or {}
    rej = fwm.get("rejected", {})
    m["e2e_errors"] += rej.get("bad_crc", 0) + rej.get("stale_counter", 0)
    m["lost_frames"] += fwm.get("lost_frames", 0)
    m["firmware"] = _firmware_from_json(fwm) if fwm else None
    m["firmware_process"] = cm
    sched = cm.get("firmware_schedule")
    if sched:
        m["deadline_misses"] += sched["deadline_misses"]
        m["lateness_us_max"] = max(m["lateness_us_max"], sched["lateness_us_max"])
        m["firmware_schedule"] = ScheduleStats(**sched)
        m["cpu_us_per_tick_firmware"] = cm.get("cpu_us_per_tick_firmware", 0.0)
        # This process's CPU leaves the child's out; a polling child holds a core of its own.
        m["firmware_process_cpu_percent"] = cm.get("process_cpu_percent", 0.0)


def faults_record(
    report: Mapping[str, Any],
    child: Mapping[str, Any] | None = None,
    windows: tuple[OutageWindow, ...] | None = None,
) -> FaultsReport:
    """`rig.hil.fault_report.fault_report`'s section as a record, with a firmware child's
    injections added (``child``: its ``faults`` section) and the outage windows."""
    kinds = {}
    for kind in FAULT_KINDS:
        k = dict(report[kind])
        if child and isinstance(child.get(kind), dict):
            k["injected"] += child[kind]["injected"]
            k["injected_e2e"] += child[kind]["injected_e2e"]
        kinds[kind] = FaultCount(**k)
    return FaultsReport(
        spec=report["spec"], in_flight=report["in_flight"], outage_windows=windows, **kinds
    )


def _faults(src: PlantSide, m: Mapping[str, Any], end: Ending) -> FaultsReport | None:
    spec = end.fault_spec
    if spec is None:
        return None
    fw = m["firmware"]
    plant_counters = {"rx": as_json(m["plant_rx"]), "lost_frames": src.plant.lost_frames}
    detected = detected_from_counters(spec, as_json(fw) if fw else None, plant_counters)
    windows = None
    if src.fw is not None and src.cfg.run.mode == "lockstep":
        fw_cfg = FwConfig(
            watchdog_ticks=src.cfg.supervisor.watchdog, latch=src.cfg.supervisor.latch
        )
        windows = outage_windows(spec.outages, src.fw.transitions, fw_cfg)
    report = fault_report(spec, list(end.faulty), detected)
    return faults_record(report, (end.child or {}).get("faults"), windows)


def plant_metrics(src: PlantSide, wall: float, cpu_s: float, end: Ending) -> PlantMetrics:
    """The run's metrics at its end, with the verdict's measurements and the verdict."""
    m = _counters(src, wall) | _timing(src, cpu_s, wall)
    if end.child is not None:
        _merge_child(m, end.child)
    m["faults"] = _faults(src, m, end)
    windows = m["faults"].outage_windows if m["faults"] is not None else None
    reactions = {"faults": {"outage_windows": [as_json(w) for w in windows or ()]}}
    settle: dict[str, Any] = end.watch.values()
    record = PlantMetrics(
        **m,
        **settle,
        live=end.live,
        interrupted=end.interrupted,
        stop_latency_ms=end.stop_latency_ms,
        error=end.error,
        fault_reaction_ticks=fault_reaction_ticks(reactions),
        xcp=xcp_report(src.xcp, src.cfg.bus.bitrate),
        scenario=src.cfg.document(),
    )
    verdict = evaluate(src.cfg.expectations(), as_json(record))
    return dataclasses.replace(record, verdict=verdict)


def firmware_role_metrics(
    cfg: RunConfig,
    port: Port,
    fw: FirmwareNode,
    ended: str,
    sched: Schedule | None,
    timing: tuple[float, float, float],
) -> dict[str, Any]:
    """A firmware-only run's fields (`FirmwareRoleMetrics`): ``timing`` is the wall time,
    the CPU time and the CPU per tick (ns), this process's."""
    wall, cpu_s, cpu_ns = timing
    m: dict[str, Any] = {
        "role": "firmware",
        "ended": ended,
        "wall_s": wall,
        "bitrate": cfg.bus.bitrate,
        "bus_kwargs": dict(cfg.bus.kwargs),
        "frames_tx": port.frames_tx,
        "frames_rx": port.frames_rx,
        "firmware": firmware_metrics(fw),
    }
    if sched is not None:
        m["firmware_schedule"] = schedule_stats(sched)
        m["cpu_us_per_tick_firmware"] = cpu_ns / 1000
        m["spin_us"], m["process_cpu_percent"] = schedule_cost(cfg, cpu_s, wall)
    return m
