"""A closed-loop run as a table: the trace, its CSV form and its summary metrics.

Every loop (``rig.offline``, ``rig.hil``) produces a `Trace`; row n holds the
state at t_{n+1} and the torque applied during the step from t_n.
"""

__all__ = [
    "CONTROL_KEYS",
    "MEAN_COLUMNS",
    "RAW_COLUMNS",
    "TRACE_COLUMNS",
    "ControlSpec",
    "RunningMetrics",
    "Trace",
    "csv_header",
    "csv_row",
    "metrics",
    "pairwise_plan",
    "trace_values",
    "write_trace_csv",
    "write_trace_rows",
]

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import reduce
from operator import add
from pathlib import Path
from typing import TextIO

import numpy as np

from rig.analysis.control_metrics import CONTROL_KEYS, ControlSpec, LinkRunning, control_metrics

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


def metrics(
    trace: Trace, control: ControlSpec | None = None
) -> dict[str, float | int | str | None]:
    """Means over the run's ticks (the paper's figures), final values and the controller
    metrics of `rig.analysis.control_metrics` (``control``: the controller's zeta, u_max
    and the settling band; default the paper's, 2 % of the peak)."""
    x, u = trace.x, trace.u
    out: dict[str, float | int | str | None] = {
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
    out.update(control_metrics(x, u, trace.dt, control or ControlSpec()))
    return out


def _fmt(v: float) -> str:
    # repr is the shortest string that reads back to the same double: traces compare exactly.
    return repr(float(v)) if math.isfinite(v) else str(v)


def csv_header(raw: bool) -> str:
    """The CSV's first line: TRACE_COLUMNS, plus RAW_COLUMNS for q15."""
    return ",".join(TRACE_COLUMNS + (RAW_COLUMNS if raw else ())) + "\n"


def csv_row(
    n: int, dt: float, x: Sequence[float], u: Sequence[float], raw: Sequence[int] | None
) -> str:
    """Row n of the CSV (the state at t_{n+1}); one formatter for every writer, so a
    trace streamed by the rig and one written whole by rig.simulate are the same bytes."""
    row = [str(n), _fmt((n + 1) * dt)]
    row += [_fmt(v) for v in x]
    row += [_fmt(v) for v in u]
    if raw is not None:
        row += [str(v) for v in raw]
    return ",".join(row) + "\n"


def write_trace_rows(trace: Trace, f: TextIO) -> None:
    """Write the whole trace, header first, onto an open text file."""
    f.write(csv_header(trace.raw is not None))
    for n in range(trace.ticks):
        raw = trace.raw[n].tolist() if trace.raw is not None else None
        f.write(csv_row(n, trace.dt, trace.x[n].tolist(), trace.u[n].tolist(), raw))


def write_trace_csv(trace: Trace, path: Path) -> None:
    """Write the trace: TRACE_COLUMNS, plus RAW_COLUMNS for q15."""
    with open(path, "w", encoding="ascii", newline="") as f:
        write_trace_rows(trace, f)


# -- the same metrics, a row at a time ----------------------------------------------------

# The columns `metrics` averages, as (name, index into the row's x + u, 10 values).
MEAN_COLUMNS = (
    ("theta1_mean", 0), ("theta2_mean", 4), ("u1_mean", 8), ("u2_mean", 9),
    ("phi1_mean", 2), ("phi2_mean", 6),
)  # fmt: skip
_PW_BLOCK = 128  # numpy's PW_BLOCKSIZE: pairwise_sum adds blocks this long with 8 lanes


def pairwise_plan(n: int) -> Iterator[int]:
    """numpy's pairwise summation tree of n values, in post-order: each leaf's length
    (a block numpy sums in one go), then 0 for each sum of two subtrees.

    numpy (``pairwise_sum`` in ``loops_utils.h``) splits a run longer than 128 values at
    n2 = n // 2 rounded down to a multiple of 8; the generator holds one frame per
    level, O(log n), so the tree of an hour's run costs nothing to walk.
    """
    if n <= _PW_BLOCK:
        yield n
        return
    n2 = n // 2
    n2 -= n2 % 8
    yield from pairwise_plan(n2)
    yield from pairwise_plan(n - n2)
    yield 0


class RunningMetrics:
    """The metrics a rig run reports of its trace (`metrics`' finals, means, |phi|
    max and controller metrics), fed a row at a time, in memory that does not grow
    with the run.

    Finals, the maximum and the controller metrics (`CONTROL_KEYS`) are exact, for a
    complete run and for any prefix of one. The means of a run that reaches ``planned`` rows
    are bit-identical to `metrics` on the whole trace: numpy's ``mean`` sums by pairwise
    summation, whose tree depends on the row count only, so the rows are summed along
    that tree as they come (one block of at most 128 rows held, one partial sum per
    level). Before then (a snapshot while the run goes, a run stopped by a signal or
    an error) the mean adds up the partial sums so far: as accurate as pairwise
    summation, but not numpy's tree for that count, so it can differ from
    `metrics` on those rows in the last bits.

    Parameters
    ----------
    planned : int
        The rows the run will have if it completes.
    control : ControlSpec or None
        The controller's zeta, u_max and settling band (default: the paper's).
    dt : float
        Tick, s.
    """

    def __init__(self, planned: int, control: ControlSpec | None = None, dt: float = 1e-3) -> None:
        self.planned = planned
        self.dt = dt
        control = control or ControlSpec()
        self.links = (LinkRunning(1, control), LinkRunning(2, control))
        self.ticks = 0
        self.last_x: Sequence[float] = ()
        self.phi_abs_max = 0.0
        self._plan = pairwise_plan(planned) if planned > 0 else iter(())
        self._leaf_len = next(self._plan, -1)
        # the open leaf: rows (tuples, from `add`) and blocks of rows ((k, 6), `add_rows`)
        self._leaf: list[tuple[float, ...] | np.ndarray] = []
        self._leaf_rows = 0
        self._partial: list[list[float]] = []  # one per open level of the tree

    def add(self, x: Sequence[float], u: Sequence[float]) -> None:
        """One trace row: the state (8 values) and the torque (2 values)."""
        self.ticks += 1
        self.last_x = x
        p1, p2 = abs(x[2]), abs(x[6])
        m = self.phi_abs_max
        if not (p1 <= m and p2 <= m) and m == m:  # larger, or nan: np.max keeps a nan
            self.phi_abs_max = math.nan if p1 != p1 or p2 != p2 else max(m, p1, p2)
        self.links[0].add(x[0], x[1], u[0])
        self.links[1].add(x[4], x[5], u[1])
        self._leaf.append((x[0], x[4], u[0], u[1], x[2], x[6]))  # MEAN_COLUMNS' order
        self._leaf_rows += 1
        if self._leaf_rows == self._leaf_len:
            self._close_leaf()

    def add_rows(self, x: np.ndarray, u: np.ndarray) -> None:
        """`add` of each row of a block (x: (n, 8) states, u: (n, 2) torques), with
        numpy: the same state after it, bit for bit."""
        k = len(x)
        if not k:
            return
        self.ticks += k
        self.last_x = tuple(x[-1].tolist())
        m = self.phi_abs_max
        if m == m:  # once nan, nan (np.max keeps a nan)
            p = np.abs(x[:, (2, 6)])
            self.phi_abs_max = math.nan if np.isnan(p).any() else max(m, float(p.max()))
        self.links[0].add_rows(x[:, 0], x[:, 1], u[:, 0])
        self.links[1].add_rows(x[:, 4], x[:, 5], u[:, 1])
        cols = np.column_stack((x[:, 0], x[:, 4], u[:, 0], u[:, 1], x[:, 2], x[:, 6]))
        a = 0  # MEAN_COLUMNS' order, as `add` keeps them; leaves end where add ends them
        while a < k:
            b = k if self._leaf_len <= 0 else min(k, a + self._leaf_len - self._leaf_rows)
            self._leaf.append(cols[a:b])
            self._leaf_rows += b - a
            a = b
            if self._leaf_rows == self._leaf_len:
                self._close_leaf()

    def _close_leaf(self) -> None:
        self._partial.append(_column_sums(self._leaf))
        self._leaf.clear()
        self._leaf_rows = 0
        while (nxt := next(self._plan, -1)) == 0:
            right = self._partial.pop()
            left = self._partial.pop()
            self._partial.append([a + b for a, b in zip(left, right, strict=True)])
        self._leaf_len = nxt

    def means(self) -> dict[str, float]:
        """The mean of each of MEAN_COLUMNS over the rows so far."""
        if self.ticks == self.planned and len(self._partial) == 1 and not self._leaf:
            sums = self._partial[0]
        else:
            parts = [*self._partial, _column_sums(self._leaf)] if self._leaf else self._partial
            sums = [0.0] * len(MEAN_COLUMNS)
            for part in reversed(parts):  # the smallest, latest partial sums first
                sums = [a + b for a, b in zip(sums, part, strict=True)]
        n = max(self.ticks, 1)
        return {name: s / n for (name, _), s in zip(MEAN_COLUMNS, sums, strict=True)}

    def values(self) -> dict[str, float | int | None]:
        """`metrics`' finals, means, |phi| max and controller metrics (the rig's
        TRACE_KEYS); {} before a row."""
        if not self.ticks:
            return {}
        return trace_values(self.last_x, self.phi_abs_max, self.means(), self.links, self.dt)


def trace_values(
    x: Sequence[float] | np.ndarray,
    phi_abs_max: float,
    means: dict[str, float],
    links: tuple[LinkRunning, LinkRunning],
    dt: float,
) -> dict[str, float | int | None]:
    """`RunningMetrics.values` of a run's last state ``x``, its |phi| max, its column means
    and its links' running metrics; shared with `rig.offline.sil_batch`, whose C keeps them."""
    return {
        "theta1_final": x[0],
        "theta2_final": x[4],
        "theta1_dot_final": x[1],
        "theta2_dot_final": x[5],
        "phi_abs_max": phi_abs_max,
        **means,
        **links[0].values(dt),
        **links[1].values(dt),
    }


def _column_sums(rows: Sequence[tuple[float, ...] | np.ndarray]) -> list[float]:
    """numpy's own sum of each column of a block of <= 128 rows (its 8-lane leaf), given
    as rows and blocks of rows: stacked first, so the sum does not see how they came.

    Rows only (real time, a row a tick) are summed in Python by `_leaf_sum`, bit for bit
    numpy's: a numpy call in a real-time tick's slack finds its caches cold and costs
    about ten times the Python loop (300 us against 25 for a leaf of 128 rows).
    """
    if any(isinstance(r, np.ndarray) for r in rows):
        block = np.vstack(rows).astype(float, copy=False)
        return [float(np.add.reduce(block[:, j])) for j in range(block.shape[1])]
    return [_leaf_sum(col) for col in zip(*rows, strict=True)]


def _leaf_sum(col: Sequence[float]) -> float:
    """``np.add.reduce`` of at most 128 float64 values, bit for bit, in plain Python.

    numpy's ``pairwise_sum`` (``loops_utils.h``) sums a leaf this short without splitting
    it: fewer than 8 values one after another from 0.0; otherwise 8 lanes, lane j
    starting at col[j] and adding every 8th value up to the last whole group of 8, the
    lanes combined as ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the
    remaining n % 8 values one after another. The reduction starts from add's identity,
    0.0, and adds that result to it (so a sum of -0.0 values is 0.0). `reduce` adds
    left to right, as C does; the built-in ``sum`` compensates its error from Python 3.12
    on, so it is not used.
    """
    n = len(col)
    if n > _PW_BLOCK:
        raise ValueError(f"_leaf_sum sums at most {_PW_BLOCK} values (numpy's leaf), not {n}")
    if n < 8:
        res = 0.0
        for v in col:
            res += v
        return 0.0 + res
    n8 = n - n % 8
    r = [reduce(add, col[j:n8:8]) for j in range(8)]
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for v in col[n8:]:
        res += v
    return 0.0 + res
