"""The Q15 sliding-mode step: zero case, init refusals, overflow proof, one-tick bounds."""

import ast
import inspect
import itertools
import math
from dataclasses import astuple

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from firmware_model import formats
from firmware_model.params import PAPER_PARAMS, SmcParamError, SmcParams
from firmware_model.smc_f64 import smc_law_f64
from firmware_model.smc_q15 import (
    LAW_INTERMEDIATES,
    SmcLinkQ15,
    smc_init_q15,
    smc_law_q15,
    smc_reset_q15,
    smc_step_q15,
)
from rig.analysis.bounds import sign_band, tick_bound
from tools.corners import BL_RSHIFT_MAX, ZETA_SHIFTS, extreme_link, param_sets

INT16 = st.integers(-32768, 32767)
INT32_LIM = 2**31
INT64_LIM = 2**63

# Supported parameter ranges (docs/system.md, "Q formats"): the property tests draw from these.
PARAMS = param_sets(phi=False)


def test_all_zero_inputs_give_zero_torque():
    s = smc_init_q15(PAPER_PARAMS)
    assert astuple(smc_step_q15(s, 0, 0, 0, 0, 0, 0)) == (0,) * 12
    assert s.ticks == 1 and s.sat_count == 0


def test_paper_coefficients():
    s = smc_init_q15(PAPER_PARAMS)
    c = s.link1
    # (b - Je zeta) THD_FS/U_FS = (1.99 - 0.0099) * 4 = 7.9204 = 0.99005 * 2**3
    assert (c.thd_fract, c.thd_rshift) == (round(0.990050 * 32768), 12)
    # k PH_FS/U_FS = 6.4 pi / 8 = 2.5133 = 0.62832 * 2**2
    assert (c.ph_fract, c.ph_rshift) == (round(6.4 * math.pi / 8 / 4 * 32768), 13)
    # zeta TH_FS/THD_FS = 0.1 = 0.8 * 2**-3
    assert (c.zeta_fract, c.zeta_lshift, c.zeta_rshift) == (26214, 0, 3)
    assert c.k_sw == 328  # 0.01 N m / 2**-15 N m = 327.68
    assert c.u_lim == 16384  # 0.5 N m
    assert not s.boundary and c.bl_fract == 0


@pytest.mark.parametrize(
    ("params", "words"),
    [
        (SmcParams(zeta=0.0), "zeta"),
        (SmcParams(zeta=-1.0), "zeta"),
        (SmcParams(k_sw=0.0), "k_sw"),
        (SmcParams(k_sw=1e-6), "rounds to 0 LSB"),
        (SmcParams(k_sw=2.0), "exceeds the torque full scale"),
        (SmcParams(u_max=1.0), "exceeds the torque full scale"),
        (SmcParams(u_max=1e-6), "rounds to 0 LSB"),
        (SmcParams(u_max=float("nan")), "finite"),
        (SmcParams(j_eq=(0.0, 0.1)), "j_eq[0]"),
        (SmcParams(b_eq=-1.0), "b_eq"),
        (SmcParams(b_eq=5000.0), "too large"),
        (SmcParams(k_stiff=1e6), "too large"),
        (SmcParams(zeta=1e-9), "too small"),
        (SmcParams(zeta=1e6), "too large"),
        (SmcParams(phi=0.0), "phi"),
        (SmcParams(phi=1e-12), "too large"),
    ],
)
def test_init_refuses_unrepresentable(params, words):
    with pytest.raises(SmcParamError, match=None) as e:
        smc_init_q15(params)
    msg = str(e.value)
    assert words in msg and "\n" not in msg


def test_step_has_no_floats_and_no_division():
    for fn in (smc_law_q15, smc_step_q15):
        tree = ast.parse(inspect.getsource(fn))
        for node in ast.walk(tree):
            assert not (isinstance(node, ast.Constant) and isinstance(node.value, float)), fn
            assert not isinstance(node, ast.BinOp | ast.AugAssign) or not isinstance(
                node.op, ast.Div | ast.FloorDiv
            ), fn
            assert not (isinstance(node, ast.Name) and node.id == "float"), fn


def _extreme_links():
    """Coefficient sets at every extreme the init allows."""
    rails = (-32768, 32767)
    for thd_f, ph_f, z_f, z_shifts, k, bl_f, bl_r in itertools.product(
        rails, rails, rails, ZETA_SHIFTS, (1, 32767), (0, *rails), (0, BL_RSHIFT_MAX)
    ):
        yield extreme_link(thd_f, ph_f, z_f, z_shifts, k, (bl_f, bl_r))


def test_accumulators_cannot_overflow():
    """Every intermediate at every corner of the input domain and of the coefficient
    domain fits its C container (int32 for torque terms, int64 for the surface)."""
    q63 = {"s_zeta", "s_acc"}
    worst: dict[str, int] = dict.fromkeys(LAW_INTERMEDIATES, 0)
    corners = list(itertools.product((-32768, 32767, 0), repeat=3))
    for c in _extreme_links():
        for boundary in (False, True):
            for th, thd, ph in corners:
                out = smc_law_q15(c, boundary, th, thd, ph)
                for name in LAW_INTERMEDIATES:
                    worst[name] = max(worst[name], abs(getattr(out, name)))
    for name, v in worst.items():
        lim = INT64_LIM if name in q63 else INT32_LIM
        assert v < lim, (name, v)
    # The documented widths: torque terms below 2**29, acc below 2**31, surface below 2**45.
    assert worst["t_thd"] <= 2**29 and worst["t_ph"] <= 2**29 and worst["acc"] < 2**31
    assert worst["s_acc"] < 2**45 and worst["u"] <= 32767


