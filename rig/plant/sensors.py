"""Sensor quantisation as an ADC or encoder does it: round to nearest, saturate.

The HIL plant publishes its states as int16 raw values in the firmware's Q15
formats. ``quantise`` is the one place this happens, for Python floats and
(``quantise_array``) numpy arrays, with bit-identical results: both round half
away from zero with the same float operations, then clip to int16. A value
that clips is a saturation; the plant counts them and flags the frame.
"""

__all__ = ["quantise", "quantise_array", "saturated_array"]


import numpy as np

from firmware_model.q15 import INT16_MAX, INT16_MIN, round_to_int


def quantise(x: float, lsb: float) -> tuple[int, bool]:
    """Quantise an SI value to an int16 raw value.

    Parameters
    ----------
    x : float
        Value in SI units.
    lsb : float
        The signal's LSB (a power of two, so ``x / lsb`` is exact).

    Returns
    -------
    (raw, saturated)
        ``raw`` in [-32768, 32767]; ``saturated`` when x lay beyond the rails.
    """
    r = round_to_int(x / lsb)  # half away from zero: the project's one offline rounding
    if r > INT16_MAX:
        return INT16_MAX, True
    if r < INT16_MIN:
        return INT16_MIN, True
    return r, False


def quantise_array(x: np.ndarray, lsb: float) -> np.ndarray:
    """``quantise`` on an array: int64 raw values, bit-identical element by element."""
    r = x / lsb + np.copysign(0.5, x)
    # astype truncates toward zero like int(); clipping first keeps the cast in range.
    raw: np.ndarray = np.clip(r, INT16_MIN, INT16_MAX).astype(np.int64)
    return raw


def saturated_array(x: np.ndarray, lsb: float) -> np.ndarray:
    """Mask of the elements ``quantise`` would clip."""
    r = x / lsb + np.copysign(0.5, x)
    mask: np.ndarray = (r >= INT16_MAX + 1) | (r <= INT16_MIN - 1)
    return mask
