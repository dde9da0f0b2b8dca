"""What a batch backend's loop hands back: its running sums over the ticks.

Shared by the numpy loop (`rig.offline.batch`) and the C backend
(`rig.offline.c_batch`), so that neither imports the other's module to name it.
"""

__all__ = ["LoopSums"]

from dataclasses import dataclass

import numpy as np


@dataclass
class LoopSums:
    """What a backend's loop hands back: running sums over the ticks, shapes as in numpy."""

    th: np.ndarray  # (2, N): sum of th after each step, rad
    ph: np.ndarray  # (2, N): sum of ph, rad
    u: np.ndarray  # (2, N): sum of the applied torque, N m
    phi_abs_max: np.ndarray  # (N,)
    sats: np.ndarray  # (N,) int64
    x_final: np.ndarray  # (N, 8)
    hist: np.ndarray | None  # (n, 8, N) or None
