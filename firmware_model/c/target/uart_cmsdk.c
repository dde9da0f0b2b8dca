/**
 * @file uart_cmsdk.c
 * @brief CMSDK APB UART: RX interrupt into a ring, polled TX.
 */
#include "uart_cmsdk.h"

void uart_cmsdk_init(uart_cmsdk_t *u, uintptr_t base, uint32_t bauddiv)
{
    u->regs = (uart_cmsdk_regs_t *)base;
    u->head = 0u;
    u->tail = 0u;
    u->dropped = 0u;
    u->regs->ctrl = 0u;
    u->regs->bauddiv = bauddiv;
    u->regs->intstatus = 0xFu; /* clear anything pending from before reset */
    u->regs->ctrl = UART_CTRL_TXEN | UART_CTRL_RXEN | UART_CTRL_RXINT;
}

void uart_cmsdk_rx_isr(uart_cmsdk_t *u)
{
    uint32_t head = u->head;

    /*
     * Clear first, drain second. Reading DATA frees the holding register and
     * the next byte may land at once; its interrupt must find the flag
     * cleared already, or it is never signalled and the link deadlocks.
     */
    u->regs->intstatus = UART_INT_RX;
    while ((u->regs->state & UART_STATE_RXFULL) != 0u) {
        uint8_t c = (uint8_t)(u->regs->data & 0xFFu);
        if ((head - u->tail) < UART_RX_RING) {
            u->ring[head & (UART_RX_RING - 1u)] = c;
            head++;
        } else {
            u->dropped++;
        }
    }
    if ((u->regs->state & UART_STATE_RXOVR) != 0u) {
        u->regs->state = UART_STATE_RXOVR; /* write 1 to clear */
        u->dropped++;
    }
    u->head = head;
}

bool uart_cmsdk_getc(uart_cmsdk_t *u, uint8_t *c)
{
    uint32_t tail = u->tail;

    if (tail == u->head) {
        return false;
    }
    *c = u->ring[tail & (UART_RX_RING - 1u)];
    u->tail = tail + 1u;
    return true;
}

bool uart_cmsdk_rx_empty(const uart_cmsdk_t *u)
{
    return u->tail == u->head;
}

void uart_cmsdk_write(uart_cmsdk_t *u, const uint8_t *buf, uint32_t n)
{
    uint32_t i;

    for (i = 0u; i < n; i++) {
        while ((u->regs->state & UART_STATE_TXFULL) != 0u) {
        }
        u->regs->data = buf[i];
    }
}
