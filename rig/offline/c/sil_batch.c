/**
 * @file sil_batch.c
 * @brief The SIL batch: see sil_batch.h.
 */
#include "sil_batch.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Frames for one node within one tick: filled and emptied inside the tick. The lanes append
 * to it as to any fault_out_t. */
typedef struct {
    fault_out_t out;
    fault_frame_t f[SIL_QUEUE];
} queue_t;

/* A tick's four queues: each node's inner bus queue and its wrapper's own receive path. */
typedef struct {
    queue_t to_fw;     /* the firmware's virtual-bus queue: what the plant's lane delivered */
    queue_t to_plant;  /* the plant's: what the firmware's lane delivered */
    queue_t fw_rx;     /* the firmware wrapper's receive path: its babble */
    queue_t plant_rx;  /* the plant wrapper's */
} queues_t;

struct sil_instance {
    plant_node_t plant;
    fw_t fw;
    uint32_t faulty;          /* the run has fault wrappers */
    uint32_t cuts;            /* the spec has outage windows: the receive lanes cut */
    fault_spec_c_t spec;
    fault_lane_t tx[2];       /* send lanes of the plant's (0) and the firmware's (1) wrapper */
    babbler_t babbler[2];     /* the babble on each wrapper's receive path */
    uint32_t rx_outage;       /* frames the receive lanes cut (kind outage) */
    sil_ports_t ports;
    int64_t latency_tick;     /* the tick whose sent time the latency took (Recorder.sent_s) */
    uint32_t n_transitions;
    uint32_t trans_cap;
    uint32_t *trans;
    double *trace_x;
    int32_t *trace_raw;
    uint32_t error;
    /* RunningMetrics' means, numpy's pairwise summation as the rows come */
    uint32_t plan_pos;          /* the plan's next entry */
    uint32_t leaf_len;          /* the open leaf's length */
    uint32_t leaf_pos;          /* rows in it so far */
    double lanes[SIL_MEANS][8]; /* pairwise_sum's 8 accumulators */
    double res[SIL_MEANS];      /* its running result (short leaves, the tail) */
    uint32_t n_partial;
    double partial[SIL_LEVELS][SIL_MEANS];
    double phi_abs_max;
    /* the controller metrics and the verdict's SettleWatch, a row at a time */
    sil_figures_cfg_t fig;
    sil_link_running_t links[2];
    int64_t settle_last_out;
    double u_abs_max;
    double phi_abs_final;
};

const uint32_t sil_sizeof_instance = (uint32_t)sizeof(sil_instance_t);
const uint32_t sil_sizeof_out = (uint32_t)sizeof(sil_out_t);
const uint32_t sil_sizeof_ports = (uint32_t)sizeof(sil_ports_t);
const uint32_t sil_sizeof_seeds = (uint32_t)sizeof(sil_seeds_t);
const uint32_t sil_sizeof_sim = (uint32_t)sizeof(plant_sim_t);

static void reset(queue_t *q)
{
    q->out.frames = q->f;
    q->out.frames_cap = SIL_QUEUE;
    q->out.n_frames = 0u;
    q->out.injected = NULL;
    q->out.injected_cap = 0u;
    q->out.n_injected = 0u;
}

static void push(sil_instance_t *s, queue_t *q, const fault_frame_t *f)
{
    if (q->out.n_frames >= SIL_QUEUE) {
        s->error = SIL_E_QUEUE;
        return;
    }
    q->f[q->out.n_frames] = *f;
    q->out.n_frames++;
}

static void check(sil_instance_t *s, fault_status_t st)
{
    if (st == FAULT_ERR_HELD_FULL) {
        s->error = SIL_E_LANE;
    } else if (st != FAULT_OK) {
        s->error = SIL_E_QUEUE;
    }
}

/* ---- the fault model's calls (rig/hil/fault_model.py through fault_lane.h), as FaultyBus
 * makes them ---- */

/* FaultyBus._pump at t: the send lane's due frames to the peer, then the babble due by t to
 * this node's own receive path (an outage-only receive lane holds nothing to release). */
