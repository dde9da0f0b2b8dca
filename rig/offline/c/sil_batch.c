/**
 * @file sil_batch.c
 * @brief The SIL batch: see sil_batch.h.
 */
#include "sil_batch.h"

#include <stdlib.h>
#include <string.h>

#define CLOCK_EPS_S 1e-9 /* rig.hil.fault_model.CLOCK_EPS_S */

/* FAULT_KINDS' order (rig/hil/fault_spec.py) */
#define K_DROP 0u
#define K_DUPLICATE 1u
#define K_CORRUPT 2u
#define K_DELAY 3u
#define K_REORDER 4u
#define K_OUTAGE 5u
#define K_BABBLE 6u

/* Frames for one node within one tick: filled and emptied inside the tick. */
typedef struct {
    uint32_t n;
    plant_frame_t f[SIL_QUEUE];
} queue_t;

/* A tick's four queues: each node's inner bus queue and its wrapper's own receive path. */
typedef struct {
    queue_t to_fw;     /* the firmware's virtual-bus queue: what the plant's lane delivered */
    queue_t to_plant;  /* the plant's: what the firmware's lane delivered */
    queue_t fw_rx;     /* the firmware wrapper's receive path: its babble */
    queue_t plant_rx;  /* the plant wrapper's */
} queues_t;

/* ---- the fault model's calls (rig/hil/fault_model.py): the one place the lanes are wired.
 * Until the C fault lane is merged, a send lane only cuts in the outage windows (no draw, no
 * frame held) and the babbler is silent: rig.offline.sil_batch refuses the specs that need
 * more. */
typedef struct {
    uint32_t pending; /* frames held for delay or reorder */
} lane_t;

typedef struct {
    double due; /* the next frame's due time, s (unused while silent) */
} babbler_t;

struct sil_instance {
    plant_node_t plant;
    fw_t fw;
    sil_faults_t spec;
    uint32_t faulty;          /* the run has fault wrappers */
    uint32_t cuts;            /* the spec has outage windows: the receive lanes cut */
    lane_t tx[2];             /* send lanes of the plant's (0) and the firmware's (1) wrapper */
    babbler_t babbler[2];
    uint32_t injected[SIL_KINDS];
    uint32_t injected_e2e[SIL_KINDS];
    uint32_t pport_tx;
    uint32_t pport_rx;
    uint64_t pport_bits;
    uint32_t fport_tx;
    uint32_t fport_rx;
    uint32_t latency_count;
    int64_t latency_tick;     /* the tick whose sent time the latency took (Recorder.sent_s) */
    uint32_t n_transitions;
    uint32_t trans_cap;
    uint32_t *trans;
    double *trace_x;
    int32_t *trace_raw;
    uint32_t error;
};

const uint32_t sil_sizeof_instance = (uint32_t)sizeof(sil_instance_t);
const uint32_t sil_sizeof_out = (uint32_t)sizeof(sil_out_t);
const uint32_t sil_sizeof_faults = (uint32_t)sizeof(sil_faults_t);
const uint32_t sil_sizeof_sim = (uint32_t)sizeof(plant_sim_t);

static void push(sil_instance_t *s, queue_t *q, const plant_frame_t *f)
{
    if (q->n >= SIL_QUEUE) {
        s->error = SIL_E_QUEUE;
        return;
    }
    q->f[q->n] = *f;
    q->n++;
}

/* fault_model.in_outage: t inside a window, edges within CLOCK_EPS_S. */
static int in_outage(const sil_faults_t *spec, double t)
{
    for (uint32_t k = 0u; k < spec->n_outages; k++) {
        if ((spec->outage[k][0] - CLOCK_EPS_S <= t) && (t < spec->outage[k][1] - CLOCK_EPS_S)) {
            return 1;
        }
    }
    return 0;
}

/* FaultyBus._count of one injection. */
static void count(sil_instance_t *s, uint32_t kind, const plant_frame_t *f)
{
    s->injected[kind]++;
    if ((kind == K_DROP) || (kind == K_CORRUPT) || (kind == K_DUPLICATE)) {
        const uint32_t id = f->id;
        const int e2e = (id == PLANT_TORQUE_ID) || (id == PLANT_SENSOR1_ID) ||
                        (id == PLANT_SENSOR2_ID);
        s->injected_e2e[kind] += (uint32_t)(e2e && (f->ext == 0u));
    }
}

/* FaultLane.release(t): the held frames due by t, to the peer's queue. */
static void lane_release(sil_instance_t *s, uint32_t lane, double t, queue_t *out)
{
    (void)s;
    (void)lane;
    (void)t;
    (void)out;
}

/* FaultLane.offer(t, frame): one frame sent at t through the send path. */
static void lane_offer(sil_instance_t *s, uint32_t lane, double t, const plant_frame_t *f,
                       queue_t *out)
{
    (void)lane;
    if ((s->spec.n_outages > 0u) && in_outage(&s->spec, t)) {
        count(s, K_OUTAGE, f);
        return;
    }
    push(s, out, f);
}

/* Babbler.step(t): the babble due by t, to this node's own receive path. */
static void babble(sil_instance_t *s, uint32_t stream, double t, queue_t *rx)
{
    (void)s;
    (void)stream;
    (void)t;
    (void)rx;
}

/* FaultyBus._pump at t: the send lane's due frames to the peer, then the babble due. */
static void pump(sil_instance_t *s, uint32_t stream, double t, queue_t *peer, queue_t *own)
{
    lane_release(s, stream, t, peer);
    babble(s, stream, t, own);
}

/* The outage-only receive lane's offer: the frame is cut inside an outage. */
static int rx_cut(sil_instance_t *s, double t, const plant_frame_t *f)
{
    if (s->cuts && in_outage(&s->spec, t)) {
        count(s, K_OUTAGE, f);
        return 1;
    }
    return 0;
}
/* ---- end of the fault model's calls ---- */

