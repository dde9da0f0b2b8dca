/**
 * @file batch_q15.h
 * @brief N closed loops of the C twin and the C plant: the C backend of rig/offline/batch.py.
 *
 * One tick of one instance, as run_batch_q15's numpy loop does it::
 *
 *     raw    = quantise(th, thd, ph of both links)         sensors.h
 *     out    = smc_step_q15(smc, raw)                      firmware_model/c (the C twin)
 *     sats  += out.sat1 | out.sat2
 *     u      = out.u * u_lsb                               N m
 *     x      = rk4_link(x, u, dt), both links              physics.h
 *     sums  += th, ph, u; phi_abs_max = max(phi_abs_max, |ph1|, |ph2|)
 *
 * Tick-major over a chunk: every instance of the chunk for one tick, then
 * the next tick (the chunk is sized to stay in cache). The doubles are the
 * numpy path's IEEE operations in the same order, so each field equals
 * numpy's bit for bit (tests/rig/offline/test_batch_c.py) as long as the
 * build has -ffp-contract=off and the state stays finite.
 */
#ifndef BATCH_Q15_H
#define BATCH_Q15_H

#include <stddef.h>
#include <stdint.h>

#include "../../../firmware_model/c/smc_q15.h"
#include "../../plant/c/physics.h"

#ifdef __cplusplus
extern "C" {
#endif

/** What every instance of a run shares. */
typedef struct {
    double inv_th_lsb;  /**< 1 / TH_LSB_RAD (a power of two) */
    double inv_thd_lsb; /**< 1 / THD_LSB_RAD_S */
    double inv_ph_lsb;  /**< 1 / PH_LSB_RAD */
    double u_lsb;       /**< U_LSB_NM, N m per raw torque */
    double dt;          /**< RK4 step and control tick, s */
    uint32_t ticks;     /**< ticks to run */
} batch_q15_config_t;

/** One instance: its inputs, its running state and its sums (in and out). */
typedef struct {
    smc_q15_t smc;          /**< the controller; ticks and sat_count run on */
    link_coeffs_t c[2];     /**< plant coefficients, links 1 and 2 */
    link_state_t x[2];      /**< state: x0 in, the final state out */
    double th_sum[2];       /**< sum over ticks of th after each step, rad */
    double ph_sum[2];       /**< sum of ph, rad */
    double u_sum[2];        /**< sum of the applied torque, N m */
    double phi_abs_max;     /**< largest |ph| of either link after a step, rad */
    int64_t saturations;    /**< ticks with either output clipped to the actuator limit */
} batch_q15_instance_t;

/**
 * @brief Run cfg->ticks ticks of n instances (a chunk), tick-major.
 * @param[in]     cfg          shared settings
 * @param[in,out] inst         n instances; sums and saturations accumulate
 * @param[in]     n            instances in the chunk
 * @param[out]    hist         NULL, or the (ticks, 8, stride) state history from this chunk's
 *                             first column: hist[(t * 8 + k) * stride + i]
 * @param[in]     hist_stride  columns of the whole history (the run's N)
 */
void batch_q15_run(const batch_q15_config_t *cfg, batch_q15_instance_t *inst, size_t n,
                   double *hist, size_t hist_stride);

/** sizeof(batch_q15_instance_t), for the ctypes mirror's check. */
extern const uint32_t batch_q15_sizeof_instance;
/** sizeof(batch_q15_config_t). */
extern const uint32_t batch_q15_sizeof_config;

#ifdef __cplusplus
}
#endif

#endif /* BATCH_Q15_H */
