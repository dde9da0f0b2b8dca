"""``--daq FILE.mf4``: the DAQ list's samples as an MF4 file, one channel a measurement.

asammdf (the ``mf4`` extra) writes it once the run ends: each channel holds the raw
values the DTOs carried, with the measurement's linear conversion (the map's factor,
`firmware_model.xcp_map`, the A2L's COMPU_METHOD) and unit, so an MDF tool shows the
physical values and the raw ones are there too. Sample k is the k-th tick the list ran
for: time k ms from its first tick.
"""

__all__ = ["write_daq"]

from pathlib import Path

import numpy as np

from rig.hil.xcp_master import DaqRecorder
from rig.plant.physics import DT


def write_daq(path: Path, rec: DaqRecorder, first_tick: int = 0) -> int:
    """Write ``rec``'s samples to ``path``; returns the samples written. Raises OSError."""
    from asammdf import MDF, Signal

    names = rec.layout.names
    rows = np.array(rec.samples, dtype=np.int64).reshape(len(rec.samples), len(names))
    t = (first_tick + np.arange(len(rows))) * DT
    mdf = MDF(version="4.10")
    signals = []
    for i, m in enumerate(m for odt in rec.layout.odts for m in odt):
        signals.append(
            Signal(
                rows[:, i],
                t,
                name=m.name,
                unit=m.unit,
                comment=m.comment,
                conversion={"a": m.factor, "b": 0.0},
            )
        )
    if signals:
        mdf.append(signals, comment="tlfm firmware DAQ list 0, event 0 (the 1 ms tick)")
    mdf.save(path, overwrite=True)
    mdf.close()
    return len(rows)
