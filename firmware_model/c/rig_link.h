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

/** RigControl with this command, by the firmware's own rule for the unprotected
 *  command frame (control_valid: known command and mode, reserved bytes zero). */
bool rig_link_is_control(uint32_t id, bool is_extended, bool is_remote, const uint8_t *data,
                         uint8_t len, uint8_t command);

/** An end-of-tick marker (RigControl NOP, Mode LOCKSTEP): true, and its Seq in *seq. */
bool rig_link_marker_seq(uint32_t id, bool is_extended, bool is_remote, const uint8_t *data,
                         uint8_t len, uint16_t *seq);

#endif /* RIG_LINK_H */
