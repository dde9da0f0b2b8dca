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

from typing import Any

from rig.analysis.trace import ControlSpec
from rig.hil.config import RunConfig
from rig.hil.fault_model import stream_seed
from rig.hil.fault_spec import FaultSpec
from rig.offline.sil_batch import SilFaults, SilInstance, SilInstanceResult


def sil_faults(spec: FaultSpec) -> SilFaults:
    """A fault spec as the SIL batch takes it, with the seeds of both nodes' streams."""
    return SilFaults(
        drop=float(spec.drop),
        duplicate=float(spec.duplicate),
        corrupt=float(spec.corrupt),
        delay_s=float(spec.delay_s),
        jitter_s=float(spec.jitter_s),
        reorder=float(spec.reorder),
        outages=tuple((float(a), float(b)) for a, b in spec.outages),
        babble_id=spec.babble_id,
        babble_hz=float(spec.babble_hz),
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
    )


def sil_metrics(cfg: RunConfig, r: SilInstanceResult, dbc_load_percent: float) -> dict[str, Any]:
    """The rig's metrics document of this instance (as ``rig.run --mode lockstep
    --metrics`` writes it), its ``"verdict"`` judged by ``cfg``'s expectations.

    ``dbc_load_percent``: the DBC's bus load at ``cfg.bus.bitrate``, as the rig is given it.
    """
    raise NotImplementedError("being built on branch h23sil")
