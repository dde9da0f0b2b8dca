/**
 * @file plant_node.c
 * @brief PlantNode (rig/hil/plant_node.py) in C: see plant_node.h.
 */
#include "plant_node.h"

#include "../../../firmware_model/c/e2e_p2.h"
#include "../../plant/c/sensors.h"

#define MAX_DELTA_COUNTER 7u /* firmware_model.supervisor.MAX_DELTA_COUNTER */
#define SENSOR_SAT 0x10u     /* codec._SENSOR_SAT */
#define FW_STATE_RUN 1
#define FW_STATE_FAULT 2
#define FW_STATE_MAX 2       /* codec.FwState: INIT, RUN, FAULT */

/* PlantSim.sense: quantise one value; *sat |= it lay beyond the rails (round_to_int's
 * r > INT16_MAX or r < INT16_MIN, read off the same double before the clip). */
static int16_t sim_quantise(double x, double inv_lsb, uint32_t *sat)
{
    const double r = x * inv_lsb + copysign(0.5, x);
    if ((r >= 32768.0) || (r <= -32769.0)) {
        *sat += 1u;
    }
    return quantise(x, inv_lsb);
}

/* PlantSim.sense: the six raw values and the per-link saturation flags. */
static void sim_sense(plant_sim_t *s, int16_t raw[6], uint32_t *sat1, uint32_t *sat2)
{
    uint32_t n1 = 0u;
    uint32_t n2 = 0u;
    raw[0] = sim_quantise(s->x[0].th, s->inv_lsb[0], &n1);
    raw[1] = sim_quantise(s->x[0].thd, s->inv_lsb[1], &n1);
    raw[2] = sim_quantise(s->x[0].ph, s->inv_lsb[2], &n1);
    raw[3] = sim_quantise(s->x[1].th, s->inv_lsb[0], &n2);
    raw[4] = sim_quantise(s->x[1].thd, s->inv_lsb[1], &n2);
    raw[5] = sim_quantise(s->x[1].ph, s->inv_lsb[2], &n2);
    *sat1 = n1 > 0u;
    *sat2 = n2 > 0u;
    s->sat_count += n1 + n2;
}

/* PlantSim.apply_raw: hold raw Q15 torques over one RK4 step. */
static void sim_apply_raw(plant_sim_t *s, int32_t u1_raw, int32_t u2_raw)
{
    rk4_link(&s->c[0], &s->x[0], (double)u1_raw * s->u_lsb, s->dt);
    rk4_link(&s->c[1], &s->x[1], (double)u2_raw * s->u_lsb, s->dt);
    s->tick++;
}

/* codec.encode_sensor: "<BBhhh" (CRC, counter|sat, th, thd, ph), the CRC over the rest. */
static void encode_sensor(uint32_t id, const uint8_t *ids, uint32_t counter, const int16_t v[3],
                          uint32_t sat, plant_frame_t *f)
{
    f->id = id;
    f->ext = 0u;
    f->len = PLANT_DLC;
    f->data[0] = 0u;
    f->data[1] = (uint8_t)(counter | (sat != 0u ? SENSOR_SAT : 0u));
    for (uint32_t k = 0u; k < 3u; k++) {
        const uint16_t w = (uint16_t)v[k];
        f->data[2u + 2u * k] = (uint8_t)(w & 0xFFu);
        f->data[3u + 2u * k] = (uint8_t)(w >> 8);
    }
    f->data[0] = e2e_p2_crc(f->data, ids);
}

static int32_t le_i16(const uint8_t *d)
{
    return (int32_t)(int16_t)(uint16_t)((uint32_t)d[0] | ((uint32_t)d[1] << 8));
}

void plant_node_init(plant_node_t *p, const plant_sim_t *sim, uint32_t watchdog_ticks,
                     int32_t limit)
{
    *p = (plant_node_t){0};
    p->sim = *sim;
    p->watchdog_ticks = watchdog_ticks;
    p->limit = limit;
    p->expect_tick = -1;
    p->cmd.tick = -1;
    p->cmd_counter = -1;
    p->fw_state = -1;
}

uint32_t plant_node_tick(const plant_node_t *p)
{
    return p->sim.tick;
}

void plant_node_sensor_frames(plant_node_t *p, plant_frame_t frames[2])
{
    int16_t raw[6];
    uint32_t sat1;
    uint32_t sat2;
    sim_sense(&p->sim, raw, &sat1, &sat2);
    for (uint32_t k = 0u; k < 6u; k++) {
        p->sensed[k] = raw[k];
    }
    const uint32_t c = p->sim.tick & 0x0Fu;
    p->sensor_sat_frames += sat1 + sat2;
    encode_sensor(PLANT_SENSOR1_ID, SENSOR1_DATA_IDS, c, &raw[0], sat1, &frames[0]);
    encode_sensor(PLANT_SENSOR2_ID, SENSOR2_DATA_IDS, c, &raw[3], sat2, &frames[1]);
}

static uint32_t plant_node_not_torque(plant_node_t *p, uint32_t can_id, bool is_extended,
                                      const uint8_t *data, uint8_t len);
static uint32_t plant_node_ignore(plant_node_t *p, uint32_t reason);

