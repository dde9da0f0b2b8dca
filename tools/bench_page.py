"""The benchmark page, ``docs/benchmarks.md``: ``python -m tools.bench --markdown FILE``.

A pure function of the numbers ``tools.bench`` measured (its ``--json`` document) and
the machine they were measured on: a header of its own naming the machine and the day,
the table, and what each row measures. The page is data, written whole by each run;
nothing else edits it.
"""

import datetime
import os
import platform
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

Res = Mapping[str, Any]


@dataclass(frozen=True)
class Machine:
    """Where the numbers were measured."""

    cpu: str  # /proc/cpuinfo's model name
    cores: int  # logical CPUs the process may use
    python: str
    numpy: str


def _cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    try:
        text = cpuinfo.read_text(encoding="utf-8")
    except OSError:
        return platform.processor() or "unknown"
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name":
            return value.strip()
    return platform.processor() or "unknown"


def this_machine() -> Machine:
    """The machine this process runs on."""
    return Machine(
        cpu=_cpu_model(),
        cores=len(os.sched_getaffinity(0)),
        python=platform.python_version(),
        numpy=np.__version__,
    )


def today() -> str:
    return datetime.date.today().isoformat()


def _get(res: Res, path: str) -> Any:
    """``res["a"]["b"]`` for ``"a.b"``; KeyError when the run did not measure it."""
    node: Any = res
    for part in path.split("."):
        node = node[part]
    return node


def _rt(key: str, res: Res) -> str:
    rt = res[key]
    miss = 100.0 * rt["deadline_misses"] / (2 * rt["ticks"])
    return (
        f"{rt['lateness_us_p50']:.0f} / {rt['lateness_us_p99']:.0f} / "
        f"{rt['lateness_us_max']:.0f} µs, misses {miss:.3f} %"
    )


def _rt_cpu(key: str, res: Res) -> str:
    rt = res[key]
    cpu = rt["cpu_us_per_tick_plant"] + rt["cpu_us_per_tick_firmware"]
    outs = rt.get("cpu_us_per_tick_plant_outputs")
    extra = f" (+ {outs:.1f} µs of the plant's outputs after its tick)" if outs else ""
    return f"{cpu:.1f} µs{extra} / {rt['process_cpu_percent']:.0f} % of a core"


def _bare(res: Res) -> str:
    poll, sleep = res["bare_loop_spin1000"], res["bare_loop_spin0"]
    return (
        f"{poll['p99']:.0f} µs, {poll['miss_percent']:.3f} % / "
        f"{sleep['p99']:.0f} µs, {sleep['miss_percent']:.3f} %"
    )


def _mits(x: float) -> str:
    return f"{x / 1e6:.2f} M instance-ticks/s"


Row = tuple[str, Callable[[Res], str], str]