static void pump(sil_instance_t *s, uint32_t stream, double t, queue_t *peer, queue_t *own)
{
    const double due = t + FAULT_CLOCK_EPS_S;
    if (fault_lane_next_due(&s->tx[stream]) <= due) {
        check(s, fault_lane_release(&s->tx[stream], t, &peer->out));
    }
    if (s->babbler[stream].due <= due) {
        check(s, babbler_step(&s->babbler[stream], t, &own->out));
    }
}

/* FaultyBus.send of one frame at t: through this node's send lane to the peer's queue. */
static void send(sil_instance_t *s, uint32_t stream, double t, const fault_frame_t *f,
                 queue_t *peer)
{
    if (s->faulty) {
        check(s, fault_lane_offer(&s->tx[stream], t, f, &peer->out));
    } else {
        push(s, peer, f);
    }
}

/* The receive lane (FaultLane(FaultSpec(outages=...))) offered a frame at t: cut inside an
 * outage (no draw, nothing held otherwise); without windows it is not asked (_rx_passes). */
static int rx_cut(sil_instance_t *s, double t)
{
    if (s->cuts && fault_in_outage(&s->spec, t)) {
        s->rx_outage++;
        return 1;
    }
    return 0;
}
/* ---- end of the fault model's calls ---- */

/* ---- RunningMetrics' means: numpy's pairwise_sum (loops_utils.h) of each column, along the
 * tree its row count fixes, as the rows come (rig.analysis.trace._leaf_sum, _close_leaf) ---- */

static void open_leaf(const sil_config_t *cfg, sil_instance_t *s)
{
    s->leaf_len = s->plan_pos < cfg->plan_len ? (uint32_t)cfg->plan[s->plan_pos] : 0u;
    s->plan_pos++;
    s->leaf_pos = 0u;
    for (uint32_t c = 0u; c < SIL_MEANS; c++) {
        s->res[c] = 0.0;
    }
}

/* ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)) */
static double lanes_sum(const double r[8])
{
    return ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
}

static void close_leaf(const sil_config_t *cfg, sil_instance_t *s)
{
    const uint32_t n = s->leaf_len;
    const uint32_t n8 = n - n % 8u;
    if (s->n_partial >= SIL_LEVELS) {
        s->error = SIL_E_QUEUE;
        return;
    }
    for (uint32_t c = 0u; c < SIL_MEANS; c++) {
        double res = s->res[c];
        if ((n >= 8u) && (n8 == n)) {
            res = lanes_sum(s->lanes[c]); /* no tail */
        }
        s->partial[s->n_partial][c] = 0.0 + res; /* the reduction adds it to add's identity */
    }
    s->n_partial++;
    while ((s->plan_pos < cfg->plan_len) && (cfg->plan[s->plan_pos] == 0)) {
        s->plan_pos++;
        double *left = s->partial[s->n_partial - 2u];
        const double *right = s->partial[s->n_partial - 1u];
        for (uint32_t c = 0u; c < SIL_MEANS; c++) {
            left[c] = left[c] + right[c];
        }
        s->n_partial--;
    }
    open_leaf(cfg, s);
}

/* One row's six MEAN_COLUMNS values into the open leaf (pairwise_sum's order). */
static void add_row(const sil_config_t *cfg, sil_instance_t *s, const double v[SIL_MEANS])
{
    const uint32_t n = s->leaf_len;
    const uint32_t p = s->leaf_pos;
    const uint32_t n8 = n - n % 8u;
    for (uint32_t c = 0u; c < SIL_MEANS; c++) {
        if (n < 8u) {
            s->res[c] += v[c]; /* fewer than 8: one after another from 0.0 */
        } else if (p < 8u) {
            s->lanes[c][p] = v[c];
        } else if (p < n8) {
            s->lanes[c][p & 7u] += v[c];
        } else {
            if (p == n8) {
                s->res[c] = lanes_sum(s->lanes[c]);
            }
            s->res[c] += v[c]; /* the n % 8 left, one after another */
        }
    }
    s->leaf_pos = p + 1u;
    if (s->leaf_pos == n) {
        close_leaf(cfg, s);
    }
}

