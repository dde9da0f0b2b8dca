/**
 * @file uart_cmsdk.h
 * @brief Arm CMSDK APB UART driver: interrupt-driven receive into a ring, polled transmit.
 *
 * The CMSDK UART holds one received byte (no FIFO). The receive interrupt
 * moves it into a 256-byte single-producer/single-consumer ring that the
 * main loop drains; transmit waits for the holding register (no TX
 * interrupt: the image only writes from the main loop).
 */
#ifndef UART_CMSDK_H
#define UART_CMSDK_H

#include <stdbool.h>
#include <stdint.h>

/** Ring size, a power of two so the indices wrap with a mask. */
#define UART_RX_RING 256u

/** Register block (CMSDK APB UART technical reference, DDI 0479). */
typedef struct {
    volatile uint32_t data;     /**< 0x00 RX on read, TX on write (bits 7:0) */
    volatile uint32_t state;    /**< 0x04 bit 0 TX full, 1 RX full, 2 TX overrun, 3 RX overrun */
    volatile uint32_t ctrl;     /**< 0x08 bit 0 TX en, 1 RX en, 2 TX int, 3 RX int, 4/5 overrun int */
    volatile uint32_t intstatus; /**< 0x0C read: pending; write 1: clear. bit 0 TX, 1 RX, 2/3 ovr */
    volatile uint32_t bauddiv;  /**< 0x10 PCLK / baud, >= 16 */
} uart_cmsdk_regs_t;

#define UART_STATE_TXFULL 0x1u
#define UART_STATE_RXFULL 0x2u
#define UART_STATE_RXOVR 0x8u
#define UART_CTRL_TXEN 0x1u
#define UART_CTRL_RXEN 0x2u
#define UART_CTRL_RXINT 0x8u
#define UART_INT_RX 0x2u

/** Driver state: the registers and the receive ring. */
typedef struct {
    uart_cmsdk_regs_t *regs;
    volatile uint8_t ring[UART_RX_RING];
    volatile uint32_t head;    /**< written by the ISR only (free-running) */
    volatile uint32_t tail;    /**< written by the main loop only (free-running) */
    volatile uint32_t dropped; /**< bytes lost to a full ring or a hardware overrun */
} uart_cmsdk_t;

/** Enable TX, RX and the RX interrupt at PCLK / bauddiv (NVIC enabling is the caller's). */
void uart_cmsdk_init(uart_cmsdk_t *u, uintptr_t base, uint32_t bauddiv);

/** The RX interrupt body: clear the interrupt, then move every held byte into the ring. */
void uart_cmsdk_rx_isr(uart_cmsdk_t *u);

/** Take one received byte; false if the ring is empty. */
bool uart_cmsdk_getc(uart_cmsdk_t *u, uint8_t *c);

/** Ring empty (call with interrupts masked before WFI, so no byte slips in unseen). */
bool uart_cmsdk_rx_empty(const uart_cmsdk_t *u);

/** Send n bytes, waiting for the holding register before each. */
void uart_cmsdk_write(uart_cmsdk_t *u, const uint8_t *buf, uint32_t n);

#endif /* UART_CMSDK_H */
