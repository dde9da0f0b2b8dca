/**
 * @file e2e_p2.h
 * @brief AUTOSAR E2E profile 2 as the firmware does it (C twin of firmware_model/e2e_p2.py).
 *
 * Byte 0 of every 1 kHz frame is Crc_CalculateCRC8H2F (poly 0x2F, init 0xFF,
 * xor-out 0xFF) over bytes 1..7 followed by one data ID byte taken from the
 * message's 16-entry DataIDList by the alive counter in the low nibble of
 * byte 1. DataIDList entry c is 0x11 * c ^ salt, salt = the sum of the frame
 * ID's hex digits mod 16 (TorqueCmd 0x100 -> 1, SensorLink1 0x110 -> 2,
 * SensorLink2 0x111 -> 3); dbc/tlfm.dbc lists the same bytes in its
 * E2EDataIDList attributes.
 */
#ifndef E2E_P2_H
#define E2E_P2_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CRC8H2F_POLY 0x2Fu    /**< x^8 + x^5 + x^3 + x^2 + x + 1 */
#define CRC8H2F_INIT 0xFFu    /**< start value */
#define CRC8H2F_XOR_OUT 0xFFu /**< final xor */

extern const uint8_t CRC8H2F_TABLE[256];   /**< MSB-first table of CRC8H2F_POLY */
extern const uint8_t TORQUE_DATA_IDS[16];  /**< DataIDList of TorqueCmd 0x100 */
extern const uint8_t SENSOR1_DATA_IDS[16]; /**< DataIDList of SensorLink1 0x110 */
extern const uint8_t SENSOR2_DATA_IDS[16]; /**< DataIDList of SensorLink2 0x111 */

/**
 * @brief Profile 2 CRC of an 8-byte frame d with DataIDList ids.
 * @param[in] d    the 8 payload bytes; d[0] (the CRC itself) is not read
 * @param[in] ids  the message's 16-entry DataIDList
 * @return CRC, 0..255
 *
 * Scaling and Overflow Behavior: every intermediate is a uint8_t table index.
 */
uint8_t e2e_p2_crc(const uint8_t d[8], const uint8_t ids[16]);

#ifdef __cplusplus
}
#endif

#endif /* E2E_P2_H */
