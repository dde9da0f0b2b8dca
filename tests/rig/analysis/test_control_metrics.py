"""rig.analysis.control_metrics: each definition on traces whose answer is known by hand,
and the streamed values equal to the whole-trace ones on any trace."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.formats import U_LSB_NM
from rig.analysis.control_metrics import (
    CONTROL_KEYS,
    SETTLING_FRACTION,
    ControlSpec,
    LinkRunning,
    control_metrics,
    link_metrics,
)
from rig.analysis.trace import Trace, metrics
from rig.offline.closed_loop import run_f64, run_q15

DT = 1e-3
SPEC = ControlSpec()


def _streamed(i, th, thd, u, spec=SPEC):
    r = LinkRunning(i, spec)
    for a, b, c in zip(th.tolist(), thd.tolist(), u.tolist(), strict=True):
        r.add(a, b, c)
    return r.values(DT)


def _both(th, thd=None, u=None, spec=SPEC):
    """Link 1's metrics, whole-trace and streamed; they must agree exactly."""
    th = np.asarray(th, dtype=float)
    thd = np.zeros_like(th) if thd is None else np.asarray(thd, dtype=float)
    u = np.zeros_like(th) if u is None else np.asarray(u, dtype=float)
    whole = link_metrics(1, th, thd, u, DT, spec)
    _same(_streamed(1, th, thd, u, spec), whole)
    return whole


def _same(got, want):
    assert got.keys() == want.keys()
    for k, v in want.items():
        w = got[k]
        assert w == v or (isinstance(v, float) and math.isnan(v) and math.isnan(w)), k


def test_all_zero_trace():
    m = _both(np.zeros(50))
    assert m == {
        "theta1_peak_rad": 0.0,
        "theta1_overshoot_rad": 0.0,
        "theta1_overshoot_percent": 0.0,
        "theta1_settling_s": 0.0,
        "theta1_settling_band_rad": 0.0,
        "s1_abs_integral": 0.0,
        "u1_sign_changes": 0,
        "u1_sign_changes_per_s": 0.0,
        "u1_saturated_s": 0.0,
    }


def test_one_row_outside_the_band_has_not_settled():
    m = _both([0.3])
    assert m["theta1_peak_rad"] == 0.3
    assert m["theta1_settling_s"] is None


def test_settling_is_the_time_of_the_last_row_outside_the_band():
    # peak 1.0 at row 0; rows up to 4 are outside 2 %, row 5 on inside
    th = np.array([1.0, 0.5, 0.1, 0.05, 0.03, 0.01, 0.0, 0.019, 0.0])
    m = _both(th)
    assert m["theta1_settling_band_rad"] == SETTLING_FRACTION * 1.0
    assert m["theta1_settling_s"] == 5 * DT  # row 4 holds the state at t = 5 dt


def test_a_later_peak_moves_the_band_and_the_settling_time():
    th = np.array([0.01, 0.0, 0.0, 1.0, 0.0, 0.0])
    m = _both(th)
    assert m["theta1_settling_s"] == 4 * DT
    assert m["theta1_settling_band_rad"] == pytest.approx(0.02)


def test_absolute_band():
    th = np.array([0.05, 0.03, 0.009, 0.011, 0.002, 0.0])
    m = _both(th, spec=ControlSpec(settling_band=0.01))
    assert m["theta1_settling_band_rad"] == 0.01
    assert m["theta1_settling_s"] == 4 * DT


def test_overshoot_is_measured_on_the_far_side_of_the_first_excursion():
    th = np.array([0.0, -0.2, -0.4, -0.1, 0.05, 0.1, 0.02, -0.01])
    m = _both(th)
    assert m["theta1_peak_rad"] == 0.4
    assert m["theta1_overshoot_rad"] == 0.1
    assert m["theta1_overshoot_percent"] == pytest.approx(25.0)


def test_integral_of_abs_s_uses_the_controllers_zeta():
    th = np.array([1.0, 2.0, -1.0])
    thd = np.array([0.5, -1.0, 0.0])
    spec = ControlSpec(zeta=0.5)
    m = _both(th, thd, spec=spec)
    # S = thd + zeta th = 1.0, 0.0, -0.5
    assert m["s1_abs_integral"] == pytest.approx(1.5 * DT, rel=1e-15)


def test_sign_changes_skip_zero_torque():
    u = np.array([0.0, 0.01, -0.01, 0.0, -0.02, 0.03, 0.0, 0.0, -0.01])
    m = _both(np.zeros(len(u)), u=u)
    assert m["u1_sign_changes"] == 3
    assert m["u1_sign_changes_per_s"] == pytest.approx(3 / (len(u) * DT))