/* np.maximum-like: a NaN sticks (RunningMetrics.add_rows: once nan, nan). */
static double max_nan(double m, double a)
{
    if (m != m) {
        return m;
    }
    if (a != a) {
        return a;
    }
    return a > m ? a : m;
}
/* LinkRunning.add (rig/analysis/control_metrics.py): one row of one link. */
static void link_add(const sil_figures_cfg_t *f, sil_link_running_t *k, double th, double thd,
                     double u)
{
    const uint32_t n = k->n;
    k->n = n + 1u;
    /* _angle */
    const double a = fabs(th);
    if (a > k->peak) {
        k->peak = a;
    }
    if (th > 0.0) {
        if (th > k->up) {
            k->up = th;
        }
        if (k->first_sign == 0) {
            k->first_sign = 1;
        }
    } else if (th < 0.0) {
        if (a > k->down) {
            k->down = a;
        }
        if (k->first_sign == 0) {
            k->first_sign = -1;
        }
    }
    const double band = f->band < 0.0 ? 0.02 * k->peak : f->band; /* SETTLING_FRACTION */
    if (!(a <= band)) {
        k->last_out = (int64_t)n;
    }
    k->s_sum += fabs(thd + f->zeta * th);
    if ((u > 0.0) || (u < 0.0)) {
        const int32_t sign = u > 0.0 ? 1 : -1;
        if (sign != k->u_sign) {
            if (k->u_sign != 0) {
                k->changes++;
            }
            k->u_sign = sign;
        }
    }
    if (fabs(u) >= f->sat_at) {
        k->saturated++;
    }
}

/* Python's max(a, b): b only if it is larger (a NaN b never is). */
static double py_max(double a, double b)
{
    return b > a ? b : a;
}

/* SettleWatch.add (rig/analysis/verdict.py): the verdict's own measurements. */
static void settle_add(sil_instance_t *s, const link_state_t *x, double u1, double u2,
                       uint32_t n)
{
    const double band = s->fig.settle_band;
    if (!((fabs(x[0].th) <= band) && (fabs(x[1].th) <= band))) {
        s->settle_last_out = (int64_t)n;
    }
    s->u_abs_max = py_max(py_max(s->u_abs_max, fabs(u1)), fabs(u2));
    s->phi_abs_final = py_max(fabs(x[0].ph), fabs(x[1].ph));
}
/* ---- end of the means ---- */

int sil_init(sil_instance_t *s, const fw_config_t *fw_cfg, const smc_q15_t *smc,
             const plant_sim_t *sim, uint32_t watchdog, int32_t limit,
             const fault_spec_c_t *faults, const sil_seeds_t *seeds, fault_held_t *held,
             uint32_t held_cap, const sil_figures_cfg_t *figures, double *trace_x,
             int32_t *trace_raw, uint32_t *trans, uint32_t trans_cap)
{
    memset(s, 0, sizeof *s);
    if (fw_init(&s->fw, fw_cfg, smc) != 0) {
        return -1;
    }
    plant_node_init(&s->plant, sim, watchdog, limit);
    if (faults != NULL) {
        s->spec = *faults;
        s->faulty = 1u;
        s->cuts = faults->n_outages > 0u;
        for (uint32_t k = 0u; k < 2u; k++) {
            fault_held_t *h = held == NULL ? NULL : held + (size_t)k * held_cap;
            fault_lane_init(&s->tx[k], faults, seeds->key[k], seeds->key_len[k], h,
                            h == NULL ? 0u : held_cap);
            /* each wrapper's babbler starts with it, at tick 0 */
            babbler_init(&s->babbler[k], faults, seeds->key[2u + k], seeds->key_len[2u + k], 0.0);
        }
    }
    s->latency_tick = -1;
    s->fig = *figures;
    s->links[0].last_out = -1;
    s->links[1].last_out = -1;
    s->settle_last_out = -1;
    s->trans = trans;
    s->trans_cap = trans_cap;
    s->trace_x = trace_x;
    s->trace_raw = trace_raw;
    return 0;
}

