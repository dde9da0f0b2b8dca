"""``python -m tools.bench``: the model rows run and print numbers; the loop helpers return
sane figures. No assertion is on a time: the benchmark is the measurement, and a test
checks only that each figure is produced, finite, positive and in the unit it claims."""

import json
import math
from pathlib import Path

import pytest

from rig.cli import EXIT_USAGE, run_main
from rig.offline import c_batch
from tools import bench, bench_page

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
        # the SIL batch (tools.bench_faults): this process, and on Dask at 1 and 2 workers
        for key in ("sil_runs_per_s_core", "sil_instance_ticks_per_s", "sil_runs_per_s_1w",
                    "sil_runs_per_s_2w"):  # fmt: skip
            assert _positive_finite(res[key]), key
        for key in ("sil_core_time_over_c_batch", "sil_with_metrics_time_over_c_batch"):
            assert _positive_finite(res["sil"][key]), key  # tools.bench_sil's
        assert res["scaling_efficiency_sil_2w_percent"] == pytest.approx(
            100 * res["sil_runs_per_s_2w"] / (2 * res["sil_runs_per_s_1w"])
        )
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


# -- the benchmark page (--markdown): numbers faked, nothing timed -------------------------------

_RT = {
    "lateness_us_p50": 1.0, "lateness_us_p99": 7.0, "lateness_us_max": 707.0,
    "deadline_misses": 2, "ticks": 15_000, "cpu_us_per_tick_plant": 20.0,
    "cpu_us_per_tick_firmware": 26.25, "cpu_us_per_tick_plant_outputs": 6.8,
    "latency_us_p50": 499.0, "latency_us_p99": 517.0, "process_cpu_percent": 100.0,
}  # fmt: skip
FAKE = {
    "q15_step_us": 1.151, "f64_step_us": 1.02, "plant_rk4_step_us": 2.11,
    "loop_q15_15s_s": 0.097, "loop_f64_15s_s": 0.09, "loop_plain_float_15s_s": 0.0679,
    "batch_setup_s": 0.2, "batch_instance_ticks_per_s_process": 9.64e6,
    "batch_instance_ticks_per_s_1w": 8.93e6, "batch_instance_ticks_per_s_2w": 19.1e6,
    "scaling_efficiency_2w_percent": 106.9, "task_overhead_ms": 3.43,
    "task_overhead_percent": 0.19, "task_overhead_small_ms": 2.56,
    "task_overhead_small_percent": 4.9, "lockstep_runs_per_s_per_worker": 0.59,
    "lockstep_run_s": 15.0, "batch_c_instance_ticks_per_s": 20.98e6,
    "bare_c_loop_instance_ticks_per_s": 22.13e6, "c_backend_time_over_bare_c": 1.05,
    "batch_c_instance_ticks_per_s_1w": 23.09e6, "batch_c_instance_ticks_per_s_2w": 42.22e6,
    "scaling_efficiency_c_2w_percent": 91.4, "batch_c_1w_time_per_core_over_bare_c": 0.96,
    "batch_c_2w_time_per_core_over_bare_c": 1.05,
    "codec": {"sensor": {"ours_us": 0.69, "cantools_us": 8.11},
              "torque": {"ours_us": 0.74, "cantools_us": 9.58}},
    "sil_runs_per_s_core": 131.2, "sil_run_s": 15.0, "sil_instance_ticks_per_s": 2.1e6,
    "sil": {"sil_core_time_over_c_batch": 3.1, "sil_with_metrics_time_over_c_batch": 9.5},
    "sil_runs_per_s_1w": 120.0, "sil_runs_per_s_2w": 230.0,
    "scaling_efficiency_sil_2w_percent": 95.8, "rig_worker_s": 1.15, "rig_worker_run_s": 15.0,
    "rig_worker_rig_run_s": 1.1, "rig_worker_in_process_s": 1.12,
    "rig_worker_over_rig_run": 1.045, "rig_campaign_sensor_faults_wall_s": 4.2,
    "rig_campaign_fault_matrix_wall_s": 420.0, "rig_campaign_fault_matrix_pass_rate": 0.5,
    "rig_lockstep": {"wall_s": 0.532, "realtime_factor": 28.2},
    "rig_realtime_spin1000": _RT, "rig_realtime_spin0": {**_RT, "process_cpu_percent": 20.0},
    "bare_loop_spin1000": {"p50": 0.0, "p99": 0.0, "max": 3.0, "miss_percent": 0.0},
    "bare_loop_spin0": {"p50": 50.0, "p99": 198.0, "max": 900.0, "miss_percent": 0.3},
    "python_can_cyclic_task": {"p50": 36.0, "p99": 236.0, "max": 7246.0},
}  # fmt: skip
MACHINE = bench_page.Machine(cpu="Example CPU @ 2.0GHz", cores=2, python="3.11.2", numpy="1.26.4")