int sil_init(sil_instance_t *s, const fw_config_t *fw_cfg, const smc_q15_t *smc,
             const plant_sim_t *sim, uint32_t watchdog, int32_t limit, const sil_faults_t *faults,
             double *trace_x, int32_t *trace_raw, uint32_t *trans, uint32_t trans_cap)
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
    }
    s->latency_tick = -1;
    s->trans = trans;
    s->trans_cap = trans_cap;
    s->trace_x = trace_x;
    s->trace_raw = trace_raw;
    return 0;
}

/* Port.send's counting on the plant's port (its bits: 55 + 10 per byte, a standard ID). */
static void plant_sent(sil_instance_t *s, const plant_frame_t *f)
{
    s->pport_tx++;
    s->pport_bits += 55u + 10u * f->len;
}

/* Port.recv then loops._feed_plant: counted, checked, and a valid answer's latency taken. */
static void plant_takes(sil_instance_t *s, const plant_frame_t *f, uint32_t n)
{
    s->pport_rx++;
    s->pport_bits += (f->ext ? 80u : 55u) + 10u * f->len;
    const uint32_t r = plant_node_on_frame(&s->plant, f->id, f->ext != 0u, false, f->data, f->len,
                                           false);
    /* An accepted torque answers tick n (expect_tick): sent_s[n] is popped once, 0 ns after. */
    if ((r == PRX_OK) && (s->latency_tick != (int64_t)n)) {
        s->latency_tick = (int64_t)n;
        s->latency_count++;
    }
}

/* Port.recv then loops._feed_fw. */
static void fw_takes(sil_instance_t *s, const plant_frame_t *f)
{
    s->fport_rx++;
    (void)fw_node_on_frame(&s->fw, f->id, f->ext != 0u, false, false, f->data, f->len);
}

/* FaultyBus.send (or the plain bus's) of one frame of the plant (stream 0) or firmware (1). */
static void send(sil_instance_t *s, uint32_t stream, double t, const plant_frame_t *f,
                 queue_t *peer)
{
    if (s->faulty) {
        lane_offer(s, stream, t, f, peer);
    } else {
        push(s, peer, f);
    }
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
        plant_frame_t f;
        f.id = frames[j].id;
        f.ext = 0u;
        f.len = frames[j].len;
        memcpy(f.data, frames[j].data, sizeof f.data);
        s->fport_tx++;
        send(s, 1u, t, &f, to_plant);
    }
}

static void record(sil_instance_t *s, uint32_t n)
{
    if (s->trace_x != NULL) {
        double *x = s->trace_x + (size_t)n * 8u;
        for (uint32_t l = 0u; l < 2u; l++) {
            x[4u * l + 0u] = s->plant.sim.x[l].th;
            x[4u * l + 1u] = s->plant.sim.x[l].thd;
            x[4u * l + 2u] = s->plant.sim.x[l].ph;
            x[4u * l + 3u] = s->plant.sim.x[l].phd;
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
    plant_frame_t sensors[2];
    q->to_fw.n = 0u;
    q->to_plant.n = 0u;
    q->fw_rx.n = 0u;
    q->plant_rx.n = 0u;
    /* A: the plant publishes (its bus pumps at its first send) */
    plant_node_sensor_frames(&s->plant, sensors);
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
    for (uint32_t k = 0u; k < q->fw_rx.n; k++) {
        fw_takes(s, &q->fw_rx.f[k]);
    }
    for (uint32_t k = 0u; k < q->to_fw.n; k++) {
        if (!rx_cut(s, t, &q->to_fw.f[k])) {
            fw_takes(s, &q->to_fw.f[k]);
        }
    }
    /* C: the firmware ticks and sends */
    firmware_tick(s, t, &q->to_plant);
    /* D: the plant receives: its babble, then the firmware's frames */
    s->plant.expect_tick = (int32_t)(n & 0xFFFFu);
    for (uint32_t k = 0u; k < q->plant_rx.n; k++) {
        plant_takes(s, &q->plant_rx.f[k], n);
    }
    for (uint32_t k = 0u; k < q->to_plant.n; k++) {
        if (!rx_cut(s, t, &q->to_plant.f[k])) {
            plant_takes(s, &q->to_plant.f[k], n);
        }
    }
    /* E: the plant steps; the row */
    plant_node_step(&s->plant);
    record(s, n);
}

/* roles._close: the plant port's drain after the last tick, at ticks * dt: its bus pumps (the
 * send lane's due frames leave, the babble due comes in), and what it receives is counted. */
static void drain(const sil_config_t *cfg, sil_instance_t *s, queues_t *q)
{
    const double t = (double)cfg->ticks * cfg->dt;
    q->to_fw.n = 0u;
    q->plant_rx.n = 0u;
    if (!s->faulty) {
        return;
    }
    pump(s, 0u, t, &q->to_fw, &q->plant_rx);
    for (uint32_t k = 0u; k < q->plant_rx.n; k++) {
        s->pport_rx++;
        s->pport_bits += (q->plant_rx.f[k].ext ? 80u : 55u) + 10u * q->plant_rx.f[k].len;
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
    o->pport_tx = s->pport_tx;
    o->pport_rx = s->pport_rx;
    o->pport_bits = s->pport_bits;
    o->fport_tx = s->fport_tx;
    o->fport_rx = s->fport_rx;
    o->latency_count = s->latency_count;
    memcpy(o->injected, s->injected, sizeof o->injected);
    memcpy(o->injected_e2e, s->injected_e2e, sizeof o->injected_e2e);
    o->in_flight = s->tx[0].pending + s->tx[1].pending;
}
