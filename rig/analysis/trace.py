"""A closed-loop run as a table: the trace, its CSV form and its summary metrics.

Every loop (``rig.offline``, ``rig.hil``) produces a `Trace`; row n holds the
state at t_{n+1} and the torque applied during the step from t_n.
"""

__all__ = ["RAW_COLUMNS", "TRACE_COLUMNS", "Trace", "metrics", "write_trace_csv"]

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TRACE_COLUMNS = (
    "tick", "t", "th1", "th1_dot", "ph1", "ph1_dot", "th2", "th2_dot", "ph2", "ph2_dot", "u1", "u2",
)  # fmt: skip
RAW_COLUMNS = (
    "th1_raw", "th1_dot_raw", "ph1_raw", "th2_raw", "th2_dot_raw", "ph2_raw", "u1_raw", "u2_raw",
)  # fmt: skip


@dataclass
class Trace:
    """One run, a row per tick.

    Attributes
    ----------
    controller : str
        "q15" or "f64".
    dt : float
        Tick, s.
    x : ndarray, shape (n, 8)
        Plant state after each step, rad and rad/s.
    u : ndarray, shape (n, 2)
        Torque held during each step, N m.
    raw : ndarray of int, shape (n, 8) or None
        q15 only: raw sensor inputs and raw torque outputs (RAW_COLUMNS).
    sat : ndarray of int, shape (n, 2) or None
        q15 only: the controller's output-saturation flags.
    sensor_sat : int
        Sensor values the quantiser clipped over the run.
    """

    controller: str
    dt: float
    x: np.ndarray
    u: np.ndarray
    raw: np.ndarray | None = None
    sat: np.ndarray | None = None
    sensor_sat: int = 0

    @property
    def ticks(self) -> int:
        return len(self.x)


def metrics(trace: Trace) -> dict[str, float | int | str]:
    """Means over the run's ticks (the paper's figures) and final values."""
    x, u = trace.x, trace.u
    out: dict[str, float | int | str] = {
        "controller": trace.controller,
        "ticks": trace.ticks,
        "duration_s": trace.ticks * trace.dt,
        "theta1_mean": float(x[:, 0].mean()),
        "theta2_mean": float(x[:, 4].mean()),
        "u1_mean": float(u[:, 0].mean()),
        "u2_mean": float(u[:, 1].mean()),
        "phi1_mean": float(x[:, 2].mean()),
        "phi2_mean": float(x[:, 6].mean()),
        "theta1_final": float(x[-1, 0]),
        "theta2_final": float(x[-1, 4]),
        "theta1_dot_final": float(x[-1, 1]),
        "theta2_dot_final": float(x[-1, 5]),
        "phi1_final": float(x[-1, 2]),
        "phi2_final": float(x[-1, 6]),
        "u1_final": float(u[-1, 0]),
        "u2_final": float(u[-1, 1]),
        "phi_abs_max": float(np.abs(x[:, [2, 6]]).max()),
        "u_abs_max": float(np.abs(u).max()),
    }
    if trace.sat is not None:
        out["output_saturations"] = int(trace.sat.any(axis=1).sum())
        out["sensor_saturations"] = int(trace.sensor_sat)
    return out


def _fmt(v: float) -> str:
    # repr is the shortest string that reads back to the same double: traces compare exactly.
    return repr(float(v)) if math.isfinite(v) else str(v)


def write_trace_csv(trace: Trace, path: Path) -> None:
    """Write the trace: TRACE_COLUMNS, plus RAW_COLUMNS for q15."""
    header = list(TRACE_COLUMNS) + (list(RAW_COLUMNS) if trace.raw is not None else [])
    with open(path, "w", encoding="ascii", newline="") as f:
        f.write(",".join(header) + "\n")
        for n in range(trace.ticks):
            row = [str(n), _fmt((n + 1) * trace.dt)]
            row += [_fmt(v) for v in trace.x[n].tolist()]
            row += [_fmt(v) for v in trace.u[n].tolist()]
            if trace.raw is not None:
                row += [str(v) for v in trace.raw[n].tolist()]
            f.write(",".join(row) + "\n")