@pytest.fixture
def faked(monkeypatch: pytest.MonkeyPatch) -> list[tuple[bool, bool]]:
    """tools.bench with its measurements, machine and day faked: what measure() was asked."""
    asked: list[tuple[bool, bool]] = []

    def measure(quick: bool, skip_rig: bool, fault_matrix: bool) -> dict[str, object]:
        asked.append((quick, skip_rig))
        if skip_rig:
            return {k: v for k, v in FAKE.items() if not k.startswith(("rig_", "bare_", "codec",
                                                                        "python_can"))}  # fmt: skip
        return dict(FAKE)

    monkeypatch.setattr(bench, "measure", measure)
    monkeypatch.setattr(bench_page, "this_machine", lambda: MACHINE)
    monkeypatch.setattr(bench_page, "today", lambda: "2026-12-23")
    return asked


def _section(page: str, title: str) -> list[str]:
    return page.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0].strip().splitlines()


def test_the_markdown_page_comes_out_of_the_command(faked, tmp_path: Path) -> None:
    page_file = tmp_path / "benchmarks.md"
    assert bench.main(["--markdown", str(page_file)]) == 0
    assert faked == [(False, False)]
    page = page_file.read_text(encoding="utf-8")
    assert page.startswith("# Benchmarks\n")
    assert _section(page, "The machine")[2:] == [
        "| measured on | 2026-12-23 |",
        "| CPU | Example CPU @ 2.0GHz |",
        "| cores | 2 |",
        "| Python | 3.11.2 |",
        "| numpy | 1.26.4 |",
        "| command | `python -m tools.bench` |",
    ]
    rows = _section(page, "The table")
    assert rows[:2] == ["| row | measured | target |", "|---|---|---|"]
    assert len(rows) == 2 + len(bench_page.ROWS)  # every row measured, every row written
    assert "| scalar Q15 step, both links | 1.15 µs | ≤ 10 µs |" in rows
    assert "| rig lock-step 15 s, virtual bus | 0.532 s, 28.2x real time | ≥ 10x |" in rows
    assert (  # 2 misses of 2 x 15,000 ticks
        "| rig real time (default, polling): lateness p50 / p99 / max, deadline misses "
        "| 1 / 7 / 707 µs, misses 0.007 % | p99 ≤ 150 µs, misses ≤ 0.1 % |"
    ) in rows
    assert "(the Q15 loop takes 1.43x)" in page and "## What the rows measure" in page


def test_a_run_without_the_rig_leaves_its_rows_out_and_says_how_it_ran(faked, tmp_path) -> None:
    page_file = tmp_path / "b.md"
    assert bench.main(["--quick", "--skip-rig", "--markdown", str(page_file)]) == 0
    page = page_file.read_text(encoding="utf-8")
    assert "| command | `python -m tools.bench --quick --skip-rig` |" in page
    rows = _section(page, "The table")
    assert not [r for r in rows if r.startswith(("| rig ", "| codec", "| bare 1 kHz"))]
    assert "| scalar Q15 step, both links | 1.15 µs | ≤ 10 µs |" in rows


def test_an_existing_page_is_refused_before_any_row(faked, tmp_path, capsys) -> None:
    page_file = tmp_path / "benchmarks.md"
    page_file.write_text("precious")
    assert run_main(bench.PROG, bench.main, ["--markdown", str(page_file)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(page_file) in err[0] and "--force" in err[0]
    assert page_file.read_text() == "precious" and faked == []  # nothing measured
    assert bench.main(["--force", "--markdown", str(page_file)]) == 0
    assert page_file.read_text(encoding="utf-8").startswith("# Benchmarks\n")


def test_the_cpu_model_is_proc_cpuinfos(tmp_path: Path) -> None:
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: X\nmodel name\t: Example CPU @ 2.0GHz\n")
    assert bench_page._cpu_model(info) == "Example CPU @ 2.0GHz"
    m = bench_page.this_machine()
    assert m.cores >= 1 and m.python.count(".") == 2 and m.numpy
