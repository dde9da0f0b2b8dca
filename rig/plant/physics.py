"""Lumped-parameter two-link flexible manipulator (paper eqs. 1-2): pure physics.

Per link i, with joint angle th, link deflection ph and joint torque u::

    th'' = -(b/Je) th' + (k/Je) ph + u/Je
    ph'' =  (b/Je) th' - k (1/Je + 1/Jl) ph - u/Je

The two links are independent. The state vector is
``x = (th1, th1', ph1, ph1', th2, th2', ph2, ph2')`` in rad and rad/s, the
order of the trace columns. The torque is held constant over a step (zero-order
hold, as from a 1 kHz firmware timer) and the step is classical RK4 with an
explicit ``dt``.

The arithmetic is written once, in ``rk4_link``, on plain operators, so the
same code runs on Python floats (the scalar loop) and on numpy arrays (the
batch path) and gives bit-identical results.
"""

__all__ = [
    "DT",
    "STATE_NAMES",
    "LinkCoeffs",
    "PlantParams",
    "dynamics",
    "link_coeffs",
    "rk4_link",
    "rk4_step",
]

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

DT = 1e-3  # s: the 1 kHz control tick and the paper's RK4 step

STATE_NAMES = ("th1", "th1_dot", "ph1", "ph1_dot", "th2", "th2_dot", "ph2", "ph2_dot")


@dataclass(frozen=True)
class PlantParams:
    """Table 1 of the paper.

    Attributes
    ----------
    b_eq : float
        Equivalent viscous damping, N m s/rad.
    k_stiff : float
        Link stiffness, N m/rad (the paper's "6.4 pi Hz").
    j_eq : tuple of float
        Equivalent joint inertias, kg m^2.
    j_link : tuple of float
        Link inertias, kg m^2.
    """

    b_eq: float = 1.99
    k_stiff: float = 6.4 * math.pi
    j_eq: tuple[float, float] = (0.099, 0.092)
    j_link: tuple[float, float] = (0.00195, 0.00933)


@dataclass(frozen=True)
class LinkCoeffs:
    """The four coefficients of one link's accelerations (floats or arrays)."""

    b_je: Any  # b/Je, 1/s
    k_je: Any  # k/Je, 1/s^2
    inv_je: Any  # 1/Je, 1/(kg m^2)
    k_sum: Any  # k (1/Je + 1/Jl), 1/s^2


def link_coeffs(b_eq: Any, k_stiff: Any, j_eq: Any, j_link: Any) -> LinkCoeffs:
    """Coefficients of eqs. 1-2 for one link; arguments may be floats or arrays."""
    return LinkCoeffs(
        b_je=b_eq / j_eq,
        k_je=k_stiff / j_eq,
        inv_je=1.0 / j_eq,
        k_sum=k_stiff * (1.0 / j_eq + 1.0 / j_link),
    )


def _accel(c: LinkCoeffs, thd: Any, ph: Any, iu: Any) -> tuple[Any, Any]:
    bt = c.b_je * thd  # (b/Je) th'
    thdd = c.k_je * ph - bt + iu  # eq. 1
    phdd = bt - c.k_sum * ph - iu  # eq. 2
    return thdd, phdd


def rk4_link(
    c: LinkCoeffs, th: Any, thd: Any, ph: Any, phd: Any, u: Any, dt: float
) -> tuple[Any, Any, Any, Any]:
    """One classical RK4 step of one link with ``u`` held over the step.

    Parameters
    ----------
    c : LinkCoeffs
        This link's coefficients.
    th, thd, ph, phd : float or ndarray
        Joint angle (rad), rate (rad/s), deflection (rad), deflection rate (rad/s).
    u : float or ndarray
        Joint torque, N m, constant over the step.
    dt : float
        Step, s.

    Returns
    -------
    tuple
        The state after the step, same order and types.
    """
    # th never enters the accelerations, so only the stages of th', ph, ph' are formed.
    h2 = 0.5 * dt
    iu = c.inv_je * u  # u/Je, the same in all four stages (zero-order hold)
    a1, b1 = _accel(c, thd, ph, iu)
    thd_2 = thd + h2 * a1
    ph_2 = ph + h2 * phd
    phd_2 = phd + h2 * b1
    a2, b2 = _accel(c, thd_2, ph_2, iu)
    thd_3 = thd + h2 * a2
    ph_3 = ph + h2 * phd_2
    phd_3 = phd + h2 * b2
    a3, b3 = _accel(c, thd_3, ph_3, iu)
    thd_4 = thd + dt * a3
    ph_4 = ph + dt * phd_3
    phd_4 = phd + dt * b3
    a4, b4 = _accel(c, thd_4, ph_4, iu)
    h6 = dt / 6.0
    th_n = th + h6 * (thd + 2.0 * (thd_2 + thd_3) + thd_4)
    thd_n = thd + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    ph_n = ph + h6 * (phd + 2.0 * (phd_2 + phd_3) + phd_4)
    phd_n = phd + h6 * (b1 + 2.0 * (b2 + b3) + b4)
    return th_n, thd_n, ph_n, phd_n


def _coeffs(params: PlantParams) -> tuple[LinkCoeffs, LinkCoeffs]:
    return (
        link_coeffs(params.b_eq, params.k_stiff, params.j_eq[0], params.j_link[0]),
        link_coeffs(params.b_eq, params.k_stiff, params.j_eq[1], params.j_link[1]),
    )


def dynamics(t: float, x: np.ndarray, u: np.ndarray, params: PlantParams) -> np.ndarray:
    """State derivative ``dx/dt = f(t, x, u, params)`` (time-invariant).

    Parameters
    ----------
    t : float
        Time, s (unused: the plant is time-invariant).
    x : ndarray, shape (8,) or (8, N)
        State, order STATE_NAMES, rad and rad/s.
    u : ndarray, shape (2,) or (2, N)
        Joint torques, N m.
    params : PlantParams
        Physical parameters.

    Returns
    -------
    ndarray, same shape as x
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    c1, c2 = _coeffs(params)
    a1, b1 = _accel(c1, x[1], x[2], c1.inv_je * u[0])
    a2, b2 = _accel(c2, x[5], x[6], c2.inv_je * u[1])
    return np.stack([x[1], a1, x[3], b1, x[5], a2, x[7], b2])


def rk4_step(x: np.ndarray, u: np.ndarray, dt: float, params: PlantParams) -> np.ndarray:
    """One RK4 step of the whole plant with ``u`` held (zero-order hold).

    Parameters and shapes as in ``dynamics``; returns the state after ``dt`` s.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    c1, c2 = _coeffs(params)
    l1 = rk4_link(c1, x[0], x[1], x[2], x[3], u[0], dt)
    l2 = rk4_link(c2, x[4], x[5], x[6], x[7], u[1], dt)
    return np.stack([*l1, *l2])
