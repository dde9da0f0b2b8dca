/**
 * @file q15.h
 * @brief Q15 primitives: the C twin of firmware_model/q15.py, line for line.
 *
 * A Q15 value is an int16_t standing for raw / 32768 in [-1, 1). The
 * functions here behave exactly like their Python twins for every input of
 * their documented domain (tests/firmware_model/test_c_twin.py checks them
 * against firmware_model.q15 through ctypes, vectors/edge_q15.txt pins the
 * corners):
 *
 * - products of two Q15 values are 2.30 and fit in int32_t;
 * - narrowing to 16 bits always saturates (ssat), never wraps;
 * - every right shift is arithmetic (floor), as >> is in Python;
 * - no / or % on Q values (C truncates toward zero, Python floors).
 *
 * Rounding: run time is floor (arithmetic right shift), as CMSIS-DSP without
 * ARM_MATH_ROUNDING. The offline helpers of q15.py (round_to_int,
 * float_to_q15, q15_to_float) use floats and are not ported: coefficients
 * come from a generated header (tools/export_gains.py).
 *
 * Implementation-defined behaviour this code relies on, checked at compile
 * time below:
 *
 * - >> of a negative signed value is arithmetic (sign-extending). C99 6.5.7
 *   leaves it implementation-defined; gcc documents it as arithmetic on every
 *   target ("Integers implementation", GCC manual 4.5), arm-none-eabi-gcc and
 *   armclang included, so -1 >> 1 == -1.
 * - int is at least 32 bits, so the product of two int16_t (promoted to int)
 *   is exact: |a * b| <= 2**30.
 *
 * Undefined behaviour it avoids: a left shift of a negative value (C99
 * 6.5.7p4) is never written; code scales by multiplying by a power of two
 * in a wide enough type instead, as the Python does.
 *
 * The functions are C99 inline definitions; q15.c holds the one external
 * definition of each (for -O0 builds and for ctypes).
 *
 * Instruction or portable C, by the core's ACLE feature macros: where the
 * compiler defines __ARM_FEATURE_SAT (ARMv7-M and up: M3, M4, M7, M33) the
 * Q15 narrowings (mult, scale, shift left, negate, abs) are SSAT #16, and
 * where it defines __ARM_FEATURE_DSP (M4, M7, M33) add_q15 and sub_q15 are
 * QADD16/QSUB16, whose low halfword is the saturated sum (the upper one is
 * discarded by the conversion to q15_t, which gcc and clang define as modulo
 * 2**16). A Cortex-M0 has neither and a host build neither: both run the
 * portable C. -DQ15_PORTABLE forces the portable C on any core, so that
 * `make test-cmX` checks both paths against the vectors on every core that
 * has the instructions. ssat() itself stays C: its width is a run-time
 * argument, and SSAT takes an immediate.
 */
#ifndef Q15_H
#define Q15_H

#include <limits.h>
#include <stdint.h>

#if defined(__ARM_FEATURE_SAT) && !defined(Q15_PORTABLE)
#define Q15_USE_SSAT 1 /**< the narrowings to Q15 are SSAT #16 */
#endif
#if defined(__ARM_FEATURE_DSP) && !defined(Q15_PORTABLE)
#define Q15_USE_QADD16 1 /**< add_q15, sub_q15 are QADD16, QSUB16 */
#endif
#ifdef Q15_USE_SSAT
/* SSAT #16 of a q31_t, and below QADD16/QSUB16: the compiler builtins behind ACLE's
 * __ssat, __qadd16 and __qsub16 (gcc and clang have them), not <arm_acle.h>: clang's
 * intrinsics there are static inline, which an inline function with external linkage
 * must not call (C99 6.7.4p3), and gcc 12's __ssat macro converts its builtin's unsigned
 * result implicitly, which -Wsign-conversion rejects in the caller; the cast is written. */
#define Q15_SSAT16(x) ((q15_t)(q31_t)__builtin_arm_ssat((x), 16))
#endif

