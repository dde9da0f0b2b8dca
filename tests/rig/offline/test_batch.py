"""The batch path is bit-identical to the scalar path, instance by instance."""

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
