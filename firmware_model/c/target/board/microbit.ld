/*
 * QEMU microbit (BBC micro:bit, Nordic nRF51822, Cortex-M0, ARMv6-M):
 *   0x00000000  256 KB  code flash, the core boots from its address 0
 *   0x20000000   16 KB  RAM: .data, .bss, heap (newlib's FILE buffers) and stack
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 256K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 16K
}

INCLUDE runner.ld