@given(INT16, INT16, INT16, INT16, INT16, INT16)
def test_output_within_limit_and_flags(th1, thd1, ph1, th2, thd2, ph2):
    p = SmcParams(u_max=0.05)
    s = smc_init_q15(p)
    out = smc_step_q15(s, th1, thd1, ph1, th2, thd2, ph2)
    for u, sat, c in ((out.u1, out.sat1, s.link1), (out.u2, out.sat2, s.link2)):
        assert -c.u_lim <= u <= c.u_lim and isinstance(u, int)
        if sat:
            assert abs(u) == c.u_lim
    r1 = smc_law_q15(s.link1, False, th1, thd1, ph1)
    assert out.sat1 == (r1.acc != out.u1) and out.sgn1 == r1.sgn_s
    assert s.sat_count == (1 if out.sat1 or out.sat2 else 0)
    smc_reset_q15(s)
    assert s.ticks == 0 and s.sat_count == 0


def _f64_lsb(p: SmcParams, j_eq: float, th: int, thd: int, ph: int) -> tuple[float, int, float]:
    """The float law on the dequantised inputs: (u in torque LSB, sgn S, S in thd LSB)."""
    u, sgn, s, _ = smc_law_f64(
        p, j_eq, th * formats.TH_LSB_RAD, thd * formats.THD_LSB_RAD_S, ph * formats.PH_LSB_RAD
    )
    return u / formats.U_LSB_NM, sgn, s / formats.THD_LSB_RAD_S


def _link_or_reject(p: SmcParams, link: int) -> tuple[SmcLinkQ15, float]:
    """Link ``link`` (0, 1) of smc_init_q15(p) and its j_eq; a set the init refuses is
    not an example (hypothesis draws another)."""
    try:
        s = smc_init_q15(p)
    except SmcParamError:
        assume(False)
    return (s.link1, s.link2)[link], p.j_eq[link]


@given(PARAMS, st.sampled_from([0, 1]), INT16, INT16, INT16)
def test_one_tick_bound(p, link, th, thd, ph):
    """|u_q - u_f| <= the derived bound outside the sign band; inside, at most 2 K more."""
    c, j_eq = _link_or_reject(p, link)
    r = smc_law_q15(c, False, th, thd, ph)
    u_q, sgn_q = r.u, r.sgn_s
    u_f, sgn_f, s_f = _f64_lsb(p, j_eq, th, thd, ph)
    bound = tick_bound(c, p, j_eq, th, thd, ph)
    if abs(s_f) > sign_band(c, p, th):
        assert sgn_q == sgn_f
        assert abs(u_q - u_f) <= bound
    else:
        assert abs(u_q - u_f) <= bound + 2 * c.k_sw


@given(PARAMS, st.floats(1e-3, 1.0), st.sampled_from([0, 1]), INT16, INT16, INT16)
def test_one_tick_bound_boundary_layer(p, phi, link, th, thd, ph):
    p = SmcParams(p.zeta, p.k_sw, p.b_eq, p.k_stiff, p.j_eq, p.u_max, phi)
    c, j_eq = _link_or_reject(p, link)
    u_q = smc_law_q15(c, True, th, thd, ph).u
    u_f, _, _ = _f64_lsb(p, j_eq, th, thd, ph)
    # No sign band: sat(S/phi) is continuous, its error is inside tick_bound.
    assert abs(u_q - u_f) <= tick_bound(c, p, j_eq, th, thd, ph)


def test_bound_is_not_vacuous():
    """The bound is a few LSB for the paper's gains, and the error does reach ~1 LSB."""
    s = smc_init_q15(PAPER_PARAMS)
    c = s.link1
    worst_bound = tick_bound(c, PAPER_PARAMS, 0.099, 32767, 32767, 32767)
    assert worst_bound < 12
    errs = [
        abs(smc_law_q15(c, False, 0, thd, ph).u - _f64_lsb(PAPER_PARAMS, 0.099, 0, thd, ph)[0])
        for thd in range(1, 3000, 7)
        for ph in (-5, 0, 5)
    ]
    assert max(errs) > 0.5


def test_sign_band_flip_is_possible_and_bounded():
    """Just inside the band, where S_f is tiny, the torque differs by about 2 K at most."""
    p = PAPER_PARAMS
    s = smc_init_q15(p)
    c = s.link1
    # S_f = thd + 0.1 th; pick th, thd with S_f slightly negative but Q15 S >= 0.
    found = False
    for th in range(-32768, 32768, 97):
        thd = -math.floor(0.1 * th)
        r = smc_law_q15(c, False, th, thd, 0)
        u_q, sgn_q = r.u, r.sgn_s
        u_f, sgn_f, s_f = _f64_lsb(p, 0.099, th, thd, 0)
        if sgn_q != sgn_f:
            found = True
            assert abs(s_f) <= sign_band(c, p, th)
            assert abs(u_q - u_f) <= tick_bound(c, p, 0.099, th, thd, 0) + 2 * c.k_sw
    assert found, "no sign flip found: the band test would not exercise anything"
