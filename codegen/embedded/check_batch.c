/* check_batch.c -- drives a model folder's compiled back ends over its example and edge inputs,
 * for the memory checkers (AddressSanitizer, UndefinedBehaviorSanitizer, valgrind).
 *
 * Model-independent: compile with -DAFTC_MODEL=<m> and the model folder's <m>_sim.c (CasADi's batch
 * entry), <m>_simd.c (the SIMD kernel), <m>_loop.c, <m>_plant.c, <m>_controller.c and <m>_step.c.
 * Every entry runs trajectories that start at the model's x0, at the origin, far out (1e6), so far out
 * that the state overflows (1e150: the trajectory must end non-finite, and never count as settled),
 * and at tiny magnitudes (1e-300). Prints one line per entry; exit status 0 unless an entry rejects
 * valid arguments or reports a non-finite trajectory as settled.
 */
#include <stdio.h>
#include <stdlib.h>

#ifndef AFTC_MODEL
#error "compile with -DAFTC_MODEL=<model name>"
#endif
#define AFTC_STR_(x) #x
#define AFTC_STR(x) AFTC_STR_(x)
#define AFTC_CAT_(a, b) a##b
#define AFTC_CAT(a, b) AFTC_CAT_(a, b)
#define AFTC_FN(suffix) AFTC_CAT(AFTC_MODEL, suffix)
#define AFTC_HEADER(suffix) AFTC_STR(AFTC_CAT(AFTC_MODEL, suffix))

#include AFTC_HEADER(_sim.h)
#include AFTC_HEADER(_simd.h)
#include AFTC_HEADER(_loop.h)

#define N_TRAJ 5
#define N_STEPS 2000
/* half-width of the chattering index's moving mean: 21 ms at 1 ms samples */
#define CHATTER_H 10

static int finite(double v)
{
    return v - v == 0;
}

/* A trajectory is consistent when it is finite, or non-finite and not settled. */
static int check(const char *what, long j, int is_finite, double settle)
{
    if (!is_finite && finite(settle)) {
        printf("%s: trajectory %ld is not finite but reported settled at %g\n", what, j, settle);
        return 1;
    }
    return 0;
}

