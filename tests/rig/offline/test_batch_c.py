"""The C batch backend gives the numpy backend's BatchResult bit for bit.

Every field is compared as raw bits (a float that differs by one ulp fails),
over a few hundred instances with spread plant parameters and random initial
states, one of them driven into the actuator limit and one onto a sensor rail.
The C quantiser and RK4 step are checked one call at a time against the Python
ones, half-way cases included. Skipped where there is no C compiler.
"""

import os
import subprocess
from dataclasses import fields, replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.formats import PH_LSB_RAD, TH_LSB_RAD, THD_LSB_RAD_S
from firmware_model.params import SmcParams
from rig.offline import c_batch
from rig.offline.batch import BatchResult, concat_results, run_batch_q15, sample_instances
from rig.plant.physics import PlantParams, link_coeffs, rk4_link
from rig.plant.sensors import quantise, quantise_array

pytestmark = pytest.mark.skipif(
    c_batch.unavailable() is not None, reason=f"C backend: {c_batch.unavailable()}"
)

N_INST = 300
TICKS = 2000
SATURATING = 0  # instance index: a joint rate far beyond what u_max can hold
ON_RAIL = 1  # instance index: an angle beyond the sensor's full scale


def _bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.uint64) if a.dtype == np.float64 else a


def assert_same(a: BatchResult, b: BatchResult) -> None:
    for f in fields(BatchResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is None or y is None:
            assert x is None and y is None, f.name
            continue
        assert x.dtype == y.dtype and x.shape == y.shape, f.name
        assert np.array_equal(_bits(x), _bits(y)), f"{f.name}: {np.sum(x != y)} differ"


def _instances(seed: int) -> tuple[list[SmcParams], list[PlantParams], list[tuple[float, ...]]]:
    smcs, plants, _ = sample_instances(N_INST, 10.0, seed=seed)
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-1.0, 1.0, size=(N_INST, 8)) * np.tile([0.5, 1.0, 0.01, 0.5], 2)
    x0[SATURATING, [1, 5]] = 3.9  # rad/s: the law asks for ~8 N m, u_max is 0.5
    x0[ON_RAIL, [0, 4]] = (5.0, -5.0)  # rad: beyond TH_FS = 4, the quantiser clips
    return smcs, plants, [tuple(map(float, r)) for r in x0]


@pytest.mark.parametrize("phi", [None, 0.02])
def test_every_field_is_bit_identical(phi):
    smcs, plants, x0s = _instances(seed=7)
    smcs = [SmcParams(phi=phi)] * N_INST
    a = run_batch_q15(TICKS * 1e-3, smcs, plants, x0s)
    b = run_batch_q15(TICKS * 1e-3, smcs, plants, x0s, backend="c")
    assert_same(a, b)
    assert a.output_saturations[SATURATING] > 0  # the clipping path ran
    assert N_INST % c_batch.CHUNK != 0  # and a partial last chunk


def test_history_is_bit_identical():
    smcs, plants, x0s = _instances(seed=8)
    a = run_batch_q15(0.3, smcs, plants, x0s, record=True)
    b = run_batch_q15(0.3, smcs, plants, x0s, record=True, backend="c")
    assert b.x_history is not None and b.x_history.shape == (300, 8, N_INST)
    assert_same(a, b)


def test_chunks_of_any_size_give_the_same_bits():
    smcs, plants, x0s = _instances(seed=9)
    whole = run_batch_q15(0.2, smcs, plants, x0s, backend="c")
    parts = [
        run_batch_q15(0.2, smcs[a:b], plants[a:b], x0s[a:b], backend="c")
        for a, b in ((0, 1), (1, 130), (130, N_INST))
    ]
    assert_same(whole, concat_results(parts))


