"""Derived bounds on the Q15 step's error against the float law (docs/system.md, "Derived bounds").

One tick (per link, in torque LSB, U_LSB = U_FS/32768). Write each gain as the
true ``G`` and the quantised ``Gq = fract * 2**(shift-15)``:
``G1 = (b - Je zeta) THD_FS/U_FS``, ``G2 = k PH_FS/U_FS``, ``G3 = zeta TH_FS/THD_FS``,
``Kq = round(K/U_LSB)``, ``Lq = round(u_max/U_LSB)``. On the same raw inputs
(th, thd, ph), the Q15 torque and the f64 law on the dequantised inputs differ by

    |u_q - u_f| <= |thd| |G1q - G1| + 1          rate term: coefficient + floor
                 + |ph| |G2q - G2| + 1            deflection term: coefficient + floor
                 + |Kq - K/U_LSB|                 switching gain (sgn mode: exact product)
                 + |Lq - u_max/U_LSB|             actuator limit (clip is 1-Lipschitz)
                 + 1e-6                           float64 rounding of the reference

whenever sgn(S) agrees. The Q15 surface (in thd LSB) differs from the float
one by at most ``e_S = |th| |G3q - G3| + 2**-15`` (the floor of its right
shift), so the signs agree wherever ``|S_f| > e_S``; inside that band the sign
may differ and the torque may differ by up to ``2 Kq`` more. With the
boundary layer the switching term's error is bounded the same way (below).

Closed loop (per link, SI units). Substituting the law into eq. 1 gives, with
``a = K/Je`` the switching authority, ``S' = -a sgn(sigma_n) + d(t)`` where
``sigma_n`` is the controller's S at tick n and ``d`` gathers everything that
the equivalent control fails to cancel:

* quantisation, ``D_q = |b/Je - zeta| THD_LSB/2 + (k/Je) PH_LSB/2 + E U_LSB/Je``
  (sensor rounding leaks through the cancelling terms; E is the one-tick
  bound above, its largest value over the run);
* the zero-order hold, ``D_zoh = |b/Je - zeta| max|th''| dt + (k/Je) max|ph'| dt``
  (the torque is computed at t_n and held while th' and ph move), taken from
  the observed extremes of both runs; it applies to the float loop too.

Both loops start from the same S0 and, while S keeps its sign, their S move
at slopes differing by at most ``D = D_q + 2 D_zoh``: ``|dS| <= D t``. Each
reaches its chattering band within ``T_r = |S0| / (a - D_q - D_zoh) + dt``
(the bound needs ``a > D_q + D_zoh``) and stays in it: ``|S_f| <= B_f =
(a + D_zoh) dt`` and ``|S_q| <= B_q = e_S + (a + D_q + D_zoh) dt`` with
``e_S`` the surface measurement error (sensor rounding plus the Q15 surface
error). Hence for all t::

    |dS(t)|  <= B_S(t) = D min(t, T_r) + 2 (B_f + B_q)
    |dth(t)| <= int_0^t exp(-zeta (t - s)) B_S(s) ds       (th' = -zeta th + S)
    |dth'(t)| <= B_S(t) + zeta |dth(t)|

The bound assumes neither loop saturates its actuator or sensors (the
equivalent control then no longer cancels the plant). The deflection is not
bounded: with the law substituted, eq. 2 becomes ``ph'' = -(k/Jl) ph + zeta th'
+ (K/Je) sgn(S)``, an undamped oscillator driven by the switching, so two
switching sequences that differ at a few ticks can leave different residual
oscillations of any phase.
"""

__all__ = [
    "FLOAT_EPS_LSB",
    "LinkBound",
    "closed_loop_bound",
    "sign_band",
    "tick_bound",
    "trajectory_bound",
]

import math
from dataclasses import dataclass

import numpy as np

from firmware_model import formats
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import SmcLinkQ15, smc_init_q15
from rig.analysis.trace import Trace
from rig.plant.physics import PlantParams

FLOAT_EPS_LSB = 1e-6  # float64 rounding of the reference law, in torque LSB (it is ~1e-9)


def _gq(fract: int, rshift: int) -> float:
    """The gain a (fract, right shift) pair realises on raw values."""
    return fract * 2.0**-rshift


