/**
 * @file sensors.h
 * @brief The sensor quantiser: the C twin of rig/plant/sensors.py (quantise, quantise_array).
 *
 * Round half away from zero with the same float operations as the Python
 * (x / lsb + copysign(0.5, x), then truncate toward zero), clipped to int16
 * first so the cast stays in range. Not numpy's rint (half to even): that is
 * a different rule, and the half-way cases are where the two part.
 *
 * x * (1/lsb) is the same double as x / lsb when lsb is a power of two
 * (every LSB of firmware_model/formats.py is): 1/lsb is exact and both
 * operations round the same real number. The caller passes 1/lsb and checks
 * that lsb is a power of two; a multiply costs a fraction of a divide.
 *
 * A NaN reads as 0 (C's cast of NaN is undefined; numpy's is
 * platform-defined and warns), so the two agree for finite values only.
 */
#ifndef PLANT_SENSORS_H
#define PLANT_SENSORS_H

#include <math.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief Quantise an SI value to an int16 raw value.
 * @param[in] x        value in SI units, finite (a NaN reads as 0)
 * @param[in] inv_lsb  1 / the signal's LSB, the LSB a power of two
 * @return round(x / lsb) half away from zero, clipped to [-32768, 32767]
 */
inline int16_t quantise(double x, double inv_lsb)
{
    double r = x * inv_lsb + copysign(0.5, x);
    if (r != r) {
        return 0;
    }
    if (r > 32767.0) {
        r = 32767.0;
    }
    if (r < -32768.0) {
        r = -32768.0;
    }
    return (int16_t)r; /* truncates toward zero, as numpy's astype and Python's int() */
}

#ifdef __cplusplus
}
#endif

#endif /* PLANT_SENSORS_H */
