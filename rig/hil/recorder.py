"""The plant's trace rows, as the run makes them, fanned out to the row sinks.

`Recorder` takes one row a tick from the loops (the state, the sensed values, the
applied torque), holds it if asked and hands it to every `RowSink` (the trace CSV and
running metrics of `rig.hil.outputs`, the verdict's `SettleWatch`, the live view): at
once, in blocks (lock-step) or in the loop's slack after a tick's work (real time). It
also holds the sensor-to-torque latency histogram the loops fill.
"""

__all__ = ["Recorder", "RowSink"]

import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from firmware_model.formats import U_LSB_NM
from rig.hil.histogram import Tally, UsHistogram
from rig.hil.plant_node import PlantNode


class RowSink(Protocol):
    """Takes each trace row as the run makes it (rig.hil.outputs: the CSV, the metrics).

    A sink may also have ``rows(xs, raws, x, u)``, which takes a block of rows at once
    (the tuples, the states as an (n, 8) array and the torques in N m as (n, 2)) and
    must leave the sink as ``row`` on each would: the `Recorder` then hands it blocks.
    """

    def row(self, x: Sequence[float], raw: Sequence[int]) -> None: ...


class Recorder:
    """Per-tick trace rows of the plant, in rig.analysis.trace.Trace's layout.

    Each row goes to every sink (``keep`` also holds them all in ``x`` and ``raw``: the
    memory then grows with the run; tests, ``--plot``): at once, or held and handed
    over by `drain`, in the same order.

    Parameters
    ----------
    keep : bool
        Hold every row.
    deferred : int
        Real time: hold the rows, and hand them over in the loop's slack after a tick's
        work (`slack`) ``deferred`` rows at a time, so the sinks (the trace CSV, the
        running metrics, the flush every 100 ticks) take the slack, not the tick.
        ``sink_ns`` is the CPU they take. Ten rows at once cost about half of ten one
        a tick: the sinks' code and data stay in the caches from one row to the next.
        A batch ends on a multiple of ``deferred`` rows, so with one that divides the
        flush interval every flush comes at the tick it would. 0: not deferred.
    block : int
        Lock-step: hold rows until ``block`` are held, then hand them over as one block
        (numpy, to sinks with ``rows``): a quarter of the per-row cost. A block ends on a
        multiple of ``block`` rows, so a sink that flushes every ``block`` rows flushes
        where it would row by row. 0: no blocks.
    """

    def __init__(
        self, *sinks: RowSink, keep: bool = True, deferred: int = 0, block: int = 0
    ) -> None:
        self.sinks = sinks
        self.keep = keep
        self.hold = deferred > 0 or block > 0
        self.deferred = deferred
        self.block = block
        self.ticks = 0
        self.x: list[tuple[float, ...]] = []
        self.raw: list[tuple[int, ...]] = []
        self.latency = UsHistogram()  # sensor frames out -> torque in, 1 us bins
        self.sent_s: dict[int, float] = {}  # Port.now() each tick's sensor frames went out
        self.sink_ns = Tally()  # CPU of the held rows' sinks, one entry per drain
        self._xs: list[tuple[float, ...]] = []
        self._raws: list[tuple[int, ...]] = []

    def row(self, plant: PlantNode, x: tuple[float, ...], sensed: tuple[int, ...]) -> None:
        raw = (*sensed, *plant.applied)
        self.ticks += 1
        if self.keep:
            self.x.append(x)
            self.raw.append(raw)
        if not self.hold:
            for sink in self.sinks:
                sink.row(x, raw)
            return
        self._xs.append(x)
        self._raws.append(raw)
        if self.block and not self.deferred and len(self._xs) >= self.block:
            self.drain()

    def slack(self) -> None:
        """The loop's slack after a tick (``deferred``): hand over a full batch."""
        if self.deferred and len(self._xs) >= self.deferred:
            self.drain()

    def drain(self) -> None:
        """Hand every held row to the sinks (taken first: a sink that raises does not
        see them again): a full block or batch, or the end of the run."""
        xs, raws = self._xs, self._raws
        if not xs:
            return
        c0 = time.thread_time_ns()
        self._xs, self._raws = [], []
        if self.block:
            x = np.array(xs, dtype=float)
            u = np.array([r[6:8] for r in raws], dtype=np.int64) * U_LSB_NM  # as Trace.u
        for sink in self.sinks:
            rows = getattr(sink, "rows", None) if self.block else None
            if rows is not None:
                rows(xs, raws, x, u)
            else:
                for xr, rr in zip(xs, raws, strict=True):
                    sink.row(xr, rr)
        self.sink_ns.append(time.thread_time_ns() - c0)
