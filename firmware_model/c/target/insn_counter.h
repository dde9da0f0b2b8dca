/**
 * @file insn_counter.h
 * @brief A free-running SysTick as the vector runner's instruction counter (QEMU -icount).
 *
 * SysTick counts down its 24-bit value at the processor clock (CLKSOURCE = 1), with no
 * interrupt. Under QEMU `-icount shift=0` one guest instruction takes one virtual
 * nanosecond, so one count is 1e9 / f_clk instructions: 40 on MPS2 AN385/AN386/AN500
 * (25 MHz), 50 on the AN505 (20 MHz), 62.5 on the micro:bit's nRF51 (16 MHz);
 * test/insn_measure.c calibrates it on a block of known length. On a board a count is a
 * core cycle.
 */
#ifndef INSN_COUNTER_H
#define INSN_COUNTER_H

#include <stdint.h>

#define INSN_COUNTER_MASK 0x00FFFFFFu /**< SysTick's 24-bit value and reload */

/** Start SysTick free-running from INSN_COUNTER_MASK, no interrupt. */
void insn_counter_start(void);

/** The current SysTick value (counts down). */
uint32_t insn_counter_read(void);

/**
 * @brief Counts from the reading `start` to the later reading `end`.
 * @param[in] start  an insn_counter_read value
 * @param[in] end    a later one, less than one period (2^24 counts) after
 * @return (start - end) mod 2^24
 *
 * Overflow Behavior: unsigned, modulo the 24-bit period, so one wrap is exact.
 */
uint32_t insn_counter_elapsed(uint32_t start, uint32_t end);

#endif /* INSN_COUNTER_H */
