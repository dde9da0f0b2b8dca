"""A batch backend's interface: what its loop is given (`LoopInputs`) and hands back
(`LoopSums`, its running sums over the ticks).

Shared by the numpy loop (`rig.offline.batch`) and the C backend
(`rig.offline.c_batch`), so that neither imports the other's module to name it.
"""

__all__ = ["LoopInputs", "LoopSums"]

from dataclasses import dataclass

import numpy as np

from firmware_model.smc_q15 import SmcLinkQ15
from rig.plant.physics import LinkCoeffs


@dataclass(frozen=True)
class LoopInputs:
    """N closed loops to run, links stacked as (2, N) arrays."""

    c: SmcLinkQ15  # the gains, each field a (2, N) int64 array
    boundary: bool  # the law's boundary layer (phi > 0) in any instance
    pc: LinkCoeffs  # the plant's coefficients, (2, N)
    x0: np.ndarray  # (8, N): the initial states
    n: int  # ticks
    dt: float  # s
    record: bool  # keep every tick's state (x_history)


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
