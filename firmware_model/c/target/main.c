/**
 * @file main.c
 * @brief The firmware image for QEMU mps2-an386: the C twin behind an SLCAN front end on UART0.
 *
 * What runs here is the unchanged firmware (fw.c, smc_q15.c, q15.c,
 * e2e_p2.c, fw_node.c, the generated codec); this file is the board
 * support a port writes: it owns the UART (the "CAN interface", SLCAN over
 * UART0 at 115200 8N1), the clock (SysTick, 1 kHz) and the run mode.
 *
 * Interrupts: UART0 RX queues bytes into a ring (uart_cmsdk.c); SysTick
 * counts milliseconds. Everything that touches fw_t runs in the main loop,
 * so fw_rx and fw_tick never preempt each other (README, "ISR skeleton").
 *
 * Runs, as sil_node.c (and rig.run --role firmware):
 *
 * - Idle: wait for RigControl START; other frames are ignored.
 * - START with Mode LOCKSTEP: event-driven lock-step by docs/wire.md's
 *   lock-step protocol (rig.hil.loops lockstep_firmware): each START is
 *   answered with one FwStatus, every other frame but the markers goes to
 *   fw_node_on_frame, and fw_node_tick runs once per end-of-tick marker
 *   (RigControl NOP, Mode LOCKSTEP) with a new Seq, whatever arrived before it.
 * - START with Mode REALTIME: fw_node_tick on every SysTick millisecond,
 *   after the frames received before it (rig.hil.loops realtime_firmware); a
 *   late main loop skips ticks as a timer interrupt would.
 * - RigControl STOP ends the run: the firmware is initialised again (the
 *   state a fresh sil_node starts with) and the target is idle. RESET is
 *   the firmware's own (fw_rx: back to INIT at once).
 *
 * Out: every frame fw_node_tick returns (TorqueCmd; FwStatus every 100
 * ticks), then after each FwStatus two FwProfile frames (profile.h): the
 * SysTick counts of fw_node_tick and of fw_node_on_frame over the window,
 * each measured with interrupts masked. Frames go out as `t` lines while
 * the SLCAN channel is open, and are dropped while it is closed.
 */
#include <stdbool.h>
#include <stdint.h>

#include "../fw.h"
#include "../fw_node.h"
#include "../generated/tlfm.h"
#include "../rig_link.h"
#include "../smc_gains_paper.h"
#include "cm4.h"
#include "profile.h"
#include "slcan.h"
#include "uart_cmsdk.h"

#define TICK_HZ 1000u
#define SYSTICK_PERIOD (CM4_CORE_HZ / TICK_HZ) /* counts per tick: 25,000 */
#define UART_BAUD 115200u

/* FwConfig().watchdog_ticks; a test image may widen it (make target TARGET_DEFS=...): the
 * emulated UART cannot feed a real-time run at 1 kHz, a 3-tick watchdog would trip at once. */
#ifndef TARGET_WATCHDOG_TICKS
#define TARGET_WATCHDOG_TICKS 3u
#endif

#define RUN_IDLE 0u
#define RUN_LOCKSTEP 1u
#define RUN_REALTIME 2u

static uart_cmsdk_t uart0;
static fw_t fw;
/* The XCP slave's working and measurement pages as objects of their own, in sections a
 * linker script can put at the map's addresses (firmware_model/xcp_map.py CAL_BASE,
 * MEAS_BASE), so the A2L's addresses are the image's whatever the toolchain. Named .bss.*,
 * they are NOBITS (xcp_use_pages fills them at start-up) and a script without a rule of its
 * own for them takes them with the rest of .bss. */
static uint8_t xcp_cal_work[XCP_CAL_SIZE] __attribute__((section(".bss.xcp_cal")));
static uint8_t xcp_meas_page[XCP_MEAS_SIZE] __attribute__((section(".bss.xcp_meas")));
static const smc_q15_t gains = SMC_GAINS_PAPER;
static const fw_config_t cfg = {TARGET_WATCHDOG_TICKS, true, 10u, XCP_MAX_DTO_DEFAULT}; /* FwConfig() */
static slcan_t slcan;
static slcan_line_t line;
static profile_t prof_step;
static profile_t prof_frame;
static uint8_t run_mode;
static volatile uint32_t ms; /* SysTick interrupts since reset */
static uint32_t ms_done;     /* real time: the last millisecond that ran a tick */
static bool marker_seen;     /* lock-step: a marker has ticked since the start */
static uint16_t marker_last; /* ... and its Seq */

int main(void);

void SysTick_Handler(void);
void SysTick_Handler(void)
{
    ms = ms + 1u;
}

void UART0RX_IRQHandler(void);
void UART0RX_IRQHandler(void)
{
    uart_cmsdk_rx_isr(&uart0);
}

static void send_frame(const fw_frame_t *f)
{
    uint8_t text[SLCAN_FRAME_TEXT];
    uint32_t n;

    if (slcan.open == 0u) {
        return;
    }
    n = slcan_format_frame(f->id, f->len, f->data, text);
    uart_cmsdk_write(&uart0, text, n);
}