int main(void)
{
    const double scales[N_TRAJ] = {1.0, 0.0, 1e6, 1e150, 1e-300};
    long dims[5], nx, nxc, j, c, n_bad = 0;
    casadi_int nxa, nxd, np, ntt;
    long long sdims[6];
    double *xa0, *xa, *soa, *settle, *x0, *x_final, *xc_final, *u_final, *band, *chatter, *measures, *work;
    long *refused;
    int *fin, rc, failures = 0;
    /* settle weights of ||x|| < 1e-3: q1 = ||x||^2 / 1e-6, q2 = 0 */
    const double settle_w[4] = {1e6, 1e6, 0.0, 0.0};

    AFTC_FN(_loop_dims)(dims);
    nx = dims[0];
    nxc = dims[1];
    AFTC_FN(_batch_dims)(&nxa, &nxd, &np, &ntt);
    AFTC_FN(_simd_dims)(sdims);
    if ((long)nxa != nx + nxc || sdims[0] != (long long)nxa) {
        printf("inconsistent sizes: nx %ld nxc %ld nxa %ld simd %lld\n", nx, nxc, (long)nxa, sdims[0]);
        return 1;
    }
    xa0 = calloc((size_t)(N_TRAJ * nxa), sizeof *xa0);
    xa = calloc((size_t)(N_TRAJ * nxa), sizeof *xa);
    soa = calloc((size_t)(N_TRAJ * nxa), sizeof *soa);
    settle = calloc(3 * N_TRAJ, sizeof *settle);     /* the batch kernels' entry times at tol/2, tol, 2 tol */
    x0 = calloc((size_t)(N_TRAJ * nx), sizeof *x0);
    x_final = calloc((size_t)(N_TRAJ * nx), sizeof *x_final);
    xc_final = calloc((size_t)(N_TRAJ * (nxc > 0 ? nxc : 1)), sizeof *xc_final);
    u_final = calloc((size_t)(N_TRAJ * dims[2]), sizeof *u_final);
    band = calloc(N_TRAJ, sizeof *band);
    chatter = calloc(N_TRAJ, sizeof *chatter);
    refused = calloc(N_TRAJ, sizeof *refused);
    fin = calloc(N_TRAJ, sizeof *fin);
    measures = calloc(4 * N_TRAJ, sizeof *measures);
    work = calloc((size_t)((2 * CHATTER_H + 1) * dims[2]), sizeof *work);     /* one thread's ring */
    if (!xa0 || !xa || !soa || !settle || !x0 || !x_final || !xc_final || !u_final || !band || !chatter || !refused ||
        !fin || !measures || !work)
        return 2;
    for (j = 0; j < N_TRAJ; ++j) {
        for (c = 0; c < nx; ++c) {
            const double v = j == 0 ? AFTC_FN(_loop_x0)[c] : scales[j] * (c % 2 ? -1.0 : 1.0);
            x0[j * nx + c] = v;
            xa0[j * nxa + c] = v;
        }
        for (c = 0; c < nxc; ++c) xa0[j * nxa + nx + c] = AFTC_FN(_loop_xc0)[c];
    }

    /* CasADi's generated batch entry */
    rc = AFTC_FN(_batch)(N_TRAJ, N_STEPS, 0.0, 1e-3, xa0, AFTC_FN(_loop_p_plant), 0, AFTC_FN(_loop_p_model), 0, 1,
                         settle_w, 2, 1, xa, settle);
    for (j = 0, n_bad = 0; j < N_TRAJ; ++j) {
        int ok = 1;
        for (c = 0; c < nxa; ++c) ok &= finite(xa[j * nxa + c]);
        n_bad += !ok;
        failures += check("casadi batch", j, ok, settle[3 * j + 1]);
    }
    printf("casadi batch: status %d, %ld of %d trajectories non-finite\n", rc, n_bad, N_TRAJ);
    failures += rc != 0;

    /* the SIMD kernel: component-major state */
    for (j = 0; j < N_TRAJ; ++j)
        for (c = 0; c < nxa; ++c) soa[c * N_TRAJ + j] = xa0[j * nxa + c];
    {
        unsigned char bad[N_TRAJ];
        long long n_nonfinite;
        rc = AFTC_FN(_simd_batch)(N_TRAJ, N_STEPS, 1e-3, soa, NULL, AFTC_FN(_loop_p_plant), NULL,
                                  AFTC_FN(_loop_p_model), settle_w, settle, 0, 0, NULL, NULL, 1, 2, NULL, NULL);
        n_nonfinite = AFTC_FN(_simd_nonfinite)(N_TRAJ, nxa, soa, bad);
        printf("simd kernel: status %d, %lld of %d trajectories non-finite\n", rc, n_nonfinite, N_TRAJ);
        failures += rc != 0;
    }

    /* the firmware controller in the sampled-data loop, with noise, a delay and plant sub-steps */
    {
        const double noise[2] = {1e-4, 1e-3};
        rc = AFTC_FN(_loop_sampled)(N_TRAJ, N_STEPS, 1e-3, 2, 1, x0, NULL, 0, NULL, 0, NULL, nx == 2 ? noise : NULL,
                                    7u, settle_w, N_STEPS - 1000, 0, NULL, x_final, xc_final, u_final, settle, band,
                                    chatter, refused, fin, measures, CHATTER_H, work, 1, NULL, NULL);
        for (j = 0, n_bad = 0; j < N_TRAJ; ++j) {
            n_bad += !fin[j];
            failures += check("firmware loop", j, fin[j], settle[3 * j + 1]);
        }
        printf("firmware loop: status %d, %ld of %d trajectories non-finite, %ld samples refused in the first\n",
               rc, n_bad, N_TRAJ, refused[0]);
        failures += rc != 0;
    }
    free(xa0);
    free(xa);
    free(soa);
    free(settle);
    free(x0);
    free(x_final);
    free(xc_final);
    free(u_final);
    free(band);
    free(chatter);
    free(refused);
    free(fin);
    free(measures);
    free(work);
    printf("%s\n", failures ? "FAILED" : "ok");
    return failures ? 1 : 0;
}
