"""rig.simulate --batch on Dask: the same bits for any worker count and chunking."""

import json

import dask
import numpy as np
import pytest

from rig.campaign.engine import chunk_bounds, open_client, run_batch
from rig.offline.batch import run_batch_q15, sample_instances
from rig.simulate import main as simulate


def test_chunk_bounds_cover_in_order() -> None:
    assert chunk_bounds(7, 3) == [(0, 3), (3, 6), (6, 7)]
    assert chunk_bounds(2, 5) == [(0, 2)]


@pytest.mark.slow
def test_any_chunking_on_two_workers_equals_one_process() -> None:
    smcs, plants, x0s = sample_instances(23, 10.0, seed=4)
    ref = run_batch_q15(0.3, smcs, plants, x0s)
    with open_client(workers=2) as client:
        # no statistical profiler taking the GIL from the tasks every 10 ms
        profiling = client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
        assert list(profiling.values()) == [False, False]
        for chunk in (None, 1, 5, 23):
            r = run_batch(client, 0.3, smcs, plants, x0s, chunk)
            for name in ("x_final", "phi_abs_max", "output_saturations", "u2_mean"):
                assert np.array_equal(getattr(r, name), getattr(ref, name)), (chunk, name)


@pytest.mark.slow
def test_simulate_batch_same_json_for_one_and_two_workers(tmp_path) -> None:
    out = {}
    for w, chunk in ((1, None), (2, 7)):
        path = tmp_path / f"{w}.json"
        args = ["--batch", "30", "--duration", "0.2", "--spread", "10", "--workers", str(w)]
        args += ["--metrics", str(path), "--quiet"] + (["--chunk", str(chunk)] if chunk else [])
        assert simulate(args) == 0
        out[w] = json.loads(path.read_text())
    assert out[1] == out[2]
