/**
 * @file insn_measure.h
 * @brief Instructions per call of fw_node_tick and fw_node_on_frame, for the vector runner.
 *
 * Built into the runner on Arm only (-DVECTOR_RUNNER_INSN, `make insn-cmX`), run under QEMU
 * `-icount shift=0`. Each figure: INSN_REPEAT calls, each on a fresh copy of the state the
 * vector reached, between two SysTick readings, less the same loop calling an empty
 * function of the same signature; tools/port_report.py turns the counts into
 * instructions.
 */
#ifndef INSN_MEASURE_H
#define INSN_MEASURE_H

#include <stdbool.h>
#include <stdint.h>

#include "../fw.h"
#include "../fw_node.h"

#ifndef INSN_REPEAT
#define INSN_REPEAT 256u /**< calls per reading: 2 counts of error / 256 < 0.5 instruction */
#endif

/** Start the counter; print the calibration and the empty loops (`I calib`, `I null`). */
void insn_measure_start(void);

/**
 * Print `I tick FILE LINE COUNTS`: fw_node_tick on copies of `fw`, less the empty loop; and
 * `I tick_late ...`: the same with fw->ticks moved near 2^32 (the same ticks % 100); and
 * `I tick_status ...`: with fw->ticks near 2^32 where the FwStatus frame is due.
 */
void insn_measure_tick(const fw_t *fw, const char *file, long line);

/** Print `I frame FILE LINE COUNTS`: fw_node_on_frame with these arguments on copies of `fw`. */
void insn_measure_frame(const fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote,
                        bool is_error, const uint8_t *data, uint8_t len, const char *file,
                        long line);

#endif /* INSN_MEASURE_H */
