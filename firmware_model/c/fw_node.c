/**
 * @file fw_node.c
 * @brief FirmwareNode (firmware_model/fw_node.py) in C: frame filter and torque/status frames.
 */
#include "fw_node.h"

#include "e2e_p2.h"
#include "generated/tlfm.h"
#include "generated/xcp_meas_fill.h" /* meas_fill: the tick's values onto the XCP page */

/* The DBC is the wire contract: the IDs and the status period must be the generated ones. */
Q15_STATIC_ASSERT(SENSOR1_ID == TLFM_SENSOR_LINK1_FRAME_ID, "SensorLink1 ID differs from the DBC");
Q15_STATIC_ASSERT(SENSOR2_ID == TLFM_SENSOR_LINK2_FRAME_ID, "SensorLink2 ID differs from the DBC");
Q15_STATIC_ASSERT(CONTROL_ID == TLFM_RIG_CONTROL_FRAME_ID, "RigControl ID differs from the DBC");
Q15_STATIC_ASSERT(TORQUE_ID == TLFM_TORQUE_CMD_FRAME_ID, "TorqueCmd ID differs from the DBC");
Q15_STATIC_ASSERT(STATUS_ID == TLFM_FW_STATUS_FRAME_ID, "FwStatus ID differs from the DBC");
Q15_STATIC_ASSERT(FRAME_LEN == TLFM_TORQUE_CMD_LENGTH, "TorqueCmd length differs from the DBC");
Q15_STATIC_ASSERT(STATUS_EVERY == TLFM_FW_STATUS_CYCLE_TIME_MS, "FwStatus period differs");
Q15_STATIC_ASSERT(CMD_RESET == TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_RESET_CHOICE, "RESET value");
Q15_STATIC_ASSERT(XCP_CMD_ID == TLFM_XCP_CMD_FRAME_ID, "XcpCmd ID differs from the DBC");
Q15_STATIC_ASSERT(XCP_RES_ID == TLFM_XCP_RES_FRAME_ID, "XcpRes ID differs from the DBC");
Q15_STATIC_ASSERT(XCP_DAQ_ID0 == TLFM_XCP_DAQ0_FRAME_ID, "XcpDaq0 ID differs from the DBC");
Q15_STATIC_ASSERT((XCP_DAQ_ID0 + 3u) == TLFM_XCP_DAQ3_FRAME_ID, "XcpDaq3 ID differs from the DBC");

uint8_t fw_node_on_frame(fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote,
                         bool is_error, const uint8_t *data, uint8_t len)
{
    if ((can_id == TORQUE_ID) || (can_id == STATUS_ID)) {
        return RX_OK; /* our own transmissions echoed by the bus: not input */
    }
    if (xcp_owns(can_id, is_extended, is_remote, is_error) != 0u) {
        if (can_id == XCP_CMD_ID) {
            (void)xcp_on_cto(&fw->xcp, data, len); /* the response waits in fw->xcp.res */
        }
        return RX_OK; /* XCP's, never fw_rx's */
    }
    return fw_rx(fw, can_id, is_extended, is_remote, is_error, data, len);
}

uint32_t fw_node_reply(fw_t *fw, fw_frame_t *frame)
{
    uint32_t i;

    if (fw->xcp.res_len == 0u) {
        return 0u;
    }
    fw->xcp.res_len = 0u;
    frame->id = XCP_RES_ID;
    frame->len = XCP_MAX_CTO;
    for (i = 0u; i < XCP_MAX_CTO; i++) {
        frame->data[i] = fw->xcp.res[i];
    }
    return 1u;
}

bool fw_node_both_fresh(const fw_t *fw)
{
    return fw->link1.fresh && fw->link2.fresh;
}

/* codec.encode_torque: pack with CRC 0, CRC over bytes 1..7 + data ID, pack with the CRC. */
static void encode_torque(uint8_t counter, const fw_out_t *out, uint16_t tick, fw_frame_t *f)
{
    struct tlfm_torque_cmd_t m;

    m.torque_cmd_crc = 0u;
    m.torque_cmd_counter = counter;
    m.torque_cmd_sat1 = out->sat1;
    m.torque_cmd_sat2 = out->sat2;
    m.torque_cmd_fault = out->fault;
    m.torque_cmd_u1 = out->u1; /* raw int16, LSB 2**-15 N m: no float scaling */
    m.torque_cmd_u2 = out->u2;
    m.torque_cmd_tick = tick;
    f->id = TORQUE_ID;
    f->len = (uint8_t)tlfm_torque_cmd_pack(f->data, &m, sizeof f->data);
    m.torque_cmd_crc = e2e_p2_crc(f->data, TORQUE_DATA_IDS);
    (void)tlfm_torque_cmd_pack(f->data, &m, sizeof f->data);
}

/* codec.encode_status (no E2E protection). */
static void encode_status(const fw_status_t *st, fw_frame_t *f)
{
    struct tlfm_fw_status_t m;

    m.fw_status_state = st->state;
    m.fw_status_fault_code = st->fault_code;
    m.fw_status_rx_ok = st->rx_ok;
    m.fw_status_rx_rejected = st->rx_rejected;
    m.fw_status_ticks = st->ticks;
    m.fw_status_sat_count = st->sat_count;
    f->id = STATUS_ID;
    f->len = (uint8_t)tlfm_fw_status_pack(f->data, &m, sizeof f->data);
}

uint32_t fw_node_tick(fw_t *fw, fw_out_t *out, fw_frame_t frames[FW_NODE_MAX_FRAMES])
{
    uint32_t n = 0u;
    fw_status_t st;

    (void)xcp_take(&fw->xcp, &fw->smc); /* the tick boundary: a committed gain set, whole */
    fw_tick(fw, out);
    encode_torque(fw->tx_counter, out, fw->seq, &frames[n]);
    n++;
    fw->tx_counter = (uint8_t)((fw->tx_counter + 1u) & 0x0Fu);
    if ((fw->ticks % STATUS_EVERY) == 0u) { /* a counter, not a Q value: unsigned modulo */
        fw_status(fw, &st);
        encode_status(&st, &frames[n]);
        n++;
    }
    if (fw->xcp.connected != 0u) {
        meas_fill(fw, out);
    }
    n += xcp_event(&fw->xcp, &frames[n]); /* the DTOs go out after the control frames */
    return n;
}

uint32_t fw_node_status_frame(const fw_t *fw, fw_frame_t *frame)
{
    fw_status_t st;

    fw_status(fw, &st);
    encode_status(&st, frame);
    return 1u;
}
