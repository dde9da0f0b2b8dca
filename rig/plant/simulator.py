"""The HIL plant simulator's per-tick work, shared by rig.simulate and the CAN plant node.

Each tick: ``sense`` quantises the current state into the six raw sensor
values the firmware reads; ``apply_raw`` (or ``apply_si``) holds the torque over
one RK4 step. Running the same object in the offline loop and behind the CAN
bus is what makes a lock-step CAN run bit-identical to ``rig.simulate``.
"""

__all__ = ["PAPER_X0", "PlantSim"]

from firmware_model.formats import PH_LSB_RAD, TH_LSB_RAD, THD_LSB_RAD_S, U_LSB_NM
from rig.plant.physics import DT, PlantParams, link_coeffs, rk4_link
from rig.plant.sensors import quantise

# Paper, section 4: (th1, th1', th2, th2') = (0, 0.1, 0, 0.1), every other state 0.
PAPER_X0 = (0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0)


class PlantSim:
    """Two-link plant with its sensor quantiser.

    Parameters
    ----------
    params : PlantParams
        Physical parameters (Table 1 by default).
    x0 : tuple of 8 floats
        Initial state, order ``rig.plant.physics.STATE_NAMES``.
    dt : float
        Step, s.
    """

    def __init__(
        self, params: PlantParams | None = None, x0: tuple[float, ...] = PAPER_X0, dt: float = DT
    ) -> None:
        self.params = params or PlantParams()
        p = self.params
        self.c1 = link_coeffs(p.b_eq, p.k_stiff, p.j_eq[0], p.j_link[0])
        self.c2 = link_coeffs(p.b_eq, p.k_stiff, p.j_eq[1], p.j_link[1])
        self.dt = dt
        self.x = tuple(float(v) for v in x0)
        if len(self.x) != 8:
            raise ValueError(f"x0 has {len(self.x)} values; the plant has 8 states")
        self.tick = 0
        self.sat_count = 0  # sensor values clipped by the quantiser

    def sense(self) -> tuple[int, int, int, int, int, int, bool, bool]:
        """Quantise the state: (th1, thd1, ph1, th2, thd2, ph2) raw, then per-link saturation."""
        th1, thd1, ph1, _, th2, thd2, ph2, _ = self.x
        r_th1, s_th1 = quantise(th1, TH_LSB_RAD)
        r_thd1, s_thd1 = quantise(thd1, THD_LSB_RAD_S)
        r_ph1, s_ph1 = quantise(ph1, PH_LSB_RAD)
        r_th2, s_th2 = quantise(th2, TH_LSB_RAD)
        r_thd2, s_thd2 = quantise(thd2, THD_LSB_RAD_S)
        r_ph2, s_ph2 = quantise(ph2, PH_LSB_RAD)
        sat1 = s_th1 or s_thd1 or s_ph1
        sat2 = s_th2 or s_thd2 or s_ph2
        self.sat_count += s_th1 + s_thd1 + s_ph1 + s_th2 + s_thd2 + s_ph2
        return r_th1, r_thd1, r_ph1, r_th2, r_thd2, r_ph2, sat1, sat2

    def apply_si(self, u1: float, u2: float) -> tuple[float, ...]:
        """Hold torques (N m) over one RK4 step; returns the new state."""
        th1, thd1, ph1, phd1, th2, thd2, ph2, phd2 = self.x
        self.x = (
            *rk4_link(self.c1, th1, thd1, ph1, phd1, u1, self.dt),
            *rk4_link(self.c2, th2, thd2, ph2, phd2, u2, self.dt),
        )
        self.tick += 1
        return self.x

    def apply_raw(self, u1_raw: int, u2_raw: int) -> tuple[float, ...]:
        """Hold raw Q15 torques (the firmware's output, or 0 for a disabled driver)."""
        return self.apply_si(u1_raw * U_LSB_NM, u2_raw * U_LSB_NM)