def test_saturation_counts_the_torque_at_the_quantised_limit():
    lim = round(0.3 / U_LSB_NM) * U_LSB_NM  # 0.3 N m is not a whole number of LSB
    u = np.array([lim, -lim, lim - U_LSB_NM, 0.0, 0.3])
    m = _both(np.zeros(len(u)), u=u, spec=ControlSpec(u_max=0.3))
    assert m["u1_saturated_s"] == pytest.approx(3 * DT)


def test_nan_angle_counts_as_outside_the_band_and_not_as_the_peak():
    m = _both([0.5, math.nan, 0.0, 0.0])
    assert m["theta1_peak_rad"] == 0.5
    assert m["theta1_settling_s"] == 2 * DT
    assert math.isnan(m["s1_abs_integral"])  # as numpy's sum


@pytest.mark.parametrize("run", [run_q15, run_f64], ids=["q15", "f64"])
def test_paper_run(run):
    """The paper's set-up: no overshoot (theta decays on the surface), no saturation,
    the torque switching at nearly every tick once S has reached 0, theta not yet
    within 2 % of its peak at 15 s (a 10 s time constant)."""
    t = run(15.0)
    m = metrics(t)
    for i in (1, 2):
        assert m[f"theta{i}_overshoot_rad"] == 0.0
        assert m[f"u{i}_saturated_s"] == 0.0
        assert m[f"theta{i}_settling_s"] is None
        assert 0.04 < m[f"theta{i}_peak_rad"] < 0.05
        assert 800 < m[f"u{i}_sign_changes_per_s"] < 1000
        assert 0.0 < m[f"s{i}_abs_integral"] < 0.1
    wide = metrics(t, ControlSpec(settling_band=0.02))
    for i in (1, 2):
        assert 5.0 < wide[f"theta{i}_settling_s"] < 15.0


def test_control_metrics_names_every_key():
    t = run_q15(0.05)
    assert tuple(control_metrics(t.x, t.u, t.dt, SPEC)) == CONTROL_KEYS


_values = st.floats(allow_nan=True, allow_infinity=False, width=64) | st.sampled_from(
    [0.0, -0.0, 0.5, -0.5, 0.5 - U_LSB_NM / 2]
)


@given(
    rows=st.lists(st.tuples(_values, _values, _values), min_size=1, max_size=60),
    band=st.none() | st.floats(0.0, 10.0),
)
def test_streamed_equals_whole_trace_on_any_rows(rows, band):
    a = np.array(rows, dtype=float)
    spec = ControlSpec(settling_band=band)
    whole = link_metrics(2, a[:, 0], a[:, 1], a[:, 2], DT, spec)
    _same(_streamed(2, a[:, 0], a[:, 1], a[:, 2], spec), whole)


def test_trace_metrics_carry_the_controller_metrics():
    t = Trace("f64", DT, np.zeros((3, 8)), np.zeros((3, 2)))
    assert set(CONTROL_KEYS) <= set(metrics(t))


def _cuts(n: int, data: st.DataObject) -> list[int]:
    """Block boundaries 0 < c1 < ... < n, drawn by hypothesis."""
    inner = data.draw(st.sets(st.integers(1, max(n - 1, 1)), max_size=6)) if n > 1 else set()
    return [0, *sorted(c for c in inner if 0 < c < n), n]


@given(
    rows=st.lists(st.tuples(_values, _values, _values), min_size=1, max_size=60),
    band=st.none() | st.floats(0.0, 10.0),
    data=st.data(),
)
def test_blocks_leave_the_state_rows_leave_on_any_rows(rows, band, data):
    # The rig's lock-step feeds LinkRunning blocks of rows with numpy (add_rows): every
    # field must end as row by row, bit for bit, however the rows are cut into blocks.
    a = np.array(rows, dtype=float)
    spec = ControlSpec(settling_band=band)
    by_row, by_block = LinkRunning(1, spec), LinkRunning(1, spec)
    for th, thd, u in rows:
        by_row.add(th, thd, u)
    cuts = _cuts(len(rows), data)
    for lo, hi in itertools.pairwise(cuts):
        by_block.add_rows(a[lo:hi, 0], a[lo:hi, 1], a[lo:hi, 2])
    for k, v in vars(by_row).items():
        w = vars(by_block)[k]
        assert w == v or (isinstance(v, float) and math.isnan(v) and math.isnan(w)), k
        assert type(w) is type(v), k
    _same(by_block.values(DT), by_row.values(DT))
