"""Float64 reference of the sliding-mode controller (paper eqs. 5-8).

Same law, names and outputs as ``smc_q15`` with an ``_f64`` suffix, on SI
values, with no quantisation. It is the paper's set-up and the yardstick the
Q15 step is bounded against.
"""

__all__ = ["SmcF64", "smc_init_f64", "smc_law_f64", "smc_reset_f64", "smc_step_f64"]

from dataclasses import dataclass

from firmware_model.params import SmcParams


@dataclass(slots=True)
class SmcF64:
    """Float controller instance: parameters plus run state."""

    p: SmcParams
    ticks: int = 0
    sat_count: int = 0


def smc_init_f64(p: SmcParams) -> SmcF64:
    """Build the float instance (validates the parameters like smc_init_q15)."""
    p.check()
    return SmcF64(p=p)


def smc_reset_f64(s: SmcF64) -> None:
    """Clear the run state."""
    s.ticks = 0
    s.sat_count = 0


def smc_law_f64(
    p: SmcParams, j_eq: float, th: float, thd: float, ph: float
) -> tuple[float, int, float, float]:
    """One link of the law in float64.

    Parameters
    ----------
    p : SmcParams
        Controller parameters.
    j_eq : float
        This link's equivalent inertia, kg m^2.
    th, thd, ph : float
        Joint angle (rad), joint rate (rad/s), link deflection (rad).

    Returns
    -------
    (u, sgn_s, s, acc)
        Torque after the actuator limit (N m), sign of S, S (rad/s) and the
        torque before the limit (N m).
    """
    s = thd + p.zeta * th  # rad/s
    sgn_s = (s > 0.0) - (s < 0.0)
    if p.phi is not None:
        sw = min(max(s / p.phi, -1.0), 1.0)
    else:
        sw = float(sgn_s)
    acc = p.b_eq * thd - p.k_stiff * ph - j_eq * p.zeta * thd - p.k_sw * sw  # N m, eq. 7
    u = min(max(acc, -p.u_max), p.u_max)
    return u, sgn_s, s, acc


def smc_step_f64(
    s: SmcF64, th1: float, thd1: float, ph1: float, th2: float, thd2: float, ph2: float
) -> tuple[float, float, int, int, int, int]:
    """One tick of both links in SI units; outputs as smc_step_q15 (torques in N m)."""
    p = s.p
    u1, sgn1, _, acc1 = smc_law_f64(p, p.j_eq[0], th1, thd1, ph1)
    u2, sgn2, _, acc2 = smc_law_f64(p, p.j_eq[1], th2, thd2, ph2)
    sat1 = 1 if acc1 != u1 else 0
    sat2 = 1 if acc2 != u2 else 0
    s.ticks += 1
    if sat1 | sat2:
        s.sat_count += 1
    return u1, u2, sat1, sat2, sgn1, sgn2
