/* startup_m4.c -- reset and fault handlers for the Cortex-M4F example under QEMU.
 *
 * The FPU is off after reset and the first floating-point instruction would
 * fault (UsageFault, escalated to HardFault), so it is enabled before anything
 * else runs: this file must contain no float code. A fault ends the run
 * through semihosting with an error status, so QEMU never hangs.
 */
#include <stdint.h>
#include <stdlib.h>

int main(void);
extern void initialise_monitor_handles(void);   /* newlib rdimon: opens the semihosting console */
extern uint32_t __stack_top, __bss_start__, __bss_end__;

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

void aftc_m4_reset_handler(void);
void aftc_m4_fault_handler(void);
void _init(void);
void _fini(void);

/* With -nostartfiles there is no crti.o; newlib's exit() may still call
 * these (__libc_fini_array). There are no constructors to run. */
void _init(void)
{
}

void _fini(void)
{
}

static void semihosting_fail(void)
{
    /* SYS_EXIT (0x18) with ADP_Stopped_RunTimeErrorUnknown (0x20023): QEMU exits non-zero. */
    register uint32_t op __asm__("r0") = 0x18u;
    register uint32_t reason __asm__("r1") = 0x20023u;
    __asm__ volatile("bkpt 0xab" : : "r"(op), "r"(reason) : "memory");
    for (;;) {
    }
}

void aftc_m4_fault_handler(void)
{
    semihosting_fail();
}

void aftc_m4_reset_handler(void)
{
    uintptr_t a;
    SCB_CPACR |= 0xFu << 20;   /* CP10 and CP11 full access: bits 20-23 */
    __asm__ volatile("dsb\n\tisb" : : : "memory");
    /* .bss runs from __bss_start__ to __bss_end__ (the linker script); as addresses, not as pointers
     * into one C object, so that the comparison is defined */
    for (a = (uintptr_t)&__bss_start__; a < (uintptr_t)&__bss_end__; a += sizeof(uint32_t)) *(uint32_t *)a = 0u;
    initialise_monitor_handles();
    exit(main());   /* newlib's exit flushes stdout, then SYS_EXIT ends QEMU */
}

/* The vector table: initial stack pointer, then reset, NMI, HardFault,
 * MemManage, BusFault, UsageFault. A union keeps the data pointer and the
 * function pointers apart, as ISO C wants. */
typedef union {
    const void *stack;          /* cppcheck-suppress unusedStructMember ; read by the hardware at reset */
    void (*handler)(void);      /* cppcheck-suppress unusedStructMember ; read by the hardware on an exception */
} aftc_m4_vector;

__attribute__((section(".vectors"), used)) static const aftc_m4_vector vectors[] = {
    {.stack = &__stack_top}, {.handler = aftc_m4_reset_handler}, {.handler = aftc_m4_fault_handler},
    {.handler = aftc_m4_fault_handler}, {.handler = aftc_m4_fault_handler}, {.handler = aftc_m4_fault_handler},
    {.handler = aftc_m4_fault_handler},
};
