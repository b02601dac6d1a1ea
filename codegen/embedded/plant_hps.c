/* plant_hps.c -- Eq. (50) and its zero-order-hold RK4 step.
 *
 * The same scheme as the Python reference (codegen/_discrete_loop.py), with
 * the operations in the same order, so the two agree to rounding.
 */
#include "plant_hps.h"

#include <math.h>

void hps_plant_rhs(double t, const double x[HPS_AFTC_NX], double u, const double p[HPS_AFTC_NP],
                   double xdot[HPS_AFTC_NX])
{
    const double x1 = x[0], x2 = x[1];
    /* Eq. (50): f = -a x2 - b sin x1 + q cos x1 sin x1 + h cos(w t) */
    const double f = -p[HPS_P_A] * x2 - p[HPS_P_B] * sin(x1) + p[HPS_P_Q] * cos(x1) * sin(x1)
                     + p[HPS_P_H] * cos(p[HPS_P_W] * t);
    /* The paper's disturbance, unknown to the controller: |d| <= 0.1 + 0.2 ||x|| */
    const double d = p[HPS_P_D_X2] * sin(p[HPS_P_D_W1] * t) * x2 + p[HPS_P_D_0] * cos(p[HPS_P_D_W0] * t);
    xdot[0] = x2;
    xdot[1] = f + d + u;   /* g = 1 */
}

void hps_plant_zoh_rk4(double t, double x[HPS_AFTC_NX], double u, const double p[HPS_AFTC_NP], double h)
{
    double k1[HPS_AFTC_NX], k2[HPS_AFTC_NX], k3[HPS_AFTC_NX], k4[HPS_AFTC_NX], y[HPS_AFTC_NX];
    int i;
    hps_plant_rhs(t, x, u, p, k1);
    for (i = 0; i < HPS_AFTC_NX; ++i) y[i] = x[i] + h / 2 * k1[i];
    hps_plant_rhs(t + h / 2, y, u, p, k2);
    for (i = 0; i < HPS_AFTC_NX; ++i) y[i] = x[i] + h / 2 * k2[i];
    hps_plant_rhs(t + h / 2, y, u, p, k3);
    for (i = 0; i < HPS_AFTC_NX; ++i) y[i] = x[i] + h * k3[i];
    hps_plant_rhs(t + h, y, u, p, k4);
    for (i = 0; i < HPS_AFTC_NX; ++i) x[i] = x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}
