/**
 * @file fault_lane.c
 * @brief rig/hil/fault_model.py in C, statement for statement (see fault_lane.h).
 *
 * Each function below is named for the Python it mirrors: fault_lane_step is
 * FaultLane.step, lane_release FaultLane._release, lane_offer FaultLane._offer,
 * lane_damage FaultLane._damage, lane_reorder_stage FaultLane._reorder_stage,
 * lane_delay_stage FaultLane._delay_stage, babbler_step Babbler.step. The held frames
 * are a binary min-heap on (due, order), as heapq keeps Python's list: the keys are
 * unique (order counts up), so both pop the same frame first.
 */
#include "fault_lane.h"

#include <math.h>
#include <string.h>

const uint32_t fault_lane_sizeof_lane = (uint32_t)sizeof(fault_lane_t);
const uint32_t fault_lane_sizeof_babbler = (uint32_t)sizeof(babbler_t);
const uint32_t fault_lane_sizeof_spec = (uint32_t)sizeof(fault_spec_c_t);
const uint32_t fault_lane_sizeof_frame = (uint32_t)sizeof(fault_frame_t);
const uint32_t fault_lane_sizeof_injection = (uint32_t)sizeof(fault_injection_t);
const uint32_t fault_lane_sizeof_held = (uint32_t)sizeof(fault_held_t);
const uint32_t fault_lane_sizeof_counts = (uint32_t)sizeof(fault_counts_t);

/* -- out: Python's out.append / injected.append ----------------------------------------- */

static fault_status_t out_frame(fault_out_t *out, const fault_frame_t *frame)
{
    if (out->n_frames >= out->frames_cap) {
        return FAULT_ERR_OUT_FULL;
    }
    out->frames[out->n_frames] = *frame;
    out->n_frames++;
    return FAULT_OK;
}

/* Injection(kind, frame, damaged): counted by kind, recorded if the caller asked. */
static fault_status_t out_injection(fault_out_t *out, uint64_t *count, uint64_t *count_e2e,
                                    fault_kind_t kind, const fault_frame_t *frame,
                                    const uint8_t *damaged)
{
    fault_injection_t *rec;
    (*count)++;
    if (frame->e2e != 0u && count_e2e != NULL) {
        (*count_e2e)++;
    }
    if (out->injected == NULL) {
        return FAULT_OK;
    }
    if (out->n_injected >= out->injected_cap) {
        return FAULT_ERR_OUT_FULL;
    }
    rec = &out->injected[out->n_injected];
    rec->kind = (uint32_t)kind;
    rec->frame = *frame;
    if (damaged != NULL) {
        memcpy(rec->damaged, damaged, FAULT_DATA_MAX);
    } else {
        memset(rec->damaged, 0, FAULT_DATA_MAX);
    }
    out->n_injected++;
    return FAULT_OK;
}

static fault_status_t lane_inject(fault_lane_t *lane, fault_out_t *out, fault_kind_t kind,
                                  const fault_frame_t *frame, const uint8_t *damaged)
{
    return out_injection(out, &lane->counts.injected[kind], &lane->counts.injected_e2e[kind],
                         kind, frame, damaged);
}

/* -- heapq on (due, order) ------------------------------------------------------------ */

static int held_less(const fault_held_t *a, const fault_held_t *b)
{
    return (a->due < b->due) || ((a->due == b->due) && (a->order < b->order));
}

/* heapq.heappush(heap, (due, order, frame)) */
static fault_status_t heappush(fault_lane_t *lane, double due, const fault_frame_t *frame)
{
    fault_held_t *heap = lane->held;
    fault_held_t item;
    uint32_t pos;
    if (lane->n_held >= lane->held_cap) {
        return FAULT_ERR_HELD_FULL;
    }
    item.due = due;
    item.order = lane->order;
    item.frame = *frame;
    pos = lane->n_held;
    lane->n_held++;
    while (pos > 0u) { /* sift up */
        uint32_t parent = (pos - 1u) >> 1;
        if (!held_less(&item, &heap[parent])) {
            break;
        }
        heap[pos] = heap[parent];
        pos = parent;
    }
    heap[pos] = item;
    return FAULT_OK;
}

/* heapq.heappop(heap): the smallest (due, order); n_held > 0. */
static fault_held_t heappop(fault_lane_t *lane)
{
    fault_held_t *heap = lane->held;
    fault_held_t top = heap[0];
    fault_held_t last;
    uint32_t n;
    uint32_t pos = 0u;
    lane->n_held--;
    n = lane->n_held;
    if (n == 0u) {
        return top;
    }
    last = heap[n];
    for (;;) { /* sift down */
        uint32_t child = 2u * pos + 1u;
        if (child >= n) {
            break;
        }
        if (child + 1u < n && held_less(&heap[child + 1u], &heap[child])) {
            child++;
        }
        if (!held_less(&heap[child], &last)) {
            break;
        }
        heap[pos] = heap[child];
        pos = child;
    }
    heap[pos] = last;
    return top;
}

