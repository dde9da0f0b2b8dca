/**
 * @file smc_q15.c
 * @brief Fixed-point sliding-mode controller (C twin of firmware_model/smc_q15.py).
 *
 * Equations, formats and the overflow argument: smc_q15.h. Each statement
 * below is one line of the Python, in the same order, with the same local
 * names and the Python's trailing comment.
 */
#include "smc_q15.h"

#define SW_ONE ((q31_t)32768) /* sw at saturation: +1.0 in Q15 held in an int32 */

void smc_reset_q15(smc_q15_t *s)
{
    s->ticks = 0u;
    s->sat_count = 0u;
}

/*
 * Scaling and Overflow Behavior: th, thd, ph are int16_t; th * zeta_fract is
 * 2.30 (|.| <= 2**30), times 2**zeta_lshift <= 2**14 in int64_t; thd * 32768
 * is exact in int64_t; s_acc * bl_fract < 2**60 in int64_t; the int16_t
 * products of t_thd and t_ph are formed in int32_t (never in a promoted int
 * of unknown width) and shifted right by 1..30; every >> floors.
 */
void smc_law_q15(const smc_link_q15_t *c, bool boundary, q15_t th, q15_t thd, q15_t ph,
                 smc_law_out_q15_t *r)
{
    q63_t s_zeta;
    q63_t s_acc;
    int32_t sgn_s;
    q31_t sw;
    q31_t k_term;
    q31_t t_thd;
    q31_t t_ph;
    q31_t acc;
    q15_t u;

    /* Left shifts of negative values are UB in C: scale by multiplying. */
    s_zeta = ((q63_t)th * c->zeta_fract * ((q63_t)1 << c->zeta_lshift)) >> c->zeta_rshift; /* q63, S raw * 2**15 */
    s_acc = ((q63_t)thd * 32768) + s_zeta; /* q63, S raw * 2**15 */
    sgn_s = sign(s_acc);                 /* -1, 0, +1 */
    if (boundary) {
        sw = (q31_t)clip_q63((s_acc * c->bl_fract) >> c->bl_rshift, -SW_ONE, SW_ONE); /* q31, Q15 */
        k_term = ((q31_t)c->k_sw * sw) >> 15; /* q31, U raw */
    } else {
        sw = sgn_s * SW_ONE;             /* q31, Q15 */
        k_term = (q31_t)c->k_sw * sgn_s; /* q31, U raw */
    }
    t_thd = ((q31_t)thd * c->thd_fract) >> c->thd_rshift; /* q31, U raw */
    t_ph = ((q31_t)ph * c->ph_fract) >> c->ph_rshift;     /* q31, U raw */
    acc = t_thd - t_ph - k_term;                          /* q31, U raw */
    u = (q15_t)clip(acc, -(q31_t)c->u_lim, c->u_lim);     /* q15, U raw */
    r->u = u;
    r->sgn_s = sgn_s;
    r->s_zeta = s_zeta;
    r->s_acc = s_acc;
    r->sw = sw;
    r->k_term = k_term;
    r->t_thd = t_thd;
    r->t_ph = t_ph;
    r->acc = acc;
}

void smc_step_q15(smc_q15_t *s, q15_t th1, q15_t thd1, q15_t ph1, q15_t th2, q15_t thd2,
                  q15_t ph2, smc_out_q15_t *out)
{
    smc_law_out_q15_t r1;
    smc_law_out_q15_t r2;
    q15_t u1;
    q15_t u2;
    uint8_t sat1;
    uint8_t sat2;

    smc_law_q15(&s->link1, s->boundary, th1, thd1, ph1, &r1);
    smc_law_q15(&s->link2, s->boundary, th2, thd2, ph2, &r2);
    u1 = r1.u;
    u2 = r2.u;
    sat1 = (r1.acc != u1) ? 1u : 0u; /* the law's value was clipped */
    sat2 = (r2.acc != u2) ? 1u : 0u;
    s->ticks = s->ticks + 1u; /* uint32_t: wraps at 2**32 */
    if ((sat1 | sat2) && (s->sat_count < 0xFFFFu)) {
        s->sat_count = (uint16_t)(s->sat_count + 1u); /* saturates at 65535 */
    }
    out->u1 = u1;
    out->u2 = u2;
    out->sat1 = sat1;
    out->sat2 = sat2;
    out->sgn1 = (int8_t)r1.sgn_s;
    out->sgn2 = (int8_t)r2.sgn_s;
    out->s1 = (q31_t)(r1.s_acc >> 15); /* |s_acc| < 2**45, so |S| < 2**30 */
    out->s2 = (q31_t)(r2.s_acc >> 15);
    out->u_eq1 = r1.t_thd - r1.t_ph; /* |.| < 2**30 */
    out->u_eq2 = r2.t_thd - r2.t_ph;
    out->u_sw1 = -r1.k_term; /* |k_term| < 2**30 */
    out->u_sw2 = -r2.k_term;
}
