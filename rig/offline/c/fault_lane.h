/**
 * @file fault_lane.h
 * @brief The bus fault model in tick time, in C: rig/hil/fault_model.py's FaultLane and
 *        Babbler, statement for statement, bit-exact (the same draws, times and frames).
 *
 * One lane is one direction of a bus. fault_lane_step(lane, t, frames) = FaultLane.step:
 *
 * 1. release: the held frames due by t (due <= t + FAULT_CLOCK_EPS_S) leave, earliest due
 *    first, in the order held among equal dues; one due inside an outage is lost (outage);
 * 2. each frame sent, in order, through the send path:
 *
 *        exempt?    -> delivered as it is: no draw, no outage (the rig's own frames)
 *        outage?    -> lost (FAULT_OUTAGE)
 *        drop?      -> lost (FAULT_DROP)                      one random()
 *        corrupt?   -> one data bit flipped (FAULT_CORRUPT)   random(), randrange(8 * dlc)
 *        reorder    -> held back, delivered right after the next frame (FAULT_REORDER)
 *        delay      -> due = t + delay_s + uniform(0, jitter_s); held if due > t + eps
 *                      (FAULT_DELAY), else delivered at once
 *        duplicate? -> a second copy follows the first through reorder and delay
 *
 *    A lane draws only for the faults whose probability is non-zero, in that order;
 *    an exempt frame draws nothing.
 *
 * A babbler (babbler_step = Babbler.step) makes frame k, 8 random bytes, at
 * t0 + k / babble_hz, none inside an outage.
 *
 * Time: t is a double in seconds, computed by the caller exactly as Python computes it
 * (lock-step: tick n is n * 1e-3, rig.hil.clocks.TickClock). All arithmetic on times is
 * Python's, in its order; build with -ffp-contract=off (the Makefile does).
 *
 * Randomness: each lane and babbler owns an mt19937_t seeded with the words of its
 * stream seed (rig.hil.fault_model.stream_seed(spec.seed, stream, "send" or "babble"),
 * computed in Python; rig.offline.c_fault_lane.seed_words splits it).
 *
 * Memory: no allocation. A lane is a plain struct; the frames it holds for delay live in
 * an array the caller gives it (fault_lane_init), of a capacity the caller chooses:
 * fault_lane_held_bound says how many a tick-time run can hold at most. Every call
 * returns FAULT_OK or an error (a full held array, a full output array); after an error
 * the lane's state is void and the caller refuses the run.
 *
 * Output: a step appends what it delivers to out->frames and, if out->injected is not
 * NULL, what it injected (in order, as Python's Delivered.injected) to out->injected;
 * the caller resets out->n_frames and out->n_injected. Every injection is also counted
 * in lane->counts.injected[kind] (and counts.injected_e2e[kind] for frames with e2e set).
 */
#ifndef FAULT_LANE_H
#define FAULT_LANE_H

#include <stddef.h>
#include <stdint.h>

#include "mt19937.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Times this close to a due time or window edge have reached it, s (CLOCK_EPS_S). */
#define FAULT_CLOCK_EPS_S 1e-9
/** Most outage windows one spec carries (rig.offline.c_fault_lane refuses more). */
#define FAULT_OUTAGES_MAX 8u
/** Payload bytes of a classic CAN frame. */
#define FAULT_DATA_MAX 8u
/** The babbler's data length (rig.hil.fault_spec.BABBLE_DLC). */
#define FAULT_BABBLE_DLC 8u

/**
 * The kinds of injection, numbered by their order: rig.hil.fault_spec.FAULT_KINDS's, which
 * rig.offline.c_fault_lane.FAULT_KINDS_C indexes with a kind's number (both orders checked by
 * tests/rig/offline/test_c_fault_lane.py). FAULT_KIND_COUNT, last, counts them.
 */
typedef enum {
    FAULT_DROP = 0,
    FAULT_DUPLICATE,
    FAULT_CORRUPT,
    FAULT_DELAY,
    FAULT_REORDER,
    FAULT_OUTAGE,
    FAULT_BABBLE,
    FAULT_KIND_COUNT
} fault_kind_t;

/** What a call returns. */
typedef enum {
    FAULT_OK = 0,
    FAULT_ERR_HELD_FULL = 1, /**< a frame to hold for delay found the held array full */
    FAULT_ERR_OUT_FULL = 2   /**< out->frames or out->injected was full */
} fault_status_t;

/** One classic CAN frame (rig.hil.fault_model.Frame). */
typedef struct {
    uint32_t can_id;                /**< arbitration ID, 11 or 29 bits */
    uint32_t tag;                   /**< the caller's, carried untouched (Frame.tag) */
    uint8_t extended;               /**< 1: 29-bit ID */
    uint8_t exempt;                 /**< 1: the rig's own protocol: untouched, no draw */
    uint8_t e2e;                    /**< 1: counted in injected_e2e too (the caller's rule) */
    uint8_t dlc;                    /**< payload bytes, 0..8 */
    uint8_t data[FAULT_DATA_MAX];   /**< payload; bytes from dlc on are carried untouched */
} fault_frame_t;

