"""Benchmarks: print numbers, never pass or fail.

``python -m tools.bench`` measures, side by side in one run on this machine:

* one scalar Q15 step (both links), one f64 step, one plant RK4 step;
* a 15 s closed loop (Q15 and f64) against a plain-Python float loop of the
  same system written inline (the yardstick);
* the batch path, N = 10,000 instances over 15,000 ticks, in instance-ticks/s,
  in this process and on Dask LocalClusters of 1 and 2 workers, with the
  engine's scaling, overhead per task and lock-step runs per second
  (`tools.bench_campaign`); beside the numpy row in this process, the C
  backend through ``run_batch_q15`` (one process, set-up included) and the
  bare C loop it is measured against (``rig/offline/c/bench_bare.c``, the same
  C sources, timed inside C), with their ratio;
* the fault campaigns (`tools.bench_faults`, `tools.bench_sil`): the SIL batch's
  fault runs per second per core and its time over the C batch's (this process), on
  Dask at 1 and 2 workers
  with its scaling; a lock-step fault run on a Dask worker beside ``rig.run`` in a
  fresh process and in this process; ``rig.campaign sensor-faults`` on 2 workers,
  Dask's start included; with ``--fault-matrix``, the whole ``fault-matrix`` campaign
  (102,400 runs: minutes) on 2 workers;
* the CAN rig on python-can's virtual bus: a 15 s lock-step run (x real
  time), real-time runs polling (the default) and sleeping (lateness,
  deadline misses, CPU per tick) next to a bare 1 kHz loop that does nothing
  (how well the machine keeps time right now) and python-can's own
  thread-based 1 ms cyclic task, and the codec per frame against plain
  cantools.

``--quick`` shortens the long rows; ``--json FILE`` also writes the numbers and
``--markdown FILE`` the benchmark page, ``docs/benchmarks.md`` (``tools.bench_page``:
the machine and the day in a header of its own, the table, what each row measures).
An existing FILE is replaced only with ``--force``: checked before the first row, one
line on stderr and exit 2.
"""

import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from firmware_model.params import PAPER_PARAMS, SmcParams
from firmware_model.smc_f64 import smc_init_f64, smc_step_f64
from firmware_model.smc_q15 import smc_init_q15, smc_step_q15
from rig.cli import Parser, RunFailed, check_output, run_main
from rig.hil.clocks import Schedule, no_gc_pauses
from rig.hil.sections import SPIN_US_DEFAULT
from rig.offline import c_batch
from rig.offline.batch import run_batch_q15, sample_instances
from rig.offline.closed_loop import run_f64, run_q15
from rig.plant.physics import PlantParams
from rig.plant.simulator import PlantSim
from rig.run import main as rig_main
from tools import bench_page
from tools.bench_campaign import campaign_rows
from tools.bench_faults import campaign_wall, sil_rows, worker_vs_rig
from tools.codec_bench import codec_bench

PROG = "python -m tools.bench"


def per_call_us(fn: Callable[[], object], number: int, repeat: int = 5) -> float:
    """Best of ``repeat`` runs of ``number`` calls, in microseconds per call."""
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, time.perf_counter() - t)
    return best / number * 1e6


