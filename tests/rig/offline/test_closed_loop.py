"""Offline closed loops: the paper's run, sliding-mode facts, and the Q15-vs-f64 bound."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from firmware_model.params import SmcParamError, SmcParams
from firmware_model.smc_q15 import smc_init_q15
from rig.analysis.bounds import trajectory_bound
from rig.analysis.trace import metrics
from rig.offline.closed_loop import run_f64, run_q15
from rig.plant.physics import PlantParams
from rig.plant.simulator import PAPER_X0

PAPER = {
    "theta1_mean": 2.764e-2,
    "theta2_mean": 2.532e-2,
    "u1_mean": 9.675e-4,
    "u2_mean": 8.765e-4,
}


@pytest.fixture(scope="module")
def paper_runs():
    return run_f64(15.0), run_q15(15.0)


def test_zero_initial_state_stays_at_rest():
    tr = run_q15(0.5, x0=(0.0,) * 8)
    assert not tr.x.any() and not tr.raw.any()


def test_paper_angles_and_torques(paper_runs):
    """The paper leaves its solver details open; the issue's independent implementation
    lands within about 8 % of the angle means and about 20 % of the torque means. The
    torque mean is a small difference of +-K chattering, hence the larger spread."""
    m = metrics(paper_runs[0])
    for key in ("theta1_mean", "theta2_mean"):
        assert abs(m[key] / PAPER[key] - 1) < 0.08, key
    for key in ("u1_mean", "u2_mean"):
        assert abs(m[key] / PAPER[key] - 1) < 0.25, key


def test_reaching_then_sliding(paper_runs):
    """S = th' + zeta th falls at a = K/Je until it reaches 0 (t ~ S0 Je/K = 0.99 s,
    0.92 s), then chatters in a band of about a dt, and th decays as th' = -zeta th."""
    f = paper_runs[0]
    p = SmcParams()
    for base, je in ((0, 0.099), (4, 0.092)):
        s = f.x[:, base + 1] + p.zeta * f.x[:, base]
        t_cross = (np.argmax(s <= 0) + 1) * f.dt
        assert t_cross == pytest.approx(0.1 * je / p.k_sw, rel=0.05)
        after = s[int(1.2 * t_cross / f.dt) :]
        assert np.abs(after).max() < 3 * p.k_sw / je * f.dt
        # th' = -zeta th + S: th(15) = th(5) e^-1 + int exp(-zeta (15 - s)) S(s) ds.
        th = f.x[:, base]
        i5, i15 = 5000 - 1, 15000 - 1
        decay = math.exp(-p.zeta * 10)
        s_max = np.abs(s[i5:]).max()
        assert abs(th[i15] - th[i5] * decay) <= s_max * (1 - decay) / p.zeta


def test_q15_close_to_f64_on_paper_run(paper_runs):
    f, q = paper_runs
    b1, b2 = trajectory_bound(SmcParams(), PlantParams(), PAPER_X0, q, f)
    for b, base in ((b1, 0), (b2, 4)):
        assert b.valid
        assert (np.abs(q.x[:, base] - f.x[:, base]) <= b.th).all()
        assert (np.abs(q.x[:, base + 1] - f.x[:, base + 1]) <= b.thd).all()


CLOSED_LOOP_EXAMPLES = max(4, settings().max_examples // 250)


@pytest.mark.slow
@settings(max_examples=CLOSED_LOOP_EXAMPLES, suppress_health_check=[HealthCheck.too_slow])
@given(
    zeta=st.floats(0.05, 2.0),
    k_sw=st.floats(0.005, 0.05),
    b_eq=st.floats(0.5, 4.0),
    k_stiff=st.floats(5.0, 60.0),
    je=st.tuples(st.floats(0.05, 0.3), st.floats(0.05, 0.3)),
    jl=st.tuples(st.floats(0.001, 0.02), st.floats(0.001, 0.02)),
    x0=st.tuples(*[st.floats(-0.3, 0.3)] * 2, *[st.floats(-0.3, 0.3)] * 2),
)
def test_q15_trajectory_within_derived_bound(zeta, k_sw, b_eq, k_stiff, je, jl, x0):
    """Over random plants (the controller designed for each) and initial states, every
    tick of the 15 s Q15 trajectory stays within the derived bound of the f64 one."""
    p = SmcParams(zeta=zeta, k_sw=k_sw, b_eq=b_eq, k_stiff=k_stiff, j_eq=je, u_max=0.99)
    plant = PlantParams(b_eq=b_eq, k_stiff=k_stiff, j_eq=je, j_link=jl)
    start = (x0[0], x0[1], 0.0, 0.0, x0[2], x0[3], 0.0, 0.0)
    try:
        smc_init_q15(p)
    except SmcParamError:
        assume(False)
    q = run_q15(15.0, p, plant, start)
    f = run_f64(15.0, p, plant, start)
    # The bound's premise: no actuator or sensor saturation in either loop.
    assume(not q.sat.any() and q.sensor_sat == 0 and np.abs(f.u).max() < p.u_max)
    bounds = trajectory_bound(p, plant, start, q, f)
    assume(all(b.valid for b in bounds))
    for b, base in zip(bounds, (0, 4), strict=True):
        assert (np.abs(q.x[:, base] - f.x[:, base]) <= b.th).all()
        assert (np.abs(q.x[:, base + 1] - f.x[:, base + 1]) <= b.thd).all()
