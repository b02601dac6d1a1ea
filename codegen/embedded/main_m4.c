/* main_m4.c -- the paper's closed loop on a Cortex-M4F, printed over semihosting.
 *
 * The same loop as main_host (hps_loop.c): controller step, then the C plant
 * with the held input, 10 s at Ts = 1 ms from (-2, 1). HPS_M4_PRINT_EVERY > 1
 * prints only every n-th sample (and the last) to shorten the run.
 */
#include "hps_loop.h"

#ifndef HPS_M4_PRINT_EVERY
#define HPS_M4_PRINT_EVERY 1
#endif
#ifndef HPS_M4_T_FINAL
#define HPS_M4_T_FINAL 10.0
#endif
#ifndef HPS_M4_TS
#define HPS_M4_TS 1e-3
#endif

int main(void)
{
    static const double x0[HPS_AFTC_NX] = HPS_AFTC_X0;
    return hps_loop_run(stdout, "cortex-m4f", HPS_M4_T_FINAL, HPS_M4_TS, x0, HPS_M4_PRINT_EVERY) == 0 ? 0 : 1;
}