def best_s(fn: Callable[[], object], repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def plain_float_loop(n: int = 15000) -> float:
    """The same system as a bare Python float loop: the law, RK4, no structure at all."""
    b, k, zeta, ks, dt = 1.99, 6.4 * math.pi, 0.1, 0.01, 1e-3
    links = [[0.0, 0.1, 0.0, 0.0, 0.099, 0.00195], [0.0, 0.1, 0.0, 0.0, 0.092, 0.00933]]
    acc = 0.0
    for _ in range(n):
        for s in links:
            th, thd, ph, phd, je, jl = s
            sv = thd + zeta * th
            u = b * thd - k * ph - je * zeta * thd - ks * ((sv > 0) - (sv < 0))

            def f(thd: float, ph: float, je: float = je, jl: float = jl, u: float = u):
                return -b / je * thd + k / je * ph + u / je, (
                    b / je * thd - k * (1 / je + 1 / jl) * ph - u / je
                )

            a1, c1 = f(thd, ph)
            a2, c2 = f(thd + dt / 2 * a1, ph + dt / 2 * phd)
            a3, c3 = f(thd + dt / 2 * a2, ph + dt / 2 * (phd + dt / 2 * c1))
            a4, c4 = f(thd + dt * a3, ph + dt * (phd + dt / 2 * c2))
            s[0] = th + dt / 6 * (
                thd + 2 * (thd + dt / 2 * a1) + 2 * (thd + dt / 2 * a2) + thd + dt * a3
            )
            s[1] = thd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            s[2] = ph + dt / 6 * (
                phd + 2 * (phd + dt / 2 * c1) + 2 * (phd + dt / 2 * c2) + phd + dt * c3
            )
            s[3] = phd + dt / 6 * (c1 + 2 * c2 + 2 * c3 + c4)
        acc += links[0][0]
    return acc


def cyclic_task_lateness(seconds: float) -> dict[str, float]:
    """python-can's own 1 ms cyclic task on the virtual bus, lateness per frame."""
    with (
        can.Bus(interface="virtual", channel="bench-cyclic") as tx,
        can.Bus(interface="virtual", channel="bench-cyclic") as rx,
    ):
        msg = can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False)
        task = tx.send_periodic(msg, 0.001)
        stamps = []
        end = time.time() + seconds
        while time.time() < end:
            m = rx.recv(0.1)
            if m is not None:
                stamps.append(m.timestamp)
        task.stop()
    t = np.asarray(stamps[10:])
    k = np.arange(t.size)
    late = t - k * 1e-3
    late = (late - late.min()) * 1e6  # relative to the earliest-aligned grid
    return {
        "p50": float(np.percentile(late, 50)),
        "p99": float(np.percentile(late, 99)),
        "max": float(late.max()),
        "frames": int(t.size),
    }


def bare_loop_lateness(seconds: float, spin_ns: int) -> dict[str, float]:
    """A 1 kHz schedule that does nothing: how well this machine keeps time right now.

    The rig's rows are only as good as this one; a busy host shows here first.
    """
    stop = threading.Event()
    with no_gc_pauses():
        sched = Schedule(time.perf_counter_ns() + 1_000_000, catch_up=True, spin_ns=spin_ns)
        for _ in range(int(seconds * 1000)):
            sched.wait(stop)
    st = sched.stats()
    return {
        "p50": st["lateness_us_p50"],
        "p99": st["lateness_us_p99"],
        "max": st["lateness_us_max"],
        "miss_percent": 100.0 * st["deadline_misses"] / sched.lateness.count,
    }


