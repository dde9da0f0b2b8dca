"""rig.plant.sensors: the scalar and the array quantiser agree bit for bit, and round as
firmware_model.q15.round_to_int does (half away from zero), then saturate."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import formats
from firmware_model.q15 import INT16_MAX, INT16_MIN, round_to_int
from rig.plant.sensors import quantise, quantise_array, saturated_array

LSBS = (formats.TH_LSB_RAD, formats.PH_LSB_RAD, formats.U_LSB_NM)
HALVES = (0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 32766.5, -32767.5, 32767.5, -32768.5)


@pytest.mark.parametrize("lsb", LSBS)
@pytest.mark.parametrize("k", HALVES)
def test_halves_round_away_from_zero(lsb, k):
    raw, sat = quantise(k * lsb, lsb)
    expected = max(INT16_MIN, min(INT16_MAX, round_to_int(k)))
    assert raw == expected and abs(raw) >= abs(int(k))
    assert sat == (round_to_int(k) != expected)


@given(st.floats(-10.0, 10.0, allow_nan=False), st.sampled_from(LSBS))
def test_scalar_and_array_agree(x, lsb):
    raw, sat = quantise(x, lsb)
    assert raw == max(INT16_MIN, min(INT16_MAX, round_to_int(x / lsb)))
    assert quantise_array(np.array([x]), lsb)[0] == raw
    assert bool(saturated_array(np.array([x]), lsb)[0]) == sat
