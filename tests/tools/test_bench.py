"""``python -m tools.bench``: the model rows run and print numbers; the loop helpers return
sane figures. No assertion is on a time: the benchmark is the measurement, and a test
checks only that each figure is produced, finite, positive and in the unit it claims."""

import json
import math

import pytest

from rig.offline import c_batch
from tools import bench

MODEL_ROWS = {  # json key -> (the unit the table prints it in, the row's label)
    "q15_step_us": ("us", "scalar Q15 step, both links"),
    "f64_step_us": ("us", "f64 step, both links"),
    "plant_rk4_step_us": ("us", "plant RK4 step, both links"),
    "loop_q15_15s_s": ("s", "15 s closed loop, Q15"),
    "loop_f64_15s_s": ("s", "15 s closed loop, f64"),
    "loop_plain_float_15s_s": ("s", "15 s plain-Python float loop"),
    "batch_setup_s": ("s", "set-up (init 10,000 instances)"),
}


def _positive_finite(x: object) -> bool:
    return isinstance(x, float | int) and math.isfinite(x) and x > 0


def test_bare_loop_reports_every_tick():
    b = bench.bare_loop_lateness(0.05, spin_ns=0)
    assert set(b) == {"p50", "p99", "max", "miss_percent"}
    assert all(math.isfinite(v) for v in b.values())
    assert 0 <= b["p50"] <= b["p99"] <= b["max"]
    assert 0 <= b["miss_percent"] <= 100


def test_per_call_us_is_the_best_run_per_call():
    calls = []
    us = bench.per_call_us(lambda: calls.append(1), number=100, repeat=3)
    assert len(calls) == 300  # repeat x number calls, one figure per call
    assert _positive_finite(us) and us < 1e6  # a no-op call is far below a second


def test_model_rows_print_and_write_json(run_module, tmp_path):
    out = tmp_path / "bench.json"
    r = run_module("tools.bench", "--quick", "--skip-rig", "--json", str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    for key, (unit, label) in MODEL_ROWS.items():
        assert _positive_finite(res[key]), key
        (row,) = [line for line in r.stdout.splitlines() if line.strip().startswith(label)]
        value, printed_unit = row[44:].split()[:2]
        assert printed_unit == unit, row
        # The table prints the JSON figure, in the JSON key's unit (us or s).
        assert float(value) == round(res[key], 3 if unit == "s" else 2), row
    for workers in (1, 2):
        rate = res[f"batch_instance_ticks_per_s_{workers}w"]
        assert _positive_finite(rate)
    # The engine's rows (tools.bench_campaign): figures, whatever they are on this host.
    for key in ("batch_instance_ticks_per_s_process", "scaling_efficiency_2w_percent",
                "task_overhead_ms", "lockstep_runs_per_s_per_worker"):  # fmt: skip
        assert math.isfinite(res[key]), key
    assert _positive_finite(res["lockstep_runs_per_s_per_worker"])
    if c_batch.unavailable() is None:
        backend, bare = (
            res["batch_c_instance_ticks_per_s"],
            res["bare_c_loop_instance_ticks_per_s"],
        )
        assert _positive_finite(backend) and _positive_finite(bare)
        assert res["c_backend_time_over_bare_c"] == pytest.approx(bare / backend)
        assert "bare C loop, N=10000, 3000 ticks" in r.stdout
    # Units agree: 15,000 Q15 steps (us each) fit inside the 15 s Q15 loop (s) they are part of.
    assert res["loop_q15_15s_s"] > 15_000 * res["q15_step_us"] * 1e-6


def test_existing_json_is_refused_before_any_row(run_module, one_line_error, tmp_path):
    out = tmp_path / "bench.json"
    out.write_text("precious")
    line = one_line_error(run_module("tools.bench", "--skip-rig", "--json", str(out)))
    assert str(out) in line and "--force" in line and out.read_text() == "precious"


def test_the_outputs_bench_sees_a_flush_every_100_ticks(tmp_path):
    # tools.bench_outputs reads the run's tick at each flush from the running metrics:
    # lock-step hands them blocks of rows, and a spy on the row path alone saw no ticks.
    from tools.bench_outputs import flush_intervals

    res = flush_intervals(1.0, tmp_path)
    for name in ("trace", "log", "metrics"):
        assert res[f"{name}_gap_ticks_max"] == 100, name
    assert res["log_flushes"] == res["metrics_flushes"] == 10
