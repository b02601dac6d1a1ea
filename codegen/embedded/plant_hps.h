/* plant_hps.h -- the horizontal platform system of Eq. (50), for closing the loop in C.
 *
 * This is the simulated world, not firmware: it carries the disturbance the
 * controller never sees and is always double precision.
 */
#ifndef HPS_PLANT_H
#define HPS_PLANT_H

#include "hps_aftc_config.h"

/* xdot = (x2, f + d + u), Eq. (50) with d = d_x2 sin(d_w1 t) x2 + d_0 cos(d_w0 t);
 * p in the order of hps_aftc_config.h (HPS_P_A ... HPS_P_D_W0). */
void hps_plant_rhs(double t, const double x[HPS_AFTC_NX], double u, const double p[HPS_AFTC_NP],
                   double xdot[HPS_AFTC_NX]);

/* Advance x over [t, t + h] by one classical RK4 step with u held constant
 * (zero-order hold of the controller output over a sample). */
void hps_plant_zoh_rk4(double t, double x[HPS_AFTC_NX], double u, const double p[HPS_AFTC_NP], double h);

#endif /* HPS_PLANT_H */
