/**
 * @file sil_batch.h
 * @brief The SIL batch: N whole lock-step rigs in C, tick-major (rig/offline/sil_batch.py).
 *
 * One instance is rig.run --mode lockstep with both nodes in one process
 * (rig/hil/loops.py lockstep_both over two rig/hil/buses.py FaultyBus wrappers
 * of one virtual bus): the plant node twin (plant_node.c) and the firmware as
 * the SIL node runs it (firmware_model/c fw_node.c, fw.c, e2e_p2.c, the
 * generated codec, smc_q15.c), the frames between them as bytes through the
 * fault model in tick time (rig/hil/fault_model.py's lanes and babbler, in C).
 *
 * One tick n of one instance, at t = n * dt, as lockstep_both and FaultyBus do it:
 *
 *     A  plant publishes S1, S2: the plant bus pumps at t (its send lane's frames
 *        due by t to the firmware, its babbler's due by t to its own receive
 *        path), then each sensor frame goes through its send lane
 *     B  the firmware receives: its bus pumps at t (send lane 1's due frames to
 *        the plant, babbler 1's to the firmware), then the firmware takes its
 *        babble, then the plant's frames (an outage-only receive lane cuts them)
 *     C  fw_node_tick: TorqueCmd (and FwStatus every 100 ticks) through send lane 1
 *     D  plant.expect_tick = n; the plant takes its babble, then the firmware's
 *        frames (receive lane 0 cuts them in an outage)
 *     E  plant step; the trace row (state, sensed, applied)
 *
 * and after the last tick the rig's drain: the plant bus pumps once more at
 * ticks * dt (its babble is received and counted, nothing is fed).
 *
 * The doubles are the Python's IEEE operations in the same order
 * (-ffp-contract=off), so the trace is the rig's bit for bit.
 */
#ifndef SIL_BATCH_H
#define SIL_BATCH_H

#include <stddef.h>
#include <stdint.h>

#include "../../../firmware_model/c/fw_node.h"
#include "fault_lane.h"
#include "plant_node.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SIL_QUEUE 4096u     /**< frames one node may receive in one tick */

/* errors (sil_out_t.error) */
#define SIL_OK 0u
#define SIL_E_QUEUE 1u      /**< more than SIL_QUEUE frames for one node in one tick */
#define SIL_E_LANE 2u       /**< the fault lane ran out of room for held frames */

#define SIL_MEANS 6u       /**< MEAN_COLUMNS: th1, th2, u1, u2, ph1, ph2 */
#define SIL_LEVELS 40u     /**< partial sums of the pairwise tree held at once, at most */

/** What every instance of a call shares. */
typedef struct {
    double dt;              /**< the tick, s */
    uint32_t ticks;         /**< ticks to run */
    uint32_t plan_len;      /**< entries of plan */
    const int32_t *plan;    /**< numpy's pairwise tree of ticks values, post-order: a leaf's
                                 length, or 0 for the sum of the two subtrees before it
                                 (rig.analysis.trace._pairwise_plan) */
} sil_config_t;

/** The seeds of a run's four random streams, as 32-bit key words (c_fault_lane.seed_words). */
typedef struct {
    uint32_t key[4][2];   /**< send 0, send 1, babble 0, babble 1: stream_seed's words */
    uint32_t key_len[4];  /**< words of each, 1 or 2 */
} sil_seeds_t;

/** The trace figures' settings (rig.analysis ControlSpec and the verdict's band). */
typedef struct {
    double zeta;        /**< ControlSpec.zeta: S = th' + zeta th */
    double band;        /**< ControlSpec.settling_band, rad; < 0: None (2 % of the peak) */
    double sat_at;      /**< ControlSpec.saturated_at, N m */
    double settle_band; /**< expect.band_rad: SettleWatch's band, rad */
} sil_figures_cfg_t;

/** One link's LinkRunning state (rig.analysis.control_metrics), its attributes. */
typedef struct {
    double peak;
    double up;
    double down;
    double s_sum;
    int32_t first_sign;
    int32_t u_sign;
    int64_t last_out;
    uint32_t n;
    uint32_t changes;
    uint32_t saturated;
} sil_link_running_t;

/** The two ports' counts (rig.hil.port.Port's) and the answers whose latency was taken. */
typedef struct {
    uint32_t pport_tx;      /**< the plant's port: frames sent */
    uint32_t pport_rx;      /**< frames received */
    uint64_t pport_bits;    /**< worst-case stuffed bits sent and received (Port.bits) */
    uint32_t fport_tx;      /**< the firmware's port: frames sent */
    uint32_t fport_rx;      /**< frames received */
    uint32_t latency_count; /**< answers whose latency the rig measured */
} sil_ports_t;

