"""What a run measured: the metrics dict of each role, and its printed summary.

The keys are the metrics JSON's (docs/cli.md, docs/api/metrics.rst); a firmware child's metrics
are merged into its parent's by `merge_child`.
"""

__all__ = [
    "SUMMARY_KEYS",
    "firmware_metrics",
    "merge_child",
    "outage_windows",
    "plant_metrics",
    "print_summary",
    "print_verdict",
    "schedule_cost",
    "trace_of",
    "verdict_lines",
]

import sys
from typing import Any

import numpy as np

from firmware_model import codec
from firmware_model.formats import U_LSB_NM
from firmware_model.fw_node import FirmwareNode
from firmware_model.supervisor import FW_FAULT, FW_RUN, FwConfig
from rig.analysis.trace import CONTROL_KEYS, RunningMetrics, Trace
from rig.hil.clocks import Schedule
from rig.hil.config import RunConfig
from rig.hil.histogram import Tally, UsHistogram
from rig.hil.plant_node import PlantNode, PlantRxReason
from rig.hil.port import Port
from rig.hil.recorder import Recorder
from rig.plant.physics import DT

# plant.rx is indexed by reason, 0..n-1: its keys once (an enum's names cost ~10 us a snapshot)
_PLANT_RX_KEYS = tuple(r.name.lower() for r in sorted(PlantRxReason))


def firmware_metrics(fw: FirmwareNode) -> dict[str, Any]:
    f = fw.fw
    return {
        "state": codec.FwState(f.state).name,
        "fault_code": codec.FaultCode(f.fault_code).name,
        "rx_ok": f.rx_ok,
        "rejected": fw.rejects(),
        "lost_frames": f.lost_frames,
        "watchdog_trips": f.trips,
        "ticks": f.ticks,
        "output_saturations": f.smc.sat_count,
    }


def schedule_cost(cfg: RunConfig, cpu_s: float, wall: float) -> dict[str, float]:
    """What a real-time schedule cost this process: with --spin-us at a full period it
    holds a core for the whole run, whatever the CPU per tick says."""
    return {
        "spin_us": cfg.run.spin_us,
        "process_cpu_percent": 100.0 * cpu_s / wall if wall > 0 else 0.0,
    }


def outage_windows(
    outages: tuple[tuple[float, float], ...], fw: FirmwareNode, cfg: FwConfig
) -> list[dict[str, Any]]:
    """Per outage (lock-step, one process): when the watchdog tripped and when RUN came back.

    Firmware tick k answers plant tick k - 1, and the outage swallows the frames of
    plant ticks [start, end); reaction_ticks counts the ticks from the first one without
    frames to the trip, both included, so a prompt watchdog shows exactly N.
    """
    out = []
    for start_s, length_s in outages:
        first = round(start_s / DT)
        end = round((start_s + length_s) / DT)
        trip = next((t - 1 for t, st in fw.transitions if st == FW_FAULT and t - 1 >= first), None)
        back = None
        if trip is not None:
            back = next((t - 1 for t, st in fw.transitions if st == FW_RUN and t - 1 > trip), None)
        out.append(
            {
                "start_tick": first,
                "ticks": end - first,
                "tripped": trip is not None and trip < end + cfg.watchdog_ticks,
                "reaction_ticks": None if trip is None else trip - first + 1,
                "recovered_after_end_ticks": None if back is None else back - end + 1,
            }
        )
    return out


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


def merge_child(m: dict[str, Any], cm: dict[str, Any]) -> None:
    m["frames_tx"] += cm.get("frames_tx", 0)
    m["frames_rx"] += cm.get("frames_rx", 0)
    fwm = cm.get("firmware") or {}
    rej = fwm.get("rejected", {})
    m["e2e_errors"] += rej.get("bad_crc", 0) + rej.get("stale_counter", 0)
    m["lost_frames"] += fwm.get("lost_frames", 0)
    sched = cm.get("firmware_schedule")
    if sched:
        m["deadline_misses"] += sched["deadline_misses"]
        m["lateness_us_max"] = max(m["lateness_us_max"], sched["lateness_us_max"])
        m["firmware_schedule"] = sched
        m["cpu_us_per_tick_firmware"] = cm.get("cpu_us_per_tick_firmware", 0.0)
        # This process's CPU leaves the child's out; a polling child holds a core of its own.
        m["firmware_process_cpu_percent"] = cm.get("process_cpu_percent", 0.0)