/* Port.send's counting on the plant's port (its bits: 55 + 10 per byte, a standard ID). */
static void plant_sent(sil_instance_t *s, const fault_frame_t *f)
{
    s->ports.pport_tx++;
    s->ports.pport_bits += 55u + 10u * f->dlc;
}

/* Port.recv's counting on the plant's port (its bits: 80 for an extended ID, else 55). */
static void plant_received(sil_instance_t *s, const fault_frame_t *f)
{
    s->ports.pport_rx++;
    s->ports.pport_bits += (f->extended ? 80u : 55u) + 10u * f->dlc;
}

/* Port.recv then loops._feed_plant: counted, checked, and a valid answer's latency taken. */
static void plant_takes(sil_instance_t *s, const fault_frame_t *f, uint32_t n)
{
    plant_received(s, f);
    const uint32_t r = plant_node_on_frame(&s->plant, f->can_id, f->extended != 0u, false,
                                           f->data, f->dlc, false);
    /* An accepted torque answers tick n (expect_tick): sent_s[n] is popped once, 0 ns after. */
    if ((r == PRX_OK) && (s->latency_tick != (int64_t)n)) {
        s->latency_tick = (int64_t)n;
        s->ports.latency_count++;
    }
}

/* Port.recv then loops._feed_fw. */
static void fw_takes(sil_instance_t *s, const fault_frame_t *f)
{
    s->ports.fport_rx++;
    (void)fw_node_on_frame(&s->fw, f->can_id, f->extended != 0u, false, false, f->data, f->dlc);
}

/* A frame as the lanes carry it; e2e marks the E2E-protected IDs (FaultyBus._E2E_IDS). */
static void as_lane_frame(uint32_t id, uint8_t len, const uint8_t *data, fault_frame_t *f)
{
    f->can_id = id;
    f->tag = 0u;
    f->extended = 0u;
    f->exempt = 0u;
    f->e2e = (uint8_t)((id == PLANT_TORQUE_ID) || (id == PLANT_SENSOR1_ID) ||
                       (id == PLANT_SENSOR2_ID));
    f->dlc = len;
    memcpy(f->data, data, FAULT_DATA_MAX);
}

static void firmware_tick(sil_instance_t *s, double t, queue_t *to_plant)
{
    fw_out_t out;
    fw_frame_t frames[FW_NODE_MAX_FRAMES];
    const uint8_t before = s->fw.state;
    const uint32_t k = fw_node_tick(&s->fw, &out, frames);
    if (s->fw.state != before) {
        if ((s->trans != NULL) && (s->n_transitions < s->trans_cap)) {
            s->trans[2u * s->n_transitions] = s->fw.ticks;
            s->trans[2u * s->n_transitions + 1u] = s->fw.state;
        }
        s->n_transitions++;
    }
    for (uint32_t j = 0u; j < k; j++) {
        fault_frame_t f;
        as_lane_frame(frames[j].id, frames[j].len, frames[j].data, &f);
        s->ports.fport_tx++;
        send(s, 1u, t, &f, to_plant);
    }
}

static void record(const sil_config_t *cfg, sil_instance_t *s, uint32_t n)
{
    const link_state_t *x = s->plant.sim.x;
    const double u_lsb = s->plant.sim.u_lsb;
    /* MEAN_COLUMNS' order; u as Trace.u: the applied raw torque times U_LSB_NM */
    const double row[SIL_MEANS] = {x[0].th, x[1].th, (double)s->plant.applied[0] * u_lsb,
                                   (double)s->plant.applied[1] * u_lsb, x[0].ph, x[1].ph};
    add_row(cfg, s, row);
    s->phi_abs_max = max_nan(max_nan(s->phi_abs_max, fabs(x[0].ph)), fabs(x[1].ph));
    link_add(&s->fig, &s->links[0], x[0].th, x[0].thd, row[2]);
    link_add(&s->fig, &s->links[1], x[1].th, x[1].thd, row[3]);
    settle_add(s, x, row[2], row[3], n);
    if (s->trace_x != NULL) {
        double *tx = s->trace_x + (size_t)n * 8u;
        for (uint32_t l = 0u; l < 2u; l++) {
            tx[4u * l + 0u] = x[l].th;
            tx[4u * l + 1u] = x[l].thd;
            tx[4u * l + 2u] = x[l].ph;
            tx[4u * l + 3u] = x[l].phd;
        }
    }
    if (s->trace_raw != NULL) {
        int32_t *raw = s->trace_raw + (size_t)n * 8u;
        for (uint32_t k = 0u; k < 6u; k++) {
            raw[k] = s->plant.sensed[k];
        }
        raw[6] = s->plant.applied[0];
        raw[7] = s->plant.applied[1];
    }
}

