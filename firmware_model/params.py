"""Controller parameters in SI units, with the paper's values as defaults.

These floats exist offline only: ``smc_init_q15`` turns them into the Q15
coefficient struct that the firmware carries, and ``smc_init_f64`` into the
float reference.
"""

__all__ = ["PAPER_PARAMS", "SmcParamError", "SmcParams"]

import math
from dataclasses import dataclass


class SmcParamError(ValueError):
    """A parameter set the controller cannot represent; the message says why and what to do."""


@dataclass(frozen=True)
class SmcParams:
    """Sliding-mode controller parameters (paper eqs. 5-8, Table 1).

    Attributes
    ----------
    zeta : float
        Sliding-surface slope in ``S = th' + zeta * th``, 1/s (paper: 0.1).
    k_sw : float
        Switching gain K, N m (paper: 0.01).
    b_eq : float
        Equivalent viscous damping, N m s/rad (Table 1: 1.99).
    k_stiff : float
        Link stiffness, N m/rad (Table 1 prints "6.4 pi Hz"; used as N m/rad).
    j_eq : tuple of float
        Equivalent joint inertia of links 1 and 2, kg m^2 (0.099, 0.092).
    u_max : float
        Actuator limit, N m; the torque command saturates at +-u_max.
    phi : float or None
        Boundary-layer width in rad/s: ``sat(S / phi)`` replaces ``sgn(S)``.
        None (the default, as in the paper) switches on the sign of S.
    """

    zeta: float = 0.1
    k_sw: float = 0.01
    b_eq: float = 1.99
    k_stiff: float = 6.4 * math.pi
    j_eq: tuple[float, float] = (0.099, 0.092)
    u_max: float = 0.5
    phi: float | None = None

    def check(self) -> None:
        """Raise SmcParamError unless every value is finite and physically meaningful."""
        values = {
            "zeta": self.zeta,
            "k_sw": self.k_sw,
            "b_eq": self.b_eq,
            "k_stiff": self.k_stiff,
            "j_eq[0]": self.j_eq[0],
            "j_eq[1]": self.j_eq[1],
            "u_max": self.u_max,
        }
        if self.phi is not None:
            values["phi"] = self.phi
        for name, value in values.items():
            if not math.isfinite(value):
                raise SmcParamError(f"{name} = {value}: must be a finite number")
        positive = ("zeta", "k_sw", "j_eq[0]", "j_eq[1]", "u_max", "phi")
        for name in positive:
            if name in values and values[name] <= 0:
                raise SmcParamError(f"{name} = {values[name]:g}: must be > 0")
        for name in ("b_eq", "k_stiff"):
            if values[name] < 0:
                raise SmcParamError(f"{name} = {values[name]:g}: must be >= 0")


PAPER_PARAMS = SmcParams()
