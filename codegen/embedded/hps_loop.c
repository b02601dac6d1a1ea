/* hps_loop.c -- controller (aftc_controller.c) and plant (plant_hps.c) in one sampled-data loop. */
#include "hps_loop.h"

#include "plant_hps.h"

#ifdef HPS_AFTC_F32
#define HPS_LOOP_PRECISION "float"
#else
#define HPS_LOOP_PRECISION "double"
#endif

void hps_loop_print_row(FILE *out, double t, const double x[HPS_AFTC_NX], const hps_aftc_real xc[HPS_AFTC_NXC],
                        hps_aftc_real s, hps_aftc_real u)
{
    /* %.17g round-trips a double (and so any float) exactly. */
    fprintf(out, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", t, x[0], x[1], (double)xc[0], (double)s,
            (double)u, (double)xc[1], (double)xc[2]);
}

int hps_loop_run(FILE *out, const char *source, double t_final, double ts, const double x0[HPS_AFTC_NX],
                 long print_every)
{
    static const double p[HPS_AFTC_NP] = HPS_AFTC_P_NOMINAL;   /* the plant's true parameters */
    static hps_aftc_controller ctl;
    double x[HPS_AFTC_NX];
    const long n_steps = (long)(t_final / ts + 0.5);
    long k;
    int i, rc;

    rc = hps_aftc_controller_init(&ctl, (hps_aftc_real)ts, NULL, NULL);
    if (rc != HPS_AFTC_CONTROLLER_OK) {
        fprintf(out, "# error: hps_aftc_controller_init: %s\n", hps_aftc_controller_strerror(rc));
        return rc;
    }
    for (i = 0; i < HPS_AFTC_NX; ++i) x[i] = x0[i];
    fprintf(out, "# {\"source\": \"%s\", \"precision\": \"%s\", \"ts\": %.17g, \"t_final\": %.17g, "
            "\"sizeof_controller\": %u}\n", source, HPS_LOOP_PRECISION, ts, t_final, (unsigned)sizeof ctl);
    fprintf(out, "%s\n", HPS_LOOP_COLUMNS);
    for (k = 0; k <= n_steps; ++k) {
        const double t = (double)k * ts;   /* a product, not a running sum: no drift */
        hps_aftc_real xm[HPS_AFTC_NX], xc[HPS_AFTC_NXC], u, s;
        for (i = 0; i < HPS_AFTC_NX; ++i) xm[i] = (hps_aftc_real)x[i];   /* the measurement */
        for (i = 0; i < HPS_AFTC_NXC; ++i) xc[i] = ctl.xc[i];
        rc = hps_aftc_controller_step(&ctl, (hps_aftc_real)t, xm, &u, &s);
        if (rc != HPS_AFTC_CONTROLLER_OK) {
            fprintf(out, "# error: hps_aftc_controller_step at k = %ld: %s\n", k, hps_aftc_controller_strerror(rc));
            return rc;
        }
        if (k % print_every == 0 || k == n_steps) hps_loop_print_row(out, t, x, xc, s, u);
        if (k < n_steps) hps_plant_zoh_rk4(t, x, (double)u, p, ts);
    }
    fprintf(out, "# end %ld samples\n", n_steps + 1);
    hps_aftc_controller_release(&ctl);
    return 0;
}
