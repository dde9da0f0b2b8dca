"""Fixed-point sliding-mode controller, one step per 1 kHz tick (Q15).

Control law, per link (paper eqs. 5-8, with the sliding surface of eqs. 4,
5, 10 and the Lyapunov proof; eq. 3 prints ``S = th + zeta th'``, a typo,
since only ``S = th' + zeta th`` gives ``S' = th'' + zeta th'`` as eq. 4
uses)::

    S = th' + zeta * th
    u = b * th' - k * ph - Je * zeta * th' - K * sgn(S)       sgn(0) = 0
      = c_thd * th' - k * ph - K * sw,   c_thd = b - Je * zeta
    u = sat(u, +-u_max)

``sw`` is ``sgn(S)``, or ``sat(S / phi, +-1)`` when the optional boundary
layer is on.

Fixed-point realisation (raw values are Q15 of the full scales in
``formats``; every coefficient is a Q15 fraction and a power-of-two shift,
``g = fract * 2**(shift - 15)``, normalised so ``|fract|`` is in
[16384, 32767]; one line of Python is one line of the C twin)::

    s_zeta = (th * zeta_fract * 2**zeta_lshift) >> zeta_rshift   q63, Q15 below thd LSB
    s_acc  = thd * 2**15 + s_zeta                                q63, same
    sgn_s  = sgn(s_acc)
    sw     = clip((s_acc * bl_fract) >> bl_rshift, +-32768)      q31, Q15 (1.0 = 32768)
    k_term = (k_sw * sw) >> 15            or  k_sw * sgn_s       q31, U raw
    t_thd  = (thd * thd_fract) >> thd_rshift                     q31, U raw
    t_ph   = (ph * ph_fract) >> ph_rshift                        q31, U raw
    acc    = t_thd - t_ph - k_term                               q31, U raw
    u      = clip(acc, -u_lim, u_lim)                            q15, U raw

Scaling and overflow (inputs are any int16; the init guarantees every shift
below, and a test drives every intermediate to its extreme):

* ``t_thd``, ``t_ph``: the 2.30 product is at most 2**30 in magnitude and the
  right shift is at least 1 (gain shift <= 14), so each term is at most 2**29;
  ``acc`` is below 2**29 + 2**29 + 2**15 < 2**31: int32 never overflows.
* ``s_zeta`` is at most 2**30 * 2**14 = 2**44, ``s_acc`` below 2**45; the
  boundary-layer product below 2**60: int64 never overflows.
* ``k_term``: ``|k_sw * sw| <= 32767 * 32768 < 2**30``.
* Products floor (arithmetic right shift); the only narrowing is the final
  clip to the actuator limit, which sets the saturation flag.
"""

__all__ = [
    "ACC_SHIFT_MAX",
    "LAW_INTERMEDIATES",
    "SmcLawOutQ15",
    "SmcLinkQ15",
    "SmcOutQ15",
    "SmcQ15",
    "fract_shift",
    "smc_init_q15",
    "smc_law_q15",
    "smc_reset_q15",
    "smc_step_q15",
]

import math
from dataclasses import dataclass, fields
from typing import Any

from firmware_model import formats
from firmware_model.params import SmcParamError, SmcParams
from firmware_model.q15 import INT16_MAX, clip, clip_q63, round_to_int, sign

# Largest gain exponent a torque term may have: keeps t_thd, t_ph < 2**29, acc < 2**31.
ACC_SHIFT_MAX = 14
# Smallest gain exponent: a right shift of 30 is the most a 2.30 product can take in C.
ACC_SHIFT_MIN = -15
# The surface gain zeta TH_FS/THD_FS: 2**14 keeps s_zeta below 2**44; below 2**-15 the
# surface term would vanish under the 2**-15 LSB of s_acc for every int16 angle.
ZETA_SHIFT_MAX = 14
ZETA_SHIFT_MIN = -15
# Boundary-layer gain THD_FS / (phi * 32768): right shift 15 - shift must be in 0..62.
BL_SHIFT_MAX = 15
BL_SHIFT_MIN = -47

SW_ONE = 32768  # sw at saturation: +1.0 in Q15 held in an int32


