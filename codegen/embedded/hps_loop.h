/* hps_loop.h -- the sampled-data closed loop of the example, shared by the host and the M4F mains. */
#ifndef HPS_LOOP_H
#define HPS_LOOP_H

#include <stdio.h>

#include "aftc_controller.h"

/* Columns of every row printed (the order of aftc_sym's Trajectory tables). */
#define HPS_LOOP_COLUMNS "t,x1,x2,z,s,u,b0_hat,b1_hat"

/* Run the paper's loop: at t_k = k ts the controller reads x_k and returns
 * u_k, which is held while the plant advances by one RK4 step (plant_hps.c);
 * k = 0 .. round(t_final / ts). Prints a JSON comment line, the column line
 * and one row per sample to out (every print_every-th row, and always the
 * last). Returns 0, or the controller's negative return code. */
int hps_loop_run(FILE *out, const char *source, double t_final, double ts, const double x0[HPS_AFTC_NX],
                 long print_every);

/* Print one row: t, x, the controller state before the step, s and u. */
void hps_loop_print_row(FILE *out, double t, const double x[HPS_AFTC_NX], const hps_aftc_real xc[HPS_AFTC_NXC],
                        hps_aftc_real s, hps_aftc_real u);

#endif /* HPS_LOOP_H */