/** One fault applied (rig.hil.fault_model.Injection). */
typedef struct {
    uint32_t kind;                     /**< a fault_kind_t */
    fault_frame_t frame;               /**< the frame it hit, as it was before */
    uint8_t damaged[FAULT_DATA_MAX];   /**< FAULT_CORRUPT: the data after; else zeros */
} fault_injection_t;

/**
 * The faults, as plain numbers (rig.hil.fault_spec.FaultSpec without its seed).
 * rig.offline.c_fault_lane.fault_spec_c fills it from a FaultSpec.
 */
typedef struct {
    double drop;        /**< probability per frame sent that it is lost, [0, 1] */
    double duplicate;   /**< probability that a second copy follows it, [0, 1] */
    double corrupt;     /**< probability that one data bit is flipped, [0, 1] */
    double delay_s;     /**< fixed extra latency, s, >= 0 */
    double jitter_s;    /**< extra latency drawn from [0, jitter_s], s, >= 0 */
    double reorder;     /**< probability that it is held back behind the next frame */
    double outage_start[FAULT_OUTAGES_MAX]; /**< window k's start, s (float(start)) */
    double outage_end[FAULT_OUTAGES_MAX];   /**< window k's end, s (float(start + length)) */
    uint32_t n_outages; /**< windows in use, 0..FAULT_OUTAGES_MAX */
    int32_t babble_id;  /**< the babbler's 11-bit ID, or -1: no babbler */
    double babble_hz;   /**< its rate, frames/s (> 0 with an ID, else 0) */
} fault_spec_c_t;

/** One frame held for delay: (due, order held, frame), Python's heap entry. */
typedef struct {
    double due;            /**< when it falls due, s */
    uint64_t order;        /**< how many were held before it: the tie-break among equal dues */
    fault_frame_t frame;   /**< the frame */
} fault_held_t;

/** Where a call puts what it delivers and injects (appended; the caller resets n_*). */
typedef struct {
    fault_frame_t *frames;        /**< delivered frames, in order */
    uint32_t frames_cap;          /**< room in frames */
    uint32_t n_frames;            /**< frames in use */
    fault_injection_t *injected;  /**< NULL: injections only counted, not recorded */
    uint32_t injected_cap;        /**< room in injected */
    uint32_t n_injected;          /**< records in use */
} fault_out_t;

/** Injections by kind (FaultLane.injected and injected_e2e; the SIL batch's sums of them). */
typedef struct {
    uint64_t injected[FAULT_KIND_COUNT];     /**< injections so far, by kind */
    uint64_t injected_e2e[FAULT_KIND_COUNT]; /**< the same, frames with e2e set only */
} fault_counts_t;

/** One direction of a bus with faults (rig.hil.fault_model.FaultLane). */
typedef struct {
    fault_spec_c_t spec;          /**< the faults (a copy) */
    mt19937_t rng;                /**< stream_seed(seed, stream, "send") */
    fault_held_t *held;           /**< the caller's array: frames held for delay, sorted by
                                       (due, order); held[0] falls due first */
    uint32_t held_cap;            /**< room in held */
    uint32_t n_held;              /**< frames held for delay */
    uint8_t has_reordered;        /**< 1: reordered holds a frame waiting for the next one */
    fault_frame_t reordered;      /**< the frame held back for reorder (FaultLane._held) */
    uint64_t order;               /**< frames held for delay so far (FaultLane._order) */
    fault_counts_t counts;        /**< injections so far, by kind */
} fault_lane_t;

/** A babbling node (rig.hil.fault_model.Babbler). */
typedef struct {
    fault_spec_c_t spec;   /**< babble_id, babble_hz and the outage windows are used */
    mt19937_t rng;         /**< stream_seed(seed, stream, "babble") */
    double t0;             /**< when it started, s */
    uint64_t k;            /**< the next frame's number (Babbler._k) */
    double due;            /**< when frame k falls due, s; +inf without a babbler */
    uint64_t injected;     /**< babble frames made so far */
} babbler_t;

/**
 * @brief in_outage: t inside one of the spec's windows, start - eps <= t < end - eps.
 * @param[in] spec  the windows
 * @param[in] t     time, s
 * @return 1 inside a window, else 0
 */
int fault_in_outage(const fault_spec_c_t *spec, double t);

/**
 * @brief FaultLane(spec, stream): a lane with nothing held and its generator seeded.
 * @param[out] lane        the lane
 * @param[in]  spec        the faults (copied)
 * @param[in]  key         the stream seed's 32-bit words (mt19937_seed_by_array)
 * @param[in]  key_length  words in key, >= 1
 * @param[in]  held        room for the frames held for delay (the caller's, lives as
 *                         long as the lane); NULL with held_cap 0 for a spec without
 *                         delay or jitter (then nothing is ever held for delay)
 * @param[in]  held_cap    entries in held (fault_lane_held_bound gives enough)
 */
void fault_lane_init(fault_lane_t *lane, const fault_spec_c_t *spec, const uint32_t key[],
                     size_t key_length, fault_held_t held[], uint32_t held_cap);