@dataclass(slots=True)
class SmcLinkQ15:
    """Precomputed coefficients for one link (C: ``smc_link_q15_t``).

    Fields hold ints in the firmware; the batch path stores numpy arrays of
    the same fields, one element per instance.
    """

    thd_fract: Any  # q15_t, (b - Je zeta) THD_FS/U_FS / 2**(15 - thd_rshift)
    thd_rshift: Any  # uint8_t, 1..30
    ph_fract: Any  # q15_t, k PH_FS/U_FS / 2**(15 - ph_rshift)
    ph_rshift: Any  # uint8_t, 1..30
    zeta_fract: Any  # q15_t, zeta TH_FS/THD_FS / 2**(zeta_lshift - zeta_rshift)
    zeta_lshift: Any  # uint8_t, 0..14
    zeta_rshift: Any  # uint8_t, 0..15 (one of the two shifts is 0)
    k_sw: Any  # q15_t, U raw: switching gain K
    u_lim: Any  # q15_t, U raw: actuator limit, 1..32767
    bl_fract: Any  # q15_t, THD_FS/(phi 32768) / 2**(15 - bl_rshift); 0 when off
    bl_rshift: Any  # uint8_t, 0..62


@dataclass(slots=True)
class SmcQ15:
    """Controller instance (C: ``smc_q15_t``): coefficients plus run state."""

    link1: SmcLinkQ15
    link2: SmcLinkQ15
    boundary: bool  # bool: sat(S/phi) instead of sgn(S)
    ticks: int = 0  # uint32_t: steps since reset (wraps)
    sat_count: int = 0  # uint16_t: steps with a saturated output (saturating)


@dataclass(slots=True, init=False)
class SmcLawOutQ15:
    """What ``smc_law_q15`` returns: u, sgn(S), every intermediate (C: ``smc_law_out_q15_t``).

    Built empty and filled one field per line, as the C fills ``*r`` (no
    ``__init__``: that keeps the step as fast as the tuple it replaces).
    Ints in the firmware, numpy arrays on the batch path.
    """

    u: Any  # q15_t, U raw, within +-u_lim: the torque
    sgn_s: Any  # int32_t, -1, 0, +1: sign of S
    s_zeta: Any  # q63_t, S raw * 2**15: the surface's angle term
    s_acc: Any  # q63_t, S raw * 2**15: the surface
    sw: Any  # q31_t, Q15 (1.0 = 32768): switching function
    k_term: Any  # q31_t, U raw: switching torque
    t_thd: Any  # q31_t, U raw: rate torque
    t_ph: Any  # q31_t, U raw: deflection torque
    acc: Any  # q31_t, U raw: torque before the actuator limit


@dataclass(slots=True, init=False)
class SmcOutQ15:
    """What ``smc_step_q15`` returns (C: ``smc_out_q15_t``), filled like ``SmcLawOutQ15``."""

    u1: int  # q15_t, U raw: link 1 torque
    u2: int  # q15_t, U raw: link 2 torque
    sat1: int  # uint8_t, 0/1: link 1 clipped to the actuator limit
    sat2: int  # uint8_t, 0/1: link 2 clipped to the actuator limit
    sgn1: int  # int8_t, -1, 0, +1: sign of S, link 1
    sgn2: int  # int8_t, -1, 0, +1: sign of S, link 2
    s1: int  # q31_t, THD raw: link 1 surface S (s_acc >> 15, floor)
    s2: int  # q31_t, THD raw: link 2 surface S
    u_eq1: int  # q31_t, U raw: link 1 equivalent torque t_thd - t_ph
    u_eq2: int  # q31_t, U raw: link 2 equivalent torque
    u_sw1: int  # q31_t, U raw: link 1 switching torque -k_term
    u_sw2: int  # q31_t, U raw: link 2 switching torque


# Names of SmcLawOutQ15's fields, in order (range instrumentation reads them).
LAW_INTERMEDIATES = tuple(f.name for f in fields(SmcLawOutQ15))


def fract_shift(gain: float, name: str, shift_min: int, shift_max: int) -> tuple[int, int]:
    """Split ``gain`` into a Q15 fraction and an exponent: ``gain ~ fract * 2**(shift - 15)``.

    ``|fract|`` is normalised to [16384, 32767] (or exactly -32768), so the
    relative quantisation error is at most 2**-15. Raises SmcParamError when
    the exponent leaves [shift_min, shift_max].
    """
    if gain == 0.0:
        return 0, 0
    _, shift = math.frexp(abs(gain))  # |gain| = m * 2**shift, 0.5 <= m < 1
    fract = round_to_int(gain / 2.0**shift * 32768.0)
    if fract == 32768:  # m rounded up to 1.0: renormalise
        shift += 1
        fract = 16384
    if shift > shift_max:
        raise SmcParamError(
            f"{name} = {gain:.6g} is too large for the Q15 step (needs 2**{shift}, "
            f"at most 2**{shift_max}): reduce the gain or raise the signal full scale"
        )
    if shift < shift_min:
        raise SmcParamError(
            f"{name} = {gain:.6g} is too small for the Q15 step (needs 2**{shift}, "
            f"at least 2**{shift_min}): raise the gain or lower the signal full scale"
        )
    return fract, shift


