/**
 * @file xcp_key.h
 * @brief The XCP seed-and-key function: C twin of firmware_model/xcp_key.py.
 *
 *     x = seed XOR SECRET[resource]
 *     x = x * 0x9E3779B1 mod 2**32;  x ^= x >> 15
 *     x = x * 0x85EBCA77 mod 2**32;  x ^= x >> 13
 *
 * Public on purpose: it keeps a babbler or a confused tool out (a random key passes
 * with probability 2**-32 a seed, and a wrong key drops the session), not an attacker.
 */
#ifndef XCP_KEY_H
#define XCP_KEY_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define XCP_RESOURCE_CAL_PAG 0x01u /**< XCP resource bit: calibration and paging */
#define XCP_RESOURCE_DAQ 0x04u     /**< XCP resource bit: data acquisition */
#define XCP_SEED_LEN 4u            /**< bytes of a seed */
#define XCP_KEY_LEN 4u             /**< bytes of a key */

/**
 * @brief The key of a seed for one resource.
 * @param[in] resource  XCP_RESOURCE_CAL_PAG or XCP_RESOURCE_DAQ; any other gives 0
 * @param[in] seed      the seed, as its 4 bytes read little-endian
 * @return the key, sent little-endian
 *
 * Scaling and Overflow Behavior: unsigned 32-bit arithmetic, products reduced mod 2**32.
 */
uint32_t xcp_key(uint8_t resource, uint32_t seed);

#ifdef __cplusplus
}
#endif

#endif /* XCP_KEY_H */