/** What an instance counted (rig.offline.sil_batch.SilInstanceResult's sources). */
typedef struct {
    uint32_t error;                 /**< SIL_OK or SIL_E_* */
    uint32_t ticks;
    double x_final[8];
    /* the plant node */
    uint32_t plant_rx[PRX_REASONS];
    uint32_t clamped_ticks;
    uint32_t fault_flag_ticks;
    uint32_t late_ticks;
    uint32_t late_run_max;
    uint32_t lost_frames;
    uint32_t driver_off_ticks;
    uint32_t sensor_sat_frames;
    uint32_t no_fresh_torque_ticks;
    int32_t fw_state_seen;          /**< -1: no FwStatus yet */
    uint32_t fw_reached_run;
    uint32_t fw_fault_reports;
    /* the firmware */
    uint32_t fw_state;
    uint32_t fw_fault_code;
    uint32_t fw_rx_ok;
    uint32_t fw_rejects[N_REASONS];
    uint32_t fw_lost_frames;
    uint32_t fw_trips;
    uint32_t fw_ticks;
    uint32_t fw_sat_count;
    uint32_t n_transitions;         /**< all of them; the first trans_cap are stored */
    sil_ports_t ports;
    fault_counts_t faults;          /**< the injections, both wrappers summed */
    uint32_t in_flight;
    /* the trace's running figures (rig.analysis.trace.RunningMetrics) */
    double sums[SIL_MEANS];         /**< numpy's np.add.reduce of each MEAN_COLUMNS column */
    double phi_abs_max;             /**< max |ph1|, |ph2| over the rows (a NaN sticks) */
    sil_link_running_t links[2];    /**< LinkRunning of links 1 and 2 */
    /* SettleWatch */
    int64_t settle_last_out;
    double u_abs_max;
    double phi_abs_final;
} sil_out_t;

/** One instance: opaque, sil_sizeof_instance bytes (8-byte aligned). */
typedef struct sil_instance sil_instance_t;

/**
 * @brief Set up one instance.
 * @param[out] s           sil_sizeof_instance bytes
 * @param[in]  fw_cfg      the supervisor's parameters
 * @param[in]  smc         the controller (smc_init_q15's coefficients)
 * @param[in]  sim         the plant, its x0, tick 0
 * @param[in]  watchdog    the plant node's watchdog, ticks
 * @param[in]  limit       the actuator limit, raw torque
 * @param[in]  faults      NULL: no fault wrappers at all
 * @param[in]  seeds       the streams' seeds (with faults)
 * @param[out] held        with faults: room for the frames each send lane holds for delay,
 *                         held_cap entries for lane 0 then held_cap for lane 1
 * @param[in]  held_cap    fault_lane_held_bound(faults, dt, 2): two frames a tick a lane
 * @param[in]  figures     the trace figures' settings
 * @param[out] trace_x     NULL, or ticks * 8 doubles: the state after each step
 * @param[out] trace_raw   NULL, or ticks * 8 int32: sensed (6) and applied (2) raw
 * @param[out] trans       NULL, or trans_cap (fw tick, state) pairs
 * @param[in]  trans_cap   pairs trans holds
 * @return 0, or -1 if fw_init refused fw_cfg
 */
int sil_init(sil_instance_t *s, const fw_config_t *fw_cfg, const smc_q15_t *smc,
             const plant_sim_t *sim, uint32_t watchdog, int32_t limit,
             const fault_spec_c_t *faults, const sil_seeds_t *seeds, fault_held_t *held,
             uint32_t held_cap, const sil_figures_cfg_t *figures, double *trace_x,
             int32_t *trace_raw, uint32_t *trans, uint32_t trans_cap);

/**
 * @brief Run cfg->ticks ticks of n instances, tick-major, then the rig's final drain.
 * @param[in]     cfg   shared settings
 * @param[in,out] s     n instances, each sil_sizeof_instance bytes apart
 * @param[in]     n     instances
 */
void sil_run(const sil_config_t *cfg, uint8_t *s, size_t n);

/** @brief What instance s counted. */
void sil_collect(const sil_instance_t *s, sil_out_t *out);

/** sizeof(sil_instance_t). */
extern const uint32_t sil_sizeof_instance;
/** sizeof(sil_out_t), sizeof(sil_ports_t), sizeof(sil_seeds_t), sizeof(plant_sim_t): the
 * ctypes mirrors' check. */
extern const uint32_t sil_sizeof_out;
extern const uint32_t sil_sizeof_ports;
extern const uint32_t sil_sizeof_seeds;
extern const uint32_t sil_sizeof_sim;

#ifdef __cplusplus
}
#endif

#endif /* SIL_BATCH_H */
