"""The fault campaigns' benchmark rows (``tools.bench``): the SIL batch against the rig.

* one lock-step fault run (``drop=0.01``, 15 s; ``--quick``: 3 s) three ways, side by
  side: as a task on a Dask worker of ``rig.campaign`` (``--lockstep rig``, timed on the
  worker, the whole instance), ``rig.run --mode lockstep --scenario paper`` in a fresh
  process (its run as its metrics time it; and the process, imports included), and
  `rig.hil.roles.run_plant_role` in this process; best of three each, with the worker's
  time over rig.run's, and the task thread's CPU time beside the worker's wall;
* the SIL batch in this process: the same fault run, N instances a task as campaigns
  run them (each instance's configuration, the C loop, the rig's metrics and verdict),
  in runs/s/core; beside it `tools.bench_sil` (a mix of fault specs): the C loop's and
  the whole call's time over the C batch backend's (no node, no frames, no faults) for
  the same instances and ticks, the price of the node, the frames and the faults;
* the SIL batch on Dask at 1 and 2 workers (`sil_dask_rate`, from `tools.bench_campaign`)
  and its scaling;
* ``python -m rig.campaign sensor-faults --workers 2`` in a fresh process, its wall
  time with Dask's start; with ``--fault-matrix``, ``fault-matrix`` the same way
  (minutes), its wall time and pass rate.

Numbers only: nothing here passes or fails on a time.
"""

__all__ = ["campaign_wall", "sil_dask_rate", "sil_rows", "worker_vs_rig"]

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from rig.campaign.engine import open_client
from rig.campaign.spec import Spec, parse_spec
from rig.campaign.tasks import _dbc_load, instance_config, run_chunk
from rig.hil.roles import Stopper, run_plant_role
from rig.offline import sil_batch
from tools import bench_sil

FAULT = "drop=0.01"
REPEAT = 3


def fault_spec(seconds: float, count: int, lockstep: str) -> Spec:
    """``count`` lock-step runs of the paper scenario with FAULT, each its own seed."""
    text = (
        f'count = {count}\n[run]\nlockstep = "{lockstep}"\n'
        f'[set]\n"run.duration" = {seconds}\n"faults.spec" = "{FAULT}"\n'
    )
    return parse_spec(text, "bench")


def _timed_instance(spec: Spec, i: int) -> tuple[float, float]:
    """Instance ``i`` as a campaign task runs it: (wall, the thread's CPU time), s."""
    t0, c0 = time.perf_counter(), time.thread_time()
    run_chunk(spec, i, i + 1)
    return time.perf_counter() - t0, time.thread_time() - c0


def _fresh_rig_run(spec: Spec, seconds: float) -> tuple[float, float]:
    """``rig.run`` in a fresh process on instance 0's seed: (its run's wall, as its metrics
    time it; the process's wall, imports included), s."""
    seed = instance_config(spec, 0).run.seed
    with tempfile.TemporaryDirectory() as d:
        metrics = Path(d) / "m.json"
        cmd = [sys.executable, "-m", "rig.run", "--scenario", "paper", "--mode", "lockstep"]
        cmd += ["--duration", f"{seconds}", "--fault", FAULT, "--seed", str(seed)]
        t0 = time.perf_counter()
        subprocess.run([*cmd, "--quiet", "--metrics", str(metrics)], capture_output=True)
        process = time.perf_counter() - t0
        return float(json.loads(metrics.read_text())["wall_s"]), process


def _in_process(spec: Spec) -> float:
    cfg = instance_config(spec, 0)
    t0 = time.perf_counter()
    run_plant_role(cfg, Stopper(), _dbc_load(cfg.bus.bitrate))
    return time.perf_counter() - t0


