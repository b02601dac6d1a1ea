/* main_m4.c -- a generated model's closed loop on a Cortex-M4F, printed over semihosting.
 *
 * Model-independent, as main_host.c. The same loop (<m>_loop.c): controller
 * step, then the C plant with the held input, from the model's x0.
 * AFTC_M4_PRINT_EVERY > 1 prints only every n-th sample (and the last).
 *
 * Instruction counts: SysTick runs from the processor clock; under QEMU with
 * -icount shift=0 every guest instruction advances virtual time by 1 ns, so
 * the counter counts instructions (one tick per 40 on mps2-an386, which this
 * program measures at start on a loop of known length). The controller steps
 * of samples [AFTC_M4_COUNT_FROM, AFTC_M4_COUNT_FROM + AFTC_M4_COUNT_N) are
 * counted and reported on a '# count' line, with the cost of reading the
 * counter, measured the same way, for the host to subtract.
 */
#include <stdint.h>
#include <stdio.h>

#ifndef AFTC_MODEL
#error "compile with -DAFTC_MODEL=<model name> -DAFTC_LOOP_HEADER='\"<model>_loop.h\"'"
#endif
#include AFTC_LOOP_HEADER

#define AFTC_CAT_(a, b) a##b
#define AFTC_CAT(a, b) AFTC_CAT_(a, b)
#define AFTC_FN(suffix) AFTC_CAT(AFTC_MODEL, suffix)

#ifndef AFTC_M4_PRINT_EVERY
#define AFTC_M4_PRINT_EVERY 1
#endif
#ifndef AFTC_M4_T_FINAL
#define AFTC_M4_T_FINAL 10.0
#endif
#ifndef AFTC_M4_TS
#define AFTC_M4_TS 1e-3
#endif
#ifndef AFTC_M4_COUNT_FROM
#define AFTC_M4_COUNT_FROM 1000
#endif
#ifndef AFTC_M4_COUNT_N
#define AFTC_M4_COUNT_N 1000
#endif

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MASK 0x00FFFFFFul

/* SysTick counts down from RVR; this clock counts up, modulo 2^24. */
static unsigned long aftc_m4_clock(void)
{
    return (SYST_MASK - (unsigned long)SYST_CVR) & SYST_MASK;
}

/* 2 instructions per iteration (subs, bne): a loop of known length. */
static void aftc_m4_spin(uint32_t n)
{
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

int main(void)
{
    static AFTC_FN(_loop_probe) probe = {aftc_m4_clock, SYST_MASK, AFTC_M4_COUNT_FROM, AFTC_M4_COUNT_N, 0, 0};
    const uint32_t spin = 100000u;
    unsigned long c0, spin_ticks, read_ticks = 0;
    int i, rc;

    SYST_RVR = SYST_MASK;
    SYST_CVR = 0;
    SYST_CSR = 5u;                      /* enable, processor clock, no interrupt */
    c0 = aftc_m4_clock();
    aftc_m4_spin(spin);
    spin_ticks = (aftc_m4_clock() - c0) & SYST_MASK;
    for (i = 0; i < AFTC_M4_COUNT_N; ++i) {   /* the cost of a timed empty interval */
        unsigned long a = aftc_m4_clock();
        read_ticks += (aftc_m4_clock() - a) & SYST_MASK;
    }
    rc = AFTC_FN(_loop_run)(stdout, "cortex-m4f", AFTC_M4_T_FINAL, AFTC_M4_TS, AFTC_FN(_loop_x0),
                            AFTC_M4_PRINT_EVERY, &probe);
    printf("# count {\"steps\": %ld, \"ticks\": %lu, \"read_ticks\": %lu, \"read_n\": %d, "
           "\"spin_instructions\": %lu, \"spin_ticks\": %lu}\n", probe.counted, probe.ticks, read_ticks,
           (int)AFTC_M4_COUNT_N, 2ul * spin, spin_ticks);
    return rc == 0 ? 0 : 1;
}
