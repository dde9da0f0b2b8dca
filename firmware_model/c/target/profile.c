/**
 * @file profile.c
 * @brief Execution-time windows and their FwProfile frames.
 */
#include "profile.h"

#include "../generated/tlfm.h"

#define U16_MAX 0xFFFFu
#define U8_MAX 0xFFu
#define MEAN_SCALE 16u /* FwProfile_*Mean factor 0.0625 */

Q15_STATIC_ASSERT(PROFILE_ID == TLFM_FW_PROFILE_FRAME_ID, "FwProfile ID differs from the DBC");
Q15_STATIC_ASSERT(FRAME_LEN == TLFM_FW_PROFILE_LENGTH, "FwProfile length differs from the DBC");

void profile_reset(profile_t *p)
{
    p->n = 0u;
    p->min = 0xFFFFFFFFu;
    p->max = 0u;
    p->sum = 0u;
}

void profile_add(profile_t *p, uint32_t counts)
{
    if (p->n >= PROFILE_MAX_N) {
        return; /* a window nobody reported (no ticks): keep its first PROFILE_MAX_N */
    }
    p->n++;
    p->sum += counts;
    if (counts < p->min) {
        p->min = counts;
    }
    if (counts > p->max) {
        p->max = counts;
    }
}

uint32_t profile_elapsed(uint32_t start, uint32_t end, uint32_t period)
{
    return (start >= end) ? (start - end) : ((start + period) - end); /* SysTick counts down */
}

static uint16_t sat16(uint32_t v)
{
    return (uint16_t)((v < U16_MAX) ? v : U16_MAX);
}

void profile_frame(const profile_t *p, uint8_t section, fw_frame_t *f)
{
    struct tlfm_fw_profile_t m;
    const uint16_t lo = p->n ? sat16(p->min) : 0u;
    const uint16_t hi = sat16(p->max);
    /* counters, not Q values: unsigned division; sum * 16 < 2^32 by the window bound */
    const uint16_t mean = p->n ? sat16(p->sum * MEAN_SCALE / p->n) : 0u;

    m.fw_profile_section = section;
    m.fw_profile_samples = (uint8_t)((p->n < U8_MAX) ? p->n : U8_MAX);
    m.fw_profile_step_min = lo;
    m.fw_profile_step_mean = mean;
    m.fw_profile_step_max = hi;
    m.fw_profile_frame_min = lo;
    m.fw_profile_frame_mean = mean;
    m.fw_profile_frame_max = hi;
    f->id = PROFILE_ID;
    f->len = (uint8_t)tlfm_fw_profile_pack(f->data, &m, sizeof f->data);
}
