/**
 * @file insn_counter.c
 * @brief SysTick free-running, no interrupt: the vector runner's instruction counter.
 */
#include "insn_counter.h"

#include "cm4.h" /* SysTick: the same registers on ARMv6-M, ARMv7-M and ARMv8-M */

void insn_counter_start(void)
{
    SYST_CSR = 0u;
    SYST_RVR = INSN_COUNTER_MASK;
    SYST_CVR = 0u; /* any write clears it; it reloads on the next count */
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_CLKSOURCE;
}

uint32_t insn_counter_read(void)
{
    return SYST_CVR;
}

uint32_t insn_counter_elapsed(uint32_t start, uint32_t end)
{
    return (start - end) & INSN_COUNTER_MASK; /* counts down */
}
