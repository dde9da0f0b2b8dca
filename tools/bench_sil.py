"""The SIL batch's speed beside the C batch backend: print numbers, never pass or fail.

``python -m tools.bench_sil`` runs, side by side in one process on one core, N
fifteen-second instances (a mix of fault specs, one seed each) through

* the C batch backend (``rig.offline.batch.run_batch_q15(backend="c")``): the controller
  against the plant, no node, no frames, no faults;
* the SIL batch (``rig.offline.sil_batch.run_sil_batch``): the whole firmware node and the
  plant node, the frames as bytes through the fault lanes; its C loop alone (the time
  inside ``sil_run``), the whole call (set-up, the trace, the figures), and with
  ``rig.hil.sil_config.sil_metrics`` (the rig's metrics document and verdict) on top;

in instance-ticks/s and runs/s, and the ratios of their times. ``--json FILE`` also
writes the numbers.
"""

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rig.hil.config import RunConfig
from rig.hil.scenario_file import scenario_config
from rig.hil.sil_config import sil_instance, sil_metrics
from rig.offline import c_batch, sil_batch
from rig.offline.batch import run_batch_q15

FAULT_MIX = (
    "drop=0.01",
    "delay=0.002s",
    "corrupt=0.02",
    "drop=0.05,dup=0.01",
    "outage=2.0s+0.1s",
    "babble=0x100@5000",
    "reorder=0.01,jitter=0.001s",
    "drop=0.01,corrupt=0.01,delay=0.001s",
)
DBC_LOAD = 40.0  # carried through as given: not measured here


def configs(n: int, duration: float) -> list[RunConfig]:
    """N lock-step configurations, the fault specs of FAULT_MIX in turn, seed = index."""
    return [
        scenario_config(
            None,
            {
                "run.mode": "lockstep",
                "run.duration": duration,
                "faults.spec": FAULT_MIX[i % len(FAULT_MIX)],
                "run.seed": i,
            },
        )
        for i in range(n)
    ]


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def measure(n: int, duration: float) -> dict[str, Any]:
    """Every row, printed as it is measured; the numbers."""
    cfgs = configs(n, duration)
    insts = [sil_instance(c) for c in cfgs]
    ticks = round(duration * 1000)
    c_batch.library()  # the first calls build: not part of the figures
    lib = sil_batch.library()
    sil_batch.run_sil_batch(0.01, insts[:2])
    params = ([c.controller.params for c in cfgs], [c.plant.params for c in cfgs])
    x0s = [c.plant.x0 for c in cfgs]
    t_c = _timed(lambda: run_batch_q15(duration, *params, x0s, backend="c"))
    core = [0.0]
    run = lib.sil_run

    def timed_run(*args: object) -> None:
        t0 = time.perf_counter()
        run(*args)
        core[0] += time.perf_counter() - t0

    lib.sil_run = timed_run
    try:
        t0 = time.perf_counter()
        res = sil_batch.run_sil_batch(duration, insts)
        t_sil = time.perf_counter() - t0
    finally:
        lib.sil_run = run
    pairs = list(zip(cfgs, res.instances, strict=True))
    t_m = _timed(lambda: [sil_metrics(c, r, DBC_LOAD) for c, r in pairs])
    it = n * ticks
    out = {
        "instances": n,
        "duration_s": duration,
        "c_batch_instance_ticks_per_s": it / t_c,
        "sil_core_instance_ticks_per_s": it / core[0],
        "sil_batch_instance_ticks_per_s": it / t_sil,
        "sil_with_metrics_runs_per_s": n / (t_sil + t_m),
        "sil_core_time_over_c_batch": core[0] / t_c,
        "sil_with_metrics_time_over_c_batch": (t_sil + t_m) / t_c,
    }
    rows = (
        ("C batch backend (no node, frames, faults)", it / t_c, n / t_c),
        ("SIL batch, its C loop (sil_run)", it / core[0], n / core[0]),
        ("SIL batch, run_sil_batch", it / t_sil, n / t_sil),
        ("SIL batch + sil_metrics (rig's metrics)", it / (t_sil + t_m), n / (t_sil + t_m)),
    )
    print(f"N = {n} runs of {duration:g} s, one process, one core")
    print(f"{'row':<44} {'M inst-ticks/s':>14} {'runs/s':>9}")
    for label, rate, runs in rows:
        print(f"{label:<44} {rate / 1e6:>14.2f} {runs:>9.1f}")
    print(f"{'  SIL C loop / C batch (time)':<44} {core[0] / t_c:>14.2f}  x")
    print(f"{'  SIL + metrics / C batch (time)':<44} {(t_sil + t_m) / t_c:>14.2f}  x")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_sil", description=__doc__)
    p.add_argument("--n", type=int, default=64, help="instances (default 64)")
    p.add_argument("--duration", type=float, default=15.0, help="s each (default 15)")
    p.add_argument("--json", type=Path, help="also write the numbers here")
    a = p.parse_args(argv)
    out = measure(a.n, a.duration)
    if a.json is not None:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
