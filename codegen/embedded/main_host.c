/* main_host.c -- a generated model's closed loop in C on the development machine.
 *
 * Model-independent: compile with -DAFTC_MODEL=<m> -DAFTC_LOOP_HEADER='"<m>_loop.h"' and the
 * model folder's <m>_loop.c, <m>_plant.c, <m>_controller.c and <m>_step.c (or <m>_step_f32.c).
 *
 *   main_host [T_FINAL [TS [X0 ...]]]   closed loop with the C plant (defaults: 10 s, 1e-3 s, the model's x0)
 *   main_host --replay [TS] < FILE      controller only, on the measured samples of FILE
 *
 * Both print a JSON comment line, the column line and one row per sample.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef AFTC_MODEL
#error "compile with -DAFTC_MODEL=<model name> -DAFTC_LOOP_HEADER='\"<model>_loop.h\"'"
#endif
#include AFTC_LOOP_HEADER

#define AFTC_CAT_(a, b) a##b
#define AFTC_CAT(a, b) AFTC_CAT_(a, b)
#define AFTC_FN(suffix) AFTC_CAT(AFTC_MODEL, suffix)

static int parse_double(const char *text, double *value)
{
    char *end;
    *value = strtod(text, &end);
    return end != text && *end == '\0';
}

int main(int argc, char **argv)
{
    enum { NX = sizeof AFTC_FN(_loop_x0) / sizeof AFTC_FN(_loop_x0)[0] };
    double t_final = 10.0, ts = 1e-3, x0[NX];
    int i, ok = 1;
    for (i = 0; i < NX; ++i) x0[i] = AFTC_FN(_loop_x0)[i];
    if (argc >= 2 && strcmp(argv[1], "--replay") == 0) {
        if (argc > 3 || (argc == 3 && (!parse_double(argv[2], &ts) || !(ts > 0)))) {
            fprintf(stderr, "usage: main_host --replay [TS > 0] < FILE\n");
            return 2;
        }
        return AFTC_FN(_loop_replay)(stdout, stdin, ts) == 0 ? 0 : 1;
    }
    if (argc > 3 + NX || (argc > 3 && argc != 3 + NX)) ok = 0;
    if (ok && argc >= 2) ok = parse_double(argv[1], &t_final);
    if (ok && argc >= 3) ok = parse_double(argv[2], &ts);
    for (i = 0; ok && i < NX && argc == 3 + NX; ++i) ok = parse_double(argv[3 + i], &x0[i]);
    if (!ok || !(ts > 0) || !(t_final >= ts)) {
        fprintf(stderr, "usage: main_host [T_FINAL >= TS [TS > 0 [X0 (%d numbers)]]]\n"
                        "       main_host --replay [TS > 0] < FILE\n", (int)NX);
        return 2;
    }
    return AFTC_FN(_loop_run)(stdout, "host", t_final, ts, x0, 1, NULL) == 0 ? 0 : 1;
}
