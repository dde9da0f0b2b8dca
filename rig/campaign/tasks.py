"""What a Dask worker runs: one chunk of a campaign's instances, returned as rows.

A task takes the whole spec and a range of instance indices, rebuilds each
instance's inputs from them (`rig.campaign.spec.instance_inputs`), runs it and
returns one row per instance: ``instance``, ``part``, the varied inputs, the
deterministic metrics and the verdict. Nothing here writes a file or reads a
clock, so a retry anywhere gives the same rows.

Each instance is the base scenario with its fields set (`instance_config`), the
`RunConfig` ``rig.run --scenario`` builds. Batch parts run many instances at once
through `rig.offline.batch` (numpy or the C backend, the spec's ``backend``).
Lock-step parts run on the spec's ``lockstep`` backend: the SIL batch (``sil``,
`rig.offline.sil_batch`: the whole rig in C, many instances a task, its metrics built
and judged as the rig's by `rig.hil.sil_config`), or the rig itself (``rig``: one
instance through `rig.hil.roles.run_plant_role`, the code of ``rig.run --mode
lockstep``, both nodes on a private virtual bus, no files, judged as rig.run judges).
Both give the same row. An instance the SIL batch refuses (`sil_refusal`,
`rig.offline.sil_batch.refusal`: more outage windows than it holds) runs on the rig.
"""

__all__ = ["error_rows", "instance_config", "instance_trace", "run_chunk"]

import functools
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.params import SmcParamError
from rig.analysis.trace import Trace
from rig.analysis.verdict import evaluate
from rig.campaign.base import run_config
from rig.campaign.spec import Spec, instance_inputs
from rig.campaign.verdict_columns import METRICS, row_verdict
from rig.hil.config import RunConfig
from rig.hil.roles import Stopper, run_plant_role
from rig.hil.sections import KNOWN_METRICS
from rig.hil.settings import ConfigError
from rig.hil.sil_config import sil_instance, sil_metrics, sil_refusal
from rig.offline.batch import BatchResult, run_batch_q15
from rig.offline.closed_loop import run_q15
from rig.offline.sil_batch import SilInstance, refusal, run_sil_batch
from rig.plant.physics import DT
from rig.wire.dbc import DBC_PATH, load_dbc
from rig.wire.frame_bits import bus_load

Row = dict[str, Any]


def instance_config(spec: Spec, index: int, inputs: dict[str, Any] | None = None) -> RunConfig:
    """Instance ``index`` (its ``inputs``, when already drawn) as the `RunConfig` of
    ``rig.run --scenario BASE`` with its fields set and the spec's expectations added
    (`rig.campaign.base.run_config`)."""
    part = spec.part_of(index)
    expect = (*spec.expect, *part.expect)
    if inputs is None:
        inputs = instance_inputs(spec, index)
    bus = part.path == "lockstep"
    return run_config(spec.base_source, spec.base_targets, inputs, expect, bus)


def _row(spec: Spec, index: int, inputs: dict[str, Any]) -> Row:
    row: Row = {"instance": index, "part": spec.part_of(index).name}
    row.update({k: inputs[k] for k in spec.varied})
    return row


def _judge(row: Row, metrics: dict[str, Any], verdict: dict[str, Any]) -> Row:
    row.update(metrics)
    row.update(row_verdict(verdict))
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
        cfgs = [instance_config(spec, a + j, d) for j, d in enumerate(inputs)]
        r = run_batch_q15(
            spec.base["run.duration"], [c.controller.params for c in cfgs],
            [c.plant.params for c in cfgs], [c.plant.x0 for c in cfgs], backend=spec.backend,
        )  # fmt: skip
    except (SmcParamError, ValueError) as e:  # the inputs themselves: no retry helps
        return error_rows(spec, a, b, f"cannot run: {e}")
    rows = []
    for j, cfg in enumerate(cfgs):
        m = _batch_metrics(r, j)
        # as rig.simulate --scenario judges: a check on what the batch does not measure
        # (settling, |u|, the rig's counters) is listed as skipped
        verdict = evaluate(cfg.expectations(KNOWN_METRICS), m, tuple(m))
        rows.append(_judge(_row(spec, a + j, inputs[j]), m, verdict))
    return rows


@functools.cache
def _dbc_load(bitrate: int) -> float:
    """The DBC's bus load at ``bitrate``, % (rig.run reports it; loaded once a worker)."""
    return float(bus_load(load_dbc(DBC_PATH), bitrate)["total_percent"])


def _lockstep_metrics(m: dict[str, Any]) -> dict[str, Any]:
    fw = m["firmware"]
    faults = m.get("faults") or {}
    out = {k: m.get(k) for k, kind in METRICS.items() if kind is float}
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
        cfg = instance_config(spec, index, inputs)
    except (ConfigError, ValueError) as e:
        return error_rows(spec, index, index + 1, f"cannot run: {e}")[0]
    r = run_plant_role(cfg, Stopper(), _dbc_load(cfg.bus.bitrate))
    if r.error:
        raise RuntimeError(f"instance {index}: {r.error}")  # retried, then an error row
    row = _row(spec, index, inputs)
    return _judge(row, _lockstep_metrics(r.metrics), r.metrics["verdict"])  # rig.run's


def _run_sil(spec: Spec, a: int, b: int) -> list[Row]:
    """Lock-step instances [a, b) on the SIL batch, in one call; the rig's rows."""
    rows: dict[int, Row] = {}
    todo: list[tuple[int, dict[str, Any], SilInstance, RunConfig]] = []
    for i in range(a, b):
        inputs = instance_inputs(spec, i)
        try:
            cfg = instance_config(spec, i, inputs)
        except (ConfigError, ValueError) as e:
            rows[i] = error_rows(spec, i, i + 1, f"cannot run: {e}")[0]
            continue
        inst = sil_instance(cfg) if sil_refusal(cfg) is None else None
        if inst is not None and refusal(inst) is None:
            todo.append((i, inputs, inst, cfg))
        else:  # what the SIL batch does not take runs on the rig
            rows[i] = _run_lockstep(spec, i)
    if todo:
        r = run_sil_batch(spec.base["run.duration"], [inst for _, _, inst, _ in todo])
        for (i, inputs, _, cfg), res in zip(todo, r.instances, strict=True):
            m = sil_metrics(cfg, res, _dbc_load(cfg.bus.bitrate))
            rows[i] = _judge(_row(spec, i, inputs), _lockstep_metrics(m), m["verdict"])
    return [rows[i] for i in range(a, b)]


def run_chunk(spec: Spec, a: int, b: int) -> list[Row]:
    """Instances [a, b) of one part: the Dask task."""
    if spec.part_of(a).path == "batch":
        return _run_batch(spec, a, b)
    if spec.lockstep == "sil":
        return _run_sil(spec, a, b)
    return [_run_lockstep(spec, i) for i in range(a, b)]


def instance_trace(cfg: RunConfig, path: str, csv: Path) -> Trace:
    """Rerun one instance with its per-tick trace (a report's worst cases): the scalar
    loop for a batch instance (bit-identical to the batch), the rig writing ``csv`` for a
    lock-step one."""
    if path == "batch":
        return run_q15(cfg.run.duration, cfg.controller.params, cfg.plant.params, cfg.plant.x0)
    cfg = cfg.changed({"outputs.trace": csv, "outputs.force": True})
    run_plant_role(cfg, Stopper(), _dbc_load(cfg.bus.bitrate))
    cols = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    return Trace(controller="q15", dt=DT, x=cols[:, 2:10], u=cols[:, 10:12])