def _init_link(p: SmcParams, j_eq: float, link: int) -> SmcLinkQ15:
    c_thd = p.b_eq - j_eq * p.zeta  # N m s/rad
    thd_fract, thd_shift = fract_shift(
        c_thd * formats.THD_FS_RAD_S / formats.U_FS_NM,
        f"link {link} rate gain (b - Je zeta) THD_FS/U_FS",
        ACC_SHIFT_MIN,
        ACC_SHIFT_MAX,
    )
    ph_fract, ph_shift = fract_shift(
        p.k_stiff * formats.PH_FS_RAD / formats.U_FS_NM,
        "deflection gain k PH_FS/U_FS",
        ACC_SHIFT_MIN,
        ACC_SHIFT_MAX,
    )
    zeta_fract, zeta_shift = fract_shift(
        p.zeta * formats.TH_FS_RAD / formats.THD_FS_RAD_S,
        "surface gain zeta TH_FS/THD_FS",
        ZETA_SHIFT_MIN,
        ZETA_SHIFT_MAX,
    )
    k_sw = round_to_int(p.k_sw / formats.U_LSB_NM)
    u_lim = round_to_int(p.u_max / formats.U_LSB_NM)
    if u_lim > INT16_MAX:
        raise SmcParamError(
            f"u_max = {p.u_max:g} N m exceeds the torque full scale "
            f"{formats.U_FS_NM * INT16_MAX / 32768:g} N m: lower u_max or raise U_FS_NM"
        )
    if u_lim < 1:
        raise SmcParamError(
            f"u_max = {p.u_max:g} N m rounds to 0 LSB (LSB {formats.U_LSB_NM:g} N m): raise it"
        )
    if k_sw < 1:
        raise SmcParamError(
            f"k_sw = {p.k_sw:g} N m rounds to 0 LSB (LSB {formats.U_LSB_NM:g} N m): raise it"
        )
    if k_sw > INT16_MAX:
        raise SmcParamError(
            f"k_sw = {p.k_sw:g} N m exceeds the torque full scale: lower it or raise U_FS_NM"
        )
    bl_fract, bl_shift = 0, 15
    if p.phi is not None:
        bl_fract, bl_shift = fract_shift(
            formats.THD_FS_RAD_S / (p.phi * 32768.0),
            "boundary-layer gain THD_FS/(phi 32768)",
            BL_SHIFT_MIN,
            BL_SHIFT_MAX,
        )
    return SmcLinkQ15(
        thd_fract=thd_fract,
        thd_rshift=15 - thd_shift,
        ph_fract=ph_fract,
        ph_rshift=15 - ph_shift,
        zeta_fract=zeta_fract,
        zeta_lshift=max(zeta_shift, 0),
        zeta_rshift=max(-zeta_shift, 0),
        k_sw=k_sw,
        u_lim=u_lim,
        bl_fract=bl_fract,
        bl_rshift=15 - bl_shift,
    )


def smc_init_q15(p: SmcParams) -> SmcQ15:
    """Build the Q15 instance from SI parameters (offline; floats allowed here).

    Raises
    ------
    SmcParamError
        With a one-line message naming the parameter and the fix, for any set
        the step cannot represent: non-finite or non-positive values, a gain
        whose exponent leaves the overflow-free range, K or u_max that round
        to 0 LSB or exceed the torque full scale.
    """
    p.check()
    return SmcQ15(
        link1=_init_link(p, p.j_eq[0], 1),
        link2=_init_link(p, p.j_eq[1], 2),
        boundary=p.phi is not None,
    )


def smc_reset_q15(s: SmcQ15) -> None:
    """Clear the run state; coefficients are kept."""
    s.ticks = 0
    s.sat_count = 0


class _IntOps:
    """Scalar ops for smc_law_q15 (the batch path passes numpy equivalents)."""

    sign = staticmethod(sign)
    clip = staticmethod(clip)
    clip_q63 = staticmethod(clip_q63)


