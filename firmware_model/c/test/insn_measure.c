/**
 * @file insn_measure.c
 * @brief fw_node_tick and fw_node_on_frame timed on copies of a vector's state (QEMU -icount).
 *
 * One loop function per signature, `time_tick` and `time_frame`, runs INSN_REPEAT times
 * { copy the saved state; call fn } between two SysTick readings. It runs once with the
 * entry point and once with an empty function of the same signature (`null_tick`,
 * `null_frame`: return 0), the same machine code around the call, so the difference is
 * INSN_REPEAT x (the entry point's instructions - the empty function's). Each reading is
 * exact under -icount (QEMU ends a translation block at an I/O access) and quantised to
 * one SysTick count: the difference is within 2 counts, 2 x 62.5 / 256 < 0.5 instruction
 * on the slowest clock here. The function pointers are read from volatile objects, so the
 * compiler can neither inline the call nor drop the empty one.
 *
 * `I calib`: the same loop over `calib_block`, INSN_CALIB_NOPS NOPs and a return, against
 * the empty function: the counts of INSN_REPEAT x INSN_CALIB_NOPS known instructions (the
 * board's instructions per count, which port_report checks).
 */
#include "insn_measure.h"

#include <stdio.h>

#include "../target/insn_counter.h"

#define INSN_CALIB_NOPS 100u
#define INSN_TICKS_LATE 0xFFFFFFFEu /* the largest fw_t.ticks that fw_tick does not wrap */
#define INSN_TICKS_STATUS 0xFFFFFF9Fu /* the largest below it after which ticks % 100 == 0 */

typedef uint32_t (*tick_fn_t)(fw_t *fw, fw_out_t *out, fw_frame_t frames[FW_NODE_MAX_FRAMES]);
typedef uint8_t (*frame_fn_t)(fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote,
                              bool is_error, const uint8_t *data, uint8_t len);

static fw_t g_work; /* the copy each call runs on */

static uint32_t null_tick(fw_t *fw, fw_out_t *out, fw_frame_t frames[FW_NODE_MAX_FRAMES]);
static uint32_t calib_block(fw_t *fw, fw_out_t *out, fw_frame_t frames[FW_NODE_MAX_FRAMES]);
static uint8_t null_frame(fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote,
                          bool is_error, const uint8_t *data, uint8_t len);

static tick_fn_t volatile g_tick = fw_node_tick;
static tick_fn_t volatile g_null_tick = null_tick;
static tick_fn_t volatile g_calib = calib_block;
static frame_fn_t volatile g_frame = fw_node_on_frame;
static frame_fn_t volatile g_null_frame = null_frame;
static uint32_t g_null_tick_counts;
static uint32_t g_null_frame_counts;

__attribute__((noinline)) static uint32_t null_tick(fw_t *fw, fw_out_t *out,
                                                    fw_frame_t frames[FW_NODE_MAX_FRAMES])
{
    (void)fw;
    (void)out;
    (void)frames;
    return 0u;
}

__attribute__((noinline)) static uint32_t calib_block(fw_t *fw, fw_out_t *out,
                                                      fw_frame_t frames[FW_NODE_MAX_FRAMES])
{
    (void)fw;
    (void)out;
    (void)frames;
    __asm__ volatile(".rept 100\n\tnop\n\t.endr" : : : "memory"); /* INSN_CALIB_NOPS */
    return 0u;
}

__attribute__((noinline)) static uint8_t null_frame(fw_t *fw, uint32_t can_id, bool is_extended,
                                                    bool is_remote, bool is_error,
                                                    const uint8_t *data, uint8_t len)
{
    (void)fw;
    (void)can_id;
    (void)is_extended;
    (void)is_remote;
    (void)is_error;
    (void)data;
    (void)len;
    return 0u;
}

__attribute__((noinline)) static uint32_t time_tick(tick_fn_t call, const fw_t *saved)
{
    fw_out_t out;
    fw_frame_t frames[FW_NODE_MAX_FRAMES];
    uint32_t start;
    uint32_t k;

    start = insn_counter_read();
    for (k = 0u; k < INSN_REPEAT; k++) {
        g_work = *saved;
        (void)call(&g_work, &out, frames);
    }
    return insn_counter_elapsed(start, insn_counter_read());
}

__attribute__((noinline)) static uint32_t time_frame(frame_fn_t call, const fw_t *saved,
                                                     uint32_t can_id, bool is_extended,
                                                     bool is_remote, bool is_error,
                                                     const uint8_t *data, uint8_t len)
{
    uint32_t start;
    uint32_t k;

    start = insn_counter_read();
    for (k = 0u; k < INSN_REPEAT; k++) {
        g_work = *saved;
        (void)call(&g_work, can_id, is_extended, is_remote, is_error, data, len);
    }
    return insn_counter_elapsed(start, insn_counter_read());
}

void insn_measure_start(void)
{
    static const uint8_t zeros[8] = {0u, 0u, 0u, 0u, 0u, 0u, 0u, 0u};
    static fw_t blank;
    uint32_t calib;

    insn_counter_start();
    g_null_tick_counts = time_tick(g_null_tick, &blank);
    g_null_frame_counts = time_frame(g_null_frame, &blank, 0u, false, false, false, zeros, 8u);
    calib = time_tick(g_calib, &blank);
    (void)printf("I calib %lu %lu %lu\n", (unsigned long)INSN_REPEAT,
                 (unsigned long)INSN_CALIB_NOPS, (unsigned long)(calib - g_null_tick_counts));
    (void)printf("I null %lu %lu\n", (unsigned long)g_null_tick_counts,
                 (unsigned long)g_null_frame_counts);
}

void insn_measure_tick(const fw_t *fw, const char *file, long line)
{
    static fw_t late;
    uint32_t counts = time_tick(g_tick, fw);

    (void)printf("I tick %s %ld %ld\n", file, line, (long)counts - (long)g_null_tick_counts);
    /* The same state 49.7 days later: ticks near 2^32, the same ticks % 100 (the status
     * frame's branch). The vectors' ticks stay small, and ticks % STATUS_EVERY is a
     * division whose time grows with the dividend on a core without a divider (the M0's
     * __aeabi_uidivmod). */
    late = *fw;
    late.ticks = fw->ticks + (STATUS_EVERY * ((INSN_TICKS_LATE - fw->ticks) / STATUS_EVERY));
    counts = time_tick(g_tick, &late);
    (void)printf("I tick_late %s %ld %ld\n", file, line,
                 (long)counts - (long)g_null_tick_counts);
    /* And with the FwStatus frame due at this tick, whether or not it was in the vector. */
    late.ticks = INSN_TICKS_STATUS;
    counts = time_tick(g_tick, &late);
    (void)printf("I tick_status %s %ld %ld\n", file, line,
                 (long)counts - (long)g_null_tick_counts);
}

void insn_measure_frame(const fw_t *fw, uint32_t can_id, bool is_extended, bool is_remote,
                        bool is_error, const uint8_t *data, uint8_t len, const char *file,
                        long line)
{
    const uint32_t counts =
        time_frame(g_frame, fw, can_id, is_extended, is_remote, is_error, data, len);
    (void)printf("I frame %s %ld %ld\n", file, line, (long)counts - (long)g_null_frame_counts);
}