# The trace's metrics that a rig run reports beside its own.
TRACE_KEYS = (
    "theta1_final", "theta2_final", "phi_abs_max", "theta1_mean", "theta2_mean", "u1_mean",
    "u2_mean", "phi1_mean", "phi2_mean", "theta1_dot_final", "theta2_dot_final",
    *CONTROL_KEYS,
)  # fmt: skip


def plant_metrics(
    cfg: RunConfig,
    plant: PlantNode,
    rec: Recorder,
    stats: RunningMetrics,
    dbc_load_percent: float,
    pport: Port,
    fport: Port | None,
    fw: FirmwareNode | None,
    psched: Schedule | None,
    fsched: Schedule | None,
    cpu_plant: Tally,
    cpu_fw: Tally,
    wall: float,
    missing: int,
    interface: str,
    channel: str | None,
    percentiles: bool = True,
) -> dict[str, Any]:
    """The plant-side metrics. ``percentiles=False`` is the cheap snapshot taken from the
    timed loop every 100 ticks: counters and trace metrics, no lateness or latency
    percentiles (their histograms cost a deadline; the final metrics have them)."""
    ticks = rec.ticks
    sim_s = ticks * DT
    lat50 = rec.latency.percentile_us(50) if percentiles else 0.0
    lat99 = rec.latency.percentile_us(99) if percentiles else 0.0
    m: dict[str, Any] = {
        "mode": cfg.run.mode,
        "role": cfg.run.role,
        "interface": interface,
        "channel": channel or "tlfm",
        "bitrate": cfg.bus.bitrate,
        "bus_kwargs": dict(cfg.bus.kwargs),
        "duration_s": cfg.run.duration,
        "ticks": ticks,
        "wall_s": wall,
        "realtime_factor": sim_s / wall if wall > 0 else 0.0,
        "frames_tx": pport.frames_tx + (fport.frames_tx if fport else 0),
        "frames_rx": pport.frames_rx + (fport.frames_rx if fport else 0),
        "e2e_errors": plant.e2e_errors,
        "lost_frames": plant.lost_frames + missing,
        "unanswered_ticks": missing,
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
        "deadline_misses": 0,
        "overruns": 0,
        "lateness_us_p50": 0.0,
        "lateness_us_p99": 0.0,
        "lateness_us_max": 0.0,
        "latency_us_p50": lat50,
        "latency_us_p99": lat99,
        # The load this traffic puts on a bus at --bitrate when it runs at 1 kHz.
        "bus_load_percent": 100.0 * pport.bits / sim_s / cfg.bus.bitrate if sim_s else 0.0,
        "bus_load_dbc_percent": dbc_load_percent,
        "plant_rx": dict(zip(_PLANT_RX_KEYS, plant.rx, strict=True)),
    }
    if fw is not None:
        m["firmware"] = firmware_metrics(fw)
        rej = fw.rejects()
        m["e2e_errors"] += rej["bad_crc"] + rej["stale_counter"]
        m["lost_frames"] += fw.fw.lost_frames
    scheds = [s for s in (psched, fsched) if s is not None]
    for s in scheds:
        m["deadline_misses"] += s.lateness.over
        m["overruns"] += s.overruns
    if not percentiles:
        for k in ("lateness_us_p50", "lateness_us_p99", "latency_us_p50", "latency_us_p99"):
            del m[k]
        _add_trace_metrics(m, stats)
        return m
    lat = UsHistogram.merged(s.lateness for s in scheds)
    if lat.count:
        m["lateness_us_p50"] = lat.percentile_us(50)
        m["lateness_us_p99"] = lat.percentile_us(99)
        m["lateness_us_max"] = lat.max_us
    if psched is not None:
        m["plant_schedule"] = psched.stats()
        m["cpu_us_per_tick_plant"] = cpu_plant.mean() / 1000
        # the outputs' work, after each tick (real time: `Recorder` deferred)
        m["cpu_us_per_tick_plant_outputs"] = rec.sink_ns.total / max(cpu_plant.count, 1) / 1000
    if fsched is not None:
        m["firmware_schedule"] = fsched.stats()
        m["cpu_us_per_tick_firmware"] = cpu_fw.mean() / 1000
    _add_trace_metrics(m, stats)
    return m


