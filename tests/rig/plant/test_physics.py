"""The plant: eqs. 1-2 as written in the paper, RK4 order and exactness, zero case."""

import math

import numpy as np
import pytest

from rig.plant.physics import DT, PlantParams, dynamics, rk4_step

P = PlantParams()


def test_zero_state_zero_torque_stays_zero():
    x = np.zeros(8)
    assert np.array_equal(rk4_step(x, np.zeros(2), DT, P), x)
    assert np.array_equal(dynamics(0.0, x, np.zeros(2), P), x)


def paper_rhs(x, u, p=P):
    """Eqs. 1-2 typed in again from the paper, term by term."""
    out = np.zeros(8)
    for i, base in ((0, 0), (1, 4)):
        th_d, ph, ph_d = x[base + 1], x[base + 2], x[base + 3]
        je, jl = p.j_eq[i], p.j_link[i]
        out[base] = th_d
        out[base + 1] = -p.b_eq / je * th_d + p.k_stiff / je * ph + u[i] / je
        out[base + 2] = ph_d
        out[base + 3] = p.b_eq / je * th_d - p.k_stiff * (1 / je + 1 / jl) * ph - u[i] / je
    return out


def test_dynamics_is_eqs_1_2():
    rng = np.random.default_rng(3)
    for _ in range(50):
        x, u = rng.normal(size=8), rng.normal(size=2)
        np.testing.assert_allclose(dynamics(0.0, x, u, P), paper_rhs(x, u), rtol=1e-13, atol=1e-12)


def test_table1_defaults():
    assert P.k_stiff == pytest.approx(6.4 * math.pi)
    assert P.j_eq == (0.099, 0.092) and P.j_link == (0.00195, 0.00933) and P.b_eq == 1.99


def _exact_step(x, u, dt):
    """Exact ZOH solution through the augmented matrix exponential (Taylor, squared)."""
    a = np.zeros((10, 10))
    for j in range(8):
        e = np.zeros(8)
        e[j] = 1.0
        a[:8, j] = paper_rhs(e, (0.0, 0.0))
    a[:8, 8] = paper_rhs(np.zeros(8), (1.0, 0.0))
    a[:8, 9] = paper_rhs(np.zeros(8), (0.0, 1.0))
    m = a * dt / 2**10
    ex = np.eye(10)
    term = np.eye(10)
    for k in range(1, 20):
        term = term @ m / k
        ex = ex + term
    for _ in range(10):
        ex = ex @ ex
    return (ex @ np.r_[x, u])[:8]


def test_rk4_close_to_exact_and_fourth_order():
    x0 = np.array([0.0, 0.1, 1e-4, 0.0, 0.0, 0.1, -1e-4, 0.0])
    u = np.array([0.05, -0.02])

    def err(dt, t_end=0.2):
        x = x0.copy()
        for _ in range(round(t_end / dt)):
            x = rk4_step(x, u, dt, P)
        return np.abs(x - _exact_step(x0, u, t_end)).max()

    e1, e2 = err(2e-3), err(1e-3)
    # RK4's phase error per step on the fastest mode (w = 102.5 rad/s, link 1's deflection)
    # is (w dt)**5 / 120 = 9.4e-8 of its amplitude (ph' <= 0.05 rad/s here): 200 steps give
    # at most ~1e-6 rad/s.
    assert e2 < 1e-6
    assert 10 < e1 / e2 < 22  # fourth order: halving dt divides the error by ~16


def test_links_independent():
    x = np.array([0.1, 0.2, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0])
    y = rk4_step(x, np.array([0.1, 0.0]), DT, P)
    assert np.array_equal(y[4:], np.zeros(4))
