"""Each instance's verdict: expectations ``NAME OP NUMBER`` on its metrics.

Until scenarios carry their own expectations, a spec lists them as strings
(``"phi_abs_max < 2e-4"``). `verdict` is the one function that judges; a
scenario's evaluator can take its place.
"""

__all__ = ["METRICS", "OPS", "RIG_METRICS", "parse_expect", "verdict"]

import math
import operator
import re
from collections.abc import Callable, Mapping
from typing import Any

OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, ">=": operator.ge, "==": operator.eq, "!=": operator.ne,
    "<": operator.lt, ">": operator.gt,
}  # fmt: skip
_FLOAT_METRICS = (
    "theta1_final", "theta2_final", "theta1_dot_final", "theta2_dot_final", "theta1_mean",
    "theta2_mean", "u1_mean", "u2_mean", "phi1_mean", "phi2_mean", "phi_abs_max",
)  # fmt: skip
# Lock-step only: what the rig's checks counted.
RIG_METRICS = (
    "e2e_errors", "lost_frames", "driver_off_ticks", "torque_clamped_ticks", "fault_flag_ticks",
    "late_answer_ticks", "late_answer_run_max", "watchdog_trips", "faults_injected", "fw_fault",
)  # fmt: skip
# Every deterministic metric a row can carry, and its type (README, Campaigns).
METRICS: dict[str, type] = {
    **dict.fromkeys(_FLOAT_METRICS, float),
    "output_saturations": int,
    **dict.fromkeys(RIG_METRICS, int),
}
_EXPECT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|!=|<|>)\s*(\S+)\s*$")


def parse_expect(text: Any) -> tuple[str, str, float]:
    """``"NAME OP NUMBER"`` as (name, op, number); a bad one is a ValueError saying why."""
    m = _EXPECT.match(text) if isinstance(text, str) else None
    if m is None:
        raise ValueError(
            f'expect {text!r}: write NAME OP NUMBER, e.g. "phi_abs_max < 2e-4" '
            f"(OP one of {' '.join(OPS)})"
        )
    name, op, num = m.groups()
    if name not in METRICS:
        raise ValueError(f"expect {text!r}: no metric {name!r}; use one of {', '.join(METRICS)}")
    try:
        value = float(num)
    except ValueError:
        raise ValueError(f"expect {text!r}: {num!r} is not a number") from None
    return name, op, value


def verdict(expect: tuple[str, ...], metrics: Mapping[str, Any]) -> tuple[bool, list[str]]:
    """Whether every expectation holds, and the ones that did not (a metric the instance
    did not measure, or nan, fails its expectation)."""
    failed = []
    for text in expect:
        name, op, bound = parse_expect(text)
        v = metrics.get(name)
        if v is None or (isinstance(v, float) and math.isnan(v)) or not OPS[op](v, bound):
            failed.append(text)
    return not failed, failed
