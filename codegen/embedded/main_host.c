/* main_host.c -- the paper's example in C on the development machine.
 *
 *   main_host [T_FINAL [TS [X1_0 X2_0]]]   closed loop with the C plant (defaults 10 s, 1e-3 s, (-2, 1))
 *   main_host --replay [TS] < FILE         controller only, on the measured states t,x1,x2 of FILE
 *
 * Both print a JSON comment line, the line HPS_LOOP_COLUMNS and one row per sample.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hps_loop.h"

static int parse_double(const char *text, double *value)
{
    char *end;
    *value = strtod(text, &end);
    return end != text && *end == '\0';
}

/* Lines "t,x1,x2" (others, such as a header or comments, are skipped). */
static int replay(double ts)
{
    static hps_aftc_controller ctl;
    char line[512];
    long rows = 0;
    int rc = hps_aftc_controller_init(&ctl, (hps_aftc_real)ts, NULL, NULL);
    if (rc != HPS_AFTC_CONTROLLER_OK) {
        fprintf(stderr, "main_host: hps_aftc_controller_init: %s\n", hps_aftc_controller_strerror(rc));
        return 1;
    }
    printf("# {\"source\": \"host replay\", \"ts\": %.17g}\n%s\n", ts, HPS_LOOP_COLUMNS);
    while (fgets(line, sizeof line, stdin) != NULL) {
        double t, x[HPS_AFTC_NX];
        hps_aftc_real xm[HPS_AFTC_NX], xc[HPS_AFTC_NXC], u, s;
        int i;
        if (sscanf(line, "%lf,%lf,%lf", &t, &x[0], &x[1]) != 3) continue;
        for (i = 0; i < HPS_AFTC_NX; ++i) xm[i] = (hps_aftc_real)x[i];
        for (i = 0; i < HPS_AFTC_NXC; ++i) xc[i] = ctl.xc[i];
        rc = hps_aftc_controller_step(&ctl, (hps_aftc_real)t, xm, &u, &s);
        if (rc != HPS_AFTC_CONTROLLER_OK) {
            fprintf(stderr, "main_host: hps_aftc_controller_step: %s\n", hps_aftc_controller_strerror(rc));
            return 1;
        }
        hps_loop_print_row(stdout, t, x, xc, s, u);
        ++rows;
    }
    printf("# end %ld samples\n", rows);
    hps_aftc_controller_release(&ctl);
    return 0;
}

int main(int argc, char **argv)
{
    double t_final = 10.0, ts = 1e-3, x0[HPS_AFTC_NX] = HPS_AFTC_X0;
    if (argc >= 2 && strcmp(argv[1], "--replay") == 0) {
        if (argc > 3 || (argc == 3 && (!parse_double(argv[2], &ts) || !(ts > 0)))) {
            fprintf(stderr, "usage: main_host --replay [TS > 0] < FILE\n");
            return 2;
        }
        return replay(ts);
    }
    if (argc > 5 || argc == 4 || (argc >= 2 && !parse_double(argv[1], &t_final))
        || (argc >= 3 && !parse_double(argv[2], &ts)) || (argc == 5 && (!parse_double(argv[3], &x0[0])
        || !parse_double(argv[4], &x0[1]))) || !(ts > 0) || !(t_final >= ts)) {
        fprintf(stderr, "usage: main_host [T_FINAL >= TS [TS > 0 [X1_0 X2_0]]]\n"
                        "       main_host --replay [TS > 0] < FILE\n");
        return 2;
    }
    return hps_loop_run(stdout, "host", t_final, ts, x0, 1) == 0 ? 0 : 1;
}
