/**
 * @file xcp_key.c
 * @brief xcp_key (firmware_model/xcp_key.py) in C.
 */
#include "xcp_key.h"

#define SECRET_CAL_PAG 0x544C464Du /* "TLFM" */
#define SECRET_DAQ 0x44415121u     /* "DAQ!" */

uint32_t xcp_key(uint8_t resource, uint32_t seed)
{
    uint32_t x;

    if (resource == XCP_RESOURCE_CAL_PAG) {
        x = seed ^ SECRET_CAL_PAG;
    } else if (resource == XCP_RESOURCE_DAQ) {
        x = seed ^ SECRET_DAQ;
    } else {
        return 0u;
    }
    x = x * 0x9E3779B1u; /* mod 2**32 */
    x = x ^ (x >> 15);
    x = x * 0x85EBCA77u;
    x = x ^ (x >> 13);
    return x;
}