def smc_law_q15(
    c: SmcLinkQ15, boundary: bool, th: Any, thd: Any, ph: Any, ops: Any = _IntOps
) -> SmcLawOutQ15:
    """One link of the law on raw Q15 sensor values (the single source of truth).

    Parameters
    ----------
    c : SmcLinkQ15
        Coefficients (ints, or numpy arrays for the batch path).
    boundary : bool
        Use ``sat(S/phi)`` instead of ``sgn(S)``.
    th, thd, ph : int
        Joint angle, joint rate, link deflection: int16, Q15 of TH_FS_RAD,
        THD_FS_RAD_S, PH_FS_RAD. Any int16 value is allowed.
    ops
        ``sign``, ``clip`` and ``clip_q63`` for the operand type; ints by default.

    Returns
    -------
    SmcLawOutQ15
        ``u`` (int16, Q15 of U_FS_NM, within +-u_lim) and ``sgn_s`` (-1, 0, 1)
        are the outputs; the other fields are the intermediates.

    Scaling and overflow: see the module docstring; int32 holds every torque
    term and int64 the surface, for every int16 input.
    """
    # Left shifts of negative values are UB in C: scale by multiplying.
    s_zeta = (th * c.zeta_fract * (1 << c.zeta_lshift)) >> c.zeta_rshift  # q63, S raw * 2**15
    s_acc = thd * 32768 + s_zeta  # q63, S raw * 2**15
    sgn_s = ops.sign(s_acc)  # -1, 0, +1
    if boundary:
        sw = ops.clip_q63((s_acc * c.bl_fract) >> c.bl_rshift, -SW_ONE, SW_ONE)  # q31, Q15
        k_term = (c.k_sw * sw) >> 15  # q31, U raw
    else:
        sw = sgn_s * SW_ONE  # q31, Q15
        k_term = c.k_sw * sgn_s  # q31, U raw
    t_thd = (thd * c.thd_fract) >> c.thd_rshift  # q31, U raw
    t_ph = (ph * c.ph_fract) >> c.ph_rshift  # q31, U raw
    acc = t_thd - t_ph - k_term  # q31, U raw
    u = ops.clip(acc, -c.u_lim, c.u_lim)  # q15, U raw
    r = SmcLawOutQ15()
    r.u = u
    r.sgn_s = sgn_s
    r.s_zeta = s_zeta
    r.s_acc = s_acc
    r.sw = sw
    r.k_term = k_term
    r.t_thd = t_thd
    r.t_ph = t_ph
    r.acc = acc
    return r


def smc_step_q15(
    s: SmcQ15, th1: int, thd1: int, ph1: int, th2: int, thd2: int, ph2: int
) -> SmcOutQ15:
    """One 1 kHz tick of both links on raw Q15 sensor values. No floats.

    Parameters
    ----------
    s : SmcQ15
        Instance from smc_init_q15; its run state is updated.
    th1, thd1, ph1, th2, thd2, ph2 : int
        int16 raw sensor values of links 1 and 2 (Q15 of TH_FS_RAD,
        THD_FS_RAD_S, PH_FS_RAD); any int16 is allowed.

    Returns
    -------
    SmcOutQ15
        ``u1``, ``u2``: torques (int16, Q15 of U_FS_NM, within +-u_lim), saturation flags
        (0/1: the law's value was clipped to the actuator limit), the signs
        of S (-1, 0, +1), and what the measurement page shows: S (int32, in the
        joint rate's raw units) and u's equivalent and switching parts (int32, U raw;
        u = clip(u_eq + u_sw)).

    Scaling and overflow: as smc_law_q15; ``ticks`` wraps at 2**32 and
    ``sat_count`` saturates at 65535, as their C types do.
    """
    out = SmcOutQ15()
    r1 = smc_law_q15(s.link1, s.boundary, th1, thd1, ph1)
    r2 = smc_law_q15(s.link2, s.boundary, th2, thd2, ph2)
    u1 = r1.u
    u2 = r2.u
    sat1 = 1 if r1.acc != u1 else 0  # the law's value was clipped
    sat2 = 1 if r2.acc != u2 else 0
    s.ticks = (s.ticks + 1) & 0xFFFFFFFF  # uint32_t: wraps at 2**32
    if (sat1 | sat2) and s.sat_count < 0xFFFF:
        s.sat_count = s.sat_count + 1  # saturates at 65535
    out.u1 = u1
    out.u2 = u2
    out.sat1 = sat1
    out.sat2 = sat2
    out.sgn1 = r1.sgn_s  # int8_t: -1, 0, +1
    out.sgn2 = r2.sgn_s
    out.s1 = r1.s_acc >> 15  # q31_t: |s_acc| < 2**45, so |S| < 2**30
    out.s2 = r2.s_acc >> 15
    out.u_eq1 = r1.t_thd - r1.t_ph  # q31_t: |.| < 2**30
    out.u_eq2 = r2.t_thd - r2.t_ph
    out.u_sw1 = -r1.k_term  # q31_t: |k_term| < 2**30
    out.u_sw2 = -r2.k_term
    return out
