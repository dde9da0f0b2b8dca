/**
 * @file profile.h
 * @brief Execution-time windows (min/mean/max in SysTick counts) and the FwProfile frame.
 *
 * SysTick counts down from its reload value at the core clock (CLKSOURCE =
 * processor), so one count is one core cycle on a real Cortex-M4. Under
 * QEMU mps2-an386 with `-icount shift=0` the 25 MHz SysTick advances once
 * per 40 guest instructions (1 ns per instruction), so a count reads as 40
 * instructions; without -icount QEMU's virtual clock follows the host and
 * the figures mean nothing.
 */
#ifndef PROFILE_H
#define PROFILE_H

#include <stdint.h>

#include "../fw_node.h"

#define PROFILE_ID 0x301u      /**< FwProfile, FW -> RIG, after each FwStatus */
#define PROFILE_STEP 0u        /**< FwProfile_Section: fw_node_tick */
#define PROFILE_FRAME 1u       /**< FwProfile_Section: fw_node_on_frame */
#define PROFILE_MAX_N 10000u   /**< measurements per window, so sum * 16 fits in 32 bits */

/** One measurement window. */
typedef struct {
    uint32_t n;   /**< measurements */
    uint32_t min; /**< counts */
    uint32_t max; /**< counts */
    uint32_t sum; /**< counts; < PROFILE_MAX_N * 25,000 < 2^32 / 16 */
} profile_t;

void profile_reset(profile_t *p);

/** Add one measurement of `counts` SysTick counts. */
void profile_add(profile_t *p, uint32_t counts);

/** Counts elapsed from SysTick value `start` to `end` (at most one wrap of `period`). */
uint32_t profile_elapsed(uint32_t start, uint32_t end, uint32_t period);

/** The FwProfile frame of one window (generated codec): samples, min, mean in 1/16, max. */
void profile_frame(const profile_t *p, uint8_t section, fw_frame_t *f);

#endif /* PROFILE_H */
