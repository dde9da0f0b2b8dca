"""The engine's benchmark rows (``tools.bench``): Dask LocalClusters of 1 and 2 workers.

* the numpy batch path, N instances x ticks, one task per worker, in
  instance-ticks/s (the set-up and transfer of a 1-tick run subtracted, as the
  single-process row does), and the scaling efficiency rate_2 / (2 rate_1);
* the same for the C backend (where it builds), and its time per core over the
  bare C loop's (``bench_bare``, one process): bare / (rate_w / w);
* the overhead per task: K tasks of one small batch chunk each on one worker,
  (client wall - the tasks' own time) / K, also as % of a task's time;
* lock-step rig runs (``rig.run --mode lockstep``, in-process) per second per
  worker on 2 workers.

Numbers only: nothing here passes or fails on a time.
"""

__all__ = ["campaign_rows"]

import time
from typing import Any

from rig.offline import c_batch
from rig.offline.batch import run_batch_q15, sample_instances
from rig.sweep.engine import open_client, run_batch
from rig.sweep.spec import parse_spec
from rig.sweep.tasks import run_chunk

OVERHEAD_TASKS = 20
OVERHEAD_CHUNK = (200, 500)  # instances, ticks: a task of a few tens of ms


def _timed_batch(n: int, ticks: int) -> float:
    smcs, plants, x0s = sample_instances(n, 2.0, seed=3)
    t0 = time.perf_counter()
    run_batch_q15(ticks * 1e-3, smcs, plants, x0s)
    return time.perf_counter() - t0


def _batch_rate(client: Any, n_inst: int, ticks: int, backend: str = "numpy") -> float:
    smcs, plants, x0s = sample_instances(n_inst, 2.0, seed=1)
    t0 = time.perf_counter()
    # set-up, transfer and scheduling alone (and the C backend's load on each worker)
    run_batch(client, 1e-3, smcs, plants, x0s, backend=backend)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_batch(client, ticks * 1e-3, smcs, plants, x0s, backend=backend)
    return n_inst * ticks / (time.perf_counter() - t0 - setup)


def _task_overhead(client: Any) -> tuple[float, float]:
    """(ms per task, % of the task's own time)."""
    n, ticks = OVERHEAD_CHUNK
    client.submit(_timed_batch, n, ticks, pure=False).result()  # warm the worker
    t0 = time.perf_counter()
    futs = [client.submit(_timed_batch, n, ticks, pure=False) for _ in range(OVERHEAD_TASKS)]
    own = sum(client.gather(futs))
    wall = time.perf_counter() - t0
    per_task = (wall - own) / OVERHEAD_TASKS
    return per_task * 1e3, 100.0 * per_task / (own / OVERHEAD_TASKS)


def _lockstep_rate(client: Any, runs: int, seconds: float) -> float:
    spec = parse_spec(
        f'count = {runs}\n[set]\n"run.duration" = {seconds}\n"faults.spec" = "drop=0.01"\n',
        "bench",
    )
    client.submit(run_chunk, spec, 0, 1, pure=False).result()  # warm: imports, DBC
    t0 = time.perf_counter()
    client.gather([client.submit(run_chunk, spec, i, i + 1, pure=False) for i in range(runs)])
    return runs / (time.perf_counter() - t0) / len(client.scheduler_info()["workers"])


def _c_rows(client: Any, res: dict[str, float], workers: int, bare: float | None) -> None:
    """The C backend on this cluster, and its time per core over the bare C loop's."""
    n_inst, ticks = res["batch_instances"], res["batch_ticks"]
    rate = _batch_rate(client, int(n_inst), int(ticks), "c")
    res[f"batch_c_instance_ticks_per_s_{workers}w"] = rate
    label = f"batch C, N={n_inst:g}, {ticks:g} ticks, Dask {workers} w"
    print(f"{label:<44} {rate / 1e6:>12.2f}  M instance-ticks/s")
    if bare:
        ratio = bare / (rate / workers)
        res[f"batch_c_{workers}w_time_per_core_over_bare_c"] = ratio
        print(f"{'  per core: bare C loop / C backend (time)':<44} {ratio:>12.2f}  x")


def campaign_rows(quick: bool, bare_c: float | None = None) -> dict[str, float]:
    """The rows; ``bare_c``: the bare C loop's instance-ticks/s (one process), for the
    C backend's ratio (None: no ratio; the C rows go where the backend cannot build)."""
    n_inst, ticks = 10_000, (3000 if quick else 15_000)
    res: dict[str, float] = {"batch_instances": n_inst, "batch_ticks": ticks}
    with_c = c_batch.unavailable() is None
    if with_c:
        c_batch.library()  # built once here, not by both workers at once
    for workers in (1, 2):
        with open_client(workers=workers) as client:
            rate = _batch_rate(client, n_inst, ticks)
            res[f"batch_instance_ticks_per_s_{workers}w"] = rate
            label = f"batch, N={n_inst}, {ticks} ticks, Dask {workers} worker{'s' * (workers > 1)}"
            print(f"{label:<44} {rate / 1e6:>12.2f}  M instance-ticks/s")
            if with_c:
                _c_rows(client, res, workers, bare_c)
            if workers == 1:
                ms, pct = _task_overhead(client)
                res["task_overhead_ms"] = ms
                res["task_overhead_percent"] = pct
            else:
                runs, secs = (4, 3.0) if quick else (8, 15.0)
                res["lockstep_runs_per_s_per_worker"] = _lockstep_rate(client, runs, secs)
                res["lockstep_run_s"] = secs
    eff = res["batch_instance_ticks_per_s_2w"] / (2 * res["batch_instance_ticks_per_s_1w"])
    res["scaling_efficiency_2w_percent"] = 100.0 * eff
    if with_c:
        c_eff = res["batch_c_instance_ticks_per_s_2w"] / (
            2 * res["batch_c_instance_ticks_per_s_1w"]
        )
        res["scaling_efficiency_c_2w_percent"] = 100.0 * c_eff
        print(f"{'  scaling efficiency, C backend, 2 workers':<44} {100 * c_eff:>12.1f}  %")
    n, t = OVERHEAD_CHUNK
    print(f"{'  scaling efficiency, 2 workers':<44} {100 * eff:>12.1f}  %")
    print(f"{f'  overhead per task ({n} x {t} ticks)':<44} {res['task_overhead_ms']:>12.2f}  ms")
    print(f"{'  overhead / task time':<44} {res['task_overhead_percent']:>12.1f}  %")
    lab = f"lock-step {res['lockstep_run_s']:g} s runs per worker, 2 workers"
    print(f"{lab:<44} {res['lockstep_runs_per_s_per_worker']:>12.3f}  runs/s")
    return res