def _add_trace_metrics(m: dict[str, Any], stats: RunningMetrics) -> None:
    tm = stats.values()
    for k in TRACE_KEYS:
        if k in tm:
            m[k] = tm[k]


SUMMARY_KEYS = (
    ("mode", "mode"),
    ("role", "role"),
    ("interface", "interface"),
    ("ticks", "ticks"),
    ("wall_s", "wall time, s"),
    ("realtime_factor", "x real time"),
    ("frames_tx", "frames sent"),
    ("frames_rx", "frames received"),
    ("e2e_errors", "E2E errors"),
    ("lost_frames", "lost frames"),
    ("deadline_misses", "deadline misses"),
    ("lateness_us_p50", "lateness p50, us"),
    ("lateness_us_p99", "lateness p99, us"),
    ("lateness_us_max", "lateness max, us"),
    ("cpu_us_per_tick_plant", "CPU/tick plant, us"),
    ("cpu_us_per_tick_plant_outputs", "  + its outputs, us"),
    ("cpu_us_per_tick_firmware", "CPU/tick firmware, us"),
    ("spin_us", "spin before tick, us"),
    ("process_cpu_percent", "process CPU, % core"),
    ("firmware_process_cpu_percent", "firmware proc CPU, %"),
    ("latency_us_p50", "latency p50, us"),
    ("latency_us_p99", "latency p99, us"),
    ("bus_load_percent", "bus load, %"),
    ("theta1_final", "theta1 final, rad"),
    ("theta2_final", "theta2 final, rad"),
    ("phi_abs_max", "|phi| max, rad"),
)


def print_summary(m: dict[str, Any]) -> None:
    print("rig.run summary" + ("  (interrupted)" if m.get("interrupted") else ""))
    for key, label in SUMMARY_KEYS:
        if key in m:
            v = m[key]
            text = f"{v:.6g}" if isinstance(v, float) else str(v)
            print(f"  {label:<22} {text}")
    fw = m.get("firmware")
    if fw:
        print(
            f"  {'firmware state':<22} {fw['state']} ({fw['fault_code']}), "
            f"{fw['watchdog_trips']} watchdog trips"
        )
        rej = ", ".join(f"{k} {v}" for k, v in fw["rejected"].items() if v) or "none"
        print(f"  {'rejected frames':<22} {rej}")
    sys.stdout.flush()


def verdict_lines(verdict: dict[str, Any]) -> list[str]:
    """The verdict as lines: a heading, then each check, measured against wanted
    (none without checks)."""
    from rig.analysis.verdict import describe

    checks = verdict["checks"]
    if not checks:
        return []
    word = "PASS" if verdict["passed"] else "FAIL"
    failed = sum(not c["passed"] for c in checks)
    skipped = sum(bool(c.get("skipped")) for c in checks)
    skip = f", {skipped} skipped" if skipped else ""
    lines = [f"verdict: {word} ({failed} of {len(checks)} checks failed{skip})"]
    for c in checks:
        mark = "skip" if c.get("skipped") else "ok  " if c["passed"] else "FAIL"
        lines.append(f"  {mark} {describe(c)}")
    return lines


def print_verdict(verdict: dict[str, Any]) -> None:
    """The verdict under the summary: each check, measured against wanted."""
    lines = verdict_lines(verdict)
    if not lines:
        return
    print("\n".join(lines))
    sys.stdout.flush()
