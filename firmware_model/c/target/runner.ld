/*
 * Sections of the golden-vector runner (test/vector_runner.c with newlib's rdimon
 * semihosting) on every core: `make test-cm0` ... `test-cm33`. The board's file,
 * board/<board>.ld, states its MEMORY (FLASH: code, read-only data and the load image of
 * .data, the vector table first; RAM: .data, .bss, heap and stack) and INCLUDEs this one.
 *
 * target/startup.c's Reset_Handler copies .data from FLASH to RAM (a board with real
 * flash needs it: QEMU loads the image as the ELF's load addresses say) and branches to
 * newlib's crt0 _start, which zeroes .bss (__bss_start__..__bss_end__), takes the heap
 * from `end` and the stack from semihosting's SYS_HEAPINFO (or __stack below when the
 * host has no answer), parses argv and calls main.
 */
ENTRY(Reset_Handler)

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        KEEP(*(.init))
        KEEP(*(.fini))
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH

    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    .eh_frame : { KEEP(*(.eh_frame)) } > FLASH

    .init_array : ALIGN(4)
    {
        PROVIDE_HIDDEN(__preinit_array_start = .);
        KEEP(*(.preinit_array))
        PROVIDE_HIDDEN(__preinit_array_end = .);
        PROVIDE_HIDDEN(__init_array_start = .);
        KEEP(*(SORT(.init_array.*)))
        KEEP(*(.init_array))
        PROVIDE_HIDDEN(__init_array_end = .);
        PROVIDE_HIDDEN(__fini_array_start = .);
        KEEP(*(SORT(.fini_array.*)))
        KEEP(*(.fini_array))
        PROVIDE_HIDDEN(__fini_array_end = .);
    } > FLASH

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
        __bss_start__ = .;
        *(.bss .bss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
        __bss_end__ = .;
    } > RAM

    end = .;
    __end__ = .;
    __stack = ORIGIN(RAM) + LENGTH(RAM);
    __stack_top = __stack;
}

ASSERT(vector_table == ORIGIN(FLASH), "the vector table must open FLASH (the core's VTOR at reset)")
