/*
 * A batch loop around one CasADi-generated RK4 step, appended to the generated
 * C (same translation unit, so the compiler sees both). The loop is the plain
 * one: trajectories one after another (split over OpenMP threads if built
 * with -fopenmp), the whole time loop per trajectory, the step called through
 * CasADi's (arg, res, iw, w, mem) interface. Expects BENCH_F (the generated
 * function's name) and BENCH_SZ_W / BENCH_SZ_IW (its work sizes, at least 1).
 */
#ifndef BENCH_F
#error "define BENCH_F to the generated step's name"
#endif

void bench_batch(long n_traj, long n_steps, double dt, const double *x0, const double *p,
                 double settle_tol, int n_threads, double *xa_final, double *settle)
{
    const double tol2 = settle_tol * settle_tol;
    long j;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 16) num_threads(n_threads)
#else
    (void)n_threads;
#endif
    for (j = 0; j < n_traj; ++j) {
        casadi_real x[5] = {0}, xn[5], t, h = dt;
        casadi_real w[BENCH_SZ_W];
        casadi_int iw[BENCH_SZ_IW];
        const casadi_real *arg[4];
        casadi_real *res[1];
        long k, last_out;
        int i;
        arg[0] = &t; arg[1] = x; arg[2] = p; arg[3] = &h;
        res[0] = xn;
        x[0] = x0[2 * j];
        x[1] = x0[2 * j + 1];
        last_out = (x[0] * x[0] + x[1] * x[1] >= tol2) ? 0 : -1;
        for (k = 0; k < n_steps; ++k) {
            t = (double)k * dt;
            BENCH_F(arg, res, iw, w, 0);
            for (i = 0; i < 5; ++i) x[i] = xn[i];
            if (x[0] * x[0] + x[1] * x[1] >= tol2) last_out = k + 1;
        }
        for (i = 0; i < 5; ++i) xa_final[5 * j + i] = x[i];
        settle[j] = (last_out == n_steps) ? NAN : (double)(last_out + 1) * dt;
    }
}