def tick_bound(c: SmcLinkQ15, p: SmcParams, j_eq: float, th: int, thd: int, ph: int) -> float:
    """One-tick |u_q - u_f| bound in torque LSB, valid where sgn(S) agrees.

    Parameters
    ----------
    c : SmcLinkQ15
        The link's Q15 coefficients.
    p : SmcParams
        The float parameters they came from.
    j_eq : float
        The link's equivalent inertia, kg m^2.
    th, thd, ph : int
        Raw inputs (int16).
    """
    g1 = (p.b_eq - j_eq * p.zeta) * formats.THD_FS_RAD_S / formats.U_FS_NM
    g2 = p.k_stiff * formats.PH_FS_RAD / formats.U_FS_NM
    e = abs(thd) * abs(_gq(c.thd_fract, c.thd_rshift) - g1) + 1.0
    e += abs(ph) * abs(_gq(c.ph_fract, c.ph_rshift) - g2) + 1.0
    e += abs(c.k_sw - p.k_sw / formats.U_LSB_NM)
    e += abs(c.u_lim - p.u_max / formats.U_LSB_NM)
    if p.phi is not None:
        e += _bl_bound(c, p, th, thd) + 1.0
    return float(e + FLOAT_EPS_LSB)


def sign_band(c: SmcLinkQ15, p: SmcParams, th: int) -> float:
    """Half-width e_S (in thd LSB) of the band of S where the Q15 sign may differ."""
    g3 = p.zeta * formats.TH_FS_RAD / formats.THD_FS_RAD_S
    g3q = c.zeta_fract * 2.0 ** (c.zeta_lshift - c.zeta_rshift - 15)
    floor_err = 2.0**-15 if c.zeta_rshift > 0 else 0.0
    return float(abs(th) * abs(g3q - g3) + floor_err)


def _bl_bound(c: SmcLinkQ15, p: SmcParams, th: int, thd: int) -> float:
    """Extra torque error (LSB) of the boundary-layer switching term.

    sw_f = clip(S_f THD_FS/phi, +-32768) and sw_q = clip(floor(S_q 2**15 G4q), +-32768)
    in Q15; clip is 1-Lipschitz, so |sw_q - sw_f| <= |S_q - S_f| THD_FS/phi
    + |S_q| 2**15 |G4q - G4| + 1, and k_term = floor(Kq sw_q / 2**15) adds
    Kq |dsw| / 2**15 + 1 (the floor; the +1 is added by the caller).
    """
    g3 = p.zeta * formats.TH_FS_RAD / formats.THD_FS_RAD_S
    assert p.phi is not None
    g4 = formats.THD_FS_RAD_S / (p.phi * 32768.0)
    g4q = c.bl_fract * 2.0 ** (-c.bl_rshift)
    s_q = abs(thd) + abs(th) * abs(g3) * 1.001 + 1.0  # |S_q| in thd LSB, generously
    dsw = sign_band(c, p, th) * formats.THD_FS_RAD_S / p.phi
    dsw += s_q * 32768.0 * abs(g4q - g4) + 1.0
    return float(c.k_sw * dsw / 32768.0)


@dataclass(frozen=True)
class LinkBound:
    """Closed-loop bound of one link, arrays over the trace's ticks."""

    d_q: float
    d_zoh: float
    t_reach: float
    b_f: float
    b_q: float
    s: np.ndarray
    th: np.ndarray
    thd: np.ndarray

    @property
    def valid(self) -> bool:
        return math.isfinite(self.t_reach)


