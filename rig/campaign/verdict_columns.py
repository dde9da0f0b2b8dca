"""Each instance's verdict, by the scenario's evaluator (`rig.analysis.verdict`).

An instance's checks are its base scenario's built-in checks and ``[expect]``
entries plus the spec's own ``NAME OP NUMBER`` expectations (scen's grammar:
``firmware.watchdog_trips <= 1``). A lock-step instance is judged by the rig
itself, as ``rig.run --scenario`` judges (``metrics["verdict"]``); a batch
instance as ``rig.simulate --scenario`` judges, on what the batch measures (a
check on a metric it does not measure, such as ``theta_settle_s``, is listed as
skipped). This module only names the row's columns and turns a verdict into them.
"""

__all__ = ["METRICS", "RIG_METRICS", "check_expect", "known_metrics", "row_verdict", "worse_of"]

from collections.abc import Mapping
from typing import Any

from rig.analysis.verdict import RUN_METRICS, Expectation, failures, parse_expectation
from rig.hil.sections import KNOWN_METRICS

_FLOAT_METRICS = (
    "theta1_final", "theta2_final", "theta1_dot_final", "theta2_dot_final", "theta1_mean",
    "theta2_mean", "u1_mean", "u2_mean", "phi1_mean", "phi2_mean", "phi_abs_max",
)  # fmt: skip
# Lock-step only: what the rig's checks counted.
RIG_METRICS = (
    "e2e_errors", "lost_frames", "driver_off_ticks", "torque_clamped_ticks", "fault_flag_ticks",
    "late_answer_ticks", "late_answer_run_max", "watchdog_trips", "faults_injected", "fw_fault",
)  # fmt: skip
# Lock-step only, float: what the verdict measures itself (None: never settled).
VERDICT_FLOATS = ("theta_settle_s", "u_abs_max", "phi_abs_final")
# Every deterministic metric a row can carry, and its type (docs/campaigns.md).
METRICS: dict[str, type] = {
    **dict.fromkeys(_FLOAT_METRICS, float),
    "output_saturations": int,
    **dict.fromkeys(RIG_METRICS, int),
    **dict.fromkeys(VERDICT_FLOATS, float),
}


def known_metrics(path: str) -> tuple[str, ...]:
    """The metrics an expectation may name on a path: rig.run's, or (batch, judged as
    rig.simulate judges) rig.run's and rig.simulate's."""
    return RUN_METRICS if path == "lockstep" else KNOWN_METRICS


def check_expect(text: Any, path: str) -> Expectation:
    """A spec's expectation parsed as a scenario's; a ValueError (ExpectationError) says why."""
    if not isinstance(text, str):
        raise ValueError(f"expect {text!r}: write NAME OP NUMBER as a string")
    return parse_expectation(text, known_metrics(path))


def row_verdict(verdict: Mapping[str, Any]) -> dict[str, str]:
    """The row's ``verdict`` and ``failed`` columns (each failure measured and wanted)."""
    return {
        "verdict": "pass" if verdict["passed"] else "fail",
        "failed": "; ".join(failures(verdict)),
        "error": "",
    }


def worse_of(e: Expectation) -> tuple[str, str]:
    """The row column an expectation judges and the worse direction ("max" or "min")."""
    column = e.metric.rsplit(".", 1)[-1] if e.metric.startswith("firmware.") else e.metric
    return column, "min" if e.op in (">", ">=") else "max"
