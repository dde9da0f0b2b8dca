"""Q15 primitives with the semantics of CMSIS-DSP's portable C build.

A Q15 value is an ``int16`` standing for ``raw / 32768`` in [-1, 1). The
functions here take and return Python ints and behave exactly like their C
twins (``firmware_model/c/q15.h``) for every int16 input:

* products of two Q15 values are 2.30 and fit in ``int32``;
* narrowing to 16 bits always saturates (``ssat``), never wraps;
* every right shift is arithmetic (floor), as ``>>`` is in both languages;
* no ``/`` or ``//`` on Q values (C truncates, Python floors).

Rounding rules, each picked once:

* run time (``mult_q15``, ``scale_q15``, ``shift_q15``): floor, no rounding,
  as CMSIS without ``ARM_MATH_ROUNDING``;
* offline quantisation of a real number (coefficients, sensor ADC model):
  round half away from zero, then saturate (``round_to_int``);
* ``float_to_q15`` mirrors ``arm_float_to_q15`` (truncate toward zero) for
  users comparing against CMSIS.
"""

__all__ = [
    "INT16_MAX",
    "INT16_MIN",
    "INT32_MAX",
    "INT32_MIN",
    "abs_q15",
    "add_q15",
    "clip",
    "clip_q63",
    "float_to_q15",
    "mult_q15",
    "negate_q15",
    "q15_to_float",
    "round_to_int",
    "scale_q15",
    "shift_q15",
    "sign",
    "ssat",
    "sub_q15",
]

import math

INT16_MAX = 32767
INT16_MIN = -32768
INT32_MAX = 2147483647
INT32_MIN = -2147483648


def clip(x: int, lo: int, hi: int) -> int:
    """Clamp ``x`` to [lo, hi] (``arm_clip_q31`` for one sample); needs lo <= hi.

    Scaling and overflow: none; q31 operands in C.
    """
    if x > hi:
        return hi
    if x < lo:
        return lo
    return x


def ssat(x: int, bits: int) -> int:
    """Saturate ``x`` to a signed ``bits``-bit integer (ARM ``__SSAT``).

    Scaling and overflow: none; the result lies in
    [-2**(bits-1), 2**(bits-1) - 1].
    """
    hi = (1 << (bits - 1)) - 1
    lo = -hi - 1
    return clip(x, lo, hi)


def clip_q63(x: int, lo: int, hi: int) -> int:
    """``clip`` on q63 operands (C ``clip_q63``: its own function for the 64-bit type).

    Python ints have no width, so it is ``clip``; the name says which C function
    the caller is.
    """
    return clip(x, lo, hi)


def add_q15(a: int, b: int) -> int:
    """Saturating Q15 add (``arm_add_q15``, ``__QADD16``).

    Scaling and overflow: the 17-bit sum saturates to int16.
    """
    return ssat(a + b, 16)


def sub_q15(a: int, b: int) -> int:
    """Saturating Q15 subtract (``arm_sub_q15``, ``__QSUB16``).

    Scaling and overflow: the 17-bit difference saturates to int16.
    """
    return ssat(a - b, 16)


def mult_q15(a: int, b: int) -> int:
    """Q15 multiply (``arm_mult_q15``): ``ssat((a * b) >> 15, 16)``.

    Scaling and overflow: the product is 2.30 in int32; the shift floors; only
    -1 * -1 = +1 overflows Q15 and saturates to 0x7FFF.
    """
    return ssat((a * b) >> 15, 16)


def scale_q15(x: int, fract: int, shift: int) -> int:
    """Scale by ``fract * 2**shift`` (``arm_scale_q15``).

    Parameters
    ----------
    x, fract : int
        Q15 input and Q15 scale fraction.
    shift : int
        Exponent, -15 < shift <= 15 (``15 - shift`` is the right shift).

    Scaling and overflow: the product is 2.30 in int32, shifted right by
    ``15 - shift`` (floor), then saturated to int16.
    """
    return ssat((x * fract) >> (15 - shift), 16)


def shift_q15(x: int, shift: int) -> int:
    """Shift a Q15 value (``arm_shift_q15``): left saturating, right floor.

    Scaling and overflow: a left shift is done in int32 and saturated to
    int16; a right shift (``shift < 0``) is arithmetic and cannot overflow.
    """
    if shift >= 0:
        return ssat(x << shift, 16)
    return x >> -shift


def negate_q15(x: int) -> int:
    """Saturating negate (``arm_negate_q15``): ``-(-32768)`` is 32767."""
    return ssat(-x, 16)


def abs_q15(x: int) -> int:
    """Saturating absolute value (``arm_abs_q15``): ``|-32768|`` is 32767."""
    return ssat(-x, 16) if x < 0 else x


def sign(x: int) -> int:
    """Sign of an integer of any width: -1, 0 or +1 (``sgn(0) = 0``)."""
    if x > 0:
        return 1
    if x < 0:
        return -1
    return 0


def round_to_int(x: float) -> int:
    """Round half away from zero (offline quantisation only, never in a step).

    ``x + copysign(0.5, x)`` is ``+-(|x| + 0.5)`` exactly (float negation is exact), and
    ``int`` truncates toward zero: ``+-floor(|x| + 0.5)``, one float operation fewer.
    """
    return int(x + math.copysign(0.5, x))


def float_to_q15(x: float) -> int:
    """Convert like ``arm_float_to_q15``: ``ssat((int)(x * 32768), 16)``.

    C's float-to-int cast truncates toward zero; offline tools that need round
    to nearest use ``round_to_int`` instead.
    """
    return ssat(math.trunc(x * 32768.0), 16)


def q15_to_float(x: int) -> float:
    """Convert like ``arm_q15_to_float``: ``x / 32768`` (exact in float64)."""
    return x / 32768.0
