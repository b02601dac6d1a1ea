/*
 * The paper's closed loop written by hand for SIMD: what the generated SIMD
 * kernel is measured against ("the limit beside every figure").
 *
 * The same equations as handwritten.c -- plant Eq. (50) with the disturbance
 * d = d_x2 sin(d_w1 t) x2 + d_0 cos(d_w0 t), surface Eq. (16), control
 * Eq. (29) with g = 1, adaptation Eqs. (30)-(31) with ||x||, classical RK4
 * with the controller re-evaluated in every stage -- written the way one
 * writes a batch kernel by hand:
 *
 *  - structure of arrays (one array per state component), the trajectory
 *    loop innermost under `#pragma omp simd`, the time loop outside it;
 *  - the terms that depend on time only (h cos(w t), d_x2 sin(d_w1 t),
 *    d_0 cos(d_w0 t) at t, t + dt/2 and t + dt) once per step for the block,
 *    in double also in the single-precision build, rounded to `real`;
 *  - the signed powers as copysign(sqrt|x|, x) and copysign(cbrt(x*x), x);
 *  - f computed once per stage and used by the plant and the controller;
 *  - blocks of trajectories, each OpenMP thread running the whole time loop
 *    over its own block (no barrier per step);
 *  - each trajectory's settle step tracked inside the loop.
 *
 * Built with the generated kernel's flags (-O3 -march=native -ffast-math
 * -fopenmp and its vector width). -DHW_SINGLE gives the single-precision
 * build (state and estimates in float), as the kernel's precision="single".
 */
#include <math.h>

#ifdef HW_SINGLE
typedef float real;
typedef int mark_t;
#define SQRT sqrtf
#define SIN sinf
#define COS cosf
#define CBRT cbrtf
#define FABS fabsf
#define COPYSIGN copysignf
#define LIT(x) x##f
#define PREFIX(name) hwsimd_f32_##name
#else
typedef double real;
typedef double mark_t;
#define SQRT sqrt
#define SIN sin
#define COS cos
#define CBRT cbrt
#define FABS fabs
#define COPYSIGN copysign
#define LIT(x) x
#define PREFIX(name) hwsimd_f64_##name
#endif

/* Order of the plant parameters (the plant's param_names). */
enum { P_A, P_B, P_Q, P_H, P_W, P_DX2, P_DW1, P_D0, P_DW0, N_PARAMS };

/* Section 4 gains: k1..k4, eta, kappa0, kappa1 (printed "alpha1 = 0.05"). */
#define K1 LIT(5.0)
#define K2 LIT(10.0)
#define K3 LIT(10.0)
#define K4 LIT(5.0)
#define ETA LIT(15.0)
#define KAPPA0 LIT(1.0)
#define KAPPA1 LIT(0.05)

/* The time-only terms of one stage: h cos(w t), d_x2 sin(d_w1 t), d_0 cos(d_w0 t). */
typedef struct { real hc, ds, dc; } time_terms;

static time_terms at_time(double t, const double *p)
{
    time_terms r;
    r.hc = (real)(p[P_H] * cos(p[P_W] * t));
    r.ds = (real)(p[P_DX2] * sin(p[P_DW1] * t));
    r.dc = (real)(p[P_D0] * cos(p[P_DW0] * t));
    return r;
}

/* Right-hand side of the augmented state (x1, x2, z, b0_hat, b1_hat) at one stage. */
static inline void rhs(real x1, real x2, real z, real b0, real b1, time_terms tt, real qa, real pa, real pb,
                       real *d1, real *d2, real *d3, real *d4, real *d5)
{
    const real sx1 = SIN(x1);
    /* Eq. (50): the dynamics known to the controller, and the disturbance */
    const real f = qa * COS(x1) * sx1 - (pa * x2 + pb * sx1) + tt.hc;
    const real d = tt.ds * x2 + tt.dc;
    /* Eq. (16): k1 x1^[1/2] + k2 x2^[2/3] + k3 x1 + k4 x1^3 */
    const real zdot = K1 * COPYSIGN(SQRT(FABS(x1)), x1) + K2 * COPYSIGN(CBRT(x2 * x2), x2) + K3 * x1
                      + K4 * (x1 * (x1 * x1));
    const real s = x2 + z;
    const real xnorm = SQRT(x1 * x1 + x2 * x2);
    const real sgn = s > 0 ? LIT(1.0) : (s < 0 ? LIT(-1.0) : LIT(0.0));
    /* Eq. (29), g = 1 */
    const real bracket = f + zdot + ETA * s + (b0 + b1 * xnorm) * sgn;
    *d1 = x2;
    *d2 = (f + d) - bracket;
    *d3 = zdot;
    *d4 = KAPPA0 * FABS(s);           /* Eq. (30) */
    *d5 = KAPPA1 * FABS(s) * xnorm;   /* Eq. (31) */
}

