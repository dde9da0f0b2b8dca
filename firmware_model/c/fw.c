/**
 * @file fw.c
 * @brief Firmware supervisor (C twin of firmware_model/supervisor.py).
 *
 * One statement per Python line, in the same order and with the same names;
 * the Python's "& U32" / "& U16" wraps are the C types' own unsigned wraps.
 */
#include "fw.h"

#include <stddef.h>

#include "e2e_p2.h"

#define U16 0xFFFFu

/* Fault code reported when the watchdog trips after frames of this reason. */
static const uint8_t FAULT_OF_REJECT[N_REASONS] = {
    FAULT_SENSOR_TIMEOUT, /* RX_OK: nothing was rejected, frames simply stopped */
    FAULT_BAD_FRAME,      /* REJ_ID */
    FAULT_BAD_FRAME,      /* REJ_LEN */
    FAULT_E2E_CRC,        /* REJ_CRC */
    FAULT_E2E_SEQUENCE,   /* REJ_STALE */
    FAULT_SENSOR_RANGE,   /* REJ_RANGE */
};

int fw_config_check(const fw_config_t *cfg)
{
    if (cfg->watchdog_ticks < 1u) { /* 1..255: the upper bound is the type's */
        return -1;
    }
    if (cfg->clear_ticks < 1u) { /* 1..65535: the upper bound is the type's */
        return -1;
    }
    if ((cfg->xcp_max_dto < 1u) || (cfg->xcp_max_dto > XCP_MAX_DTO_PER_TICK)) {
        return -1;
    }
    return 0;
}

static void link_clear(fw_link_t *lk)
{
    lk->th = 0;
    lk->thd = 0;
    lk->ph = 0;
    lk->valid = 0u;
    lk->fresh = 0u;
    lk->age = 0u;
    lk->last_reject = RX_OK;
}

int fw_init(fw_t *fw, const fw_config_t *cfg, const smc_q15_t *smc)
{
    uint32_t i;

    if (fw_config_check(cfg) != 0) {
        return -1;
    }
    fw->cfg = *cfg;
    fw->smc = *smc;
    fw->state = FW_INIT;
    fw->fault_code = FAULT_NONE;
    link_clear(&fw->link1);
    link_clear(&fw->link2);
    fw->link1.counter = -1;
    fw->link2.counter = -1;
    fw->seq = 0u;
    fw->tx_counter = 0u;
    fw->good_ticks = 0u;
    fw->ticks = 0u;
    fw->rx_ok = 0u;
    fw->rx_rejected = 0u;
    for (i = 0u; i < N_REASONS; i++) {
        fw->rejects[i] = 0u;
    }
    fw->lost_frames = 0u;
    fw->trips = 0u;
    fw->trip_tick = 0u;
    (void)xcp_init(&fw->xcp, cfg->xcp_max_dto, smc); /* max_dto checked above */
    return 0;
}

/* Counters and seq carry on: the plant's tick numbering survives a reset. */
void fw_reset(fw_t *fw)
{
    fw->state = FW_INIT;
    fw->fault_code = FAULT_NONE;
    link_clear(&fw->link1);
    link_clear(&fw->link2);
    fw->good_ticks = 0u;
    fw->ticks = 0u;
    smc_reset_q15(&fw->smc);
}

uint8_t control_valid(const uint8_t *data)
{
    if ((data[0] > CMD_MAX) || (data[1] > MODE_MAX)) {
        return 0u;
    }
    if ((data[4] | data[5] | data[6] | data[7]) != 0u) {
        return 0u;
    }
    return 1u;
}

static uint8_t reject(fw_t *fw, fw_link_t *lk, uint8_t reason)
{
    fw->rejects[reason] = fw->rejects[reason] + 1u; /* uint32_t, wraps */
    fw->rx_rejected = fw->rx_rejected + 1u;         /* uint32_t, wraps */
    if (lk != NULL) {
        lk->last_reject = reason;
    }
    return reason;
}

