/* The rig's lock-step protocol, as the test harnesses read it (see rig_link.h). */
#include "rig_link.h"

#include "fw.h"
#include "generated/tlfm.h"

bool rig_link_is_control(uint32_t id, bool is_extended, bool is_remote, const uint8_t *data,
                         uint8_t len, uint8_t command)
{
    struct tlfm_rig_control_t m;

    if ((id != TLFM_RIG_CONTROL_FRAME_ID) || is_extended || is_remote ||
        (len != TLFM_RIG_CONTROL_LENGTH)) {
        return false;
    }
    if (!control_valid(data)) { /* the firmware's rule for unprotected commands */
        return false;
    }
    if (tlfm_rig_control_unpack(&m, data, len) != 0) {
        return false;
    }
    return m.rig_control_command == command;
}

bool rig_link_marker_seq(uint32_t id, bool is_extended, bool is_remote, const uint8_t *data,
                         uint8_t len, uint16_t *seq)
{
    struct tlfm_rig_control_t m;

    if (!rig_link_is_control(id, is_extended, is_remote, data, len,
                             TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_NOP_CHOICE)) {
        return false;
    }
    (void)tlfm_rig_control_unpack(&m, data, len);
    if (m.rig_control_mode != TLFM_RIG_CONTROL_RIG_CONTROL_MODE_LOCKSTEP_CHOICE) {
        return false;
    }
    *seq = m.rig_control_seq;
    return true;
}
