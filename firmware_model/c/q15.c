/**
 * @file q15.c
 * @brief External definitions of the inline Q15 primitives of q15.h (C99 6.7.4).
 *
 * The bodies live in q15.h so the step inlines them; this file makes the one
 * out-of-line copy of each that -O0 builds call and that ctypes loads.
 */
#include "q15.h"

extern inline q31_t clip(q31_t x, q31_t lo, q31_t hi);
extern inline q31_t ssat(q31_t x, uint32_t bits);
extern inline q63_t clip_q63(q63_t x, q63_t lo, q63_t hi);
extern inline q15_t add_q15(q15_t a, q15_t b);
extern inline q15_t sub_q15(q15_t a, q15_t b);
extern inline q15_t mult_q15(q15_t a, q15_t b);
extern inline q15_t scale_q15(q15_t x, q15_t fract, int32_t shift);
extern inline q15_t shift_q15(q15_t x, int32_t shift);
extern inline q15_t negate_q15(q15_t x);
extern inline q15_t abs_q15(q15_t x);
extern inline int32_t sign(q63_t x);
