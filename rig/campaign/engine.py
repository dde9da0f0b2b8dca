"""The one engine every campaign and batch runs on: Dask distributed.

`open_client` hides local versus remote (as ``distributed`` itself does):
a `distributed.LocalCluster` of ``workers`` single-threaded processes by
default, or a running cluster at ``scheduler`` (``tcp://host:8786``). Task
functions are pure and take their whole input, so a retry, a lost worker or
a resume gives the same bytes. `run_batch` spreads a numpy batch over the
workers in chunks and joins the chunks in order.
"""

__all__ = ["LOCAL_WORKER_CONFIG", "EngineError", "chunk_bounds", "open_client", "run_batch"]

import contextlib
import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

from firmware_model.params import SmcParams
from rig.offline.batch import BatchResult, concat_results, run_batch_q15
from rig.plant.physics import DT, PlantParams

# A task that raised is run once more (a worker that died is retried by the scheduler).
RETRIES = 1
# What a local cluster's workers run with: no per-worker statistical profiler (the
# dashboard's profile page stays empty).
LOCAL_WORKER_CONFIG = {"distributed.worker.profile.enabled": False}

if TYPE_CHECKING:  # imported when a client opens: rig.simulate without --batch needs no Dask
    from distributed import Client


class EngineError(Exception):
    """The engine could not start or reach its cluster: the message says what to do."""


def default_workers() -> int:
    return os.cpu_count() or 1


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None) -> Iterator["Client"]:
    """A Dask client on a LocalCluster of ``workers`` processes, or on ``scheduler``.

    Local workers run one thread each: the batch path is memory-bound numpy and the
    lock-step rig pure Python, so a process per core is what scales. Their statistical
    profiler is off (`LOCAL_WORKER_CONFIG`): it samples the task thread's stack every
    10 ms, taking the GIL from a lock-step instance each time.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise EngineError(
                f"--scheduler {scheduler}: no Dask scheduler answered ({e}); start one "
                "(dask scheduler) or drop --scheduler for a local cluster"
            ) from None
        with client:
            yield client
        return
    n = workers or default_workers()
    with dask.config.set(LOCAL_WORKER_CONFIG):  # the nannies hand it to their workers
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
    with cluster, Client(cluster) as client:
        yield client


def chunk_bounds(n: int, chunk: int) -> list[tuple[int, int]]:
    """Consecutive [a, b) ranges of at most ``chunk`` instances covering 0..n."""
    return [(a, min(a + chunk, n)) for a in range(0, n, chunk)]


def _batch_task(
    duration: float,
    smcs: list[SmcParams],
    plants: list[PlantParams],
    x0s: list[tuple[float, ...]],
    dt: float,
    backend: str = "numpy",
) -> BatchResult:
    return run_batch_q15(duration, smcs, plants, x0s, dt, backend=backend)


def run_batch(
    client: "Client",
    duration: float,
    smcs: list[SmcParams],
    plants: list[PlantParams],
    x0s: list[tuple[float, ...]],
    chunk: int | None = None,
    dt: float = DT,
    backend: str = "numpy",
) -> BatchResult:
    """`run_batch_q15` over the client's workers, ``chunk`` instances a task.

    The default chunk gives each worker one task (fewest array set-ups); any chunk gives
    the same results bit for bit, and so does either ``backend`` (numpy or c).
    """
    n = len(smcs)
    if not (len(plants) == len(x0s) == n):
        raise ValueError("smcs, plants and x0s must have the same length")
    if chunk is None:
        nw = max(1, len(client.scheduler_info()["workers"]))
        chunk = -(-n // nw)
    futures = [
        client.submit(
            _batch_task,
            duration,
            smcs[a:b],
            plants[a:b],
            x0s[a:b],
            dt,
            backend,
            pure=False,
            retries=RETRIES,
        )
        for a, b in chunk_bounds(n, chunk)
    ]
    return concat_results(client.gather(futures))
