/**
 * @file bench_bare.c
 * @brief The bare C loop: the yardstick of the C batch backend (tools/bench.py runs it).
 *
 *     bench_bare N TICKS
 *
 * N instances of the C twin (the paper's gains, smc_gains_paper.h) against
 * the C plant (Table 1 with a +-2 % uniform spread of b, k, Je, Jl), in a
 * plain tick-major loop over all N (every instance for one tick, then the
 * next tick), built from the same sources and flags as the backend. Times
 * the loop alone inside C (CLOCK_MONOTONIC) and prints one JSON line:
 * n, ticks, seconds, instance_ticks_per_s and a checksum of the final
 * states (so the loop cannot be optimised away).
 */
#define _POSIX_C_SOURCE 199309L

#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "../../../firmware_model/c/smc_gains_paper.h"
#include "../../../firmware_model/c/smc_q15.h"
#include "../../plant/c/physics.h"
#include "../../plant/c/sensors.h"

/* firmware_model/formats.py: power-of-two full scales over 32768. */
#define INV_TH_LSB 8192.0    /* 1 / (4 rad / 32768) */
#define INV_THD_LSB 8192.0   /* 1 / (4 rad/s / 32768) */
#define INV_PH_LSB 262144.0  /* 1 / (0.125 rad / 32768) */
#define U_LSB (1.0 / 32768.0) /* 1 N m / 32768 */
#define DT 1e-3
#define SPREAD 0.02

static uint64_t rng_state = 0x9E3779B97F4A7C15u;

/* xorshift64*, uniform in [1 - SPREAD, 1 + SPREAD): only the spread's shape matters here. */
static double spread(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    const double u01 = (double)((rng_state * 2685821657736338717u) >> 11) / 9007199254740992.0;
    return 1.0 - SPREAD + 2.0 * SPREAD * u01;
}

/* np.maximum's rule, as batch_q15.c has it. */
static inline double max_np(double a, double b)
{
    return (a >= b || a != a) ? a : b;
}

static link_coeffs_t coeffs(double b, double k, double je, double jl)
{
    link_coeffs_t c;
    c.b_je = b / je;
    c.k_je = k / je;
    c.inv_je = 1.0 / je;
    c.k_sum = k * (1.0 / je + 1.0 / jl);
    return c;
}

static void init(size_t n, smc_q15_t *smc, link_coeffs_t *c, link_state_t *x)
{
    const smc_q15_t paper = SMC_GAINS_PAPER;
    const double pi = 3.14159265358979323846;
    for (size_t i = 0; i < n; i++) {
        const double b = 1.99 * spread();
        const double k = 6.4 * pi * spread();
        const double r = spread();
        smc[i] = paper;
        c[2 * i] = coeffs(b, k, 0.099 * spread(), 0.00195 * spread());
        c[2 * i + 1] = coeffs(b, k, 0.092 * spread(), 0.00933 * spread());
        x[2 * i] = (link_state_t){0.0, 0.1 * r, 0.0, 0.0};
        x[2 * i + 1] = (link_state_t){0.0, 0.1 * r, 0.0, 0.0};
    }
}

static void run(size_t n, uint32_t ticks, smc_q15_t *smc, const link_coeffs_t *c,
                link_state_t *x, double *sums, int64_t *sats)
{
    for (uint32_t t = 0; t < ticks; t++) {
        for (size_t i = 0; i < n; i++) {
            link_state_t *x1 = &x[2 * i];
            link_state_t *x2 = &x[2 * i + 1];
            smc_out_q15_t out;
            smc_step_q15(&smc[i], quantise(x1->th, INV_TH_LSB), quantise(x1->thd, INV_THD_LSB),
                         quantise(x1->ph, INV_PH_LSB), quantise(x2->th, INV_TH_LSB),
                         quantise(x2->thd, INV_THD_LSB), quantise(x2->ph, INV_PH_LSB), &out);
            sats[i] += (out.sat1 | out.sat2);
            const double u1 = (double)out.u1 * U_LSB;
            const double u2 = (double)out.u2 * U_LSB;
            rk4_link(&c[2 * i], x1, u1, DT);
            rk4_link(&c[2 * i + 1], x2, u2, DT);
            double *s = &sums[7 * i];
            s[0] += x1->th;
            s[1] += x2->th;
            s[2] += x1->ph;
            s[3] += x2->ph;
            s[4] += u1;
            s[5] += u2;
            s[6] = max_np(s[6], max_np(fabs(x1->ph), fabs(x2->ph)));
        }
    }
}

int main(int argc, char **argv)
{
    if (argc != 3 || atol(argv[1]) < 1 || atol(argv[2]) < 1) {
        fprintf(stderr, "usage: bench_bare N TICKS (both >= 1)\n");
        return 2;
    }
    const size_t n = (size_t)atol(argv[1]);
    const uint32_t ticks = (uint32_t)atol(argv[2]);
    smc_q15_t *smc = malloc(n * sizeof *smc);
    link_coeffs_t *c = malloc(2 * n * sizeof *c);
    link_state_t *x = malloc(2 * n * sizeof *x);
    double *sums = calloc(7 * n, sizeof *sums);
    int64_t *sats = calloc(n, sizeof *sats);
    if (smc == NULL || c == NULL || x == NULL || sums == NULL || sats == NULL) {
        fprintf(stderr, "bench_bare: out of memory for N = %zu\n", n);
        return 2;
    }
    init(n, smc, c, x);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    run(n, ticks, smc, c, x, sums, sats);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    const double s = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    double check = 0.0;
    for (size_t i = 0; i < 2 * n; i++) {
        check += x[i].th + x[i].ph;
    }
    printf("{\"n\": %zu, \"ticks\": %" PRIu32 ", \"seconds\": %.6f, "
           "\"instance_ticks_per_s\": %.1f, \"checksum\": %.17g}\n",
           n, ticks, s, (double)n * (double)ticks / s, check);
    free(smc);
    free(c);
    free(x);
    free(sums);
    free(sats);
    return 0;
}
