/*
 * Linker script of the target image for MPS2 AN386 (Cortex-M4), as QEMU's
 * mps2-an386 maps it:
 *
 *   0x00000000  4 MB  ZBT SSRAM1: code ("flash": the vector table, .text, .rodata,
 *                     the load image of .data; .xcp_id at 0x00080000); the core boots
 *                     from its address 0
 *   0x20000000  4 MB  ZBT SSRAM2/3: .xcp_cal, .xcp_meas (the first 512 bytes), then
 *                     .data, .bss, the stack
 *
 * A board with real flash moves FLASH/RAM below; nothing else changes. No heap:
 * nothing here provides sbrk, and the build links no C library.
 */
MEMORY
{
    FLASH    (rx)  : ORIGIN = 0x00000000, LENGTH = 512K
    XCP_ID   (r)   : ORIGIN = 0x00080000, LENGTH = 256
    XCP_CAL  (rw)  : ORIGIN = 0x20000000, LENGTH = 256
    XCP_MEAS (rw)  : ORIGIN = 0x20000100, LENGTH = 256
    RAM      (rwx) : ORIGIN = 0x20000200, LENGTH = 4M - 512
}

/*
 * The XCP slave's areas sit at their XCP addresses (firmware_model/xcp_map.py, generated
 * into xcp_map.h: XCP_ID_BASE, XCP_CAL_BASE, XCP_MEAS_BASE), whatever the toolchain puts
 * elsewhere, so the A2L (dbc/tlfm_fw.a2l) holds for every build and a debugger reading the
 * ELF's symbols sees what an XCP master sees. An object goes there by its input section
 * (.bss.xcp_cal: the calibration working page, main.c's xcp_cal_work; .bss.xcp_meas: the
 * measurement page, xcp_meas_page; .xcp_id: a const object for the ID area, which today's
 * xcp.c keeps in .rodata). These rules come before .bss's, so they take the two pages;
 * NOLOAD: xcp_use_pages fills them at start-up.
 */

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

    .xcp_id : { KEEP(*(.xcp_id .xcp_id.*)) } > XCP_ID
    .xcp_cal (NOLOAD) : { KEEP(*(.bss.xcp_cal .xcp_cal)) } > XCP_CAL
    .xcp_meas (NOLOAD) : { KEEP(*(.bss.xcp_meas .xcp_meas)) } > XCP_MEAS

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
ASSERT(ADDR(.xcp_id) == 0x00080000, "XCP_ID_BASE moved: firmware_model/xcp_map.py and this script")
ASSERT(ADDR(.xcp_cal) == 0x20000000, "XCP_CAL_BASE moved: firmware_model/xcp_map.py and this script")
ASSERT(ADDR(.xcp_meas) == 0x20000100, "XCP_MEAS_BASE moved: firmware_model/xcp_map.py and this script")
