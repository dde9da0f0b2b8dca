"""The engine's benchmark rows (``tools.bench``): Dask LocalClusters of 1 and 2 workers.

* the numpy batch path, N instances x ticks, one task per worker, in
  instance-ticks/s (the set-up and transfer of a 1-tick run subtracted, as the
  single-process row does), and the scaling efficiency rate_2 / (2 rate_1);
* the same for the C backend (where it builds), and its time per core over the
  bare C loop's (``bench_bare``, one process): bare / (rate_w / w);
* the overhead per task on one worker: (client wall - the tasks' own time, as the
  worker timed all of it) / K, for K of the campaign's own tasks (``paper-spread``
  chunks of 500 instances x 15,000 ticks; ``--quick``: 1,500 ticks) and for K small
  ones (200 x 500 ticks, tens of ms), in ms and as % of a task's time;
* lock-step rig runs (``rig.run --mode lockstep``, in-process) per second per
  worker on 2 workers;
* SIL batch fault runs per second on 1 and 2 workers, and their scaling
  (`tools.bench_faults.sil_dask_rate`), where the C builds.

Numbers only: nothing here passes or fails on a time.
"""

__all__ = ["campaign_rows"]

import time
from typing import Any

from rig.campaign.engine import open_client, run_batch
from rig.campaign.execute import _timed_chunk
from rig.campaign.spec import parse_spec, spec_path
from rig.campaign.tasks import run_chunk
from rig.offline import c_batch
from rig.offline.batch import run_batch_q15, sample_instances
from tools.bench_faults import sil_dask_rate

OVERHEAD_TASKS = 10
OVERHEAD_CHUNK = (200, 500)  # instances, ticks: a small task, a few tens of ms


def _timed_batch(n: int, ticks: int) -> float:
    """A small batch task, timed whole on the worker (its sampling too)."""
    t0 = time.perf_counter()
    smcs, plants, x0s = sample_instances(n, 2.0, seed=3)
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


def _overhead(client: Any, submit: Any) -> tuple[float, float]:
    """(ms per task, % of the task's own time) of OVERHEAD_TASKS tasks that ``submit(k)``
    submits, each returning its own time on the worker."""
    client.gather([submit(-1)])  # warm the worker: imports, the first set-up
    t0 = time.perf_counter()
    own = sum(client.gather([submit(k) for k in range(OVERHEAD_TASKS)]))
    per_task = (time.perf_counter() - t0 - own) / OVERHEAD_TASKS
    return per_task * 1e3, 100.0 * per_task / (own / OVERHEAD_TASKS)


def _task_overhead(client: Any, quick: bool) -> dict[str, float]:
    """The overhead per task of the campaign's own tasks and of small ones."""
    text = spec_path("paper-spread").read_text()
    if quick:
        text += '\n[set]\n"run.duration" = 1.5\n'
    spec = parse_spec(text, "paper-spread")

    def chunk(k: int) -> Any:
        a = (k + 1) * spec.chunk  # chunk 0 warms, then chunks 1..K
        return client.submit(lambda: _timed_chunk(spec, a, a + spec.chunk)[1], pure=False)

    def small(k: int) -> Any:
        return client.submit(_timed_batch, *OVERHEAD_CHUNK, pure=False)

    ms, pct = _overhead(client, chunk)
    small_ms, small_pct = _overhead(client, small)
    return {
        "task_overhead_ms": ms,
        "task_overhead_percent": pct,
        "task_overhead_small_ms": small_ms,
        "task_overhead_small_percent": small_pct,
    }


def _lockstep_rate(client: Any, runs: int, seconds: float) -> float:
    spec = parse_spec(
        f'count = {runs}\n[run]\nlockstep = "rig"\n'
        f'[set]\n"run.duration" = {seconds}\n"faults.spec" = "drop=0.01"\n',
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
                sil = sil_dask_rate(client, quick)
                res[f"sil_runs_per_s_{workers}w"] = sil
                label = f"SIL fault runs, Dask {workers} worker{'s' * (workers > 1)}"
                print(f"{label:<44} {sil:>12.1f}  runs/s ({sil / workers:.1f} a worker)")
            if workers == 1:
                res.update(_task_overhead(client, quick))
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
        sil_eff = res["sil_runs_per_s_2w"] / (2 * res["sil_runs_per_s_1w"])
        res["scaling_efficiency_sil_2w_percent"] = 100.0 * sil_eff
        print(f"{'  scaling efficiency, SIL batch, 2 workers':<44} {100 * sil_eff:>12.1f}  %")
    n, t = OVERHEAD_CHUNK
    print(f"{'  scaling efficiency, 2 workers':<44} {100 * eff:>12.1f}  %")
    ms, pct = res["task_overhead_ms"], res["task_overhead_percent"]
    print(f"{'  overhead per task (paper-spread chunk)':<44} {ms:>12.2f}  ms, {pct:.2f} % of it")
    ms, pct = res["task_overhead_small_ms"], res["task_overhead_small_percent"]
    print(
        f"{f'  overhead per small task ({n} x {t} ticks)':<44} {ms:>12.2f}  ms, {pct:.1f} % of it"
    )
    lab = f"lock-step {res['lockstep_run_s']:g} s runs per worker, 2 workers"
    print(f"{lab:<44} {res['lockstep_runs_per_s_per_worker']:>12.3f}  runs/s")
    return res
