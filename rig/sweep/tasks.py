"""What a Dask worker runs: one chunk of a campaign's instances, returned as rows.

A task takes the whole spec and a range of instance indices, rebuilds each
instance's inputs from them (`rig.sweep.spec.instance_inputs`), runs it and
returns one row per instance: ``instance``, ``part``, the varied inputs, the
deterministic metrics and the verdict. Nothing here writes a file or reads a
clock, so a retry anywhere gives the same rows.

Batch parts run many instances at once through `rig.offline.batch`; lock-step
parts run one instance through `rig.hil.roles.run_plant_role`, the code of
``rig.run --mode lockstep`` (both nodes on a private virtual bus, no files).
"""

__all__ = ["error_rows", "instance_trace", "run_chunk", "run_config"]

import dataclasses
import functools
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.params import SmcParamError, SmcParams
from rig.analysis.trace import Trace
from rig.hil.config import ConfigError, RunConfig
from rig.hil.roles import Stopper, run_plant_role
from rig.offline.batch import BatchResult, run_batch_q15
from rig.offline.closed_loop import run_q15
from rig.plant.physics import DT, STATE_NAMES, PlantParams
from rig.plant.simulator import PlantSim
from rig.sweep.spec import Spec, fault_text, instance_inputs
from rig.sweep.verdict import METRICS, verdict
from rig.wire.busload import bus_load
from rig.wire.dbc import DBC_PATH, load_dbc

Row = dict[str, Any]


def smc_of(inputs: dict[str, Any]) -> SmcParams:
    """The controller: the instance's gains on the *nominal* plant (the firmware does not
    know its arm's spread)."""
    phi = inputs["controller.phi"]
    return SmcParams(
        zeta=inputs["controller.zeta"],
        k_sw=inputs["controller.K"],
        u_max=inputs["controller.u_max"],
        phi=phi if phi > 0 else None,
    )


def plant_of(inputs: dict[str, Any]) -> PlantParams:
    return PlantParams(
        b_eq=inputs["plant.b_eq"],
        k_stiff=inputs["plant.k_stiff"],
        j_eq=(inputs["plant.j_eq1"], inputs["plant.j_eq2"]),
        j_link=(inputs["plant.j_link1"], inputs["plant.j_link2"] + inputs["plant.payload"]),
    )


def x0_of(inputs: dict[str, Any]) -> tuple[float, ...]:
    return tuple(inputs[f"x0.{n}"] for n in STATE_NAMES)


def _row(spec: Spec, index: int, inputs: dict[str, Any]) -> Row:
    row: Row = {"instance": index, "part": spec.part_of(index).name}
    row.update({k: inputs[k] for k in spec.varied})
    return row


def _judge(spec: Spec, row: Row, metrics: dict[str, Any]) -> Row:
    row.update(metrics)
    ok, failed = verdict((*spec.expect, *spec.part_of(row["instance"]).expect), metrics)
    row.update(verdict="pass" if ok else "fail", failed="; ".join(failed), error="")
    return row


def error_rows(spec: Spec, a: int, b: int, error: str) -> list[Row]:
    """The rows of instances that could not run: inputs, no metrics, the error."""
    rows = []
    for i in range(a, b):
        row = _row(spec, i, instance_inputs(spec, i))
        row.update(verdict="error", failed="", error=error)
        rows.append(row)
    return rows


def _batch_metrics(r: BatchResult, j: int) -> dict[str, Any]:
    x = r.x_final[j]
    return {
        "theta1_final": float(x[0]), "theta2_final": float(x[4]),
        "theta1_dot_final": float(x[1]), "theta2_dot_final": float(x[5]),
        "theta1_mean": float(r.theta1_mean[j]), "theta2_mean": float(r.theta2_mean[j]),
        "u1_mean": float(r.u1_mean[j]), "u2_mean": float(r.u2_mean[j]),
        "phi1_mean": float(r.phi1_mean[j]), "phi2_mean": float(r.phi2_mean[j]),
        "phi_abs_max": float(r.phi_abs_max[j]),
        "output_saturations": int(r.output_saturations[j]),
    }  # fmt: skip


