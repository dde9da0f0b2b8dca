/**
 * @file smc_q15.h
 * @brief Fixed-point sliding-mode controller, one step per 1 kHz tick (Q15).
 *
 * C twin of firmware_model/smc_q15.py, line for line. Control law per link
 * (paper eqs. 5-8, surface S = th' + zeta th)::
 *
 *     S = th' + zeta * th
 *     u = c_thd * th' - k * ph - K * sw,   c_thd = b - Je * zeta
 *     u = sat(u, +-u_max)
 *
 * sw is sgn(S) (sgn(0) = 0), or sat(S / phi, +-1) with the boundary layer.
 *
 * Fixed-point realisation (raw values are Q15 of the full scales of
 * firmware_model/formats.py; every coefficient is a Q15 fraction and a
 * power-of-two shift, g = fract * 2**(shift - 15))::
 *
 *     s_zeta = (th * zeta_fract * 2**zeta_lshift) >> zeta_rshift   q63, S raw * 2**15
 *     s_acc  = thd * 2**15 + s_zeta                                q63, S raw * 2**15
 *     sgn_s  = sgn(s_acc)
 *     sw     = clip((s_acc * bl_fract) >> bl_rshift, +-32768)      q31, Q15 (1.0 = 32768)
 *     k_term = (k_sw * sw) >> 15            or  k_sw * sgn_s       q31, U raw
 *     t_thd  = (thd * thd_fract) >> thd_rshift                     q31, U raw
 *     t_ph   = (ph * ph_fract) >> ph_rshift                        q31, U raw
 *     acc    = t_thd - t_ph - k_term                               q31, U raw
 *     u      = clip(acc, -u_lim, u_lim)                            q15, U raw
 *
 * Scaling and Overflow Behavior (inputs are any int16_t; coefficients in the
 * ranges of smc_link_q15_t, which smc_init_q15 guarantees):
 *
 * - t_thd, t_ph: the 2.30 product is at most 2**30 in magnitude and the right
 *   shift is at least 1, so each term is at most 2**29; acc is below
 *   2**29 + 2**29 + 2**15 < 2**31: int32_t never overflows.
 * - s_zeta is below 2**30 * 2**14 = 2**44, s_acc below 2**45, the
 *   boundary-layer product below 2**60: int64_t never overflows.
 * - k_term: |k_sw * sw| <= 32767 * 32768 < 2**30.
 * - Products floor (arithmetic right shift, see q15.h); the only narrowing
 *   is the final clip to the actuator limit, which sets the saturation flag.
 *
 * smc_init_q15 (SI floats to coefficients) runs offline in Python; the
 * firmware takes its coefficients from a header that tools/export_gains.py
 * generates (smc_gains_paper.h for the paper's parameters).
 */
#ifndef SMC_Q15_H
#define SMC_Q15_H

#include <stdbool.h>
#include <stdint.h>

#include "q15.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Precomputed coefficients for one link (Python: SmcLinkQ15). */
typedef struct {
    q15_t thd_fract;     /**< Q15, (b - Je zeta) THD_FS/U_FS / 2**(15 - thd_rshift) */
    uint8_t thd_rshift;  /**< 1..30 */
    q15_t ph_fract;      /**< Q15, k PH_FS/U_FS / 2**(15 - ph_rshift) */
    uint8_t ph_rshift;   /**< 1..30 */
    q15_t zeta_fract;    /**< Q15, zeta TH_FS/THD_FS / 2**(zeta_lshift - zeta_rshift) */
    uint8_t zeta_lshift; /**< 0..14 */
    uint8_t zeta_rshift; /**< 0..15 (one of the two shifts is 0) */
    q15_t k_sw;          /**< U raw: switching gain K, 1..32767 */
    q15_t u_lim;         /**< U raw: actuator limit, 1..32767 */
    q15_t bl_fract;      /**< Q15, THD_FS/(phi 32768) / 2**(15 - bl_rshift); 0 when off */
    uint8_t bl_rshift;   /**< 0..62 */
} smc_link_q15_t;