#ifdef __cplusplus
extern "C" {
#endif

typedef int16_t q15_t; /**< Q15 (1.15), or a raw Q15 signal value */
typedef int32_t q31_t; /**< 32-bit accumulator: 2.30 products, torque terms */
typedef int64_t q63_t; /**< 64-bit accumulator: the sliding surface */

#define INT16_MAX_Q15 ((q15_t)32767)       /**< INT16_MAX in q15.py */
#define INT16_MIN_Q15 ((q15_t)(-32767 - 1)) /**< INT16_MIN in q15.py */

/* Compile-time checks: C11 _Static_assert, or a negative array size in C99. */
#define Q15_CAT_(a, b) a##b
#define Q15_CAT(a, b) Q15_CAT_(a, b)
#if defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
#define Q15_STATIC_ASSERT(cond, msg) _Static_assert(cond, msg)
#else
#define Q15_STATIC_ASSERT(cond, msg) \
    typedef char Q15_CAT(q15_static_assert_line_, __LINE__)[(cond) ? 1 : -1]
#endif

Q15_STATIC_ASSERT((-1 >> 1) == -1, "right shift of a negative int must be arithmetic");
Q15_STATIC_ASSERT(((q31_t)-1 >> 1) == -1, "right shift of a negative int32_t must be arithmetic");
Q15_STATIC_ASSERT(((q63_t)-1 >> 1) == -1, "right shift of a negative int64_t must be arithmetic");
Q15_STATIC_ASSERT((-7 >> 1) == -4, "right shift must floor, as Python's >> does");
Q15_STATIC_ASSERT(INT_MAX >= 2147483647, "int must be 32 bits: int16_t products are 2.30");

/**
 * @brief Clamp x to [lo, hi] (arm_clip_q31 for one sample); needs lo <= hi.
 * @param[in] x   value, any int32_t (any Q format: x, lo and hi share it)
 * @param[in] lo  lower limit, int32_t in x's format
 * @param[in] hi  upper limit, int32_t in x's format, lo <= hi
 * @return x clamped to [lo, hi], in x's format
 *
 * Scaling and Overflow Behavior: none; compare and select only, no arithmetic.
 */
inline q31_t clip(q31_t x, q31_t lo, q31_t hi)
{
    if (x > hi) {
        return hi;
    }
    if (x < lo) {
        return lo;
    }
    return x;
}

/**
 * @brief Saturate x to a signed bits-bit integer (ARM __SSAT).
 * @param[in] x     any int32_t
 * @param[in] bits  1..32
 * @return x clamped to [-2**(bits-1), 2**(bits-1) - 1]
 *
 * Scaling and Overflow Behavior: none; the limits are formed in int64_t, so
 * bits = 32 does not overflow, and fit q31_t for clip.
 */
inline q31_t ssat(q31_t x, uint32_t bits)
{
    const q63_t hi = ((q63_t)1 << (bits - 1u)) - 1; /* hi = 2**(bits-1) - 1 */
    const q63_t lo = -hi - 1;                       /* lo = -2**(bits-1) */
    return clip(x, (q31_t)lo, (q31_t)hi);
}

/**
 * @brief clip on 64-bit values (q15.py's clip_q63); needs lo <= hi.
 * @param[in] x   value, any int64_t (any Q format: x, lo and hi share it)
 * @param[in] lo  lower limit, int64_t in x's format
 * @param[in] hi  upper limit, int64_t in x's format, lo <= hi
 * @return x clamped to [lo, hi], in x's format
 *
 * Scaling and Overflow Behavior: none; compare and select only, no arithmetic.
 */
inline q63_t clip_q63(q63_t x, q63_t lo, q63_t hi)
{
    if (x > hi) {
        return hi;
    }
    if (x < lo) {
        return lo;
    }
    return x;
}

/**
 * @brief Saturating Q15 add (arm_add_q15, __QADD16).
 * @param[in] a  Q15, any int16_t
 * @param[in] b  Q15, any int16_t
 * @return a + b, Q15, saturated to [-32768, 32767]
 *
 * Scaling and Overflow Behavior: the 17-bit sum is formed in int32_t and
 * saturates to int16_t.
 */
inline q15_t add_q15(q15_t a, q15_t b)
{
#ifdef Q15_USE_QADD16
    return (q15_t)__builtin_arm_qadd16(a, b); /* QADD16: low halfword = ssat(a + b, 16) */
#else
    return (q15_t)ssat((q31_t)a + b, 16u); /* ssat(a + b, 16) */
#endif
}

/**
 * @brief Saturating Q15 subtract (arm_sub_q15, __QSUB16).
 * @param[in] a  Q15, any int16_t
 * @param[in] b  Q15, any int16_t
 * @return a - b, Q15, saturated to [-32768, 32767]
 *
 * Scaling and Overflow Behavior: the 17-bit difference is formed in int32_t
 * and saturates to int16_t.
 */
inline q15_t sub_q15(q15_t a, q15_t b)
{
#ifdef Q15_USE_QADD16
    return (q15_t)__builtin_arm_qsub16(a, b); /* QSUB16: low halfword = ssat(a - b, 16) */
#else
    return (q15_t)ssat((q31_t)a - b, 16u); /* ssat(a - b, 16) */
#endif
}

/**
 * @brief Q15 multiply (arm_mult_q15): ssat((a * b) >> 15, 16).
 * @param[in] a  Q15, any int16_t
 * @param[in] b  Q15, any int16_t
 * @return a * b, Q15 (floor), saturated
 *
 * Scaling and Overflow Behavior: the product is 2.30 in int32_t; the shift
 * floors; only -1 * -1 = +1 overflows Q15 and saturates to 0x7FFF.
 */
inline q15_t mult_q15(q15_t a, q15_t b)
{
#ifdef Q15_USE_SSAT
    return Q15_SSAT16(((q31_t)a * b) >> 15); /* SSAT #16 of 2.30 >> 15 */
#else
    return (q15_t)ssat(((q31_t)a * b) >> 15, 16u); /* 2.30 >> 15 -> 1.15, saturated */
#endif
}

/**
 * @brief Scale by fract * 2**shift (arm_scale_q15 for one sample).
 * @param[in] x      Q15 input
 * @param[in] fract  Q15 scale fraction
 * @param[in] shift  exponent, -15 < shift <= 15 (15 - shift is the right shift, 0..29)
 * @return x * fract * 2**shift, Q15 (floor), saturated
 *
 * Scaling and Overflow Behavior: the product is 2.30 in int32_t, shifted right
 * by 15 - shift (floor), then saturated to int16_t.
 */
inline q15_t scale_q15(q15_t x, q15_t fract, int32_t shift)
{
#ifdef Q15_USE_SSAT
    return Q15_SSAT16(((q31_t)x * fract) >> (15 - shift)); /* SSAT #16 */
#else
    return (q15_t)ssat(((q31_t)x * fract) >> (15 - shift), 16u); /* 2.30 >> (15 - shift) */
#endif
}

/**
 * @brief Shift a Q15 value (arm_shift_q15 for one sample): left saturating, right floor.
 * @param[in] x      Q15 input
 * @param[in] shift  -31..16; > 0 shifts left, < 0 shifts right
 * @return x * 2**shift, Q15: saturated to the left, floored to the right
 *
 * Scaling and Overflow Behavior: a left shift is a multiplication by 2**shift
 * in int32_t (|x| * 2**16 <= 2**31, exact; no left shift of a negative value)
 * saturated to int16_t; a right shift is arithmetic and cannot overflow.
 */
inline q15_t shift_q15(q15_t x, int32_t shift)
{
    if (shift >= 0) {
#ifdef Q15_USE_SSAT
        return Q15_SSAT16((q31_t)((q63_t)x * ((q63_t)1 << shift))); /* SSAT #16 */
#else
        return (q15_t)ssat((q31_t)((q63_t)x * ((q63_t)1 << shift)), 16u); /* x << shift */
#endif
    }
    return (q15_t)(x >> -shift); /* floor(x / 2**-shift) */
}

/**
 * @brief Saturating negate (arm_negate_q15): -(-32768) is 32767.
 * @param[in] x  Q15, any int16_t
 * @return -x, Q15, saturated
 *
 * Scaling and Overflow Behavior: -x is formed in int32_t; only -(-32768)
 * overflows Q15 and saturates to 0x7FFF.
 */
inline q15_t negate_q15(q15_t x)
{
#ifdef Q15_USE_SSAT
    return Q15_SSAT16(-(q31_t)x); /* SSAT #16 of -x */
#else
    return (q15_t)ssat(-(q31_t)x, 16u); /* ssat(-x, 16) */
#endif
}

/**
 * @brief Saturating absolute value (arm_abs_q15): |-32768| is 32767.
 * @param[in] x  Q15, any int16_t
 * @return |x|, Q15, 0..32767
 *
 * Scaling and Overflow Behavior: -x is formed in int32_t; only |-32768|
 * overflows Q15 and saturates to 0x7FFF.
 */
inline q15_t abs_q15(q15_t x)
{
#ifdef Q15_USE_SSAT
    return (x < 0) ? Q15_SSAT16(-(q31_t)x) : x; /* SSAT #16 of -x if x < 0 */
#else
    return (x < 0) ? (q15_t)ssat(-(q31_t)x, 16u) : x; /* ssat(-x, 16) if x < 0 else x */
#endif
}

/**
 * @brief Sign of an integer of any width up to 64 bits: -1, 0 or +1 (sgn(0) = 0).
 * @param[in] x  any int64_t (any Q format: the sign does not depend on it)
 * @return -1, 0 or +1 (an integer, not a Q value)
 *
 * Scaling and Overflow Behavior: none; compares only.
 */
inline int32_t sign(q63_t x)
{
    if (x > 0) {
        return 1;
    }
    if (x < 0) {
        return -1;
    }
    return 0;
}

#ifdef __cplusplus
}
#endif

#endif /* Q15_H */
