/*
 * Linker script of the target image for MPS2 AN386 (Cortex-M4), as QEMU's
 * mps2-an386 maps it:
 *
 *   0x00000000  4 MB  ZBT SSRAM1: code ("flash": the vector table, .text, .rodata,
 *                     the load image of .data); the core boots from its address 0
 *   0x20000000  4 MB  ZBT SSRAM2/3: .data, .bss, the stack
 *
 * A board with real flash moves FLASH/RAM below; nothing else changes. No heap:
 * nothing here provides sbrk, and the build links no C library.
 */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

STACK_SIZE = 4K;

ENTRY(Reset_Handler)

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

    .data : ALIGN(4)
    {
        __data_start = .;
        *(.data .data.*)
        . = ALIGN(4);
        __data_end = .;
    } > RAM AT > FLASH
    __data_load = LOADADDR(.data);

    .bss (NOLOAD) : ALIGN(4)
    {
        __bss_start = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > RAM

    .stack (NOLOAD) : ALIGN(8)
    {
        __stack_bottom = .;
        . += STACK_SIZE;
        __stack_top = .;
    } > RAM

}

ASSERT(vector_table == 0, "the vector table must sit at address 0 (VTOR reset value)")
