"""rig.analysis.trace: the running metrics equal the whole-trace metrics, the CSV rows."""

import io
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.formats import U_LSB_NM
from rig.analysis.trace import (
    CONTROL_KEYS,
    MEAN_COLUMNS,
    RunningMetrics,
    Trace,
    _leaf_sum,
    csv_header,
    csv_row,
    metrics,
    write_trace_rows,
)
from rig.hil.metrics import TRACE_KEYS
from rig.offline.closed_loop import run_q15


def _random_trace(n: int, seed: int) -> Trace:
    rng = np.random.default_rng(seed)
    # values over many magnitudes, where the order of the additions shows
    x = rng.standard_normal((n, 8)) * np.exp(rng.standard_normal((n, 8)) * 4)
    raw = rng.integers(-32768, 32768, (n, 8))
    return Trace("q15", 1e-3, x, raw[:, 6:8] * U_LSB_NM, raw)


def _feed(t: Trace, planned: int) -> RunningMetrics:
    rm = RunningMetrics(planned)
    for n in range(t.ticks):
        rm.add(t.x[n].tolist(), t.u[n].tolist())
    return rm


@pytest.mark.parametrize("n", [1, 7, 8, 9, 127, 128, 129, 136, 255, 1000, 4097, 33333])
def test_complete_run_metrics_are_bit_identical_to_numpy(n):
    t = _random_trace(n, seed=n)
    got, want = _feed(t, n).values(), metrics(t)
    assert {k: got[k] for k in TRACE_KEYS} == {k: want[k] for k in TRACE_KEYS}


# Real time sums its rows in Python (`_leaf_sum`), lock-step in numpy: both must give
# numpy's bits, for any value a trace can hold (-0.0, subnormals, inf, 1e308; a NaN is a NaN).
_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True, width=64)
_column = st.one_of(
    st.lists(_float, min_size=0, max_size=128),
    st.lists(st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e308, -1e308, 5e-324, math.inf]), max_size=99),
    st.lists(st.floats(-1e3, 1e3, width=64), min_size=120, max_size=128),
)


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def _same(a: float, b: float) -> bool:
    """Bit for bit, except a NaN's sign and payload: IEEE 754 leaves which operand's NaN
    survives nan + -nan to the hardware and the compiler's operand order (CPython's
    `s + x` and numpy's loop differ), and JSON writes every NaN as NaN."""
    return (math.isnan(a) and math.isnan(b)) or _bits(a) == _bits(b)


@settings(max_examples=2_000)  # 3 ms an example, generating 128 floats; every path of
@given(_column)  # _leaf_sum is a length, each length boundary is tested below
def test_python_leaf_sum_is_numpy_add_reduce_bit_for_bit(col):
    with np.errstate(invalid="ignore", over="ignore"):  # inf - inf, 1e308 + 1e308
        want = float(np.add.reduce(np.array(col, dtype=float)))
    assert _same(_leaf_sum(col), want), (_bits(_leaf_sum(col)), _bits(want))


def test_a_nan_of_either_sign_is_the_same_sum():
    # the case CI's hypothesis run found: numpy gave +nan, CPython -nan
    assert math.isnan(_leaf_sum([math.nan, -math.nan]))
    assert not _same(0.0, -0.0) and not _same(math.nan, 1.0)


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 15, 16, 17, 63, 64, 127, 128])
def test_python_leaf_sum_at_every_lane_boundary(n):
    col = (np.random.default_rng(n).standard_normal(n) * 10.0 ** (np.arange(n) % 300)).tolist()
    assert _bits(_leaf_sum(col)) == _bits(float(np.add.reduce(np.array(col, dtype=float))))
    assert _bits(_leaf_sum([-0.0] * n)) == _bits(float(np.add.reduce(np.full(n, -0.0))))


def test_python_leaf_sum_refuses_more_than_a_leaf():
    with pytest.raises(ValueError, match="at most 128"):
        _leaf_sum([1.0] * 129)


def test_closed_loop_metrics_are_bit_identical():
    t = run_q15(15.0)
    got, want = _feed(t, t.ticks).values(), metrics(t)
    assert {k: got[k] for k in TRACE_KEYS} == {k: want[k] for k in TRACE_KEYS}


@pytest.mark.parametrize("n", [50, 1000, 33333])
def test_early_end_means_are_within_a_few_ulp(n):
    t = _random_trace(n, seed=7)
    got, want = _feed(t, n + 77).values(), metrics(t)
    means = {name for name, _ in MEAN_COLUMNS}
    for k in TRACE_KEYS:
        if k in means:
            assert abs(got[k] - want[k]) <= 64 * math.ulp(want[k]), k
        else:  # finals, maxima and the controller metrics are exact for any prefix
            assert got[k] == want[k], k


def test_the_rig_reports_every_controller_metric():
    assert set(CONTROL_KEYS) <= set(TRACE_KEYS)


def test_nan_phi_propagates_as_in_numpy():
    t = _random_trace(20, seed=1)
    t.x[5, 2] = math.nan
    assert math.isnan(_feed(t, 20).values()["phi_abs_max"])
    assert math.isnan(metrics(t)["phi_abs_max"])


def test_rows_are_the_bytes_of_the_whole_trace_writer():
    t = _random_trace(30, seed=2)
    f = io.StringIO()
    write_trace_rows(t, f)
    rows = [csv_header(True)]
    rows += [csv_row(n, t.dt, t.x[n].tolist(), t.u[n].tolist(), t.raw[n].tolist())
             for n in range(t.ticks)]  # fmt: skip
    assert f.getvalue() == "".join(rows)


@pytest.mark.parametrize("n, block", [(1, 100), (129, 100), (4097, 100), (4097, 7), (1000, 128)])
@pytest.mark.parametrize("nan_at", [None, 3])
def test_blocks_give_the_metrics_of_rows(n, block, nan_at):
    # Lock-step feeds RunningMetrics blocks (add_rows): the same values, bit for bit,
    # for a complete run and for a run that ends early (planned longer).
    t = _random_trace(n, seed=n + block)
    if nan_at is not None and n > nan_at:
        t.x[nan_at, 6] = math.nan
    for planned in (n, n + 33):
        rm = RunningMetrics(planned)
        for lo in range(0, n, block):
            rm.add_rows(t.x[lo : lo + block], t.u[lo : lo + block])
        got, want = rm.values(), _feed(t, planned).values()
        assert got.keys() == want.keys()
        for k, v in want.items():
            assert got[k] == v or (math.isnan(v) and math.isnan(got[k])), k