def worker_vs_rig(quick: bool) -> dict[str, float]:
    """One lock-step fault run on a worker, in a fresh rig.run and in this process."""
    seconds = 3.0 if quick else 15.0
    spec = fault_spec(seconds, 1, "rig")
    with open_client(workers=1) as client:
        client.submit(_timed_instance, spec, 0, pure=False).result()  # warm: imports, DBC
        on_worker = client.gather(
            [client.submit(_timed_instance, spec, 0, pure=False) for _ in range(REPEAT)]
        )
    wall, cpu = min(on_worker)
    fresh = min(_fresh_rig_run(spec, seconds) for _ in range(REPEAT))
    _in_process(spec)  # warm
    here = min(_in_process(spec) for _ in range(REPEAT))
    res = {
        "rig_worker_run_s": seconds,
        "rig_worker_s": wall,
        "rig_worker_cpu_s": cpu,
        "rig_worker_rig_run_s": fresh[0],
        "rig_worker_rig_run_process_s": fresh[1],
        "rig_worker_in_process_s": here,
        "rig_worker_over_rig_run": wall / fresh[0],
    }
    print(f"lock-step {seconds:g} s run, {FAULT}, best of {REPEAT}")
    print(f"{'  on a Dask worker (a campaign task)':<44} {wall:>12.3f}  s (CPU {cpu:.3f} s)")
    print(
        f"{'  rig.run, fresh process: run / process':<44} {fresh[0]:>12.3f}  s / {fresh[1]:.3f} s"
    )
    print(f"{'  run_plant_role, this process':<44} {here:>12.3f}  s")
    print(f"{'  worker / rig.run (time)':<44} {wall / fresh[0]:>12.2f}  x")
    return res


def sil_rows(quick: bool) -> dict[str, Any]:
    """The SIL batch in this process as a campaign task runs it, and `tools.bench_sil`'s
    rows (its time over the C batch backend's) for the same duration."""
    seconds, n = (3.0, 64) if quick else (15.0, 256)
    spec = fault_spec(seconds, n, "sil")
    sil_batch.library()
    run_chunk(spec, 0, 1)  # warm
    t0 = time.perf_counter()
    run_chunk(spec, 0, n)
    task = time.perf_counter() - t0
    res: dict[str, Any] = {
        "sil_runs": n,
        "sil_run_s": seconds,
        "sil_runs_per_s_core": n / task,
        "sil_instance_ticks_per_s": n * round(seconds * 1000) / task,
    }
    label = f"SIL batch, {n} x {seconds:g} s {FAULT}, a campaign task"
    print(f"{label:<44} {n / task:>12.1f}  runs/s, this process")
    res["sil"] = bench_sil.measure(16 if quick else 64, seconds)
    return res


def sil_dask_rate(client: Any, quick: bool) -> float:
    """SIL fault runs per second on this cluster, tasks of a campaign's chunk."""
    seconds, n, chunk = (3.0, 256, 64) if quick else (15.0, 1024, 128)
    spec = fault_spec(seconds, n, "sil")
    nw = len(client.scheduler_info()["workers"])
    client.gather([client.submit(run_chunk, spec, 0, 1, pure=False) for _ in range(nw)])  # warm
    t0 = time.perf_counter()
    futures = [
        client.submit(run_chunk, spec, a, min(a + chunk, n), pure=False) for a in range(0, n, chunk)
    ]
    client.gather(futures)
    return n / (time.perf_counter() - t0)


def campaign_wall(name: str, workers: int = 2) -> tuple[float, float]:
    """``python -m rig.campaign NAME --workers W`` in a fresh process: (wall s, pass rate)."""
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "rig.campaign", name, "--workers", str(workers)]
        cmd += ["--out", d, "--force", "--quiet"]
        t0 = time.perf_counter()
        subprocess.run(cmd, capture_output=True)
        wall = time.perf_counter() - t0
        verdicts = pq.read_table(Path(d) / "results", columns=["verdict"]).column("verdict")
        rows = verdicts.to_pylist()
    return wall, (rows.count("pass") / len(rows) if rows else math.nan)
