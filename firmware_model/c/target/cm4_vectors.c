/**
 * @file cm4_vectors.c
 * @brief Vector table of the firmware image (QEMU mps2-an386) and of the vector runner on every core.
 *
 * One table for the Cortex-M builds:
 *
 * - `make target` (tlfm_fw_cm4.elf): reset is startup.c's Reset_Handler
 *   (copy .data, zero .bss, call main), the initial SP is the linker
 *   script's __stack_top, and main.c supplies SysTick_Handler and
 *   UART0RX_IRQHandler.
 * - `make test-cm0` ... `test-cm33` (vector_runner_cmX.elf): reset is the
 *   same Reset_Handler built with -DSTARTUP_NEWLIB (copy .data, then newlib's
 *   crt0 _start: rdimon semihosting, .bss, argv, main(argc, argv)), and
 *   __stack_top is runner.ld's top of the board's RAM (target/board/). The
 *   runner takes no interrupt: only the 16 core entries matter, and the
 *   table's IRQ names are the AN386's on every board (on the micro:bit's
 *   nRF51 the same slots are other peripherals'; each is Default_Handler).
 *   -DCM4_RESET_HANDLER=name puts another reset handler in entry 1.
 *
 * Every build places the table first in its flash (section .vectors): address
 * 0, or the AN505's 0x10000000 (its VTOR_S at reset). Every
 * handler nobody defines is a weak alias of Default_Handler, which parks
 * the core in a loop a debugger can find.
 *
 * External interrupts: the AN386 application note's list (UART0 RX is
 * IRQ 0, as QEMU's hw/arm/mps2.c wires it); QEMU's mps2 NVIC has 32.
 *
 * Entry 0 is the initial stack pointer, an object address, and the rest are
 * handlers: each entry is a union of the two, so no object pointer is
 * converted to a function pointer (ISO C has no such conversion; CMSIS's
 * cast is what -Wpedantic rejects). Both members are 32-bit pointers on
 * Arm, so the table is 48 words, as the core reads it. The union is the
 * MISRA 19.2 deviation of misra/deviations.txt.
 */
#include <stdint.h>

#ifndef CM4_RESET_HANDLER
#define CM4_RESET_HANDLER Reset_Handler
#endif

#define CM4_N_IRQ 32u
#define CM4_N_VECTORS (16u + CM4_N_IRQ)

typedef union {
    void (*handler)(void); /* entries 1..47: exception and interrupt handlers */
    uint32_t *sp;          /* entry 0: the initial main stack pointer */
} cm4_vector_t;

extern void CM4_RESET_HANDLER(void);
extern const cm4_vector_t vector_table[CM4_N_VECTORS];
extern uint32_t __stack_top; /* the linker's: top of the stack region */

void Default_Handler(void);
void Default_Handler(void)
{
    for (;;) {
    }
}

#define WEAK_HANDLER(name) \
    void name(void) __attribute__((weak, alias("Default_Handler")))

WEAK_HANDLER(NMI_Handler);
WEAK_HANDLER(HardFault_Handler);
WEAK_HANDLER(MemManage_Handler);
WEAK_HANDLER(BusFault_Handler);
WEAK_HANDLER(UsageFault_Handler);
WEAK_HANDLER(SVC_Handler);
WEAK_HANDLER(DebugMon_Handler);
WEAK_HANDLER(PendSV_Handler);
WEAK_HANDLER(SysTick_Handler);
WEAK_HANDLER(UART0RX_IRQHandler);
WEAK_HANDLER(UART0TX_IRQHandler);
WEAK_HANDLER(UART1RX_IRQHandler);
WEAK_HANDLER(UART1TX_IRQHandler);
WEAK_HANDLER(UART2RX_IRQHandler);
WEAK_HANDLER(UART2TX_IRQHandler);
WEAK_HANDLER(GPIO0_IRQHandler);
WEAK_HANDLER(GPIO1_IRQHandler);
WEAK_HANDLER(TIMER0_IRQHandler);
WEAK_HANDLER(TIMER1_IRQHandler);
WEAK_HANDLER(DUALTIMER_IRQHandler);
WEAK_HANDLER(SPI_IRQHandler);
WEAK_HANDLER(UARTOVF_IRQHandler);
WEAK_HANDLER(ETHERNET_IRQHandler);

__attribute__((section(".vectors"), used)) const cm4_vector_t vector_table[CM4_N_VECTORS] = {
    {.sp = &__stack_top},    /* initial SP */
    {CM4_RESET_HANDLER},     /* reset */
    {NMI_Handler},           /* NMI */
    {HardFault_Handler},     /* HardFault */
    {MemManage_Handler},     /* MemManage */
    {BusFault_Handler},      /* BusFault */
    {UsageFault_Handler},    /* UsageFault */
    {0}, {0}, {0}, {0},      /* reserved */
    {SVC_Handler},           /* SVCall */
    {DebugMon_Handler},      /* DebugMonitor */
    {0},                     /* reserved */
    {PendSV_Handler},        /* PendSV */
    {SysTick_Handler},       /* SysTick */
    {UART0RX_IRQHandler},    /* IRQ 0: UART 0 receive */
    {UART0TX_IRQHandler},    /* IRQ 1: UART 0 transmit */
    {UART1RX_IRQHandler},    /* IRQ 2 */
    {UART1TX_IRQHandler},    /* IRQ 3 */
    {UART2RX_IRQHandler},    /* IRQ 4 */
    {UART2TX_IRQHandler},    /* IRQ 5 */
    {GPIO0_IRQHandler},      /* IRQ 6: GPIO 0 combined */
    {GPIO1_IRQHandler},      /* IRQ 7: GPIO 1 combined */
    {TIMER0_IRQHandler},     /* IRQ 8 */
    {TIMER1_IRQHandler},     /* IRQ 9 */
    {DUALTIMER_IRQHandler},  /* IRQ 10 */
    {SPI_IRQHandler},        /* IRQ 11 */
    {UARTOVF_IRQHandler},    /* IRQ 12: UARTs 0..2 overflow */
    {ETHERNET_IRQHandler},   /* IRQ 13 */
    {Default_Handler}, {Default_Handler}, {Default_Handler}, {Default_Handler}, /* IRQ 14..17 */
    {Default_Handler}, {Default_Handler}, {Default_Handler}, {Default_Handler}, /* IRQ 18..21 */
    {Default_Handler}, {Default_Handler}, {Default_Handler}, {Default_Handler}, /* IRQ 22..25 */
    {Default_Handler}, {Default_Handler}, {Default_Handler}, {Default_Handler}, /* IRQ 26..29 */
    {Default_Handler}, {Default_Handler},                                       /* IRQ 30..31 */
};
