"""Corner and range tables shared by the vector exporter and the tests (one place each).

* `PARAM_RANGES`: the supported controller parameter ranges (docs/system.md, "Q formats")
  that the property tests and the random vectors draw from;
* `param_sets`: those ranges as a hypothesis strategy of `SmcParams`;
* `extreme_link`: a coefficient set at the extremes `smc_init_q15` allows,
  the torque shifts at their minimum (``15 - ACC_SHIFT_MAX``) and the actuator
  limit at 32767 LSB; `ZETA_SHIFTS` and `BL_RSHIFT_MAX` name the other extremes.
"""

__all__ = ["BL_RSHIFT_MAX", "PARAM_RANGES", "ZETA_SHIFTS", "extreme_link", "param_sets"]

from typing import Any

from firmware_model import smc_q15
from firmware_model.params import SmcParams
from firmware_model.q15 import INT16_MAX
from firmware_model.smc_q15 import SmcLinkQ15

# Parameter -> (low, high), SI units. j_eq: each link's; phi: when the boundary layer is on.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "zeta": (0.01, 50.0),  # 1/s
    "k_sw": (1e-3, 0.25),  # N m
    "b_eq": (0.0, 10.0),  # N m s/rad
    "k_stiff": (0.0, 200.0),  # N m/rad
    "j_eq": (0.005, 1.0),  # kg m^2
    "u_max": (0.3, 0.99),  # N m
    "phi": (1e-3, 1.0),  # rad/s
}

ACC_RSHIFT_MIN = 15 - smc_q15.ACC_SHIFT_MAX  # 1: the largest torque-term gain
# (zeta_lshift, zeta_rshift) at the largest, unit and smallest surface gain.
ZETA_SHIFTS = ((smc_q15.ZETA_SHIFT_MAX, 0), (0, 0), (0, -smc_q15.ZETA_SHIFT_MIN))
BL_RSHIFT_MAX = 15 - smc_q15.BL_SHIFT_MIN  # 62: the narrowest boundary-layer gain


def extreme_link(
    thd_fract: int,
    ph_fract: int,
    zeta_fract: int,
    zeta_shifts: tuple[int, int],
    k_sw: int,
    bl: tuple[int, int] = (0, 0),
) -> SmcLinkQ15:
    """A link with the largest torque-term gains and u_lim = 32767; ``bl`` is
    (bl_fract, bl_rshift)."""
    return SmcLinkQ15(
        thd_fract=thd_fract,
        thd_rshift=ACC_RSHIFT_MIN,
        ph_fract=ph_fract,
        ph_rshift=ACC_RSHIFT_MIN,
        zeta_fract=zeta_fract,
        zeta_lshift=zeta_shifts[0],
        zeta_rshift=zeta_shifts[1],
        k_sw=k_sw,
        u_lim=INT16_MAX,
        bl_fract=bl[0],
        bl_rshift=bl[1],
    )


def param_sets(phi: bool) -> Any:
    """A hypothesis strategy of `SmcParams` over `PARAM_RANGES`; ``phi``: the boundary
    layer is drawn too (on or off), else off."""
    from hypothesis import strategies as st  # a test extra: the exporter never imports it

    def f(name: str) -> Any:
        return st.floats(*PARAM_RANGES[name])

    return st.builds(
        SmcParams,
        zeta=f("zeta"),
        k_sw=f("k_sw"),
        b_eq=f("b_eq"),
        k_stiff=f("k_stiff"),
        j_eq=st.tuples(f("j_eq"), f("j_eq")),
        u_max=f("u_max"),
        phi=st.none() | f("phi") if phi else st.none(),
    )