/* One lock-step tick n of one instance (sil_batch.h, steps A-E). */
static void tick(const sil_config_t *cfg, sil_instance_t *s, uint32_t n, queues_t *q)
{
    const double t = (double)n * cfg->dt; /* TickClock.now: sim.tick * DT */
    plant_frame_t sf[2];
    fault_frame_t sensors[2];
    reset(&q->to_fw);
    reset(&q->to_plant);
    reset(&q->fw_rx);
    reset(&q->plant_rx);
    /* A: the plant publishes (its bus pumps at its first send) */
    plant_node_sensor_frames(&s->plant, sf);
    as_lane_frame(sf[0].id, sf[0].len, sf[0].data, &sensors[0]);
    as_lane_frame(sf[1].id, sf[1].len, sf[1].data, &sensors[1]);
    if (s->faulty) {
        pump(s, 0u, t, &q->to_fw, &q->plant_rx);
    }
    for (uint32_t k = 0u; k < 2u; k++) {
        plant_sent(s, &sensors[k]);
        send(s, 0u, t, &sensors[k], &q->to_fw);
    }
    /* B: the firmware receives (its bus pumps at its first receive): babble first */
    if (s->faulty) {
        pump(s, 1u, t, &q->to_plant, &q->fw_rx);
    }
    for (uint32_t k = 0u; k < q->fw_rx.out.n_frames; k++) {
        fw_takes(s, &q->fw_rx.f[k]);
    }
    for (uint32_t k = 0u; k < q->to_fw.out.n_frames; k++) {
        if (!rx_cut(s, t)) {
            fw_takes(s, &q->to_fw.f[k]);
        }
    }
    /* C: the firmware ticks and sends */
    firmware_tick(s, t, &q->to_plant);
    /* D: the plant receives: its babble, then the firmware's frames */
    s->plant.expect_tick = (int32_t)(n & 0xFFFFu);
    for (uint32_t k = 0u; k < q->plant_rx.out.n_frames; k++) {
        plant_takes(s, &q->plant_rx.f[k], n);
    }
    for (uint32_t k = 0u; k < q->to_plant.out.n_frames; k++) {
        if (!rx_cut(s, t)) {
            plant_takes(s, &q->to_plant.f[k], n);
        }
    }
    /* E: the plant steps; the row */
    plant_node_step(&s->plant);
    record(cfg, s, n);
}

/* roles._close: the plant port's drain after the last tick, at ticks * dt: its bus pumps (the
 * send lane's due frames leave, the babble due comes in), and what it receives is counted. */
static void drain(const sil_config_t *cfg, sil_instance_t *s, queues_t *q)
{
    const double t = (double)cfg->ticks * cfg->dt;
    reset(&q->to_fw);
    reset(&q->plant_rx);
    if (!s->faulty) {
        return;
    }
    pump(s, 0u, t, &q->to_fw, &q->plant_rx);
    for (uint32_t k = 0u; k < q->plant_rx.out.n_frames; k++) {
        plant_received(s, &q->plant_rx.f[k]);
    }
}

