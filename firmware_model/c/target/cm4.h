/**
 * @file cm4.h
 * @brief The few Cortex-M4 core and MPS2 AN386 registers the target image touches.
 *
 * No CMSIS dependency: SysTick, the NVIC enable register, PRIMASK
 * and WFI, and the CMSDK APB UART 0 of the AN386 memory map (QEMU
 * mps2-an386; on a real MPS2+ the same FPGA image).
 */
#ifndef CM4_H
#define CM4_H

#include <stdint.h>

#define CM4_CORE_HZ 25000000u /**< AN386 SYSCLK: core and SysTick (CLKSOURCE = processor) */

/* SysTick (ARMv7-M B3.3) */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_CSR_ENABLE 0x1u
#define SYST_CSR_TICKINT 0x2u
#define SYST_CSR_CLKSOURCE 0x4u /**< 1: the processor clock */

/* NVIC */
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)

#define UART0_BASE 0x40004000u
#define UART0_IRQN 0u /**< UART 0 RX; TX is 1 */

static inline uint32_t cm4_irq_save(void)
{
    uint32_t primask;
    __asm__ volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask) : : "memory");
    return primask;
}

static inline void cm4_irq_restore(uint32_t primask)
{
    __asm__ volatile("msr primask, %0" : : "r"(primask) : "memory");
}

static inline void cm4_irq_enable(void)
{
    __asm__ volatile("cpsie i" : : : "memory");
}

static inline void cm4_irq_disable(void)
{
    __asm__ volatile("cpsid i" : : : "memory");
}

/* Wait for an interrupt; with PRIMASK set a pending interrupt still wakes the core. */
static inline void cm4_wfi(void)
{
    __asm__ volatile("dsb\n\twfi" : : : "memory");
}

#endif /* CM4_H */