/* -- FaultLane ------------------------------------------------------------------------ */

int fault_in_outage(const fault_spec_c_t *spec, double t)
{
    uint32_t w;
    for (w = 0u; w < spec->n_outages; w++) {
        if (spec->outage_start[w] - FAULT_CLOCK_EPS_S <= t &&
            t < spec->outage_end[w] - FAULT_CLOCK_EPS_S) {
            return 1;
        }
    }
    return 0;
}

void fault_lane_init(fault_lane_t *lane, const fault_spec_c_t *spec, const uint32_t key[],
                     size_t key_length, fault_held_t held[], uint32_t held_cap)
{
    memset(lane, 0, sizeof(*lane));
    lane->spec = *spec;
    mt19937_seed_by_array(&lane->rng, key, key_length);
    lane->held = held;
    lane->held_cap = (held != NULL) ? held_cap : 0u;
    lane->n_held = 0u;
    lane->has_reordered = 0u;
    lane->order = 0u;
}

int fault_lane_passes_all(const fault_lane_t *lane)
{
    const fault_spec_c_t *spec = &lane->spec;
    return spec->drop == 0.0 && spec->duplicate == 0.0 && spec->corrupt == 0.0 &&
           spec->delay_s == 0.0 && spec->jitter_s == 0.0 && spec->reorder == 0.0 &&
           spec->n_outages == 0u && spec->babble_id < 0 && spec->babble_hz == 0.0;
}

uint32_t fault_lane_pending(const fault_lane_t *lane)
{
    return lane->n_held + (uint32_t)lane->has_reordered;
}

double fault_lane_next_due(const fault_lane_t *lane)
{
    return (lane->n_held != 0u) ? lane->held[0].due : INFINITY;
}

/* FaultLane._release */
static fault_status_t lane_release(fault_lane_t *lane, double t, fault_out_t *out)
{
    fault_status_t st = FAULT_OK;
    while (st == FAULT_OK && lane->n_held != 0u && lane->held[0].due <= t + FAULT_CLOCK_EPS_S) {
        fault_held_t item = heappop(lane);
        if (lane->spec.n_outages != 0u && fault_in_outage(&lane->spec, item.due)) {
            st = lane_inject(lane, out, FAULT_OUTAGE, &item.frame, NULL);
        } else {
            st = out_frame(out, &item.frame);
        }
    }
    return st;
}

/* FaultLane._delay_stage */
static fault_status_t lane_delay_stage(fault_lane_t *lane, double t, const fault_frame_t *frame,
                                       fault_out_t *out)
{
    fault_status_t st;
    double due = t + lane->spec.delay_s;
    if (lane->spec.jitter_s != 0.0) {
        due += mt19937_uniform(&lane->rng, 0.0, lane->spec.jitter_s);
    }
    if (due > t + FAULT_CLOCK_EPS_S) {
        st = heappush(lane, due, frame);
        if (st != FAULT_OK) {
            return st;
        }
        lane->order++;
        return lane_inject(lane, out, FAULT_DELAY, frame, NULL);
    }
    return out_frame(out, frame);
}

/* FaultLane._reorder_stage */
static fault_status_t lane_reorder_stage(fault_lane_t *lane, double t,
                                         const fault_frame_t *frame, fault_out_t *out)
{
    fault_status_t st;
    if (lane->has_reordered != 0u) {
        fault_frame_t held = lane->reordered;
        lane->has_reordered = 0u;
        st = lane_delay_stage(lane, t, frame, out);
        if (st != FAULT_OK) {
            return st;
        }
        return lane_delay_stage(lane, t, &held, out);
    }
    if (lane->spec.reorder != 0.0 && mt19937_random(&lane->rng) < lane->spec.reorder) {
        lane->reordered = *frame;
        lane->has_reordered = 1u;
        return lane_inject(lane, out, FAULT_REORDER, frame, NULL);
    }
    return lane_delay_stage(lane, t, frame, out);
}