# (row, its measured figure from the numbers, target). A row whose numbers a run did not
# measure (--skip-rig, no C compiler) is left out of the page.
ROWS: tuple[Row, ...] = (
    ("scalar Q15 step, both links", lambda r: f"{r['q15_step_us']:.2f} µs", "≤ 10 µs"),
    ("f64 step, both links", lambda r: f"{r['f64_step_us']:.2f} µs", ""),
    ("plant RK4 step, both links", lambda r: f"{r['plant_rk4_step_us']:.2f} µs", ""),
    (
        "15 s closed loop, Q15 (`rig.simulate`)",
        lambda r: f"{r['loop_q15_15s_s']:.3f} s",
        "≤ 0.75 s",
    ),
    ("15 s closed loop, f64", lambda r: f"{r['loop_f64_15s_s']:.3f} s", ""),
    (
        "15 s plain-Python float loop (the yardstick)",
        lambda r: (
            f"{r['loop_plain_float_15s_s']:.3f} s (the Q15 loop takes "
            f"{r['loop_q15_15s_s'] / r['loop_plain_float_15s_s']:.2f}x)"
        ),
        "",
    ),
    (
        "batch N = 10,000, numpy, this process",
        lambda r: _mits(r["batch_instance_ticks_per_s_process"]),
        "",
    ),
    (
        "batch on Dask, numpy, 1 / 2 LocalCluster workers",
        lambda r: (
            f"{r['batch_instance_ticks_per_s_1w'] / 1e6:.2f} / "
            f"{_mits(r['batch_instance_ticks_per_s_2w'])}"
        ),
        "",
    ),
    (
        "Dask, numpy: scaling efficiency, 2 workers",
        lambda r: f"{r['scaling_efficiency_2w_percent']:.1f} %",
        "≥ 85 %",
    ),
    (
        "Dask: overhead per task, a `paper-spread` chunk (500 × 15,000 ticks)",
        lambda r: f"{r['task_overhead_ms']:.2f} ms, {r['task_overhead_percent']:.2f} % of the task",
        "< 5 % of task time",
    ),
    (
        "Dask: overhead per task, a small task (200 × 500 ticks)",
        lambda r: (
            f"{r['task_overhead_small_ms']:.2f} ms, "
            f"{r['task_overhead_small_percent']:.1f} % of the task"
        ),
        "",
    ),
    (
        "Dask: lock-step runs per second per worker, 2 workers",
        lambda r: f"{r['lockstep_runs_per_s_per_worker']:.3f} ({r['lockstep_run_s']:g} s runs)",
        "",
    ),
    (
        "batch, C backend (`--backend c`, set-up included), this process",
        lambda r: (
            f"{_mits(r['batch_c_instance_ticks_per_s'])} (numpy "
            f"{r['batch_c_instance_ticks_per_s'] / r['batch_instance_ticks_per_s_process']:.2f}x"
            " slower)"
        ),
        "",
    ),
    (
        "bare C loop (`rig/offline/c/bench_bare.c`, timed inside C)",
        lambda r: (
            f"{_mits(r['bare_c_loop_instance_ticks_per_s'])} (the C backend takes "
            f"{r['c_backend_time_over_bare_c']:.2f}x its time)"
        ),
        "backend ≤ 1.3x",
    ),
    (
        "batch on Dask, C backend, 1 / 2 workers",
        lambda r: (
            f"{r['batch_c_instance_ticks_per_s_1w'] / 1e6:.2f} / "
            f"{_mits(r['batch_c_instance_ticks_per_s_2w'])} (scaling efficiency "
            f"{r['scaling_efficiency_c_2w_percent']:.1f} %)"
        ),
        "",
    ),
    (
        "Dask, C backend: per core, its time over the bare C loop's, 1 / 2 workers",
        lambda r: (
            f"{r['batch_c_1w_time_per_core_over_bare_c']:.2f}x / "
            f"{r['batch_c_2w_time_per_core_over_bare_c']:.2f}x"
        ),
        "≤ 1.3x",
    ),
    (
        "SIL batch (`--lockstep sil`): fault runs per second per core, this process",
        lambda r: (
            f"{r['sil_runs_per_s_core']:.1f} ({r['sil_run_s']:g} s runs, a campaign task: "
            f"{_mits(r['sil_instance_ticks_per_s'])})"
        ),
        "≥ 100 (15 s runs)",
    ),
    (
        "SIL batch: its time over the C batch backend's (the node, the frames, the faults): "
        "its C loop / with the rig's metrics",
        lambda r: (
            f"{_get(r, 'sil.sil_core_time_over_c_batch'):.2f}x / "
            f"{_get(r, 'sil.sil_with_metrics_time_over_c_batch'):.2f}x"
        ),
        "",
    ),
    (
        "Dask, SIL batch: fault runs per second, 1 / 2 workers",
        lambda r: (
            f"{r['sil_runs_per_s_1w']:.1f} / {r['sil_runs_per_s_2w']:.1f} (scaling efficiency "
            f"{r['scaling_efficiency_sil_2w_percent']:.1f} %)"
        ),
        "≥ 85 %",
    ),
    (
        "codec per frame, ours / cantools",
        lambda r: (
            f"sensor {_get(r, 'codec.sensor.ours_us'):.2f} / "
            f"{_get(r, 'codec.sensor.cantools_us'):.2f} µs, torque "
            f"{_get(r, 'codec.torque.ours_us'):.2f} / {_get(r, 'codec.torque.cantools_us'):.2f} µs"
        ),
        "",
    ),
    (
        "rig lock-step 15 s, virtual bus",
        lambda r: (
            f"{_get(r, 'rig_lockstep.wall_s'):.3f} s, "
            f"{_get(r, 'rig_lockstep.realtime_factor'):.1f}x real time"
        ),
        "≥ 10x",
    ),
    (
        "rig lock-step fault run on a Dask worker / `rig.run` (fresh process) / in-process",
        lambda r: (
            f"{r['rig_worker_s']:.3f} / {r['rig_worker_rig_run_s']:.3f} / "
            f"{r['rig_worker_in_process_s']:.3f} s ({r['rig_worker_run_s']:g} s runs; the "
            f"worker {r['rig_worker_over_rig_run']:.2f}x rig.run)"
        ),
        "worker ≤ 1.3x",
    ),
    (
        "rig campaign `sensor-faults`, 2 workers, Dask's start included",
        lambda r: f"{r['rig_campaign_sensor_faults_wall_s']:.1f} s",
        "≤ 5 s",
    ),
    (
        "rig campaign `fault-matrix`, 2 workers (`--fault-matrix`)",
        lambda r: (
            f"{r['rig_campaign_fault_matrix_wall_s'] / 60:.1f} min, pass rate "
            f"{100 * r['rig_campaign_fault_matrix_pass_rate']:.1f} %"
        ),
        "≤ 10 min",
    ),
    (
        "rig real time (default, polling): lateness p50 / p99 / max, deadline misses",
        lambda r: _rt("rig_realtime_spin1000", r),
        "p99 ≤ 150 µs, misses ≤ 0.1 %",
    ),
    (
        "rig real time (default): CPU per tick, plant + firmware / process CPU",
        lambda r: _rt_cpu("rig_realtime_spin1000", r),
        "≤ 100 µs",
    ),
    (
        "rig real time (default): latency sensor → torque p50 / p99",
        lambda r: (
            f"{_get(r, 'rig_realtime_spin1000.latency_us_p50'):.0f} / "
            f"{_get(r, 'rig_realtime_spin1000.latency_us_p99'):.0f} µs"
        ),
        "",
    ),
    (
        "rig real time, `--spin-us 0` (sleeping): lateness p50 / p99 / max, misses",
        lambda r: _rt("rig_realtime_spin0", r),
        "",
    ),
    (
        "rig real time, `--spin-us 0`: CPU per tick / process CPU",
        lambda r: _rt_cpu("rig_realtime_spin0", r),
        "",
    ),
    ("bare 1 kHz loop, polling / sleeping: p99, misses", _bare, ""),
    (
        "python-can's 1 ms cyclic task: lateness p50 / p99 / max",
        lambda r: (
            f"{_get(r, 'python_can_cyclic_task.p50'):.0f} / "
            f"{_get(r, 'python_can_cyclic_task.p99'):.0f} / "
            f"{_get(r, 'python_can_cyclic_task.max'):.0f} µs"
        ),
        "beat it",
    ),
)

