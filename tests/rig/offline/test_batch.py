"""The batch path is bit-identical to the scalar path, instance by instance."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from firmware_model.params import SmcParams
from rig.offline.batch import run_batch_q15, sample_instances
from rig.offline.closed_loop import run_q15


@pytest.mark.parametrize("phi", [None, 0.02])
def test_batch_bit_identical_to_scalar(phi):
    smcs, plants, x0s = sample_instances(5, 5.0, seed=11)
    smcs = [SmcParams(phi=phi)] * len(smcs)
    b = run_batch_q15(1.5, smcs, plants, x0s, record=True)
    assert b.x_history is not None
    for i in range(len(smcs)):
        tr = run_q15(1.5, smcs[i], plants[i], x0s[i])
        assert np.array_equal(tr.x, b.x_history[:, :, i]), i
        assert b.output_saturations[i] == int(tr.sat.any(axis=1).sum())


def test_batch_instances_differ_and_match_params():
    smcs, plants, x0s = sample_instances(3, 10.0, seed=2)
    assert len({p.b_eq for p in plants}) == 3
    with pytest.raises(ValueError, match="same length"):
        run_batch_q15(0.01, smcs, plants[:2], x0s)


POOL_AFTER_A_RUN = """
import signal
from rig.offline.batch import run_batch_q15, sample_instances
signal.signal(signal.SIGTERM, lambda *a: None)  # what rig.hil.roles.Stopper leaves installed
smcs, plants, x0s = sample_instances(8, 2.0, seed=1)
for _ in range(20):  # the hang was a race: a worker that ignored the pool's SIGTERM
    run_batch_q15(0.001, smcs, plants, x0s, workers=2)
print("done")
"""


def test_workers_end_in_a_process_that_handles_sigterm():
    # Its own process group, so a hung pool's workers are killed with it, not left behind.
    p = subprocess.Popen(
        [sys.executable, "-c", POOL_AFTER_A_RUN],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail("a batch with workers=2 hung (a worker outlived the pool)")
    assert p.returncode == 0 and out == "done\n", err
