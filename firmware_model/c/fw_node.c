/**
 * @file fw_node.c
 * @brief FirmwareNode (firmware_model/fw_node.py) in C: frame filter and torque/status frames.
 */
#include "fw_node.h"

#include "e2e_p2.h"
#include "generated/tlfm.h"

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

static void meas_fill(fw_t *fw, const fw_out_t *out);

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

/* The tick's values onto the XCP measurement page (firmware_model/xcp_map.py MEASUREMENTS). */
static void meas_fill(fw_t *fw, const fw_out_t *out)
{
    xcp_t *x = &fw->xcp;

    xcp_meas_put(x, XCP_MEAS_TICKS, fw->ticks, 4u);
    xcp_meas_put(x, XCP_MEAS_RX_OK, fw->rx_ok, 4u);
    xcp_meas_put(x, XCP_MEAS_RX_REJECTED, fw->rx_rejected, 4u);
    xcp_meas_put(x, XCP_MEAS_LOST_FRAMES, fw->lost_frames, 4u);
    xcp_meas_put(x, XCP_MEAS_TRIPS, fw->trips, 4u);
    xcp_meas_put(x, XCP_MEAS_TRIP_TICK, fw->trip_tick, 4u);
    xcp_meas_put(x, XCP_MEAS_SMC_TICKS, fw->smc.ticks, 4u);
    xcp_meas_put(x, XCP_MEAS_CAL_COMMITS, x->cal_commits, 4u);
    xcp_meas_put(x, XCP_MEAS_S1, (uint32_t)out->s1, 4u);
    xcp_meas_put(x, XCP_MEAS_U_EQ1, (uint32_t)out->u_eq1, 4u);
    xcp_meas_put(x, XCP_MEAS_U_SW1, (uint32_t)out->u_sw1, 4u);
    xcp_meas_put(x, XCP_MEAS_S2, (uint32_t)out->s2, 4u);
    xcp_meas_put(x, XCP_MEAS_U_EQ2, (uint32_t)out->u_eq2, 4u);
    xcp_meas_put(x, XCP_MEAS_U_SW2, (uint32_t)out->u_sw2, 4u);
    xcp_meas_put(x, XCP_MEAS_U1, (uint32_t)(int32_t)out->u1, 2u);
    xcp_meas_put(x, XCP_MEAS_U2, (uint32_t)(int32_t)out->u2, 2u);
    xcp_meas_put(x, XCP_MEAS_TH1, (uint32_t)(int32_t)fw->link1.th, 2u);
    xcp_meas_put(x, XCP_MEAS_THD1, (uint32_t)(int32_t)fw->link1.thd, 2u);
    xcp_meas_put(x, XCP_MEAS_PH1, (uint32_t)(int32_t)fw->link1.ph, 2u);
    xcp_meas_put(x, XCP_MEAS_TH2, (uint32_t)(int32_t)fw->link2.th, 2u);
    xcp_meas_put(x, XCP_MEAS_THD2, (uint32_t)(int32_t)fw->link2.thd, 2u);
    xcp_meas_put(x, XCP_MEAS_PH2, (uint32_t)(int32_t)fw->link2.ph, 2u);
    xcp_meas_put(x, XCP_MEAS_AGE1, fw->link1.age, 2u);
    xcp_meas_put(x, XCP_MEAS_AGE2, fw->link2.age, 2u);
    xcp_meas_put(x, XCP_MEAS_SEQ, fw->seq, 2u);
    xcp_meas_put(x, XCP_MEAS_SAT_COUNT, fw->smc.sat_count, 2u);
    xcp_meas_put(x, XCP_MEAS_GOOD_TICKS, fw->good_ticks, 2u);
    xcp_meas_put(x, XCP_MEAS_STATE, fw->state, 1u);
    xcp_meas_put(x, XCP_MEAS_FAULT_CODE, fw->fault_code, 1u);
    xcp_meas_put(x, XCP_MEAS_FAULT, out->fault, 1u);
    xcp_meas_put(x, XCP_MEAS_SAT1, out->sat1, 1u);
    xcp_meas_put(x, XCP_MEAS_SAT2, out->sat2, 1u);
    xcp_meas_put(x, XCP_MEAS_SGN1, (uint32_t)(int32_t)out->sgn1, 1u);
    xcp_meas_put(x, XCP_MEAS_SGN2, (uint32_t)(int32_t)out->sgn2, 1u);
}
