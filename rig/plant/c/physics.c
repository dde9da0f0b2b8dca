/**
 * @file physics.c
 * @brief The external definitions of physics.h's inline functions.
 */
#include "physics.h"

extern inline void accel(const link_coeffs_t *c, double thd, double ph, double iu, double *thdd,
                         double *phdd);
extern inline void rk4_link(const link_coeffs_t *c, link_state_t *x, double u, double dt);
