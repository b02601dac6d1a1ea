/* m4.ld -- Cortex-M4F image for QEMU's mps2-an386 board.
 *
 * QEMU loads an ELF at its load addresses, so code, read-only data, .data
 * and .bss all live in the 4 MiB SSRAM at address 0 and need no copying at
 * start-up; the stack is the top of the second 4 MiB SSRAM (0x20000000). On
 * a real part, put .text/.rodata in flash and copy .data (AT> FLASH) instead.
 */
MEMORY
{
    RAM   (rwx) : ORIGIN = 0x00000000, LENGTH = 4M
    STACK (rw)  : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(aftc_m4_reset_handler)
__stack_top = ORIGIN(STACK) + LENGTH(STACK);

SECTIONS
{
    .text :
    {
        KEEP(*(.vectors))
        *(.text .text.*)
        *(.rodata .rodata.*)
        KEEP(*(.init)) KEEP(*(.fini))
    } > RAM
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > RAM
    .data :
    {
        *(.data .data.*)
    } > RAM
    .bss (NOLOAD) :
    {
        . = ALIGN(4);
        __bss_start__ = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        __bss_end__ = .;
    } > RAM
    /* newlib's sbrk grows the heap from here towards the stack. */
    . = ALIGN(8);
    end = .;
    _end = .;
    __end__ = .;
}