def closed_loop_bound(
    c: SmcLinkQ15,
    p: SmcParams,
    j_eq: float,
    k_stiff: float,
    b_eq: float,
    s0: float,
    e_max_lsb: float,
    e_s_lsb: float,
    thdd_abs_max: float,
    phd_abs_max: float,
    n: int,
    dt: float,
) -> LinkBound:
    """Evaluate the closed-loop bound of the module docstring on n ticks.

    Parameters
    ----------
    c, p, j_eq : the link's coefficients, parameters and inertia (kg m^2).
    k_stiff, b_eq : plant stiffness (N m/rad) and damping (N m s/rad): the same
        plant the controller was designed for.
    s0 : float
        Initial S = th'(0) + zeta th(0), rad/s.
    e_max_lsb : float
        Largest one-tick torque bound E over the run, torque LSB.
    e_s_lsb : float
        Largest Q15 surface error e_S over the run, thd LSB.
    thdd_abs_max, phd_abs_max : float
        Observed max |th''| (rad/s^2) and |ph'| (rad/s) over both runs.
    n, dt : ticks and tick length (s); row i of the result is t = (i + 1) dt.
    """
    a = p.k_sw / j_eq
    cb = abs(b_eq / j_eq - p.zeta)
    d_q = cb * formats.THD_LSB_RAD_S / 2 + (k_stiff / j_eq) * formats.PH_LSB_RAD / 2
    d_q += e_max_lsb * formats.U_LSB_NM / j_eq
    d_zoh = cb * thdd_abs_max * dt + (k_stiff / j_eq) * phd_abs_max * dt
    margin = a - d_q - d_zoh
    t_reach = abs(s0) / margin + dt if margin > 0 else math.inf
    eps_s = formats.THD_LSB_RAD_S / 2 + p.zeta * formats.TH_LSB_RAD / 2
    eps_s += e_s_lsb * formats.THD_LSB_RAD_S
    b_f = (a + d_zoh) * dt
    b_q = eps_s + (a + d_q + d_zoh) * dt
    t = (np.arange(n) + 1) * dt
    d = d_q + 2 * d_zoh
    b_s = d * np.minimum(t, t_reach) + 2 * (b_f + b_q)
    # dth_{i} <= sum over earlier ticks of exp(-zeta (t - s)) B_S(s) ds, with B_S taken at the
    # end of each tick (B_S is non-decreasing) and the kernel at its largest, so the sum is
    # an upper bound of the integral.
    decay = math.exp(-p.zeta * dt)
    th_b = np.empty(n)
    acc = 0.0
    for i in range(n):
        acc = acc * decay + b_s[i] * dt
        th_b[i] = acc
    return LinkBound(d_q, d_zoh, t_reach, b_f, b_q, s=b_s, th=th_b, thd=b_s + p.zeta * th_b)


def _accel_extremes(
    x: np.ndarray, u: np.ndarray, b: float, k: float, je: float, jl: float, base: int, link: int
) -> tuple[float, float]:
    thd, ph, phd = x[:, base + 1], x[:, base + 2], x[:, base + 3]
    # th'' at both ends of every step, with the torque held during it.
    thdd_end = -(b / je) * thd + (k / je) * ph + u[:, link] / je
    thd0, ph0 = np.r_[thd[:1], thd[:-1]], np.r_[ph[:1], ph[:-1]]
    thdd_start = -(b / je) * thd0 + (k / je) * ph0 + u[:, link] / je
    return float(max(np.abs(thdd_end).max(), np.abs(thdd_start).max())), float(np.abs(phd).max())


# Sampled extremes of th'' and ph' stand for the true ones inside each step: ph' is a
# 16-23 Hz oscillation sampled at 1 kHz (sampled peaks within 0.5 % of the true ones) and
# th'' moves by D_zoh-sized amounts within a step; 10 % covers both.
EXTREME_MARGIN = 1.1


def trajectory_bound(
    p: SmcParams,
    plant: PlantParams,
    x0: tuple[float, ...],
    q: Trace,
    f: Trace,
) -> tuple[LinkBound, LinkBound]:
    """The closed-loop bound for a q15 and an f64 trace of the same plant, p and x0."""
    s = smc_init_q15(p)
    assert q.raw is not None
    out = []
    for link, c, base in ((0, s.link1, 0), (1, s.link2, 4)):
        rb = 3 * link
        th_r, thd_r, ph_r = q.raw[:, rb], q.raw[:, rb + 1], q.raw[:, rb + 2]
        je, jl = p.j_eq[link], plant.j_link[link]
        e_max = max(
            tick_bound(c, p, je, int(abs(th_r).max()), int(abs(thd_r).max()), int(abs(ph_r).max())),
            0.0,
        )
        e_s = sign_band(c, p, int(abs(th_r).max()))
        ext = [
            _accel_extremes(t.x, t.u, plant.b_eq, plant.k_stiff, je, jl, base, link) for t in (q, f)
        ]
        thdd_max = EXTREME_MARGIN * max(e[0] for e in ext)
        phd_max = EXTREME_MARGIN * max(e[1] for e in ext)
        s0 = x0[base + 1] + p.zeta * x0[base]
        out.append(
            closed_loop_bound(
                c,
                p,
                je,
                plant.k_stiff,
                plant.b_eq,
                s0,
                e_max,
                e_s,
                thdd_max,
                phd_max,
                q.ticks,
                q.dt,
            )
        )
    return out[0], out[1]
