"""Offline closed loops (no bus): the Q15 firmware or the float law against the plant.

Per 1 ms tick n: sample the plant at t_n, run the controller, hold its torque
over the RK4 step to t_{n+1}. Trace row n holds the state at t_{n+1} and the
torque applied during the step. A scheduled calibration ``(n, params)`` swaps the
gains of ``params`` in before tick n's step, as the firmware takes a committed gain
set at a tick boundary (the rig's XCP master commits it before tick n's marker).
"""

__all__ = ["Calibrations", "n_ticks", "run_f64", "run_q15", "take_gains_q15"]

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from firmware_model.formats import U_LSB_NM
from firmware_model.params import SmcParams
from firmware_model.smc_f64 import SmcF64, smc_init_f64, smc_step_f64
from firmware_model.smc_q15 import SmcQ15, smc_init_q15, smc_step_q15
from rig.analysis.trace import Trace
from rig.plant.physics import DT, PlantParams
from rig.plant.simulator import PAPER_X0, PlantSim


class StepOut(Protocol):
    """What a step returns that the loop reads (``SmcOutQ15``, or a C twin's struct)."""

    u1: int
    u2: int
    sat1: int
    sat2: int


Step = Callable[[SmcQ15, int, int, int, int, int, int], StepOut]
Calibrations = Sequence[tuple[int, SmcParams]]  # (tick, the gain set from that tick on)


def take_gains_q15(s: SmcQ15, new: SmcQ15) -> None:
    """The firmware's gain set of ``new`` (both links' fields) in ``s``; the run state
    (ticks, saturation count) stays."""
    s.link1 = new.link1
    s.link2 = new.link2


def n_ticks(duration: float, dt: float = DT) -> int:
    """Number of ticks in ``duration`` seconds (15 s -> 15000)."""
    return round(duration / dt)


def run_q15(
    duration: float,
    smc_params: SmcParams | None = None,
    plant_params: PlantParams | None = None,
    x0: tuple[float, ...] = PAPER_X0,
    dt: float = DT,
    step: Step = smc_step_q15,
    calibrations: Calibrations = (),
) -> Trace:
    """The Q15 firmware step on quantised sensors (exactly what the CAN rig exchanges).

    ``step`` is the firmware's ``smc_step_q15``; a test passes the C twin's in its place.
    ``calibrations``: each ``(tick, params)``'s gains from that tick's step on.
    """
    s = smc_init_q15(smc_params or SmcParams())
    gains = {tick: smc_init_q15(p) for tick, p in calibrations}
    plant = PlantSim(plant_params, x0, dt)
    n = n_ticks(duration, dt)
    xs: list[tuple[float, ...]] = []
    raws: list[tuple[int, ...]] = []
    sats: list[tuple[int, int]] = []
    for tick in range(n):
        if tick in gains:
            take_gains_q15(s, gains[tick])
        th1, thd1, ph1, th2, thd2, ph2, _s1, _s2 = plant.sense()
        out = step(s, th1, thd1, ph1, th2, thd2, ph2)
        xs.append(plant.apply_raw(out.u1, out.u2))
        raws.append((th1, thd1, ph1, th2, thd2, ph2, out.u1, out.u2))
        sats.append((out.sat1, out.sat2))
    raw = np.array(raws, dtype=np.int64).reshape(n, 8)
    return Trace(
        controller="q15",
        dt=dt,
        x=np.array(xs, dtype=float).reshape(n, 8),
        u=raw[:, 6:8] * U_LSB_NM,
        raw=raw,
        sat=np.array(sats, dtype=np.int64).reshape(n, 2),
        sensor_sat=plant.sat_count,
    )


def run_f64(
    duration: float,
    smc_params: SmcParams | None = None,
    plant_params: PlantParams | None = None,
    x0: tuple[float, ...] = PAPER_X0,
    dt: float = DT,
    calibrations: Calibrations = (),
) -> Trace:
    """The paper's set-up: the float law on the exact plant states, no quantisation.

    ``calibrations``: each ``(tick, params)`` from that tick's step on."""
    s: SmcF64 = smc_init_f64(smc_params or SmcParams())
    params = dict(calibrations)
    plant = PlantSim(plant_params, x0, dt)
    n = n_ticks(duration, dt)
    xs: list[tuple[float, ...]] = []
    us: list[tuple[float, float]] = []
    for tick in range(n):
        if tick in params:
            s.p = params[tick]
        th1, thd1, ph1, _, th2, thd2, ph2, _ = plant.x
        u1, u2, _s1, _s2, _g1, _g2 = smc_step_f64(s, th1, thd1, ph1, th2, thd2, ph2)
        xs.append(plant.apply_si(u1, u2))
        us.append((u1, u2))
    return Trace(
        controller="f64",
        dt=dt,
        x=np.array(xs, dtype=float).reshape(n, 8),
        u=np.array(us, dtype=float).reshape(n, 2),
    )