/** Controller instance (Python: SmcQ15): coefficients plus run state. */
typedef struct {
    smc_link_q15_t link1;
    smc_link_q15_t link2;
    bool boundary;      /**< sat(S/phi) instead of sgn(S) */
    uint32_t ticks;     /**< steps since reset (wraps) */
    uint16_t sat_count; /**< steps with a saturated output (saturating) */
} smc_q15_t;

/** What smc_law_q15 returns, in the order of LAW_INTERMEDIATES. */
typedef struct {
    q15_t u;       /**< U raw, within +-u_lim: the torque */
    int32_t sgn_s; /**< -1, 0, +1: sign of S */
    q63_t s_zeta;  /**< S raw * 2**15: the surface's angle term */
    q63_t s_acc;   /**< S raw * 2**15: the surface */
    q31_t sw;      /**< Q15 (1.0 = 32768): switching function */
    q31_t k_term;  /**< U raw: switching torque */
    q31_t t_thd;   /**< U raw: rate torque */
    q31_t t_ph;    /**< U raw: deflection torque */
    q31_t acc;     /**< U raw: torque before the actuator limit */
} smc_law_out_q15_t;

/** What smc_step_q15 returns: u, saturation, sgn(S), and S, u_eq, u_sw (the XCP measurements). */
typedef struct {
    q15_t u1;     /**< U raw, link 1 torque */
    q15_t u2;     /**< U raw, link 2 torque */
    uint8_t sat1; /**< 0/1: link 1 clipped to the actuator limit */
    uint8_t sat2; /**< 0/1: link 2 clipped to the actuator limit */
    int8_t sgn1;  /**< -1, 0, +1: sign of S, link 1 */
    int8_t sgn2;  /**< -1, 0, +1: sign of S, link 2 */
    q31_t s1;     /**< THD raw: link 1 surface S (s_acc >> 15, floor) */
    q31_t s2;     /**< THD raw: link 2 surface S */
    q31_t u_eq1;  /**< U raw: link 1 equivalent torque t_thd - t_ph */
    q31_t u_eq2;  /**< U raw: link 2 equivalent torque */
    q31_t u_sw1;  /**< U raw: link 1 switching torque -k_term */
    q31_t u_sw2;  /**< U raw: link 2 switching torque */
} smc_out_q15_t;

/**
 * @brief Clear the run state; coefficients are kept.
 * @param[in,out] s  instance; ticks and sat_count become 0 (no Q values touched)
 *
 * Scaling and Overflow Behavior: none; stores only.
 */
void smc_reset_q15(smc_q15_t *s);

/**
 * @brief One link of the law on raw Q15 sensor values.
 * @param[in]  c         coefficients
 * @param[in]  boundary  use sat(S/phi) instead of sgn(S)
 * @param[in]  th        joint angle, Q15 of TH_FS_RAD, any int16_t
 * @param[in]  thd       joint rate, Q15 of THD_FS_RAD_S, any int16_t
 * @param[in]  ph        link deflection, Q15 of PH_FS_RAD, any int16_t
 * @param[out] r         u, sgn_s and the intermediates
 *
 * Scaling and Overflow Behavior: see the file comment.
 */
void smc_law_q15(const smc_link_q15_t *c, bool boundary, q15_t th, q15_t thd, q15_t ph,
                 smc_law_out_q15_t *r);

/**
 * @brief One 1 kHz tick of both links on raw Q15 sensor values. No floats, no division.
 * @param[in,out] s    instance; ticks and sat_count are updated
 * @param[in]     th1, thd1, ph1, th2, thd2, ph2  raw sensor values, any int16_t
 * @param[out]    out  torques (within +-u_lim), saturation flags, signs of S
 *
 * Scaling and Overflow Behavior: as smc_law_q15; ticks wraps at 2**32 and
 * sat_count saturates at 65535.
 */
void smc_step_q15(smc_q15_t *s, q15_t th1, q15_t thd1, q15_t ph1, q15_t th2, q15_t thd2,
                  q15_t ph2, smc_out_q15_t *out);

#ifdef __cplusplus
}
#endif

#endif /* SMC_Q15_H */
