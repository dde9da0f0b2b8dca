/**
 * @file fw.h
 * @brief Firmware supervisor: frame checks, sensor watchdog, state machine.
 *
 * C twin of firmware_model/supervisor.py, line for line: what runs around
 * smc_step_q15 on the microcontroller. Two entry points:
 *
 * - fw_rx: the CAN receive interrupt. Checks one frame and, if it is a good
 *   sensor sample, stores it; never replaces the last good sample with a bad
 *   one.
 * - fw_tick: the 1 kHz timer. Runs the watchdog and the state machine, steps
 *   the controller in RUN, and returns the torque command.
 *
 * State machine::
 *
 *             both links have a valid sample
 *     INIT ---------------------------------> RUN
 *       ^                                      |  a link without a valid frame
 *       | RESET command (any state)            |  for watchdog_ticks ticks
 *       |                                      v
 *       +----------------------------------- FAULT  (safe state: torque 0)
 *                                              |
 *           latch = false and clear_ticks      |
 *           consecutive ticks with fresh       |
 *           samples on both links: back to RUN +--> RUN
 *
 * Frame checks, in order (the first that fails is the reason counted):
 * REJ_ID (extended, remote or error frame, or an ID not consumed), REJ_LEN
 * (DLC other than 8), REJ_CRC (E2E profile 2), REJ_STALE (the alive counter
 * repeats the last accepted one, or lies more than MAX_DELTA_COUNTER ahead of
 * it: a late or reordered older frame; after the watchdog ran out on the link
 * any counter is taken, to resynchronise), REJ_RANGE (a raw value on an int16
 * rail: the counter is still taken, the values are not). A counter that jumps
 * by 1 < k <= 7 is accepted and counts k - 1 lost frames. RigControl has no
 * E2E: a command is taken only from 8 bytes with command 0..3, mode 0..1 and
 * reserved bytes 4..7 zero (else REJ_RANGE); RESET acts at once in fw_rx and
 * keeps the alive counters, seq and the receive statistics. The fault code says why
 * the watchdog tripped: the reason of the last rejected frame of that link
 * since its last good one, or SENSOR_TIMEOUT if none came.
 *
 * Concurrency on a target: fw_rx runs in the CAN RX interrupt and fw_tick in
 * the timer interrupt. Give both the same priority (or mask CAN RX around
 * fw_tick) so neither preempts the other; see README.md, "ISR skeleton".
 */
#ifndef FW_H
#define FW_H

#include <stdbool.h>
#include <stdint.h>

#include "q15.h"
#include "smc_q15.h"
#include "xcp.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Frame IDs the firmware consumes (the DBC's; a test keeps them equal). */
#define SENSOR1_ID 0x110u
#define SENSOR2_ID 0x111u
#define CONTROL_ID 0x010u
#define FRAME_LEN 8u

/* fw_t.state */
#define FW_INIT 0u
#define FW_RUN 1u
#define FW_FAULT 2u

/* fw_t.fault_code (the DBC's FwStatus_FaultCode value table) */
#define FAULT_NONE 0u
#define FAULT_SENSOR_TIMEOUT 1u
#define FAULT_E2E_CRC 2u
#define FAULT_E2E_SEQUENCE 3u
#define FAULT_SENSOR_RANGE 4u
#define FAULT_BAD_FRAME 5u

/* fw_rx results: RX_OK or why the frame was rejected (index of fw_t.rejects) */
#define RX_OK 0u
#define REJ_ID 1u
#define REJ_LEN 2u
#define REJ_CRC 3u
#define REJ_STALE 4u
#define REJ_RANGE 5u
#define N_REASONS 6u

#define CMD_RESET 3u         /* RigControl_Command value */
#define CMD_MAX 3u           /* RigControl_Command: NOP, START, STOP, RESET */
#define MODE_MAX 1u          /* RigControl_Mode: REALTIME, LOCKSTEP */
#define MAX_DELTA_COUNTER 7u /* largest accepted alive-counter step */

