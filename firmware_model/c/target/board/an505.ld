/*
 * QEMU mps2-an505 (Cortex-M33, ARMv8-M Mainline with the Security Extension, SSE-200):
 * the core boots in the secure state with VTOR_S = 0x10000000 and the runner stays
 * secure, so it runs from the secure aliases (address bit 28 set) of the memories:
 *   0x10000000  4 MB  ZBT SSRAM1 (secure alias of 0x00000000): "flash"
 *   0x38000000  4 MB  ZBT SSRAM2/3 (secure alias of 0x28000000): RAM
 * The memory protection controllers reset to "all blocks secure", so nothing is set up.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x10000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x38000000, LENGTH = 4M
}

INCLUDE runner.ld