/* Little-endian int16 from two bytes, sign-extended explicitly (no implementation-defined
 * conversion of a uint16_t above 32767 to int16_t). */
static q15_t s16(uint8_t lo, uint8_t hi)
{
    const uint16_t v = (uint16_t)((uint16_t)lo | (uint16_t)((uint16_t)hi << 8u)); /* uint16_t */
    return (q15_t)((int32_t)(v ^ 0x8000u) - 0x8000);                           /* int16_t */
}

/* Plant ticks since a link's last good sample: the value congruent to delta mod 16
 * nearest age + 1, so a gap longer than the 4-bit counter can tell still advances seq
 * by the true tick count (clocks within 8 ticks over the gap). span < 2^17. */
static uint16_t ticks_since(uint16_t delta, uint16_t age)
{
    uint32_t span = (uint32_t)age + 9u; /* age + 1, plus half the counter's period */
    if (span <= delta) {
        return delta;
    }
    return (uint16_t)(delta + (((span - delta) >> 4) << 4)); /* uint16_t, wraps */
}

uint8_t fw_rx(fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote, bool is_error,
              const uint8_t *data, uint8_t len)
{
    fw_link_t *lk;
    const uint8_t *ids;
    uint8_t counter;
    uint16_t delta;
    q15_t th;
    q15_t thd;
    q15_t ph;

    if (is_extended || is_remote || is_error) {
        return reject(fw, NULL, REJ_ID);
    }
    if (can_id == CONTROL_ID) {
        if (len != FRAME_LEN) {
            return reject(fw, NULL, REJ_LEN);
        }
        if (!control_valid(data)) {
            return reject(fw, NULL, REJ_RANGE);
        }
        if (data[0] == CMD_RESET) {
            fw_reset(fw);
        }
        return RX_OK;
    }
    if (can_id == SENSOR1_ID) {
        lk = &fw->link1;
        ids = SENSOR1_DATA_IDS;
    } else if (can_id == SENSOR2_ID) {
        lk = &fw->link2;
        ids = SENSOR2_DATA_IDS;
    } else {
        return reject(fw, NULL, REJ_ID);
    }
    if (len != FRAME_LEN) {
        return reject(fw, lk, REJ_LEN);
    }
    if (e2e_p2_crc(data, ids) != data[0]) {
        return reject(fw, lk, REJ_CRC);
    }
    counter = (uint8_t)(data[1] & 0x0Fu);
    delta = 1u;
    if (lk->counter >= 0) {
        delta = (uint16_t)((counter - (uint32_t)lk->counter) & 0x0Fu); /* 1 in sequence, k > 1 after k - 1 losses */
        if (delta == 0u) {
            return reject(fw, lk, REJ_STALE);
        }
        if ((delta > MAX_DELTA_COUNTER) && (lk->age < fw->cfg.watchdog_ticks)) {
            return reject(fw, lk, REJ_STALE); /* an older frame, late or reordered */
        }
        delta = ticks_since(delta, lk->age); /* resynchronises seq after an outage */
        fw->lost_frames = fw->lost_frames + delta - 1u; /* uint32_t, wraps */
    }
    if (lk == &fw->link1) {
        fw->seq = (lk->counter >= 0) ? (uint16_t)(fw->seq + delta) : counter; /* uint16_t, wraps */
    }
    lk->counter = (int8_t)counter;
    th = s16(data[2], data[3]);
    thd = s16(data[4], data[5]);
    ph = s16(data[6], data[7]);
    if ((th == INT16_MIN_Q15) || (th == INT16_MAX_Q15) || (thd == INT16_MIN_Q15) ||
        (thd == INT16_MAX_Q15)) {
        return reject(fw, lk, REJ_RANGE);
    }
    if ((ph == INT16_MIN_Q15) || (ph == INT16_MAX_Q15)) {
        return reject(fw, lk, REJ_RANGE);
    }
    lk->th = th;
    lk->thd = thd;
    lk->ph = ph;
    lk->valid = 1u;
    lk->fresh = 1u;
    lk->last_reject = RX_OK;
    fw->rx_ok = fw->rx_ok + 1u; /* uint32_t, wraps */
    return RX_OK;
}