void sil_run(const sil_config_t *cfg, uint8_t *inst, size_t n)
{
    queues_t *q = (queues_t *)malloc(sizeof(queues_t));
    if (q == NULL) {
        for (size_t i = 0; i < n; i++) {
            ((sil_instance_t *)(void *)(inst + i * sizeof(sil_instance_t)))->error = SIL_E_QUEUE;
        }
        return;
    }
    for (size_t i = 0; i < n; i++) {
        open_leaf(cfg, (sil_instance_t *)(void *)(inst + i * sizeof(sil_instance_t)));
    }
    for (uint32_t t = 0u; t < cfg->ticks; t++) {
        for (size_t i = 0; i < n; i++) {
            sil_instance_t *s = (sil_instance_t *)(void *)(inst + i * sizeof(sil_instance_t));
            tick(cfg, s, t, q);
        }
    }
    for (size_t i = 0; i < n; i++) {
        drain(cfg, (sil_instance_t *)(void *)(inst + i * sizeof(sil_instance_t)), q);
    }
    free(q);
}

void sil_collect(const sil_instance_t *s, sil_out_t *o)
{
    const plant_node_t *p = &s->plant;
    memset(o, 0, sizeof *o);
    o->error = s->error;
    o->ticks = p->sim.tick;
    for (uint32_t l = 0u; l < 2u; l++) {
        o->x_final[4u * l + 0u] = p->sim.x[l].th;
        o->x_final[4u * l + 1u] = p->sim.x[l].thd;
        o->x_final[4u * l + 2u] = p->sim.x[l].ph;
        o->x_final[4u * l + 3u] = p->sim.x[l].phd;
    }
    memcpy(o->plant_rx, p->rx, sizeof o->plant_rx);
    o->clamped_ticks = p->clamped_ticks;
    o->fault_flag_ticks = p->fault_flag_ticks;
    o->late_ticks = p->late_ticks;
    o->late_run_max = p->late_run_max;
    o->lost_frames = p->lost_frames;
    o->driver_off_ticks = p->driver_off_ticks;
    o->sensor_sat_frames = p->sensor_sat_frames;
    o->no_fresh_torque_ticks = p->no_fresh_torque_ticks;
    o->fw_state_seen = p->fw_state;
    o->fw_reached_run = p->fw_reached_run;
    o->fw_fault_reports = p->fw_fault_reports;
    o->fw_state = s->fw.state;
    o->fw_fault_code = s->fw.fault_code;
    o->fw_rx_ok = s->fw.rx_ok;
    memcpy(o->fw_rejects, s->fw.rejects, sizeof o->fw_rejects);
    o->fw_lost_frames = s->fw.lost_frames;
    o->fw_trips = s->fw.trips;
    o->fw_ticks = s->fw.ticks;
    o->fw_sat_count = s->fw.smc.sat_count;
    o->n_transitions = s->n_transitions;
    o->ports = s->ports;
    for (uint32_t k = 0u; k < (uint32_t)FAULT_KIND_COUNT; k++) {
        o->faults.injected[k] = s->tx[0].counts.injected[k] + s->tx[1].counts.injected[k];
        /* FaultyBus counts injected_e2e for what E2E can catch: drop, corrupt, duplicate */
        if ((k == FAULT_DROP) || (k == FAULT_CORRUPT) || (k == FAULT_DUPLICATE)) {
            o->faults.injected_e2e[k] =
                s->tx[0].counts.injected_e2e[k] + s->tx[1].counts.injected_e2e[k];
        }
    }
    o->faults.injected[FAULT_OUTAGE] += s->rx_outage;
    o->faults.injected[FAULT_BABBLE] += s->babbler[0].injected + s->babbler[1].injected;
    o->in_flight = fault_lane_pending(&s->tx[0]) + fault_lane_pending(&s->tx[1]);
    for (uint32_t c = 0u; c < SIL_MEANS; c++) {
        o->sums[c] = s->n_partial > 0u ? s->partial[0][c] : 0.0;
    }
    o->phi_abs_max = s->phi_abs_max;
    o->links[0] = s->links[0];
    o->links[1] = s->links[1];
    o->settle_last_out = s->settle_last_out;
    o->u_abs_max = s->u_abs_max;
    o->phi_abs_final = s->phi_abs_final;
}
