"""Run a campaign's pending chunks on a Dask client and write each as it lands."""

__all__ = ["Counts", "run_pending"]

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from rig.campaign.engine import RETRIES
from rig.campaign.results import ResultStore
from rig.campaign.tasks import error_rows, run_chunk

if TYPE_CHECKING:
    from distributed import Client


@dataclass
class Counts:
    """What this run did (the manifest's figures)."""

    chunks: int = 0
    instances: int = 0
    wall_s: float = 0.0
    task_s: list[float] = field(default_factory=list)  # per chunk, as the worker timed it
    workers: Counter[str] = field(default_factory=Counter)


def _timed_chunk(spec: Any, a: int, b: int) -> tuple[list[dict[str, Any]], float, str]:
    """run_chunk, and how long it took where (the manifest's, not the rows')."""
    from distributed import get_worker

    t0 = time.perf_counter()
    rows = run_chunk(spec, a, b)
    return rows, time.perf_counter() - t0, get_worker().address


def run_pending(client: "Client", store: ResultStore, pending: list[int], progress: Any) -> Counts:
    """Submit every pending chunk (retried once by Dask), write each one's rows as it
    completes; a chunk that failed twice is written as error rows, never dropped."""
    from distributed import as_completed

    spec = store.spec
    counts = Counts()
    t0 = time.perf_counter()
    shared = client.scatter(spec, broadcast=True)  # once to each worker, not once a task
    futures = {
        client.submit(
            _timed_chunk,
            shared,
            *store.plan[k],
            key=f"campaign-{spec.digest}-{store.chunk}-{k}",
            retries=RETRIES,
        ): k
        for k in pending
    }
    for fut in as_completed(futures):
        k = futures[fut]
        a, b = store.plan[k]
        if fut.status == "finished":
            rows, task_s, worker = fut.result()
            counts.task_s.append(task_s)
            counts.workers[worker] += 1
        else:
            rows = error_rows(spec, a, b, f"failed {RETRIES + 1} times: {fut.exception()!r}")
        store.write_chunk(k, rows)
        fut.release()
        counts.chunks += 1
        counts.instances += b - a
        progress.update(b - a)
    counts.wall_s = time.perf_counter() - t0
    return counts