/* FaultLane._damage: drop, corrupt, duplicate, then reorder and delay one frame. */
static fault_status_t lane_damage(fault_lane_t *lane, double t, const fault_frame_t *frame,
                                  fault_out_t *out)
{
    const fault_spec_c_t *spec = &lane->spec;
    mt19937_t *rng = &lane->rng;
    fault_frame_t sent;
    fault_status_t st;
    if (spec->drop != 0.0 && mt19937_random(rng) < spec->drop) {
        return lane_inject(lane, out, FAULT_DROP, frame, NULL);
    }
    sent = *frame;
    if (spec->corrupt != 0.0 && mt19937_random(rng) < spec->corrupt && frame->dlc != 0u) {
        uint64_t bit = mt19937_randbelow(rng, 8u * (uint64_t)frame->dlc);
        uint8_t bad[FAULT_DATA_MAX];
        memcpy(bad, frame->data, FAULT_DATA_MAX);
        bad[bit >> 3] ^= (uint8_t)(1u << (bit & 7u));
        st = lane_inject(lane, out, FAULT_CORRUPT, frame, bad);
        if (st != FAULT_OK) {
            return st;
        }
        memcpy(sent.data, bad, FAULT_DATA_MAX);
    }
    st = lane_reorder_stage(lane, t, &sent, out);
    if (st != FAULT_OK) {
        return st;
    }
    if (spec->duplicate != 0.0 && mt19937_random(rng) < spec->duplicate) {
        st = lane_inject(lane, out, FAULT_DUPLICATE, frame, NULL);
        if (st != FAULT_OK) {
            return st;
        }
        st = lane_reorder_stage(lane, t, &sent, out);
    }
    return st;
}

/* FaultLane._offer */
static fault_status_t lane_offer(fault_lane_t *lane, double t, const fault_frame_t *frame,
                                 fault_out_t *out)
{
    if (frame->exempt != 0u) {
        return out_frame(out, frame);
    }
    if (lane->spec.n_outages != 0u && fault_in_outage(&lane->spec, t)) {
        return lane_inject(lane, out, FAULT_OUTAGE, frame, NULL);
    }
    return lane_damage(lane, t, frame, out);
}

fault_status_t fault_lane_step(fault_lane_t *lane, double t, const fault_frame_t frames[],
                               uint32_t n_frames, fault_out_t *out)
{
    uint32_t i;
    fault_status_t st = lane_release(lane, t, out);
    for (i = 0u; i < n_frames && st == FAULT_OK; i++) {
        st = lane_offer(lane, t, &frames[i], out);
    }
    return st;
}

fault_status_t fault_lane_release(fault_lane_t *lane, double t, fault_out_t *out)
{
    if (lane->n_held == 0u || lane->held[0].due > t + FAULT_CLOCK_EPS_S) {
        return FAULT_OK;
    }
    return fault_lane_step(lane, t, NULL, 0u, out);
}

fault_status_t fault_lane_offer(fault_lane_t *lane, double t, const fault_frame_t *frame,
                                fault_out_t *out)
{
    return lane_offer(lane, t, frame, out);
}

uint32_t fault_lane_held_bound(const fault_spec_c_t *spec, double dt, uint32_t frames_per_tick)
{
    double window = spec->delay_s + spec->jitter_s;
    double ticks;
    double bound;
    if (window == 0.0) {
        return 0u;
    }
    ticks = ceil(window / dt) + 2.0; /* the window's ticks, +1 for the rounding of n * dt */
    bound = ticks * (2.0 * (double)frames_per_tick + 1.0);
    if (!(bound < 4294967295.0)) {
        return UINT32_MAX;
    }
    return (uint32_t)bound;
}

/* -- Babbler -------------------------------------------------------------------------- */

void babbler_init(babbler_t *babbler, const fault_spec_c_t *spec, const uint32_t key[],
                  size_t key_length, double t0)
{
    memset(babbler, 0, sizeof(*babbler));
    babbler->spec = *spec;
    mt19937_seed_by_array(&babbler->rng, key, key_length);
    babbler->t0 = t0;
    babbler->k = 1u;
    babbler->due = (spec->babble_id >= 0) ? t0 + 1.0 / spec->babble_hz : INFINITY;
}

fault_status_t babbler_step(babbler_t *babbler, double t, fault_out_t *out)
{
    fault_frame_t frame;
    fault_status_t st = FAULT_OK;
    if (babbler->spec.babble_id < 0 || babbler->due > t + FAULT_CLOCK_EPS_S) {
        return FAULT_OK;
    }
    memset(&frame, 0, sizeof(frame));
    frame.can_id = (uint32_t)babbler->spec.babble_id;
    frame.dlc = (uint8_t)FAULT_BABBLE_DLC;
    while (st == FAULT_OK && babbler->due <= t + FAULT_CLOCK_EPS_S) {
        double due = babbler->due;
        babbler->k++;
        babbler->due = babbler->t0 + (double)babbler->k / babbler->spec.babble_hz;
        if (babbler->spec.n_outages != 0u && fault_in_outage(&babbler->spec, due)) {
            continue; /* the bus is down: the babbler is not heard either */
        }
        mt19937_randbytes(&babbler->rng, frame.data, FAULT_BABBLE_DLC);
        st = out_frame(out, &frame);
        if (st == FAULT_OK) {
            st = out_injection(out, &babbler->injected, NULL, FAULT_BABBLE, &frame, NULL);
        }
    }
    return st;
}
