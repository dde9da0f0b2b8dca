"""The SIL batch (`rig.offline.sil_batch`) seen from the rig: a `RunConfig` as an
instance, and an instance's result as the rig's metrics document and verdict.

`sil_instance` takes of the configuration exactly what `rig.hil.roles.run_plant_role`
takes for a lock-step run with both nodes in one process; `sil_metrics` builds the
metrics the rig's `rig.hil.measure.plant_metrics` builds, every deterministic field
with the rig's value (the wall and CPU times are the batch's own), and judges them
with the run's expectations, so a campaign row (``rig.campaign.tasks._lockstep_metrics``
and ``row_verdict``) is the rig's.
"""

__all__ = ["sil_faults", "sil_instance", "sil_metrics", "sil_refusal"]

import dataclasses
from typing import Any

from firmware_model import codec
from firmware_model.supervisor import REASON_NAMES, FwConfig
from rig.analysis.trace import ControlSpec
from rig.analysis.verdict import evaluate, fault_reaction_ticks
from rig.hil.config import RunConfig
from rig.hil.fault_model import stream_seed
from rig.hil.fault_report import detected_from_counters
from rig.hil.fault_spec import FAULT_KINDS, FaultSpec, format_fault_spec
from rig.hil.measure import faults_record, outage_windows, run_fields, trace_figures
from rig.hil.metrics import (
    FaultsReport,
    FirmwareMetrics,
    PlantMetrics,
    PlantRx,
    Rejected,
    as_json,
)
from rig.hil.plant_node import ACTUATOR_LIMIT_NM
from rig.offline.sil_batch import SilFaults, SilInstance, SilInstanceResult
from rig.plant.physics import DT


def sil_faults(spec: FaultSpec) -> SilFaults:
    """A fault spec as the SIL batch takes it, with the seeds of both nodes' streams."""
    return SilFaults(
        spec,
        send_seeds=(stream_seed(spec.seed, 0, "send"), stream_seed(spec.seed, 1, "send")),
        babble_seeds=(stream_seed(spec.seed, 0, "babble"), stream_seed(spec.seed, 1, "babble")),
    )


def sil_refusal(cfg: RunConfig) -> str | None:
    """Why the SIL batch cannot stand in for this configuration's rig (None: it can)."""
    if cfg.run.mode != "lockstep":
        return "the SIL batch runs lock-step only (run.mode = lockstep)"
    if cfg.run.role != "both" or cfg.bus.cross_process:
        return "the SIL batch runs both nodes in one process (run.role = both, a virtual bus)"
    return None


def sil_instance(cfg: RunConfig) -> SilInstance:
    """The SIL instance of a lock-step, one-process `RunConfig` (`sil_refusal` is None)."""
    spec = cfg.fault_spec
    return SilInstance(
        controller=cfg.controller.params,
        plant=cfg.plant.params,
        x0=tuple(float(v) for v in cfg.plant.x0),
        watchdog_ticks=cfg.supervisor.watchdog,
        latch=cfg.supervisor.latch,
        faults=None if spec is None else sil_faults(spec),
        control=ControlSpec(zeta=cfg.controller.zeta, u_max=cfg.controller.u_max),
        band_rad=cfg.expect.band_rad,
        limit_nm=ACTUATOR_LIMIT_NM,
    )


def sil_metrics(
    cfg: RunConfig, r: SilInstanceResult, dbc_load_percent: float, wall_s: float = 0.0
) -> dict[str, Any]:
    """The rig's metrics document of this instance (as ``rig.run --mode lockstep
    --metrics`` writes it), its ``"verdict"`` judged by ``cfg``'s expectations.

    Every field is `rig.hil.measure.plant_metrics`' of the same run, built from the same
    counters in the same way, except the times: ``wall_s`` is what the caller says (the
    batch's share), ``realtime_factor`` follows from it. ``dbc_load_percent``: the DBC's
    bus load at ``cfg.bus.bitrate``, as the rig is given it.
    """
    m = _counters(cfg, r, dbc_load_percent, wall_s)
    m["faults"] = _faults(cfg, r, m)
    windows = m["faults"].outage_windows if m["faults"] is not None else None
    reactions = {"faults": {"outage_windows": [as_json(w) for w in windows or ()]}}
    record = PlantMetrics(
        **m,
        **r.settle,
        live=None,
        interrupted=False,
        stop_latency_ms=None,
        error=None,
        fault_reaction_ticks=fault_reaction_ticks(reactions),
        scenario=cfg.document(),
    )
    verdict = evaluate(cfg.expectations(), as_json(record))
    m_json = as_json(dataclasses.replace(record, verdict=verdict))
    m_json["complete"] = True  # rig.hil.outputs.Outputs.finish: the run completed
    return m_json


