/**
 * @file plant_node.h
 * @brief The rig's plant node in C: twin of rig/hil/plant_node.py PlantNode, for the SIL batch.
 *
 * Statement for statement with the Python (tests/firmware_model/test_c_twin.py keeps
 * the functions in its order): the sensor frames of a tick, the checks of a received
 * frame (error and remote frames, ID, length, E2E CRC, alive counter, the lock-step
 * Tick), the step with the latest valid torque (the watchdog, the fault flag, the
 * actuator clamp) and their counters. PlantSim (rig/plant/simulator.py) is
 * plant_sim_t, its sense and apply_raw the static sim_sense and sim_apply_raw.
 *
 * It lives beside the SIL batch, not in rig/plant/c: it speaks the wire (the codec's
 * byte layout, the E2E CRC of firmware_model/c), and rig/plant/c is the pure physics
 * that includes nothing of the project.
 */
#ifndef PLANT_NODE_H
#define PLANT_NODE_H

#include <stdbool.h>
#include <stdint.h>

#include "../../plant/c/physics.h"

#ifdef __cplusplus
extern "C" {
#endif

/* PlantRxReason */
#define PRX_OK 0u
#define PRX_NOT_FOR_PLANT 1u
#define PRX_WRONG_LENGTH 2u
#define PRX_BAD_CRC 3u
#define PRX_STALE 4u
#define PRX_ERROR_FRAME 5u
#define PRX_REMOTE_FRAME 6u
#define PRX_WRONG_TICK 7u
#define PRX_REASONS 8u

#define PLANT_TORQUE_ID 0x100u
#define PLANT_SENSOR1_ID 0x110u
#define PLANT_SENSOR2_ID 0x111u
#define PLANT_STATUS_ID 0x300u
#define PLANT_DLC 8u

/** PlantSim: the two links, their quantiser's 1/LSBs and the tick. */
typedef struct {
    link_coeffs_t c[2];  /**< links 1 and 2 */
    link_state_t x[2];   /**< the state */
    double inv_lsb[3];   /**< 1 / (TH_LSB_RAD, THD_LSB_RAD_S, PH_LSB_RAD) */
    double u_lsb;        /**< U_LSB_NM, N m per raw torque */
    double dt;           /**< s */
    uint32_t tick;       /**< ticks stepped */
    uint32_t sat_count;  /**< sensor values clipped by the quantiser */
} plant_sim_t;

/** TorqueCmd: the torque command the plant latches from a valid torque frame (its counter
 *  is the sequence window, plant_node_t.cmd_counter, which refused frames move too). */
typedef struct {
    int32_t u1;     /**< raw torque, link 1 */
    int32_t u2;     /**< raw torque, link 2 */
    int32_t fault;  /**< the frame's fault flag: drive zero torque */
    int32_t tick;   /**< the frame's Tick field; -1: no torque frame yet */
} plant_torque_cmd_t;

/** PlantNode's state, its attributes in its order. */
typedef struct {
    plant_sim_t sim;
    uint32_t watchdog_ticks;
    int32_t limit;                  /**< raw torque LSB */
    int32_t expect_tick;            /**< the Tick a torque frame must carry; -1: None */
    uint32_t clamped_ticks;
    uint32_t fault_flag_ticks;
    uint32_t late_ticks;
    uint32_t late_run;
    uint32_t late_run_max;
    plant_torque_cmd_t cmd;         /**< the latest valid torque command */
    int32_t cmd_counter;            /**< the sequence window; -1: no torque frame yet */
    bool fresh;
    uint32_t age;                   /**< ticks since the latest valid torque frame */
    uint32_t rx[PRX_REASONS];
    uint32_t lost_frames;
    uint32_t driver_off_ticks;
    uint32_t sensor_sat_frames;
    int16_t sensed[6];              /**< raw sensor values of the current tick */
    uint32_t no_fresh_torque_ticks;
    int32_t fw_state;               /**< the FwStatus frames' latest state; -1: None */
    bool fw_reached_run;
    uint32_t fw_fault_reports;
    int32_t applied[2];             /**< raw torque held over the latest step */
} plant_node_t;

/** One frame on the wire (11- or 29-bit ID, 0..8 bytes). */
typedef struct {
    uint32_t id;
    uint8_t ext;
    uint8_t len;
    uint8_t data[8];
} plant_frame_t;

/**
 * @brief PlantNode(sim, watchdog_ticks, limit_nm): every counter zero, no torque yet.
 * @param[out] p               the node
 * @param[in]  sim             the plant, its state and tick set
 * @param[in]  watchdog_ticks  ticks without a valid torque frame after which it is zero
 * @param[in]  limit           the actuator limit, raw (int(limit_nm / U_LSB_NM))
 */
void plant_node_init(plant_node_t *p, const plant_sim_t *sim, uint32_t watchdog_ticks,
                     int32_t limit);

/** @brief PlantNode.tick: the ticks stepped. */
uint32_t plant_node_tick(const plant_node_t *p);

/**
 * @brief The two sensor frames of the current tick (counter = tick mod 16).
 * @param[in,out] p       the node (sensed, sensor_sat_frames)
 * @param[out]    frames  two slots: SensorLink1, SensorLink2
 */
void plant_node_sensor_frames(plant_node_t *p, plant_frame_t frames[2]);

/**
 * @brief Check a received frame; keep it if it is a valid torque command.
 * @return the PRX_* reason
 */
uint32_t plant_node_on_frame(plant_node_t *p, uint32_t can_id, bool is_extended,
                             bool is_remote, const uint8_t *data, uint8_t len, bool is_error);

/**
 * @brief Integrate one tick with the latest valid torque (or zero, by the watchdog).
 * @param[in,out] p  the node; p->sim.x is the new state
 */
void plant_node_step(plant_node_t *p);

/** @brief The share of the ticks stepped whose torque was fresh (0.0 before a step). */
double plant_node_fresh_torque_share(const plant_node_t *p);

/** @brief bad_crc + stale + wrong_tick. */
uint32_t plant_node_e2e_errors(const plant_node_t *p);

#ifdef __cplusplus
}
#endif

#endif /* PLANT_NODE_H */
