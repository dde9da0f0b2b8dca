/**
 * @file batch_q15.c
 * @brief The C batch backend: see batch_q15.h.
 */
#include "batch_q15.h"

#include <math.h>

#include "../../plant/c/sensors.h"

const uint32_t batch_q15_sizeof_instance = (uint32_t)sizeof(batch_q15_instance_t);
const uint32_t batch_q15_sizeof_config = (uint32_t)sizeof(batch_q15_config_t);

/* np.maximum(a, b): a NaN in a wins, then one in b (so NaNs propagate as numpy's do). */
static inline double max_np(double a, double b)
{
    return (a >= b || a != a) ? a : b;
}

/* One tick of one instance, in the order of run_batch_q15's numpy loop. */
static inline void tick(const batch_q15_config_t *cfg, batch_q15_instance_t *p)
{
    smc_out_q15_t out;
    const int16_t th1 = quantise(p->x[0].th, cfg->inv_th_lsb);
    const int16_t thd1 = quantise(p->x[0].thd, cfg->inv_thd_lsb);
    const int16_t ph1 = quantise(p->x[0].ph, cfg->inv_ph_lsb);
    const int16_t th2 = quantise(p->x[1].th, cfg->inv_th_lsb);
    const int16_t thd2 = quantise(p->x[1].thd, cfg->inv_thd_lsb);
    const int16_t ph2 = quantise(p->x[1].ph, cfg->inv_ph_lsb);
    smc_step_q15(&p->smc, th1, thd1, ph1, th2, thd2, ph2, &out);
    p->saturations += (out.sat1 | out.sat2);
    const double u1 = (double)out.u1 * cfg->u_lsb; /* N m */
    const double u2 = (double)out.u2 * cfg->u_lsb;
    rk4_link(&p->c[0], &p->x[0], u1, cfg->dt);
    rk4_link(&p->c[1], &p->x[1], u2, cfg->dt);
    p->th_sum[0] += p->x[0].th;
    p->th_sum[1] += p->x[1].th;
    p->ph_sum[0] += p->x[0].ph;
    p->ph_sum[1] += p->x[1].ph;
    p->u_sum[0] += u1;
    p->u_sum[1] += u2;
    p->phi_abs_max = max_np(p->phi_abs_max, max_np(fabs(p->x[0].ph), fabs(p->x[1].ph)));
}

/* Row t of the history: the 8 states of each instance, column i of the whole run. */
static void record(const batch_q15_instance_t *inst, size_t n, double *row, size_t stride)
{
    for (size_t i = 0; i < n; i++) {
        for (size_t l = 0; l < 2; l++) {
            row[(4 * l + 0) * stride + i] = inst[i].x[l].th;
            row[(4 * l + 1) * stride + i] = inst[i].x[l].thd;
            row[(4 * l + 2) * stride + i] = inst[i].x[l].ph;
            row[(4 * l + 3) * stride + i] = inst[i].x[l].phd;
        }
    }
}

void batch_q15_run(const batch_q15_config_t *cfg, batch_q15_instance_t *inst, size_t n,
                   double *hist, size_t hist_stride)
{
    for (uint32_t t = 0; t < cfg->ticks; t++) {
        for (size_t i = 0; i < n; i++) {
            tick(cfg, &inst[i]);
        }
        if (hist != NULL) {
            record(inst, n, hist + (size_t)t * 8u * hist_stride, hist_stride);
        }
    }
}