INTRO = """\
`python -m tools.bench` measures every row side by side in one run; this page is one
such run, written whole by `python -m tools.bench --markdown docs/benchmarks.md`
(`--force` to replace it). The figures are the machine's, not the code's alone: they
move by tens of per cent between runs on a shared host, the ratios less. The
measurement is the benchmark, not a test: no test fails on a time.
"""

EXPLAINED = """\
## What the rows measure

- **The steps and loops** time one call (best of five runs of many calls) and a whole
  15 s closed loop (best of three). The plain-Python float loop is the same system
  written inline with no structure at all: the yardstick for what the Q15 loop's
  structure costs.
- **The batch rows** run 10,000 instances (the `--spread 2` plants of
  `rig.simulate --batch`) over 15,000 ticks, in instance-ticks per second; the
  single-process row subtracts the set-up (a 1-tick run). The batch path is
  memory-bound numpy (about 130 operations on (2, N) arrays a tick).
- **The Dask rows** time the engine with the work it runs: N instances split into one
  task per worker, the set-up and transfer of a 1-tick run subtracted (as the
  single-process row does). A task's overhead is the client's wall time less the
  tasks' own time as each worker measured all of it (its sampling too), over 10 tasks
  on one worker. A campaign's tasks are chunks of 250-500 instances (the spec's
  `chunk`), hundreds of ms each, where a few ms a task is well under 1 %; only tasks of
  a few tens of ms come near 5 %. A campaign's batch instance also pays for its
  `RunConfig` (the scenario with its keys set, validated), which these rows do not
  include. Scaling efficiency is the 2-worker rate over twice the 1-worker rate.
- **The C rows**: the C backend runs the firmware's own `smc_step_q15` against the C
  plant, in registers, one instance at a time. It is at the bare loop's speed because
  it runs the instances 256 at a time (`c_batch.CHUNK`, 64 KB of state, which stays in
  L2 over the ticks) where the bare loop walks all 10,000 (2.4 MB) every tick. Both
  are gcc -O2 -std=c99 -ffp-contract=off. The per-core row divides a Dask run's rate
  by its workers.
- **The SIL rows** run lock-step fault runs (`drop=0.01`, each its own seed) as a
  campaign's task runs them on the SIL batch (`rig.offline.sil_batch`, the whole rig in
  C: the firmware node, the plant node, the frames as bytes through the fault lanes):
  each instance's `RunConfig`, the C loop, the rig's metrics and verdict. The price
  row is `tools.bench_sil`'s: a mix of fault specs, the SIL batch's C loop alone and
  with the rig's metrics built, each over the C batch backend's time for the same
  instances and ticks (no node, no frames, no faults).
- **The lock-step worker row** times one fault run three ways, best of three each: a
  campaign task on a one-worker LocalCluster (`--lockstep rig`, the whole instance as
  the worker times it), `rig.run --mode lockstep --scenario paper` in a fresh process
  on the same seed (its run as its metrics time it) and `run_plant_role` in this
  process. The campaign rows run `python -m rig.campaign` in a fresh process, imports
  and Dask's start included.
- **The codec row** encodes and decodes one frame with the project's codec and with
  plain cantools.
- **The rig rows** run `rig.run` on python-can's in-process virtual bus, 15 s:
  lock-step as fast as it goes, then real time polling the whole period (the default,
  `--spin-us 1000`: it holds a core for the run but keeps the caches warm and the
  wake-up exact) and sleeping to each deadline (`--spin-us 0`: a vCPU that sleeps wakes
  with cold caches, so the same tick costs more). Lateness is how late each tick
  started against its absolute deadline, a deadline miss a tick more than 500 µs late
  (both nodes counted), CPU per tick the tick's own work (the plant's outputs are done
  after it, in the slack), latency the time from a sensor frame to the torque that
  answers it. The cyclic garbage collector is held off for the timed loop
  (`no_gc_pauses`: a tick's garbage has no cycles, so reference counting frees it all).
  The rig sends `TxMessage`, a `can.Message` built field by field whose deep copy is
  cheap, and on a plain virtual bus its `Port` fills the receivers' queues itself
  (ARCHITECTURE.md, python-can's internals).
- **The bare 1 kHz loop rows** are a schedule that does nothing, polling and sleeping:
  how well the machine kept time during this run. When they miss deadlines, so does
  the rig. **python-can's cyclic task** is its own thread-based 1 ms sender, the
  yardstick the rig's schedule beats.
"""


def header(machine: Machine, day: str, options: str) -> str:
    """The page's own header: the machine and the day it was measured."""
    return (
        "## The machine\n\n"
        "| | |\n|---|---|\n"
        f"| measured on | {day} |\n"
        f"| CPU | {machine.cpu} |\n"
        f"| cores | {machine.cores} |\n"
        f"| Python | {machine.python} |\n"
        f"| numpy | {machine.numpy} |\n"
        f"| command | `python -m tools.bench{options}` |\n"
    )


def table(res: Res) -> str:
    lines = ["## The table", "", "| row | measured | target |", "|---|---|---|"]
    for label, figure, target in ROWS:
        try:
            value = figure(res)
        except KeyError:
            continue  # not measured by this run
        lines.append(f"| {label} | {value} | {target} |")
    return "\n".join(lines) + "\n"


def markdown_page(res: Res, machine: Machine, day: str, options: str = "") -> str:
    """The whole page, from the numbers and where and when they were measured."""
    parts = ["# Benchmarks\n", INTRO, header(machine, day, options), table(res), EXPLAINED]
    return "\n".join(parts)
