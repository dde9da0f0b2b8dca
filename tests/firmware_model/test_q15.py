"""Q15 primitives against exact integer arithmetic and against CMSIS-DSP (cmsisdsp 1.10.1)."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import q15

try:
    import cmsisdsp
except ImportError:  # an optional test dependency: only the tests against it skip
    cmsisdsp = None
needs_cmsisdsp = pytest.mark.skipif(
    cmsisdsp is None, reason="cmsisdsp not installed: pip install -e '.[test]'"
)

INT16 = st.integers(q15.INT16_MIN, q15.INT16_MAX)
ALL16 = np.arange(q15.INT16_MIN, q15.INT16_MAX + 1, dtype=np.int64)
# Edge table: rails, +-1, zero and the values where carries and rounding change.
EDGES = [0, 1, -1, 2, -2, 0x3FFF, 0x4000, -0x4000, -0x4001, 0x7FFE, 0x7FFF, -0x7FFF, -0x8000]


def i16(values) -> np.ndarray:
    """An int16 array for cmsisdsp, refusing values it would wrap silently."""
    a = np.asarray(values, dtype=np.int64)
    assert a.ndim == 1 and a.size > 0
    assert a.min() >= q15.INT16_MIN and a.max() <= q15.INT16_MAX, "cmsisdsp wraps silently"
    return a.astype(np.int16)


def cmsis(fn, *arrays_and_args):
    """Call a cmsisdsp vector function, checking every array has the same length (it
    reads past a short buffer) and the result has that length and dtype int16."""
    arrays = [a for a in arrays_and_args if isinstance(a, np.ndarray)]
    n = arrays[0].size
    assert all(a.size == n and a.dtype == np.int16 for a in arrays)
    out = np.asarray(fn(*arrays_and_args))
    assert out.size == n and out.dtype == np.int16
    return out.astype(np.int64)


def exact_sat16(x: int) -> int:
    return max(-32768, min(32767, x))


# --- exact arithmetic, the whole int16 domain for unary ops, edge table x edge table --------


def test_all_zero():
    assert q15.add_q15(0, 0) == q15.sub_q15(0, 0) == q15.mult_q15(0, 0) == 0
    assert q15.scale_q15(0, 0, 0) == q15.shift_q15(0, 3) == q15.negate_q15(0) == 0
    assert q15.abs_q15(0) == q15.sign(0) == 0


@pytest.mark.parametrize("bits", [2, 8, 16, 17, 32])
def test_ssat_limits(bits):
    hi, lo = 2 ** (bits - 1) - 1, -(2 ** (bits - 1))
    assert q15.ssat(hi + 1, bits) == hi and q15.ssat(lo - 1, bits) == lo
    assert q15.ssat(hi, bits) == hi and q15.ssat(lo, bits) == lo and q15.ssat(0, bits) == 0


def test_unary_whole_domain_exact():
    for x in range(q15.INT16_MIN, q15.INT16_MAX + 1):
        assert q15.negate_q15(x) == exact_sat16(-x)
        assert q15.abs_q15(x) == exact_sat16(abs(x))
        assert q15.sign(x) == (x > 0) - (x < 0)
    assert q15.negate_q15(-32768) == 32767 and q15.abs_q15(-32768) == 32767


@pytest.mark.parametrize("a", EDGES)
@pytest.mark.parametrize("b", EDGES)
def test_binary_edges_exact(a, b):
    assert q15.add_q15(a, b) == exact_sat16(a + b)
    assert q15.sub_q15(a, b) == exact_sat16(a - b)
    assert q15.mult_q15(a, b) == exact_sat16(math.floor(a * b / 32768))


@given(INT16, INT16)
def test_binary_exact(a, b):
    assert q15.add_q15(a, b) == exact_sat16(a + b)
    assert q15.sub_q15(a, b) == exact_sat16(a - b)
    assert q15.mult_q15(a, b) == exact_sat16(math.floor(a * b / 32768))


@given(INT16, INT16, st.integers(-14, 15))
def test_scale_exact(x, fract, shift):
    assert q15.scale_q15(x, fract, shift) == exact_sat16(
        math.floor(x * fract * 2.0 ** (shift - 15))
    )


@given(INT16, st.integers(-15, 15))
def test_shift_exact(x, shift):
    assert q15.shift_q15(x, shift) == exact_sat16(math.floor(x * 2.0**shift))


def test_mult_only_overflow_is_minus_one_squared():
    assert q15.mult_q15(-32768, -32768) == 32767
    assert q15.mult_q15(-32768, 32767) == -32767
    assert q15.mult_q15(-3, 1) == -1  # floor, not truncation toward zero


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_round_to_int_half_away(x):
    r = q15.round_to_int(x)
    assert abs(r - x) <= 0.5
    if abs(abs(x - math.trunc(x)) - 0.5) == 0:
        assert abs(r) > abs(x)


# --- bit-exact against CMSIS-DSP's portable build --------------------------------------------


@needs_cmsisdsp
def test_cmsis_unary_whole_domain():
    x = i16(ALL16)
    np.testing.assert_array_equal(
        cmsis(cmsisdsp.arm_negate_q15, x), [q15.negate_q15(v) for v in ALL16]
    )
    np.testing.assert_array_equal(cmsis(cmsisdsp.arm_abs_q15, x), [q15.abs_q15(v) for v in ALL16])


@needs_cmsisdsp
@pytest.mark.parametrize("shift", [-15, -8, -1, 0, 1, 3, 8, 15])
def test_cmsis_shift_whole_domain(shift):
    got = cmsis(cmsisdsp.arm_shift_q15, i16(ALL16), shift)
    np.testing.assert_array_equal(got, [q15.shift_q15(v, shift) for v in ALL16])


@needs_cmsisdsp
@pytest.mark.parametrize("fract", [-32768, -16384, -1, 0, 1, 16384, 26214, 32767])
@pytest.mark.parametrize("shift", [-14, -3, 0, 2, 3, 8, 15])
def test_cmsis_scale_whole_domain(fract, shift):
    got = cmsis(cmsisdsp.arm_scale_q15, i16(ALL16), fract, shift)
    np.testing.assert_array_equal(got, [q15.scale_q15(v, fract, shift) for v in ALL16])


@needs_cmsisdsp
def test_cmsis_binary_edge_table():
    a = i16([x for x in EDGES for _ in EDGES])
    b = i16([y for _ in EDGES for y in EDGES])
    for fn, ref in (
        (cmsisdsp.arm_add_q15, q15.add_q15),
        (cmsisdsp.arm_sub_q15, q15.sub_q15),
        (cmsisdsp.arm_mult_q15, q15.mult_q15),
    ):
        want = [ref(int(x), int(y)) for x, y in zip(a, b, strict=True)]
        np.testing.assert_array_equal(cmsis(fn, a, b), want)


@needs_cmsisdsp
@given(st.lists(st.tuples(INT16, INT16), min_size=1, max_size=64))
def test_cmsis_binary_random(pairs):
    a = i16([p[0] for p in pairs])
    b = i16([p[1] for p in pairs])
    for fn, ref in (
        (cmsisdsp.arm_add_q15, q15.add_q15),
        (cmsisdsp.arm_sub_q15, q15.sub_q15),
        (cmsisdsp.arm_mult_q15, q15.mult_q15),
    ):
        want = [ref(x, y) for x, y in pairs]
        np.testing.assert_array_equal(cmsis(fn, a, b), want)


@needs_cmsisdsp
@given(st.lists(INT16, min_size=1, max_size=64), INT16, INT16)
def test_cmsis_clip(xs, lo, hi):
    lo, hi = min(lo, hi), max(lo, hi)
    got = cmsis(cmsisdsp.arm_clip_q15, i16(xs), lo, hi)
    np.testing.assert_array_equal(got, [q15.clip(x, lo, hi) for x in xs])


@needs_cmsisdsp
def test_cmsis_float_conversions():
    # float32-representable inputs: cmsisdsp converts in single precision.
    xs = np.array(
        [
            0.0,
            0.5 / 32768,
            1.5 / 32768,
            -1.5 / 32768,
            0.25,
            -0.25,
            0.999969482421875,
            1.0,
            -1.0,
            -1.5,
            2.0,
            1e-3,
            -1e-3,
        ],
        dtype=np.float32,
    )
    got = np.asarray(cmsisdsp.arm_float_to_q15(xs)).astype(np.int64)
    np.testing.assert_array_equal(got, [q15.float_to_q15(float(x)) for x in xs])
    back = np.asarray(cmsisdsp.arm_q15_to_float(i16(EDGES)))
    np.testing.assert_array_equal(back, [q15.q15_to_float(v) for v in EDGES])


def test_exact_tests_run_without_cmsisdsp():
    """Without cmsisdsp the CMSIS comparisons skip, one by one; the rest still runs."""
    blocked = (
        "import sys; sys.modules['cmsisdsp'] = None; import pytest; "
        "sys.exit(pytest.main([sys.argv[1], '-q', '-rs', '-p', 'no:cacheprovider', "
        "'-k', 'not without_cmsisdsp']))"
    )
    r = subprocess.run(
        [sys.executable, "-c", blocked, __file__],
        cwd=Path(__file__).resolve().parents[2],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    summary = r.stdout.strip().splitlines()[-1]
    assert " passed" in summary and " skipped" in summary and "failed" not in summary, summary
    assert "cmsisdsp not installed" in r.stdout
