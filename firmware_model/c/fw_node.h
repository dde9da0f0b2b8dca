/**
 * @file fw_node.h
 * @brief The firmware behind a CAN interface: C twin of firmware_model/fw_node.py FirmwareNode.
 *
 * Bus-free and clock-free: frames in (fw_node_on_frame), frames out
 * (fw_node_tick). The torque and status frames are packed by the code that
 * cantools generated from dbc/tlfm.dbc (generated/tlfm.c, raw integer
 * fields, no floats) and protected with the E2E profile 2 CRC of e2e_p2.c.
 * Whoever owns the bus and the clock (sil_node.c on Linux, the ISRs on a
 * target) moves the frames.
 */
#ifndef FW_NODE_H
#define FW_NODE_H

#include <stdbool.h>
#include <stdint.h>

#include "fw.h"

#ifdef __cplusplus
extern "C" {
#endif

#define TORQUE_ID 0x100u   /**< TorqueCmd, FW -> PLANT, every tick */
#define STATUS_ID 0x300u   /**< FwStatus, FW -> RIG, every STATUS_EVERY ticks */
#define STATUS_EVERY 100u  /**< ticks: FwStatus goes out at 10 Hz (its GenMsgCycleTime) */
#define FW_NODE_MAX_FRAMES (2u + XCP_MAX_DTO_PER_TICK) /**< torque, status, the DTOs */

/** One classic CAN frame to send (11-bit ID, data frame): the XCP slave's frame type. */
typedef xcp_frame_t fw_frame_t;

/**
 * @brief Pass a received frame to the XCP slave (its IDs) or to fw_rx.
 *
 * A frame xcp_owns goes to the slave and never to fw_rx (not counted, not
 * rejected), in any state; a command's response waits in fw->xcp until
 * fw_node_reply takes it. TORQUE_ID and STATUS_ID (our own transmissions echoed
 * by the bus) are ignored.
 *
 * @param[in,out] fw       the firmware state
 * @param[in] can_id       arbitration ID
 * @param[in] is_extended  29-bit ID
 * @param[in] is_remote    remote frame
 * @param[in] is_error     error frame
 * @param[in] data         payload, len bytes
 * @param[in] len          DLC, 0..8
 * @return RX_OK or the REJ_* reason
 *
 * Scaling and Overflow Behavior: fw_rx's (raw Q15 sensor values, the range
 * rejects, wrapping counters); an ignored frame changes nothing.
 */
uint8_t fw_node_on_frame(fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote,
                         bool is_error, const uint8_t *data, uint8_t len);

/**
 * @brief Take the XCP response to the last command, if it has one.
 * @param[in,out] fw     the firmware state; the response is taken (asked again: none)
 * @param[out]    frame  one slot: XCP_RES_ID, 8 bytes
 * @return number of frames written (0 or 1)
 *
 * Scaling and Overflow Behavior: none; copies 8 bytes.
 */
uint32_t fw_node_reply(fw_t *fw, fw_frame_t *frame);

/**
 * @brief Both links delivered a good sample since the last tick (the lock-step trigger).
 * @param[in] fw  the firmware state
 * @return true if both links are fresh
 *
 * Scaling and Overflow Behavior: none; reads two flags.
 */
bool fw_node_both_fresh(const fw_t *fw);

/**
 * @brief Run fw_tick and build the frames to send: torque, status every STATUS_EVERY ticks, DTOs.
 * @param[in,out] fw   the firmware state
 * @param[out] out     what fw_tick returned
 * @param[out] frames  FW_NODE_MAX_FRAMES slots
 * @return number of frames written (1 or 2, plus the DTOs of the running DAQ lists)
 *
 * Before fw_tick (the tick boundary) the XCP slave's committed calibration set, if
 * any, replaces the controller's coefficients whole (xcp_take). After the control
 * frames, while a master is connected, the tick's values go onto the measurement
 * page; then the DAQ lists' DTOs (xcp_event) follow the control frames, so the
 * control frames' latency does not change.
 *
 * The torque frame's counter is fw->tx_counter (then advanced, wrapping 15 to
 * 0) and its Tick field fw->seq, as in FirmwareNode.tick.
 *
 * Scaling and Overflow Behavior: fw_tick's; the torques go on the wire as the
 * raw Q15 values (the DBC factor of U1, U2 is 2^-15 N m, exact), the counter is
 * 4 bits and wraps, the CRC is E2E Profile 2's.
 */
uint32_t fw_node_tick(fw_t *fw, fw_out_t *out, fw_frame_t frames[FW_NODE_MAX_FRAMES]);

/**
 * @brief Build the FwStatus frame of now (lock-step: the answer to a RigControl START).
 * @param[in]  fw     the firmware state
 * @param[out] frame  one slot
 * @return number of frames written (1)
 *
 * Scaling and Overflow Behavior: fw_status's (16-bit counters wrap, sat_count
 * saturates at 255).
 */
uint32_t fw_node_status_frame(const fw_t *fw, fw_frame_t *frame);

#ifdef __cplusplus
}
#endif

#endif /* FW_NODE_H */