/**
 * @brief FaultLane.step: the frames sent at t, in order; appends what the lane delivers
 *        at t (the held frames due by then, then what the frames sent become).
 * @param[in,out] lane    the lane
 * @param[in]     t       now, s
 * @param[in]     frames  the frames sent at t, in order (NULL if n_frames is 0)
 * @param[in]     n_frames frames in frames
 * @param[in,out] out     delivered frames and injections are appended
 * @return FAULT_OK, or FAULT_ERR_HELD_FULL / FAULT_ERR_OUT_FULL (the run is void)
 */
fault_status_t fault_lane_step(fault_lane_t *lane, double t, const fault_frame_t frames[],
                               uint32_t n_frames, fault_out_t *out);

/**
 * @brief FaultLane.release: step(t, []), the held frames due by t.
 * @param[in,out] lane  the lane
 * @param[in]     t     now, s
 * @param[in,out] out   delivered frames and injections are appended
 * @return FAULT_OK or FAULT_ERR_OUT_FULL
 */
fault_status_t fault_lane_release(fault_lane_t *lane, double t, fault_out_t *out);

/**
 * @brief FaultLane.offer: one frame sent at t, without releasing what is due by then.
 * @param[in,out] lane   the lane
 * @param[in]     t      now, s
 * @param[in]     frame  the frame sent
 * @param[in,out] out    delivered frames and injections are appended
 * @return FAULT_OK, or FAULT_ERR_HELD_FULL / FAULT_ERR_OUT_FULL
 */
fault_status_t fault_lane_offer(fault_lane_t *lane, double t, const fault_frame_t *frame,
                                fault_out_t *out);

/**
 * @brief FaultLane.passes_all: the spec applies nothing (every rate, delay, jitter 0, no
 *        window, no babbler): every frame passes untouched at once, nothing drawn.
 * @param[in] lane  the lane
 * @return 1 or 0
 */
int fault_lane_passes_all(const fault_lane_t *lane);

/**
 * @brief FaultLane.pending: frames held for delay or reorder, not yet delivered.
 * @param[in] lane  the lane
 * @return held for delay + 1 if a frame waits for reorder
 */
uint32_t fault_lane_pending(const fault_lane_t *lane);

/**
 * @brief FaultLane.next_due: when the earliest frame held for delay falls due.
 * @param[in] lane  the lane
 * @return s; +inf when none is held
 */
double fault_lane_next_due(const fault_lane_t *lane);

/**
 * @brief The most frames a lane holds for delay at once in a tick-time run, so a held
 *        array of this many never fills (fault_lane_step never returns
 *        FAULT_ERR_HELD_FULL).
 *
 * Proof: a frame enters the delay stage at the tick it is sent or (held for reorder) at
 * the tick of the next frame, with due <= t + delay_s + jitter_s (uniform(0, j) <= j).
 * It is released by the first tick t' with due <= t' + eps, so after a step at tick n it
 * is held only if it entered at a tick m with (n - m) * dt < delay_s + jitter_s: at most
 * ceil((delay_s + jitter_s) / dt) + 1 ticks (+1 more for the rounding of n * dt). Each
 * tick at most 2 * frames_per_tick + 1 frames enter the stage (each frame and its
 * duplicate, plus the one held back for reorder). The bound is their product.
 *
 * @param[in] spec             the faults
 * @param[in] dt               the tick, s (> 0)
 * @param[in] frames_per_tick  the most frames offered to the lane in one tick
 * @return the bound (0 without delay or jitter); UINT32_MAX if it does not fit
 */
uint32_t fault_lane_held_bound(const fault_spec_c_t *spec, double dt, uint32_t frames_per_tick);

/**
 * @brief Babbler(spec, stream, t0): silent without a babble ID.
 * @param[out] babbler     the babbler
 * @param[in]  spec        the faults (copied)
 * @param[in]  key         the stream seed's 32-bit words
 * @param[in]  key_length  words in key, >= 1
 * @param[in]  t0          when it starts, s
 */
void babbler_init(babbler_t *babbler, const fault_spec_c_t *spec, const uint32_t key[],
                  size_t key_length, double t0);

/**
 * @brief Babbler.step: appends the babble frames due by t (each an injection of kind
 *        FAULT_BABBLE; frames: the ID, standard, dlc 8, random data, tag 0).
 * @param[in,out] babbler  the babbler
 * @param[in]     t        now, s
 * @param[in,out] out      the frames and their injections are appended
 * @return FAULT_OK or FAULT_ERR_OUT_FULL
 */
fault_status_t babbler_step(babbler_t *babbler, double t, fault_out_t *out);

/** sizeof of the structs, for the bindings' layout checks. */
extern const uint32_t fault_lane_sizeof_lane;
extern const uint32_t fault_lane_sizeof_babbler;
extern const uint32_t fault_lane_sizeof_spec;
extern const uint32_t fault_lane_sizeof_frame;
extern const uint32_t fault_lane_sizeof_injection;
extern const uint32_t fault_lane_sizeof_held;
extern const uint32_t fault_lane_sizeof_counts;

#ifdef __cplusplus
}
#endif

#endif /* FAULT_LANE_H */