/** Supervisor parameters (Python: FwConfig). */
typedef struct {
    uint8_t watchdog_ticks; /**< N, 1..255: a link with no valid frame for N ticks trips FAULT */
    bool latch;             /**< true: FAULT holds until RESET; false: clears after clear_ticks */
    uint16_t clear_ticks;   /**< M, 1..65535: consecutive fresh ticks that clear FAULT */
    uint8_t xcp_max_dto;    /**< the XCP slave's most DTOs a tick, 1..XCP_MAX_DTO_PER_TICK */
} fw_config_t;

/** Receive state of one link's sensor frame (Python: FwLink). */
typedef struct {
    int8_t counter;      /**< last accepted alive counter, -1 before the first */
    q15_t th;            /**< last good sample, Q15 of TH_FS_RAD */
    q15_t thd;           /**< Q15 of THD_FS_RAD_S */
    q15_t ph;            /**< Q15 of PH_FS_RAD */
    uint8_t valid;       /**< a good sample has been stored since reset */
    uint8_t fresh;       /**< a good sample arrived since the last tick */
    uint16_t age;        /**< ticks since the last good sample (saturating) */
    uint8_t last_reject; /**< reason of the last rejected frame since a good one */
} fw_link_t;

/** The whole firmware instance (Python: Firmware). */
typedef struct {
    fw_config_t cfg;
    smc_q15_t smc;
    uint8_t state;                 /**< FW_INIT, FW_RUN, FW_FAULT */
    uint8_t fault_code;            /**< FAULT_* */
    fw_link_t link1;
    fw_link_t link2;
    uint16_t seq;                  /**< link 1's alive counter extended to 16 bits */
    uint8_t tx_counter;            /**< alive counter of the next torque frame, 0..15 */
    uint16_t good_ticks;           /**< consecutive ticks with both links fresh, in FAULT */
    uint32_t ticks;                /**< ticks since reset (wraps) */
    uint32_t rx_ok;                /**< good sensor frames */
    uint32_t rx_rejected;          /**< rejected frames of any reason */
    uint32_t rejects[N_REASONS];   /**< rejected frames by reason */
    uint32_t lost_frames;          /**< frames missed according to counter jumps */
    uint32_t trips;                /**< watchdog trips */
    uint32_t trip_tick;            /**< ticks value at the last trip */
    xcp_t xcp;                     /**< the XCP slave (xcp.h) */
} fw_t;

/** What fw_tick returns: torques, flags, and the step's S, u_eq, u_sw (0 unless RUN). */
typedef struct {
    q15_t u1;      /**< U raw, link 1 torque; 0 unless RUN */
    q15_t u2;      /**< U raw, link 2 torque; 0 unless RUN */
    uint8_t sat1;  /**< 0/1 */
    uint8_t sat2;  /**< 0/1 */
    uint8_t fault; /**< 1 in the safe state */
    int8_t sgn1;   /**< -1, 0, +1: sign of S, link 1; 0 unless RUN */
    int8_t sgn2;   /**< link 2 */
    q31_t s1;      /**< THD raw: link 1 surface S; 0 unless RUN */
    q31_t s2;      /**< link 2 */
    q31_t u_eq1;   /**< U raw: link 1 equivalent torque; 0 unless RUN */
    q31_t u_eq2;   /**< link 2 */
    q31_t u_sw1;   /**< U raw: link 1 switching torque; 0 unless RUN */
    q31_t u_sw2;   /**< link 2 */
} fw_out_t;

/** FwStatus frame fields (what fw_status returns). */
typedef struct {
    uint8_t state;
    uint8_t fault_code;
    uint16_t rx_ok;       /**< low 16 bits */
    uint16_t rx_rejected; /**< low 16 bits */
    uint16_t ticks;       /**< low 16 bits */
    uint8_t sat_count;    /**< smc sat_count, saturated at 255 */
} fw_status_t;