def bare_c_loop(n_inst: int, ticks: int) -> dict[str, float]:
    """The bare C loop (``rig/offline/c/bench_bare.c``), timed inside C: its JSON line."""
    exe = c_batch.bare_loop_path()
    r = subprocess.run([str(exe), str(n_inst), str(ticks)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RunFailed(f"{exe} failed: {r.stderr.strip()}")
    out: dict[str, float] = json.loads(r.stdout)
    return out


def c_rows(
    res: dict[str, object],
    smcs: list[SmcParams],
    plants: list[PlantParams],
    x0s: list[tuple[float, ...]],
    ticks: int,
    numpy_rate: float,
) -> None:
    """C backend through the Python API (set-up included) beside the bare C loop, one core."""
    why = c_batch.unavailable()
    if why is not None:
        print(f"{'batch, C backend and bare C loop':<44} {'skipped':>12}  ({why})")
        return
    n_inst = len(smcs)
    c_batch.library()  # the first call builds: not part of the figure
    t0 = time.perf_counter()
    run_batch_q15(ticks * 1e-3, smcs, plants, x0s, backend="c")
    backend = n_inst * ticks / (time.perf_counter() - t0)
    bare = bare_c_loop(n_inst, ticks)["instance_ticks_per_s"]
    res["batch_c_instance_ticks_per_s"] = backend
    res["bare_c_loop_instance_ticks_per_s"] = bare
    res["c_backend_time_over_bare_c"] = bare / backend
    label = f"batch, N={n_inst}, {ticks} ticks, C backend"
    print(f"{label:<44} {backend / 1e6:>12.2f}  M instance-ticks/s")
    print(
        f"{f'bare C loop, N={n_inst}, {ticks} ticks':<44} {bare / 1e6:>12.2f}  M instance-ticks/s"
    )
    print(f"{'  C backend / bare C loop (time)':<44} {bare / backend:>12.2f}  x")
    print(f"{'  numpy / C backend (time)':<44} {backend / numpy_rate:>12.2f}  x")


def rig_row(args: list[str]) -> dict:
    out = Path("/tmp") / f"tlfm-bench-{time.time_ns()}.json"
    rig_main([*args, "--metrics", str(out), "--quiet"])
    m = json.loads(out.read_text())
    out.unlink()
    return m


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="shorter batch and real-time rows")
    p.add_argument("--json", type=Path, help="also write the numbers to this file")
    p.add_argument(
        "--markdown", type=Path, help="also write the benchmark page (docs/benchmarks.md)"
    )
    p.add_argument(
        "--force", action="store_true", help="overwrite an existing --json or --markdown file"
    )
    p.add_argument("--skip-rig", action="store_true", help="only the model rows")
    p.add_argument(
        "--fault-matrix",
        action="store_true",
        help="also run the whole fault-matrix campaign on 2 workers (minutes)",
    )
    a = p.parse_args(argv)
    check_output(a.json, a.force, "--json")
    check_output(a.markdown, a.force, "--markdown")
    res = measure(a.quick, a.skip_rig, a.fault_matrix)
    if a.json:
        a.json.write_text(json.dumps(res, indent=2) + "\n")
    if a.markdown:
        options = " --quick" * a.quick + " --skip-rig" * a.skip_rig
        options += " --fault-matrix" * a.fault_matrix
        page = bench_page.markdown_page(res, bench_page.this_machine(), bench_page.today(), options)
        a.markdown.write_text(page, encoding="utf-8")
    return 0


def campaign_walls(fault_matrix: bool) -> dict[str, float]:
    """Whole campaigns on 2 workers, each in a fresh process (Dask's start included)."""
    res: dict[str, float] = {}
    for name in ("sensor-faults", "fault-matrix")[: 1 + fault_matrix]:
        wall, pass_rate = campaign_wall(name)
        res[f"rig_campaign_{name.replace('-', '_')}_wall_s"] = wall
        res[f"rig_campaign_{name.replace('-', '_')}_pass_rate"] = pass_rate
        label = f"rig.campaign {name}, 2 workers, Dask start incl."
        print(f"{label:<44} {wall:>12.1f}  s wall, pass rate {100 * pass_rate:.1f} %")
    return res


def measure(quick: bool, skip_rig: bool, fault_matrix: bool = False) -> dict[str, object]:
    """Every row, printed as it is measured; the numbers (the ``--json`` document)."""
    res: dict[str, object] = {}

    s = smc_init_q15(PAPER_PARAMS)
    res["q15_step_us"] = per_call_us(lambda: smc_step_q15(s, 120, 819, 5, 110, 800, -7), 50_000)
    f = smc_init_f64(PAPER_PARAMS)
    res["f64_step_us"] = per_call_us(
        lambda: smc_step_f64(f, 0.01, 0.1, 1e-5, 0.01, 0.1, 0.0), 50_000
    )
    plant = PlantSim()
    res["plant_rk4_step_us"] = per_call_us(lambda: plant.apply_si(0.01, -0.01), 20_000)
    res["loop_q15_15s_s"] = best_s(lambda: run_q15(15.0))
    res["loop_f64_15s_s"] = best_s(lambda: run_f64(15.0))
    res["loop_plain_float_15s_s"] = best_s(plain_float_loop)
    print(f"{'row':<44} {'value':>12}  unit")
    print(f"{'scalar Q15 step, both links':<44} {res['q15_step_us']:>12.2f}  us")
    print(f"{'f64 step, both links':<44} {res['f64_step_us']:>12.2f}  us")
    print(f"{'plant RK4 step, both links':<44} {res['plant_rk4_step_us']:>12.2f}  us")
    print(f"{'15 s closed loop, Q15 (rig.simulate)':<44} {res['loop_q15_15s_s']:>12.3f}  s")
    print(f"{'15 s closed loop, f64':<44} {res['loop_f64_15s_s']:>12.3f}  s")
    plain = res["loop_plain_float_15s_s"]
    print(f"{'15 s plain-Python float loop (yardstick)':<44} {plain:>12.3f}  s")
    ratio = res["loop_q15_15s_s"] / res["loop_plain_float_15s_s"]
    print(f"{'  Q15 loop / plain float loop':<44} {ratio:>12.2f}  x")

    n_inst, ticks = 10_000, (3000 if quick else 15_000)
    smcs, plants, x0s = sample_instances(n_inst, 2.0, seed=1)
    t0 = time.perf_counter()
    run_batch_q15(1e-3, smcs, plants, x0s)  # set-up cost alone (init of 10,000 instances)
    setup = time.perf_counter() - t0
    res["batch_setup_s"] = setup
    t0 = time.perf_counter()
    run_batch_q15(ticks * 1e-3, smcs, plants, x0s)
    res["batch_instance_ticks_per_s_process"] = n_inst * ticks / (time.perf_counter() - t0 - setup)
    label = f"batch, N={n_inst}, {ticks} ticks, this process"
    print(
        f"{label:<44} {res['batch_instance_ticks_per_s_process'] / 1e6:>12.2f}  M instance-ticks/s"
    )
    c_rows(res, smcs, plants, x0s, ticks, res["batch_instance_ticks_per_s_process"])
    bare = res.get("bare_c_loop_instance_ticks_per_s")
    # the same on Dask, 1 and 2 workers (numpy and C backends); the engine's rows
    res.update(campaign_rows(quick, bare if isinstance(bare, float) else None))
    print(f"{'  set-up (init 10,000 instances)':<44} {setup:>12.3f}  s")
    if c_batch.unavailable() is None:  # the SIL batch builds with the C backend's compiler
        res.update(sil_rows(quick))

    if not skip_rig:
        c = codec_bench()
        res["codec"] = c
        for frame in ("sensor", "torque"):
            ours, theirs = c[frame]["ours_us"], c[frame]["cantools_us"]
            print(
                f"{f'codec, {frame} frame, ours / cantools':<44} {ours:>6.2f} / {theirs:5.2f}  us"
            )
        res.update(worker_vs_rig(quick))
        if c_batch.unavailable() is None:
            res.update(campaign_walls(fault_matrix))
        ls = rig_row(["--mode", "lockstep", "--duration", "15"])
        res["rig_lockstep"] = {k: ls[k] for k in ("wall_s", "realtime_factor")}
        print(f"{'rig lock-step 15 s, virtual bus':<44} {ls['wall_s']:>12.3f}  s wall")
        print(f"{'  x real time':<44} {ls['realtime_factor']:>12.1f}  x")
        dur = "5" if quick else "15"
        keys = (
            "lateness_us_p50",
            "lateness_us_p99",
            "lateness_us_max",
            "deadline_misses",
            "ticks",
            "cpu_us_per_tick_plant",
            "cpu_us_per_tick_firmware",
            "cpu_us_per_tick_plant_outputs",
            "latency_us_p50",
            "latency_us_p99",
            "process_cpu_percent",
        )
        # The default schedule polls the whole period; --spin-us 0 sleeps to each deadline.
        for spin in (SPIN_US_DEFAULT, 0):
            rt = rig_row(["--mode", "realtime", "--duration", dur, "--spin-us", str(spin)])
            res[f"rig_realtime_spin{spin}"] = {k: rt[k] for k in keys}
            how = "poll (default)" if spin else "sleep, --spin-us 0"
            miss_pct = 100.0 * rt["deadline_misses"] / (2 * rt["ticks"])
            print(f"rig real-time {dur} s, virtual bus, {how}")
            print(
                f"{'  lateness p50/p99/max':<44} "
                f"{rt['lateness_us_p50']:.0f} / {rt['lateness_us_p99']:.0f} / "
                f"{rt['lateness_us_max']:.0f}  us"
            )
            print(f"{'  deadline misses (> 500 us), both nodes':<44} {miss_pct:>12.3f}  % of ticks")
            cpu = rt["cpu_us_per_tick_plant"] + rt["cpu_us_per_tick_firmware"]
            print(f"{'  CPU per tick, plant + firmware':<44} {cpu:>12.1f}  us")
            outs = rt.get("cpu_us_per_tick_plant_outputs")
            if outs is not None:  # the trace, log and metrics, in the slack after the tick
                print(f"{'  + plant outputs (trace, metrics), after it':<44} {outs:>12.1f}  us")
            print(f"{'  process CPU':<44} {rt['process_cpu_percent']:>12.0f}  % of a core")
            print(
                f"{'  latency sensor -> torque p50/p99':<44} "
                f"{rt['latency_us_p50']:.0f} / {rt['latency_us_p99']:.0f}  us"
            )
        for spin in (SPIN_US_DEFAULT, 0):
            b = bare_loop_lateness(2.0 if quick else 5.0, spin * 1000)
            res[f"bare_loop_spin{spin}"] = b
            how = "poll" if spin else "sleep"
            print(
                f"{f'bare 1 kHz loop, {how}: lateness p50/p99/max':<44} "
                f"{b['p50']:.0f} / {b['p99']:.0f} / {b['max']:.0f}  us, "
                f"misses {b['miss_percent']:.3f} %"
            )
        cy = cyclic_task_lateness(5.0 if quick else 15.0)
        res["python_can_cyclic_task"] = cy
        print(
            f"{'python-can cyclic task: lateness p50/p99/max':<44} "
            f"{cy['p50']:.0f} / {cy['p99']:.0f} / {cy['max']:.0f}  us"
        )
    return res


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
