/**
 * @file cm4_vectors.c
 * @brief Cortex-M4 vector table for running vector_runner under QEMU (mps2-an386, semihosting).
 *
 * `make test-cm4` links vector_runner.c and the firmware with newlib's
 * rdimon (semihosting: stdio, fopen of host files, argv, exit status) and
 * places this table at address 0 (--section-start=.vectors=0x0); the reset
 * vector is newlib's crt0 _start, which zeroes .bss, sets up the heap and
 * stack via SYS_HEAPINFO and calls main(argc, argv). Everything else runs in
 * QEMU's 4 MB SSRAM at 0, so no .data copy is needed.
 */
#include <stdint.h>

extern void _start(void);
extern void (*const vector_table[16])(void);

static void fault(void)
{
    for (;;) {
    }
}

__attribute__((section(".vectors"), used)) void (*const vector_table[16])(void) = {
    (void (*)(void))0x20400000u, /* initial SP: top of SSRAM2/3 (crt0 resets it) */
    _start,                      /* reset */
    fault,                       /* NMI */
    fault,                       /* HardFault */
    fault,                       /* MemManage */
    fault,                       /* BusFault */
    fault,                       /* UsageFault */
    0, 0, 0, 0,                  /* reserved */
    fault,                       /* SVCall */
    fault,                       /* DebugMonitor */
    0,                           /* reserved */
    fault,                       /* PendSV */
    fault,                       /* SysTick */
};