static void tick_and_send(void)
{
    fw_out_t out;
    fw_frame_t frames[FW_NODE_MAX_FRAMES];
    fw_frame_t report;
    uint32_t n;
    uint32_t k;
    uint32_t t0;
    uint32_t t1;
    uint32_t primask;

    primask = cm4_irq_save();
    t0 = SYST_CVR;
    n = fw_node_tick(&fw, &out, frames);
    t1 = SYST_CVR;
    cm4_irq_restore(primask);
    profile_add(&prof_step, profile_elapsed(t0, t1, SYSTICK_PERIOD));
    for (k = 0u; k < n; k++) {
        send_frame(&frames[k]);
    }
    if ((n >= 2u) && (frames[1].id == STATUS_ID)) { /* FwStatus went out: report the windows */
        profile_frame(&prof_step, PROFILE_STEP, &report);
        send_frame(&report);
        profile_frame(&prof_frame, PROFILE_FRAME, &report);
        send_frame(&report);
        profile_reset(&prof_step);
        profile_reset(&prof_frame);
    }
}

static void feed(const slcan_frame_t *f)
{
    fw_frame_t reply;
    uint32_t t0;
    uint32_t t1;
    uint32_t primask;

    primask = cm4_irq_save();
    t0 = SYST_CVR;
    (void)fw_node_on_frame(&fw, f->id, f->is_extended, f->is_remote, false, f->data, f->len);
    t1 = SYST_CVR;
    cm4_irq_restore(primask);
    profile_add(&prof_frame, profile_elapsed(t0, t1, SYSTICK_PERIOD));
    if (fw_node_reply(&fw, &reply) != 0u) { /* an XCP command's response, at once */
        send_frame(&reply);
    }
}

/* rig_link.c on this image's frame type: RigControl with this command. */
static bool is_control(const slcan_frame_t *f, uint8_t command)
{
    return rig_link_is_control(f->id, f->is_extended, f->is_remote, f->data, f->len, command);
}

/* rig_link.c on this image's frame type: an end-of-tick marker and its Seq. */
static bool marker_seq(const slcan_frame_t *f, uint16_t *seq)
{
    return rig_link_marker_seq(f->id, f->is_extended, f->is_remote, f->data, f->len, seq);
}

/* The answer to a lock-step START: one FwStatus (sil_node.c answer_start). */
static void answer_start(void)
{
    fw_frame_t frame;

    (void)fw_node_status_frame(&fw, &frame);
    send_frame(&frame);
}

static void restart(void)
{
    (void)fw_init(&fw, &cfg, &gains);
    xcp_use_pages(&fw.xcp, xcp_cal_work, xcp_meas_page);
    profile_reset(&prof_step);
    profile_reset(&prof_frame);
    run_mode = RUN_IDLE;
    marker_seen = false;
}

/* A frame from the host, i.e. from the bus. */
static void on_bus_frame(const slcan_frame_t *f)
{
    uint16_t seq;

    if (run_mode == RUN_IDLE) { /* sil_node.c wait_start; the XCP slave answers before START */
        if (xcp_owns(f->id, f->is_extended, f->is_remote, false) != 0u) {
            feed(f);
            return;
        }
        if (is_control(f, TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_START_CHOICE)) {
            run_mode = (f->data[1] == TLFM_RIG_CONTROL_RIG_CONTROL_MODE_REALTIME_CHOICE)
                           ? RUN_REALTIME
                           : RUN_LOCKSTEP;
            ms_done = ms;
            if (run_mode == RUN_LOCKSTEP) {
                answer_start();
            }
        }
        return;
    }
    if (is_control(f, TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_STOP_CHOICE)) {
        restart();
        return;
    }
    if ((run_mode == RUN_LOCKSTEP) && marker_seq(f, &seq)) { /* the clock, not input */
        if (!marker_seen || (seq != marker_last)) {
            marker_seen = true;
            marker_last = seq;
            tick_and_send();
        }
        return;
    }
    feed(f);
    if ((run_mode == RUN_LOCKSTEP) &&
        is_control(f, TLFM_RIG_CONTROL_RIG_CONTROL_COMMAND_START_CHOICE)) {
        answer_start();
    }
}

static void on_line(void)
{
    slcan_frame_t f;
    uint8_t reply[SLCAN_REPLY_MAX];
    uint32_t reply_len;

    if (slcan_handle(&slcan, &line, &f, reply, &reply_len) == SLCAN_TO_BUS) {
        on_bus_frame(&f);
    }
    uart_cmsdk_write(&uart0, reply, reply_len);
    slcan_line_clear(&line);
}

/* Real time: one tick per SysTick millisecond; missed ones are skipped, not caught up. */
static void realtime_tick(void)
{
    const uint32_t now = ms;

    if ((run_mode == RUN_REALTIME) && (now != ms_done)) {
        ms_done = now;
        tick_and_send();
    }
}

int main(void)
{
    uint8_t c;
    uint32_t primask;

    restart();
    slcan_init(&slcan);
    slcan_line_clear(&line);
    uart_cmsdk_init(&uart0, UART0_BASE, CM4_CORE_HZ / UART_BAUD);
    SYST_RVR = SYSTICK_PERIOD - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
    NVIC_ISER0 = 1u << UART0_IRQN;
    cm4_irq_enable();
    for (;;) {
        while (uart_cmsdk_getc(&uart0, &c)) {
            if (slcan_line_push(&line, c)) {
                on_line();
            }
            realtime_tick();
        }
        realtime_tick();
        primask = cm4_irq_save();
        if (uart0.dropped != 0u) { /* the ISR counts; clear it with the ISR held off */
            slcan.flags |= SLCAN_FLAG_RX_OVERRUN;
            uart0.dropped = 0u;
        }
        if (uart_cmsdk_rx_empty(&uart0) && !((run_mode == RUN_REALTIME) && (ms != ms_done))) {
            cm4_wfi(); /* a pending interrupt wakes it even with PRIMASK set */
        }
        cm4_irq_restore(primask);
    }
}