static void block(long lo, long hi, long n_traj, long n_steps, double dt, real *xa, const double *p, real tol2,
                  mark_t *settle)
{
    real *const X1 = xa, *const X2 = xa + n_traj, *const Z = xa + 2 * n_traj;
    real *const B0 = xa + 3 * n_traj, *const B1 = xa + 4 * n_traj;
    const real h2 = (real)(dt / 2), h6 = (real)(dt / 6), hd = (real)dt;
    const real qa = (real)p[P_Q], pa = (real)p[P_A], pb = (real)p[P_B];
    long j, k;
#pragma omp simd
    for (j = lo; j < hi; ++j)
        settle[j] = X1[j] * X1[j] + X2[j] * X2[j] < tol2 ? 0 : 1;
    for (k = 0; k < n_steps; ++k) {
        const double t = (double)k * dt;
        const time_terms t0 = at_time(t, p), tm = at_time(t + dt / 2, p), te = at_time(t + dt, p);
        const mark_t mark = (mark_t)(k + 2);
#pragma omp simd
        for (j = lo; j < hi; ++j) {
            const real x1 = X1[j], x2 = X2[j], z = Z[j], b0 = B0[j], b1 = B1[j];
            real a1, a2, a3, a4, a5, c1, c2, c3, c4, c5, e1, e2, e3, e4, e5, g1, g2, g3, g4, g5;
            rhs(x1, x2, z, b0, b1, t0, qa, pa, pb, &a1, &a2, &a3, &a4, &a5);
            rhs(x1 + h2 * a1, x2 + h2 * a2, z + h2 * a3, b0 + h2 * a4, b1 + h2 * a5, tm, qa, pa, pb,
                &c1, &c2, &c3, &c4, &c5);
            rhs(x1 + h2 * c1, x2 + h2 * c2, z + h2 * c3, b0 + h2 * c4, b1 + h2 * c5, tm, qa, pa, pb,
                &e1, &e2, &e3, &e4, &e5);
            rhs(x1 + hd * e1, x2 + hd * e2, z + hd * e3, b0 + hd * e4, b1 + hd * e5, te, qa, pa, pb,
                &g1, &g2, &g3, &g4, &g5);
            {
                const real y1 = x1 + h6 * (a1 + 2 * c1 + 2 * e1 + g1);
                const real y2 = x2 + h6 * (a2 + 2 * c2 + 2 * e2 + g2);
                X1[j] = y1;
                X2[j] = y2;
                Z[j] = z + h6 * (a3 + 2 * c3 + 2 * e3 + g3);
                B0[j] = b0 + h6 * (a4 + 2 * c4 + 2 * e4 + g4);
                B1[j] = b1 + h6 * (a5 + 2 * c5 + 2 * e5 + g5);
                settle[j] = y1 * y1 + y2 * y2 < tol2 ? settle[j] : mark;
            }
        }
    }
}

/*
 * Integrate n_traj trajectories (a multiple of 16) over n_steps RK4 steps from t = 0.
 *   xa      5 x n_traj, component-major (x1, x2, z, b0_hat, b1_hat); initial state in, final out
 *   p       the 9 plant parameters, shared by the batch
 *   settle  n_traj out: 1 + the last step index k with ||x(t_k)|| >= settle_tol (0 if none)
 *   block   trajectories per OpenMP task (a multiple of 16)
 */
void PREFIX(batch)(long n_traj, long n_steps, double dt, real *xa, const double *p, double settle_tol,
                   mark_t *settle, int n_threads, long block_size)
{
    const long n_blocks = (n_traj + block_size - 1) / block_size;
    const real tol2 = (real)(settle_tol * settle_tol);
    long b;
#ifndef _OPENMP
    (void)n_threads;
#endif
#pragma omp parallel for schedule(dynamic, 1) num_threads(n_threads)
    for (b = 0; b < n_blocks; ++b) {
        const long lo = b * block_size;
        const long hi = lo + block_size < n_traj ? lo + block_size : n_traj;
        block(lo, hi, n_traj, n_steps, dt, xa, p, tol2, settle);
    }
}
