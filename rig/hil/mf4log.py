"""MF4 logs in batches: python-can's `can.MF4Writer`, handed its frames 100 ticks at a time.

python-can's writer passes each frame to asammdf on its own (``MDF4.extend`` with one
record): 73 µs a frame here, pauses of 100 ms, and asammdf's bookkeeping grows with
every call, so a long run's memory would too. `BatchedMF4Writer` keeps the frames until
the log is flushed (`rig.hil.outputs.LogSink` flushes every 100 ticks, as it closes a
BLF container) and extends each channel group once, with the records python-can's
writer would have made one by one: 6 µs a frame (``python -m tools.bench_logs``). The
writer's internals this needs are reached through `rig.hil.can_internals`.

Times count from the first frame (its time is the file's start time), where python-can
counts from the wall clock at open: a lock-step log's tick times (0, 1 ms, ...) would
otherwise be stored as offsets of -1.8e9 s, which MDF tools show as such and which
lose the sub-microsecond bits in float64.

asammdf writes the file only at `stop`; until then the frames sit in its temporary
file (``tmp*`` in ``$TMPDIR``, deleted when it closes), so a killed run leaves an empty
``.mf4`` and that temporary file (asammdf's records, not an MF4 file).
"""

__all__ = ["BatchedMF4Writer"]

from collections.abc import Sequence
from typing import Any

import can
import numpy as np
from can.util import channel2int, len2dlc

from rig.hil import can_internals

# python-can's MF4 channel groups, in the order its writer appends them.
_GROUPS = (("CAN_DataFrame", 0), ("CAN_ErrorFrame", 1), ("CAN_RemoteFrame", 2))


def _group(msg: can.Message) -> int:
    return 2 if msg.is_remote_frame else 1 if msg.is_error_frame else 0


def _records(msgs: Sequence[can.Message], name: str, dtype: np.dtype[Any]) -> np.ndarray:
    """The records `can.MF4Writer.on_message_received` writes, for many frames at once."""
    rec = np.zeros(len(msgs), dtype=dtype)
    fields = set(dtype.names or ())
    rec[f"{name}.ID"] = [m.arbitration_id for m in msgs]
    rec[f"{name}.IDE"] = [int(m.is_extended_id) for m in msgs]
    rec[f"{name}.Dir"] = [0 if m.is_rx else 1 for m in msgs]
    rec[f"{name}.DLC"] = [len2dlc(m.dlc) if m.is_fd else m.dlc for m in msgs]
    for i, m in enumerate(msgs):
        channel = channel2int(m.channel)
        if channel is not None:
            rec[f"{name}.BusChannel"][i] = channel
    if f"{name}.DataBytes" not in fields:  # remote frames carry no data
        return rec
    rec[f"{name}.DataLength"] = [len(m.data) for m in msgs]
    rec[f"{name}.EDL"] = [int(m.is_fd) for m in msgs]
    rec[f"{name}.BRS"] = [int(m.is_fd and m.bitrate_switch) for m in msgs]
    rec[f"{name}.ESI"] = [int(m.is_fd and m.error_state_indicator) for m in msgs]
    data = rec[f"{name}.DataBytes"]
    for i, m in enumerate(msgs):
        data[i, : len(m.data)] = m.data
    return rec


class BatchedMF4Writer(can.MF4Writer):
    """`can.MF4Writer` that hands asammdf a batch of frames at each `flush_batch` (and
    `stop`).

    It reaches python-can's writer's internals through `rig.hil.can_internals`; a
    python-can without them (`can_internals.mf4_batches` False) gets every frame
    through its own ``on_message_received``, one at a time, its times counted from the
    wall clock at open: the same frames, slower.

    Parameters
    ----------
    file : binary file object or path
        As `can.MF4Writer`'s; a file object must carry the path as its ``name``.
    """

    def __init__(self, file: Any, **kwargs: Any) -> None:
        super().__init__(file, **kwargs)
        self.batched = can_internals.mf4_batches(self)
        self._pending: list[can.Message] = []
        self._started = False

    def on_message_received(self, msg: can.Message) -> None:
        if self.batched:
            self._pending.append(msg)
        else:
            super().on_message_received(msg)

    def _start(self, first: float) -> None:
        """Count the file's times from the first frame's."""
        can_internals.set_mf4_start(self, first)
        self.last_timestamp = first
        self._started = True

    def _times(self, msgs: Sequence[can.Message]) -> np.ndarray:
        # As python-can's writer: a frame without a time takes the latest time so far.
        times = np.empty(len(msgs))
        for i, m in enumerate(msgs):
            if m.timestamp is None:
                times[i] = self.last_timestamp
            else:
                times[i] = m.timestamp
                self.last_timestamp = max(self.last_timestamp, m.timestamp)
        return times - can_internals.mf4_start_time(self)

    def flush_batch(self) -> None:
        """Extend each channel group with the frames received since the last flush."""
        msgs, self._pending = self._pending, []
        if not msgs:
            return
        if not self._started:
            first = msgs[0].timestamp
            self._start(first if first is not None else 0.0)
        dtypes = can_internals.MF4_DTYPES
        assert dtypes is not None  # batched: can_internals.mf4_batches said so
        mdf = can_internals.mf4_document(self)
        for (name, index), dtype in zip(_GROUPS, dtypes, strict=True):
            batch = [m for m in msgs if _group(m) == index]
            if batch:
                sigs = [(self._times(batch), None), (_records(batch, name, dtype), None)]
                mdf.extend(index, sigs)

    def stop(self) -> None:
        self.flush_batch()
        super().stop()
