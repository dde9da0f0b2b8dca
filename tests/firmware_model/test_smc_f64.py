"""The float reference is eq. 7 as printed, with the eq. 4 sliding surface."""

import pytest

from firmware_model.params import PAPER_PARAMS, SmcParams
from firmware_model.smc_f64 import smc_init_f64, smc_law_f64, smc_reset_f64, smc_step_f64


def test_zero():
    s = smc_init_f64(PAPER_PARAMS)
    assert smc_step_f64(s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) == (0.0, 0.0, 0, 0, 0, 0)


@pytest.mark.parametrize(
    ("th", "thd", "ph"), [(0.0, 0.1, 0.0), (0.3, -0.01, 1e-4), (-1.0, 0.05, 0.0)]
)
def test_eq7(th, thd, ph):
    p, je = PAPER_PARAMS, 0.099
    s = thd + p.zeta * th
    sgn = (s > 0) - (s < 0)
    want = je * (p.b_eq / je * thd - p.k_stiff / je * ph - p.zeta * thd) - p.k_sw * sgn
    _u, g, s_out, acc = smc_law_f64(p, je, th, thd, ph)
    assert acc == pytest.approx(want, rel=1e-12, abs=1e-15) and g == sgn and s_out == s


def test_limit_boundary_layer_and_reset():
    p = SmcParams(u_max=0.05, phi=0.01)
    s = smc_init_f64(p)
    u1, _, sat1, _, _, _ = smc_step_f64(s, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    assert u1 == 0.05 and sat1 == 1 and s.sat_count == 1
    u, _, _, _ = smc_law_f64(p, 0.099, 0.0, 0.005, 0.0)  # S/phi = 0.5: half of K
    assert u == pytest.approx((1.99 - 0.0099) * 0.005 - 0.5 * p.k_sw)
    smc_reset_f64(s)
    assert s.ticks == 0 and s.sat_count == 0