static void age(fw_link_t *lk)
{
    if (lk->fresh != 0u) {
        lk->age = 0u;
    } else if (lk->age < U16) {
        lk->age = (uint16_t)(lk->age + 1u);
    } else {
        /* age stays at U16: it saturates */
    }
}

/* The law's output when it does not run: no torque, no surface, every field 0. */
static const smc_out_q15_t SMC_IDLE = {0, 0, 0u, 0u, 0, 0, 0, 0, 0, 0, 0, 0};

/* The tick's output: the law's (SMC_IDLE when it does not run) and the safe-state flag. */
static void out_fill(fw_out_t *out, const smc_out_q15_t *r, uint8_t fault)
{
    out->u1 = r->u1;
    out->u2 = r->u2;
    out->sat1 = r->sat1;
    out->sat2 = r->sat2;
    out->fault = fault;
    out->sgn1 = r->sgn1;
    out->sgn2 = r->sgn2;
    out->s1 = r->s1;
    out->s2 = r->s2;
    out->u_eq1 = r->u_eq1;
    out->u_eq2 = r->u_eq2;
    out->u_sw1 = r->u_sw1;
    out->u_sw2 = r->u_sw2;
}

void fw_tick(fw_t *fw, fw_out_t *out)
{
    uint8_t both_fresh;
    uint8_t n;
    const fw_link_t *starving;
    const fw_link_t *l1;
    const fw_link_t *l2;
    smc_out_q15_t r;

    fw->ticks = fw->ticks + 1u; /* uint32_t, wraps */
    age(&fw->link1);
    age(&fw->link2);
    both_fresh = (uint8_t)(fw->link1.fresh & fw->link2.fresh);
    fw->link1.fresh = 0u;
    fw->link2.fresh = 0u;
    n = fw->cfg.watchdog_ticks;
    if ((fw->state == FW_INIT) && fw->link1.valid && fw->link2.valid) {
        fw->state = FW_RUN;
    }
    if ((fw->state == FW_RUN) && ((fw->link1.age >= n) || (fw->link2.age >= n))) {
        starving = (fw->link1.age >= n) ? &fw->link1 : &fw->link2;
        fw->state = FW_FAULT;
        fw->fault_code = FAULT_OF_REJECT[starving->last_reject];
        fw->trips = fw->trips + 1u; /* uint32_t, wraps */
        fw->trip_tick = fw->ticks;
        fw->good_ticks = 0u;
    } else if ((fw->state == FW_FAULT) && !fw->cfg.latch) {
        fw->good_ticks = both_fresh ? (uint16_t)(fw->good_ticks + 1u) : 0u; /* < clear_ticks <= 65535 */
        if (fw->good_ticks >= fw->cfg.clear_ticks) {
            fw->state = FW_RUN;
            fw->fault_code = FAULT_NONE;
            fw->good_ticks = 0u;
        }
    } else {
        /* INIT, RUN with both links fed, or a latched FAULT: no transition */
    }
    if (fw->state != FW_RUN) {
        out_fill(out, &SMC_IDLE, (fw->state == FW_FAULT) ? 1u : 0u);
        return;
    }
    l1 = &fw->link1;
    l2 = &fw->link2;
    smc_step_q15(&fw->smc, l1->th, l1->thd, l1->ph, l2->th, l2->thd, l2->ph, &r);
    out_fill(out, &r, 0u);
}

void fw_status(const fw_t *fw, fw_status_t *st)
{
    const uint8_t sat = (fw->smc.sat_count < 0xFFu) ? (uint8_t)fw->smc.sat_count : 0xFFu;

    st->state = fw->state;
    st->fault_code = fw->fault_code;
    st->rx_ok = (uint16_t)(fw->rx_ok & U16);
    st->rx_rejected = (uint16_t)(fw->rx_rejected & U16);
    st->ticks = (uint16_t)(fw->ticks & U16);
    st->sat_count = sat;
}
