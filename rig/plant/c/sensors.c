/**
 * @file sensors.c
 * @brief The external definition of sensors.h's inline quantiser.
 */
#include "sensors.h"

extern inline int16_t quantise(double x, double inv_lsb);
