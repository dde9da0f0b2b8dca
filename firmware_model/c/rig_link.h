/*
 * The rig's lock-step protocol as a firmware's test harness reads it (docs/wire.md, "The
 * lock-step protocol"): shared by the SIL node (sil_node.c, SocketCAN) and the
 * Cortex-M4 image (target/main.c, SLCAN). Python: rig.hil.lockstep_protocol (is_command,
 * marker_seq).
 *
 * Not part of the firmware proper: a production image has no RigControl to obey.
 */
#ifndef RIG_LINK_H
#define RIG_LINK_H

#include <stdbool.h>
#include <stdint.h>

/**
 * @brief RigControl with this command, by the firmware's own rule for the unprotected
 *        command frame (control_valid: known command and mode, reserved bytes zero).
 * @param[in] id           arbitration ID (RigControl is 0x010, 11-bit)
 * @param[in] is_extended  29-bit ID (never RigControl)
 * @param[in] is_remote    remote frame (never RigControl)
 * @param[in] data         payload, len bytes
 * @param[in] len          DLC (RigControl has 8)
 * @param[in] command      the RigControl_Command value to match (NOP, START, STOP, RESET)
 * @return true if it is that command
 *
 * Scaling and Overflow Behavior: none; compares and unpacks bytes only.
 */
bool rig_link_is_control(uint32_t id, bool is_extended, bool is_remote, const uint8_t *data,
                         uint8_t len, uint8_t command);

/**
 * @brief An end-of-tick marker (RigControl NOP, Mode LOCKSTEP): true, and its Seq in *seq.
 * @param[in]  id           arbitration ID
 * @param[in]  is_extended  29-bit ID
 * @param[in]  is_remote    remote frame
 * @param[in]  data         payload, len bytes
 * @param[in]  len          DLC
 * @param[out] seq          the marker's RigControl_Seq (the plant's tick, mod 2^16), if true
 * @return true if the frame is an end-of-tick marker
 *
 * Scaling and Overflow Behavior: none; Seq is a 16-bit counter as sent.
 */
bool rig_link_marker_seq(uint32_t id, bool is_extended, bool is_remote, const uint8_t *data,
                         uint8_t len, uint16_t *seq);

#endif /* RIG_LINK_H */