def _run_batch(spec: Spec, a: int, b: int) -> list[Row]:
    inputs = [instance_inputs(spec, i) for i in range(a, b)]
    try:
        smcs = [smc_of(d) for d in inputs]
        r = run_batch_q15(
            spec.base["run.duration"], smcs, [plant_of(d) for d in inputs],
            [x0_of(d) for d in inputs],
        )  # fmt: skip
    except (SmcParamError, ValueError) as e:  # the inputs themselves: no retry helps
        return error_rows(spec, a, b, f"cannot run: {e}")
    return [_judge(spec, _row(spec, a + j, d), _batch_metrics(r, j)) for j, d in enumerate(inputs)]


@functools.cache
def _dbc_load(bitrate: int) -> float:
    """The DBC's bus load at ``bitrate``, % (rig.run reports it; loaded once a worker)."""
    return float(bus_load(load_dbc(DBC_PATH), bitrate)["total_percent"])


def run_config(inputs: dict[str, Any]) -> RunConfig:
    """The instance as ``rig.run --mode lockstep --quiet`` would configure it, on a bus
    channel of its own (a worker may run several at once in its threads)."""
    return RunConfig(
        channel=f"campaign-{uuid.uuid4().hex}",
        bitrate=inputs["bus.bitrate"],
        duration=inputs["run.duration"],
        mode="lockstep",
        watchdog=inputs["supervisor.watchdog"],
        fault=fault_text(inputs),
        latch=inputs["supervisor.latch"],
        quiet=True,
        smc=smc_of(inputs),
    )


def _lockstep_metrics(m: dict[str, Any]) -> dict[str, Any]:
    fw = m["firmware"]
    faults = m.get("faults") or {}
    out = {k: m[k] for k, kind in METRICS.items() if kind is float}
    out.update({k: int(m[k]) for k in (
        "e2e_errors", "lost_frames", "driver_off_ticks", "torque_clamped_ticks",
        "fault_flag_ticks", "late_answer_ticks", "late_answer_run_max",
    )})  # fmt: skip
    out["output_saturations"] = int(fw["output_saturations"])
    out["watchdog_trips"] = int(fw["watchdog_trips"])
    out["fw_fault"] = int(fw["state"] == "FAULT")
    out["faults_injected"] = sum(
        int(v["injected"]) for v in faults.values() if isinstance(v, dict) and "injected" in v
    )
    return out


def _run_lockstep(spec: Spec, index: int) -> Row:
    inputs = instance_inputs(spec, index)
    try:
        cfg = run_config(inputs)
        sim = PlantSim(plant_of(inputs), x0_of(inputs))
    except (ConfigError, ValueError) as e:
        return error_rows(spec, index, index + 1, f"cannot run: {e}")[0]
    r = run_plant_role(cfg, Stopper(), _dbc_load(cfg.bitrate), sim)
    if r.error:
        raise RuntimeError(f"instance {index}: {r.error}")  # retried, then an error row
    return _judge(spec, _row(spec, index, inputs), _lockstep_metrics(r.metrics))


def run_chunk(spec: Spec, a: int, b: int) -> list[Row]:
    """Instances [a, b) of one part: the Dask task."""
    if spec.part_of(a).path == "batch":
        return _run_batch(spec, a, b)
    return [_run_lockstep(spec, i) for i in range(a, b)]


def instance_trace(inputs: dict[str, Any], path: str, csv: Path) -> Trace:
    """Rerun one instance with its per-tick trace (a report's worst cases): the scalar
    loop for a batch instance (bit-identical to the batch), the rig writing ``csv`` for a
    lock-step one."""
    if path == "batch":
        return run_q15(inputs["run.duration"], smc_of(inputs), plant_of(inputs), x0_of(inputs))
    cfg = dataclasses.replace(run_config(inputs), trace=csv, force=True)
    run_plant_role(
        cfg, Stopper(), _dbc_load(cfg.bitrate), PlantSim(plant_of(inputs), x0_of(inputs))
    )
    cols = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    return Trace(controller="q15", dt=DT, x=cols[:, 2:10], u=cols[:, 10:12])