def _firmware(r: SilInstanceResult) -> FirmwareMetrics:
    f = r.firmware
    return FirmwareMetrics(
        state=codec.FwState(f["state"]).name,
        fault_code=codec.FaultCode(f["fault_code"]).name,
        rx_ok=f["rx_ok"],
        rejected=Rejected(**{REASON_NAMES[i]: r.rejects[i] for i in range(1, len(REASON_NAMES))}),
        lost_frames=f["lost_frames"],
        watchdog_trips=f["trips"],
        ticks=f["ticks"],
        output_saturations=f["sat_count"],
    )


def _counters(cfg: RunConfig, r: SilInstanceResult, dbc_load: float, wall: float) -> dict[str, Any]:
    """`rig.hil.measure._counters` of the instance: the same fields, the same sums."""
    p, ports = r.plant, r.ports
    sim_s = r.ticks * DT
    fw = _firmware(r)
    plant_e2e = p["rx_bad_crc"] + p["rx_stale"] + p["rx_wrong_tick"]
    share = (r.ticks - p["no_fresh_torque_ticks"]) / r.ticks if r.ticks > 0 else 0.0
    logged = cfg.outputs.log is not None or cfg.live.group is not None or cfg.live.plotjuggler
    return run_fields(cfg, r.ticks, wall) | {
        "frames_tx": ports["frames_tx"] + ports["fw_frames_tx"],
        "frames_rx": ports["frames_rx"] + ports["fw_frames_rx"],
        "e2e_errors": plant_e2e + fw.rejected.bad_crc + fw.rejected.stale_counter,
        "lost_frames": p["lost_frames"] + fw.lost_frames,
        "unanswered_ticks": 0,
        "logged_frames": ports["frames_tx"] + ports["frames_rx"] if logged else 0,
        "driver_off_ticks": p["driver_off_ticks"],
        "torque_clamped_ticks": p["clamped_ticks"],
        "fault_flag_ticks": p["fault_flag_ticks"],
        "late_answer_ticks": p["late_ticks"],
        "late_answer_run_max": p["late_run_max"],
        "sensor_saturated_frames": p["sensor_sat_frames"],
        "no_fresh_torque_ticks": p["no_fresh_torque_ticks"],
        "firmware_reached_run": bool(p["fw_reached_run"]),
        "firmware_fault_reports": p["fw_fault_reports"],
        "firmware_ran": share if p["fw_reached_run"] else 0.0,
        "deadline_misses": 0,
        "overruns": 0,
        "lateness_us_max": 0.0,
        "bus_load_percent": 100.0 * ports["bits"] / sim_s / cfg.bus.bitrate if sim_s else 0.0,
        "bus_load_dbc_percent": dbc_load,
        "plant_rx": PlantRx(
            **{k.removeprefix("rx_"): v for k, v in p.items() if k.startswith("rx_")}
        ),
        "firmware": fw,
        "trace": trace_figures(r.trace_metrics),
        # lock-step in one process: no schedule; every measured latency is 0 ns
        "lateness_us_p50": 0.0,
        "lateness_us_p99": 0.0,
        "latency_us_p50": 0.0,
        "latency_us_p99": 0.0,
    }


def _faults(cfg: RunConfig, r: SilInstanceResult, m: dict[str, Any]) -> FaultsReport | None:
    """`rig.hil.measure._faults` of the instance (`fault_report`'s sums over both wrappers)."""
    spec = cfg.fault_spec
    if spec is None:
        return None
    plant_counters = {"rx": as_json(m["plant_rx"]), "lost_frames": r.plant["lost_frames"]}
    detected = detected_from_counters(spec, as_json(m["firmware"]), plant_counters)
    fw_cfg = FwConfig(watchdog_ticks=cfg.supervisor.watchdog, latch=cfg.supervisor.latch)
    windows = outage_windows(spec.outages, r.transitions, fw_cfg)
    report: dict[str, Any] = {"spec": format_fault_spec(spec), "in_flight": r.in_flight}
    for kind in FAULT_KINDS:
        report[kind] = {
            "injected": r.injected[kind],
            "injected_e2e": r.injected_e2e[kind],
            "detected": detected.get(kind),
        }
    return faults_record(report, None, windows)