uint32_t plant_node_on_frame(plant_node_t *p, uint32_t can_id, bool is_extended,
                             bool is_remote, const uint8_t *data, uint8_t len, bool is_error)
{
    if (is_error) {
        return plant_node_ignore(p, PRX_ERROR_FRAME);
    }
    if (is_remote) {
        return plant_node_ignore(p, PRX_REMOTE_FRAME);
    }
    if ((can_id != PLANT_TORQUE_ID) || is_extended) {
        return plant_node_not_torque(p, can_id, is_extended, data, len);
    }
    if (len != PLANT_DLC) {
        p->rx[PRX_WRONG_LENGTH] += 1u;
        return PRX_WRONG_LENGTH;
    }
    if (e2e_p2_crc(data, TORQUE_DATA_IDS) != data[0]) {
        p->rx[PRX_BAD_CRC] += 1u;
        return PRX_BAD_CRC;
    }
    /* codec.decode_torque: "<BBhhH" (CRC, counter|flags, u1, u2, tick) */
    const int32_t counter = (int32_t)(data[1] & 0x0Fu);
    const int32_t u1 = le_i16(&data[2]);
    const int32_t u2 = le_i16(&data[4]);
    const int32_t fault = (int32_t)((data[1] >> 6) & 1u);
    const int32_t tick = (int32_t)((uint32_t)data[6] | ((uint32_t)data[7] << 8));
    uint32_t delta = 1u;
    if (p->cmd_counter >= 0) {
        /* The firmware's sequence window: a repeat, or an older (late, reordered) frame. */
        delta = (uint32_t)(counter - p->cmd_counter) & 0x0Fu;
        const bool late = (delta > MAX_DELTA_COUNTER) && (p->age < p->watchdog_ticks);
        if ((delta == 0u) || late) {
            p->rx[PRX_STALE] += 1u;
            return PRX_STALE;
        }
    }
    if ((p->expect_tick >= 0) && (tick != p->expect_tick)) {
        /* Refused; it moves the window only as the firmware's very next frame. */
        if ((p->cmd_counter >= 0) && (delta == 1u)) {
            p->cmd_counter = counter;
        }
        p->rx[PRX_WRONG_TICK] += 1u;
        return PRX_WRONG_TICK;
    }
    p->lost_frames += delta - 1u;
    p->cmd_counter = counter;
    p->cmd = (plant_torque_cmd_t){.u1 = u1, .u2 = u2, .fault = fault, .tick = tick};
    p->fresh = true;
    p->rx[PRX_OK] += 1u;
    return PRX_OK;
}

void plant_node_step(plant_node_t *p)
{
    if (p->fresh) {
        /* The torque integrated over tick n answers the sensors of tick n; older is late. */
        if ((((uint32_t)p->sim.tick - (uint32_t)p->cmd.tick) & 0xFFFFu) > 1u) {
            p->no_fresh_torque_ticks += 1u;
            p->late_ticks += 1u;
            p->late_run += 1u;
            if (p->late_run > p->late_run_max) {
                p->late_run_max = p->late_run;
            }
        } else {
            p->late_run = 0u;
        }
        p->age = 0u;
        p->fresh = false;
    } else {
        p->no_fresh_torque_ticks += 1u;
        p->age += 1u;
    }
    if (p->age >= p->watchdog_ticks) {
        p->driver_off_ticks += 1u;
        p->applied[0] = 0;
        p->applied[1] = 0;
    } else if (p->cmd.fault != 0) {
        p->fault_flag_ticks += 1u;
        p->applied[0] = 0;
        p->applied[1] = 0;
    } else {
        const int32_t u1 = p->cmd.u1;
        const int32_t u2 = p->cmd.u2;
        const int32_t lim = p->limit;
        if ((-lim <= u1) && (u1 <= lim) && (-lim <= u2) && (u2 <= lim)) {
            p->applied[0] = u1;
            p->applied[1] = u2;
        } else {
            p->applied[0] = u1 < -lim ? -lim : (u1 > lim ? lim : u1);
            p->applied[1] = u2 < -lim ? -lim : (u2 > lim ? lim : u2);
            p->clamped_ticks += 1u;
        }
    }
    sim_apply_raw(&p->sim, p->applied[0], p->applied[1]);
}

/* Ignored, but a FwStatus tells the firmware's state (a state outside the enum is not one). */
static uint32_t plant_node_not_torque(plant_node_t *p, uint32_t can_id, bool is_extended,
                                      const uint8_t *data, uint8_t len)
{
    if ((can_id == PLANT_STATUS_ID) && !is_extended && (len == PLANT_DLC)) {
        const int32_t state = (int32_t)(data[0] & 0x0Fu); /* codec.decode_status */
        if (state <= FW_STATE_MAX) {
            if ((state == FW_STATE_FAULT) && (p->fw_state != FW_STATE_FAULT)) {
                p->fw_fault_reports += 1u;
            }
            p->fw_state = state;
            p->fw_reached_run = p->fw_reached_run || (state == FW_STATE_RUN);
        }
    }
    return plant_node_ignore(p, PRX_NOT_FOR_PLANT);
}

double plant_node_fresh_torque_share(const plant_node_t *p)
{
    const uint32_t n = p->sim.tick;
    return n > 0u ? (double)(n - p->no_fresh_torque_ticks) / (double)n : 0.0;
}

static uint32_t plant_node_ignore(plant_node_t *p, uint32_t reason)
{
    p->rx[reason] += 1u;
    return reason;
}

uint32_t plant_node_e2e_errors(const plant_node_t *p)
{
    return p->rx[PRX_BAD_CRC] + p->rx[PRX_STALE] + p->rx[PRX_WRONG_TICK];
}