def test_a_diverging_instance_stays_its_own():
    # At a 99 % spread RK4 at 1 ms goes unstable for some arms: their states end NaN in
    # both backends; its torque (u means, saturation count) is not compared (numpy casts
    # a NaN sensor value to a platform-defined integer, C reads it as 0); every other
    # field and every other instance are.
    smcs, plants, x0s = sample_instances(2000, 99.0, seed=5)
    with np.errstate(all="ignore"):
        a = run_batch_q15(1.0, smcs, plants, x0s)
    bad = np.flatnonzero(~np.isfinite(a.x_final).all(axis=1))
    assert bad.size >= 1
    keep = sorted({*bad.tolist(), 0, 1, 2})
    pick = [smcs[i] for i in keep], [plants[i] for i in keep], [x0s[i] for i in keep]
    with np.errstate(all="ignore"):
        a = run_batch_q15(1.0, *pick)
    b = run_batch_q15(1.0, *pick, backend="c")
    fin = np.isfinite(a.x_final).all(axis=1)
    assert np.array_equal(fin, np.isfinite(b.x_final).all(axis=1)) and not fin.all()
    # What the torque did once the sensors read NaN is the cast's (u means, saturations).
    torque = ("u1_mean", "u2_mean", "output_saturations")
    a = replace(a, **{k: np.where(fin, getattr(a, k), 0) for k in torque})
    b = replace(b, **{k: np.where(fin, getattr(b, k), 0) for k in torque})
    for f in fields(BatchResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is not None:
            assert np.array_equal(x, y, equal_nan=True), f.name


LSBS = [TH_LSB_RAD, THD_LSB_RAD_S, PH_LSB_RAD]
EDGES = [
    0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994,
    32766.5, -32767.5, 32767.49, 32767.5, -32768.49, -32768.5, 1e300, -1e300, 5e-324,
    float("inf"), float("-inf"),
]  # fmt: skip


@pytest.mark.parametrize("lsb", LSBS)
def test_quantiser_half_way_and_rails(lsb):
    # Half away from zero, not numpy's rint (half to even): 0.5 -> 1, 2.5 -> 3, -1.5 -> -2.
    lib = c_batch.library()
    xs = np.array(EDGES) * lsb
    want = quantise_array(xs, lsb)
    got = np.array([lib.quantise(x, 1.0 / lsb) for x in xs])
    assert got.tolist() == want.tolist()
    finite = np.isfinite(xs)  # the scalar quantiser refuses an infinity
    assert got[finite].tolist() == [quantise(float(x), lsb)[0] for x in xs[finite]]
    assert got[[2, 6, 7]].tolist() == [1, 3, -3]


@given(st.floats(allow_nan=False, width=64), st.sampled_from(LSBS))
def test_quantiser_equals_numpy(x, lsb):
    with np.errstate(over="ignore"):  # x / lsb beyond the double range: inf, the rail
        want = int(quantise_array(np.array([x]), lsb)[0])
    assert c_batch.library().quantise(x, 1.0 / lsb) == want


finite_floats = st.floats(-1e3, 1e3, allow_nan=False)


@given(
    st.tuples(finite_floats, finite_floats, finite_floats, finite_floats),
    st.floats(-0.5, 0.5),
    st.floats(0.5, 1.5),
)
def test_rk4_step_equals_python(x, u, scale):
    lib = c_batch.library()
    c = link_coeffs(1.99 * scale, 20.1, 0.099 * scale, 0.00195 / scale)
    cc = c_batch.LinkCoeffsC(c.b_je, c.k_je, c.inv_je, c.k_sum)
    xc = c_batch.LinkStateC(*x)
    lib.rk4_link(cc, xc, u, 1e-3)
    want = np.array(rk4_link(c, *x, u, 1e-3))
    got = np.array([xc.th, xc.thd, xc.ph, xc.phd])
    assert np.array_equal(want.view(np.uint64), got.view(np.uint64)), (want, got)


def test_the_build_keeps_fp_contraction_off(tmp_path):
    # Without it gcc fuses a * b + c into one FMA where the CPU has one: an ulp off numpy.
    r = subprocess.run(
        ["make", "-n", "-C", str(c_batch.C_DIR), f"BUILD={tmp_path}",
         str(tmp_path / c_batch.LIBRARY), str(tmp_path / c_batch.BARE_LOOP)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    compiles = [line for line in r.stdout.splitlines() if " -o " in line]
    assert len(compiles) == 2 and all("-ffp-contract=off" in line for line in compiles)


def test_bad_backend_is_refused():
    smcs, plants, x0s = sample_instances(2, 1.0, seed=1)
    with pytest.raises(ValueError, match="backend 'fortran'"):
        run_batch_q15(0.01, smcs, plants, x0s, backend="fortran")


def test_no_compiler_is_one_line_exit_2(run_module, one_line_error, tmp_path):
    env = {**os.environ, "CC": "/nonexistent/cc", "XDG_CACHE_HOME": str(tmp_path)}
    met = tmp_path / "m.json"
    r = run_module("rig.simulate", "--batch", "4", "--backend", "c", "--metrics", str(met), env=env)
    line = one_line_error(r, "--backend c", "no C compiler", "drop --backend c")
    assert "/nonexistent/cc" in line and not met.exists()


def test_simulate_writes_the_same_metrics_with_either_backend(run_module, tmp_path):
    outs = []
    for backend in ("numpy", "c"):
        out = tmp_path / f"{backend}.json"
        args = ("--batch", "40", "--duration", "0.5", "--spread", "20", "--quiet")
        r = run_module("rig.simulate", *args, "--backend", backend, "--metrics", str(out))
        assert r.returncode == 0, r.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
