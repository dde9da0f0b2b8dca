/*
 * QEMU mps2-an385 (Cortex-M3), mps2-an386 (Cortex-M4) and mps2-an500 (Cortex-M7): the
 * three FPGA images map their memories alike (QEMU hw/arm/mps2.c):
 *   0x00000000  4 MB  ZBT SSRAM1, the core boots from its address 0: "flash"
 *   0x20000000  4 MB  ZBT SSRAM2/3: RAM
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

INCLUDE runner.ld