/**
 * @brief Check a configuration (Python: FwConfig.check).
 * @param[in] cfg  watchdog_ticks 1..255, clear_ticks 1..65535 (tick counts, not Q values),
 *                 xcp_max_dto 1..XCP_MAX_DTO_PER_TICK
 * @return 0 if the values are in range, -1 otherwise.
 *
 * Scaling and Overflow Behavior: none; compares only.
 */
int fw_config_check(const fw_config_t *cfg);

/**
 * @brief Build the firmware around a controller instance (copied, as are the gains).
 * @param[out] fw   the firmware state, all of it written (INIT, no samples, counters 0)
 * @param[in]  cfg  the configuration, checked by fw_config_check
 * @param[in]  smc  the controller: Q15 gain fractions and shifts (smc_q15.h), copied
 * @return 0, or -1 (and fw untouched) if cfg fails fw_config_check.
 *
 * Scaling and Overflow Behavior: none; copies and stores only. The gains must be in
 * the coefficient ranges of the porting guide (a shift out of range is undefined in C).
 */
int fw_init(fw_t *fw, const fw_config_t *cfg, const smc_q15_t *smc);

/**
 * @brief Back to INIT with cleared samples, fault and run counters.
 * @param[in,out] fw  the firmware state; seq and the receive counters carry on
 *
 * Scaling and Overflow Behavior: none; stores only.
 */
void fw_reset(fw_t *fw);

/**
 * @brief 1 if an 8-byte RigControl payload is well formed (Python: control_valid).
 * @param[in] data  the 8 payload bytes: Command 0..CMD_MAX, Mode 0..MODE_MAX, bytes 4..7 zero
 * @return 1 if well formed, 0 otherwise
 *
 * Scaling and Overflow Behavior: none; compares and ORs bytes only.
 */
uint8_t control_valid(const uint8_t *data);

/**
 * @brief Check one received frame; store it if it is a good sensor sample.
 * @param[in,out] fw       the firmware state: the link's sample, counters and reject reason
 * @param[in] can_id       arbitration ID (11 or 29 bits)
 * @param[in] is_extended  29-bit ID
 * @param[in] is_remote    remote frame
 * @param[in] is_error     error frame
 * @param[in] data         payload, len bytes
 * @param[in] len          DLC, 0..8
 * @return RX_OK or the REJ_* reason it was rejected for
 *
 * Scaling and Overflow Behavior: a sensor frame's th, thd and ph are
 * little-endian Q15 raw values (th, thd of 4 rad(/s), ph of 0.125 rad),
 * sign-extended explicitly; -32768 and 32767 (a saturated sensor) are rejected
 * as REJ_RANGE; the alive counter is 4 bits (mod 16); rx and reject counters
 * are uint32_t and wrap, seq is uint16_t and wraps.
 */
uint8_t fw_rx(fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote, bool is_error,
              const uint8_t *data, uint8_t len);

/**
 * @brief One 1 kHz tick: watchdog, state machine, controller step.
 * @param[in,out] fw   the firmware state
 * @param[out]    out  torques u1, u2 (Q15 of 1 N m, 0 unless RUN), saturation flags, 1 in
 *                     the safe state
 *
 * Scaling and Overflow Behavior: the step's (smc_step_q15); the tick and trip
 * counters are uint32_t and wrap, link ages saturate at 65535 and good_ticks
 * stays below clear_ticks.
 */
void fw_tick(fw_t *fw, fw_out_t *out);

/**
 * @brief FwStatus frame fields: state, fault code, rx_ok, rx_rejected, ticks, sat count.
 * @param[in]  fw  the firmware state
 * @param[out] st  the fields, counters reduced to the frame's widths
 *
 * Scaling and Overflow Behavior: rx_ok, rx_rejected and ticks are their low 16
 * bits (they wrap); sat_count saturates at 255.
 */
void fw_status(const fw_t *fw, fw_status_t *st);

#ifdef __cplusplus
}
#endif

#endif /* FW_H */
