/**
 * @file physics.h
 * @brief Eqs. 1-2 of the paper and their RK4 step: the C twin of rig/plant/physics.py.
 *
 * Per link, with joint angle th, link deflection ph and joint torque u::
 *
 *     th'' = -(b/Je) th' + (k/Je) ph + u/Je                    (eq. 1)
 *     ph'' =  (b/Je) th' - k (1/Je + 1/Jl) ph - u/Je           (eq. 2)
 *
 * The torque is held over the step (zero-order hold) and the step is
 * classical RK4 with an explicit dt.
 *
 * Bit-identical to the Python (scalar floats and numpy arrays alike): every
 * statement is one line of physics.py, the same IEEE double operations in
 * the same order. That holds only if the compiler neither fuses a multiply
 * and an add into an FMA nor reassociates: build with -ffp-contract=off (and
 * never -ffast-math). rig/offline/c/Makefile does.
 *
 * The functions are C99 inline definitions; physics.c holds the one
 * external definition of each (for ctypes and -O0 builds).
 */
#ifndef PLANT_PHYSICS_H
#define PLANT_PHYSICS_H

#ifdef __cplusplus
extern "C" {
#endif

/** The four coefficients of one link's accelerations (Python: LinkCoeffs). */
typedef struct {
    double b_je;   /**< b/Je, 1/s */
    double k_je;   /**< k/Je, 1/s^2 */
    double inv_je; /**< 1/Je, 1/(kg m^2) */
    double k_sum;  /**< k (1/Je + 1/Jl), 1/s^2 */
} link_coeffs_t;

/** One link's state, the order of the trace columns. */
typedef struct {
    double th;  /**< joint angle, rad */
    double thd; /**< joint rate, rad/s */
    double ph;  /**< link deflection, rad */
    double phd; /**< deflection rate, rad/s */
} link_state_t;

/** Eqs. 1-2: the accelerations of one link (Python: _accel). */
inline void accel(const link_coeffs_t *c, double thd, double ph, double iu, double *thdd,
                  double *phdd)
{
    const double bt = c->b_je * thd; /* (b/Je) th' */
    *thdd = c->k_je * ph - bt + iu;  /* eq. 1 */
    *phdd = bt - c->k_sum * ph - iu; /* eq. 2 */
}

/**
 * @brief One classical RK4 step of one link with u held over the step (Python: rk4_link).
 * @param[in]     c   this link's coefficients
 * @param[in,out] x   the state, replaced by the state after the step
 * @param[in]     u   joint torque, N m
 * @param[in]     dt  step, s
 */
inline void rk4_link(const link_coeffs_t *c, link_state_t *x, double u, double dt)
{
    /* th never enters the accelerations, so only the stages of th', ph, ph' are formed. */
    const double th = x->th;
    const double thd = x->thd;
    const double ph = x->ph;
    const double phd = x->phd;
    const double h2 = 0.5 * dt;
    const double iu = c->inv_je * u; /* u/Je, the same in all four stages (zero-order hold) */
    double a1, b1, a2, b2, a3, b3, a4, b4;
    accel(c, thd, ph, iu, &a1, &b1);
    const double thd_2 = thd + h2 * a1;
    const double ph_2 = ph + h2 * phd;
    const double phd_2 = phd + h2 * b1;
    accel(c, thd_2, ph_2, iu, &a2, &b2);
    const double thd_3 = thd + h2 * a2;
    const double ph_3 = ph + h2 * phd_2;
    const double phd_3 = phd + h2 * b2;
    accel(c, thd_3, ph_3, iu, &a3, &b3);
    const double thd_4 = thd + dt * a3;
    const double ph_4 = ph + dt * phd_3;
    const double phd_4 = phd + dt * b3;
    accel(c, thd_4, ph_4, iu, &a4, &b4);
    const double h6 = dt / 6.0;
    x->th = th + h6 * (thd + 2.0 * (thd_2 + thd_3) + thd_4);
    x->thd = thd + h6 * (a1 + 2.0 * (a2 + a3) + a4);
    x->ph = ph + h6 * (phd + 2.0 * (phd_2 + phd_3) + phd_4);
    x->phd = phd + h6 * (b1 + 2.0 * (b2 + b3) + b4);
}

#ifdef __cplusplus
}
#endif

#endif /* PLANT_PHYSICS_H */
