/*
 * The manipulator's closed loop (built-in model arm2) written by hand for SIMD:
 * the limit the generated SIMD kernel is measured against on a model with n = 2.
 *
 * The two-link planar arm in Spong's convention (Robot Modeling and Control,
 * Sec. 7.4), M(q) q'' + C(q, q') q' + G(q) = tau + tau_d, with viscous
 * friction fv q' and the disturbance torque
 *   tau_d = d_0 (sin(d_w t), cos(d_w t)) + d_q cos(d_w t) q + d_v sin(d_w t) q',
 * under the AFTC law of Remark 4, Eqs. (44)-(49): per joint the surface
 * S = q' + z, z' = k1 q^[1/2] + k2 q'^[2/3] + k3 q + k4 q^3 (Eq. 16 per axis),
 * U = -M [F + z' + eta S + (b0 + b1 ||q|| + b2 ||q'||) sign(S)] (Eq. 46 with
 * G_u^-1 = M), F = -M^-1 (C q' + G + fv q'), and b_i' = kappa_i ||S|| phi_i
 * (Eqs. 47-49); regulation to q = 0; classical RK4 with the controller
 * re-evaluated in every stage. The controller's parameters are the plant's
 * (the benchmark's problem), so M, its determinant and C q' + G + fv q' are
 * computed once per stage and used by both.
 *
 * Written the way one writes a batch kernel by hand, in the layout of the
 * generated kernel:
 *  - structure of arrays (one array per state component), the trajectory
 *    loop innermost under `#pragma omp simd`, the time loop outside it;
 *  - sin(d_w t), cos(d_w t) at t, t + dt/2 and t + dt once per step;
 *  - four trigonometric calls per stage (cos q1, cos q2, sin q2, cos(q1 + q2));
 *  - the 2 x 2 inverse by formula: one division (1/det M) per stage;
 *  - the signed powers as copysign(sqrt|x|, x) and copysign(cbrt(x*x), x);
 *  - blocks of trajectories, each OpenMP thread running the whole time loop
 *    over its own block (no barrier per step);
 *  - each trajectory's settle step tracked inside the loop.
 *
 * Built with the generated kernel's flags (-O3 -march=native -ffast-math
 * -fopenmp and its vector width).
 */
#include <float.h>
#include <math.h>

/* GCC fuses sin(x) and cos(x) of one argument into sincos, which it does not vectorise;
   fmax(x, -DBL_MAX) is x for every finite x and keeps them apart (the generated kernel's device). */
#define COSARG(x) fmax((x), -DBL_MAX)

/* Order of the plant parameters (arm2's param_names). */
enum { P_M1, P_M2, P_L1, P_L2, P_LC1, P_LC2, P_I1, P_I2, P_G, P_FV1, P_FV2, P_D0, P_DW, P_DQ, P_DV, N_PARAMS };

/* The gains of arm2_law (Remark 4): k1..k4 per joint, eta, kappa0..kappa2. */
#define K1 4.0
#define K2 8.0
#define K3 8.0
#define K4 2.0
#define ETA 10.0
#define KAPPA0 50.0
#define KAPPA1 5.0
#define KAPPA2 5.0

/* The time-only terms of one stage: sin(d_w t), cos(d_w t). */
typedef struct { double s, c; } time_terms;

static time_terms at_time(double t, const double *p)
{
    time_terms r;
    r.s = sin(p[P_DW] * t);
    r.c = cos(p[P_DW] * t);
    return r;
}

/* The parameter products that depend on no state. */
typedef struct { double m22, a12, b11, hk, g1k, g2k, fv1, fv2, d0, dq, dv; } arm_consts;

/* The augmented state (q1, q2, q1', q2', z1, z2, b0_hat, b1_hat, b2_hat) of one trajectory: named fields,
   not an array, so that the compiler keeps them in (vector) registers. */
typedef struct { double q1, q2, w1, w2, z1, z2, b0, b1, b2; } aug;

/* y + h d, component by component (the RK4 stage states and the update). */
static inline aug axpy(aug y, double h, aug d)
{
    aug r;
    r.q1 = y.q1 + h * d.q1; r.q2 = y.q2 + h * d.q2; r.w1 = y.w1 + h * d.w1; r.w2 = y.w2 + h * d.w2;
    r.z1 = y.z1 + h * d.z1; r.z2 = y.z2 + h * d.z2;
    r.b0 = y.b0 + h * d.b0; r.b1 = y.b1 + h * d.b1; r.b2 = y.b2 + h * d.b2;
    return r;
}

/* a + 2 b + 2 c + d (the RK4 weights). */
static inline aug rk4_sum(aug a, aug b, aug c, aug d)
{
    aug r;
    r.q1 = a.q1 + 2 * b.q1 + 2 * c.q1 + d.q1; r.q2 = a.q2 + 2 * b.q2 + 2 * c.q2 + d.q2;
    r.w1 = a.w1 + 2 * b.w1 + 2 * c.w1 + d.w1; r.w2 = a.w2 + 2 * b.w2 + 2 * c.w2 + d.w2;
    r.z1 = a.z1 + 2 * b.z1 + 2 * c.z1 + d.z1; r.z2 = a.z2 + 2 * b.z2 + 2 * c.z2 + d.z2;
    r.b0 = a.b0 + 2 * b.b0 + 2 * c.b0 + d.b0; r.b1 = a.b1 + 2 * b.b1 + 2 * c.b1 + d.b1;
    r.b2 = a.b2 + 2 * b.b2 + 2 * c.b2 + d.b2;
    return r;
}

/* Right-hand side of the augmented state at one stage. */
static inline aug rhs(aug y, time_terms tt, const arm_consts *k)
{
    const double q1 = y.q1, q2 = y.q2, w1 = y.w1, w2 = y.w2;
    const double c2 = cos(COSARG(q2)), s2 = sin(q2);
    /* M(q): M22 constant, M12 = M22 + m2 l1 lc2 cos q2, M11 = const + 2 m2 l1 lc2 cos q2 */
    const double m12 = k->m22 + k->a12 * c2;
    const double m11 = k->b11 + 2.0 * k->a12 * c2;
    const double m22 = k->m22;
    const double inv_det = 1.0 / (m11 * m22 - m12 * m12);
    /* C q' with h = -m2 l1 lc2 sin q2; G(q); friction */
    const double h = k->hk * s2;
    const double g12 = k->g2k * cos(q1 + q2);
    const double n1 = h * w2 * w1 + h * (w1 + w2) * w2 + k->g1k * cos(q1) + g12 + k->fv1 * w1;
    const double n2 = -h * w1 * w1 + g12 + k->fv2 * w2;
    /* F = -M^-1 n, the 2 x 2 inverse by formula */
    const double f1 = -(m22 * n1 - m12 * n2) * inv_det;
    const double f2 = -(m11 * n2 - m12 * n1) * inv_det;
    /* Eq. (16) per joint: k1 q^[1/2] + k2 q'^[2/3] + k3 q + k4 q^3 */
    const double e1 = K1 * copysign(sqrt(fabs(q1)), q1) + K2 * copysign(cbrt(w1 * w1), w1) + K3 * q1
                      + K4 * (q1 * (q1 * q1));
    const double e2 = K1 * copysign(sqrt(fabs(q2)), q2) + K2 * copysign(cbrt(w2 * w2), w2) + K3 * q2
                      + K4 * (q2 * (q2 * q2));
    const double s1 = w1 + y.z1, s2_ = w2 + y.z2;
    const double nq = sqrt(q1 * q1 + q2 * q2), nw = sqrt(w1 * w1 + w2 * w2);
    const double bound = y.b0 + y.b1 * nq + y.b2 * nw;
    const double sg1 = s1 > 0 ? 1.0 : (s1 < 0 ? -1.0 : 0.0), sg2 = s2_ > 0 ? 1.0 : (s2_ < 0 ? -1.0 : 0.0);
    /* Eq. (46), G_u^-1 = M */
    const double r1 = f1 + e1 + ETA * s1 + bound * sg1;
    const double r2 = f2 + e2 + ETA * s2_ + bound * sg2;
    const double u1 = -(m11 * r1 + m12 * r2), u2 = -(m12 * r1 + m22 * r2);
    /* the plant: M q'' = u + tau_d - (C q' + G + fv q') */
    const double t1 = u1 + k->d0 * tt.s + k->dq * tt.c * q1 + k->dv * tt.s * w1 - n1;
    const double t2 = u2 + k->d0 * tt.c + k->dq * tt.c * q2 + k->dv * tt.s * w2 - n2;
    const double ns = sqrt(s1 * s1 + s2_ * s2_);
    aug d;
    d.q1 = w1;
    d.q2 = w2;
    d.w1 = (m22 * t1 - m12 * t2) * inv_det;
    d.w2 = (m11 * t2 - m12 * t1) * inv_det;
    d.z1 = e1;
    d.z2 = e2;
    d.b0 = KAPPA0 * ns;              /* Eqs. (47)-(49) */
    d.b1 = KAPPA1 * ns * nq;
    d.b2 = KAPPA2 * ns * nw;
    return d;
}

static void block(long lo, long hi, long n_traj, long n_steps, double dt, double *xa, const double *p, double tol2,
                  double *settle)
{
    double *const Q1 = xa, *const Q2 = xa + n_traj, *const W1 = xa + 2 * n_traj, *const W2 = xa + 3 * n_traj;
    double *const Z1 = xa + 4 * n_traj, *const Z2 = xa + 5 * n_traj;
    double *const B0 = xa + 6 * n_traj, *const B1 = xa + 7 * n_traj, *const B2 = xa + 8 * n_traj;
    const double h2 = dt / 2, h6 = dt / 6;
    arm_consts k;
    long j, kk;
    k.m22 = p[P_M2] * p[P_LC2] * p[P_LC2] + p[P_I2];
    k.a12 = p[P_M2] * p[P_L1] * p[P_LC2];
    k.b11 = p[P_M1] * p[P_LC1] * p[P_LC1] + p[P_I1] + p[P_M2] * (p[P_L1] * p[P_L1] + p[P_LC2] * p[P_LC2]) + p[P_I2];
    k.hk = -k.a12;
    k.g1k = (p[P_M1] * p[P_LC1] + p[P_M2] * p[P_L1]) * p[P_G];
    k.g2k = p[P_M2] * p[P_LC2] * p[P_G];
    k.fv1 = p[P_FV1];
    k.fv2 = p[P_FV2];
    k.d0 = p[P_D0];
    k.dq = p[P_DQ];
    k.dv = p[P_DV];
#pragma omp simd
    for (j = lo; j < hi; ++j)
        settle[j] = Q1[j] * Q1[j] + Q2[j] * Q2[j] + W1[j] * W1[j] + W2[j] * W2[j] < tol2 ? 0 : 1;
    for (kk = 0; kk < n_steps; ++kk) {
        const double t = (double)kk * dt;
        const time_terms t0 = at_time(t, p), tm = at_time(t + dt / 2, p), te = at_time(t + dt, p);
        const double mark = (double)(kk + 2);
#pragma omp simd
        for (j = lo; j < hi; ++j) {
            aug y, a, b, c, d;
            y.q1 = Q1[j]; y.q2 = Q2[j]; y.w1 = W1[j]; y.w2 = W2[j]; y.z1 = Z1[j]; y.z2 = Z2[j];
            y.b0 = B0[j]; y.b1 = B1[j]; y.b2 = B2[j];
            a = rhs(y, t0, &k);
            b = rhs(axpy(y, h2, a), tm, &k);
            c = rhs(axpy(y, h2, b), tm, &k);
            d = rhs(axpy(y, dt, c), te, &k);
            y = axpy(y, h6, rk4_sum(a, b, c, d));
            Q1[j] = y.q1; Q2[j] = y.q2; W1[j] = y.w1; W2[j] = y.w2; Z1[j] = y.z1; Z2[j] = y.z2;
            B0[j] = y.b0; B1[j] = y.b1; B2[j] = y.b2;
            settle[j] = y.q1 * y.q1 + y.q2 * y.q2 + y.w1 * y.w1 + y.w2 * y.w2 < tol2 ? settle[j] : mark;
        }
    }
}

/*
 * Integrate n_traj trajectories (a multiple of 16) over n_steps RK4 steps from t = 0.
 *   xa      9 x n_traj, component-major (q1, q2, q1', q2', z1, z2, b0_hat, b1_hat, b2_hat); in and out
 *   p       the 15 parameters of arm2, shared by the batch (plant and controller)
 *   settle  n_traj out: 1 + the last step index k with ||x(t_k)|| >= settle_tol (0 if none)
 *   block   trajectories per OpenMP task (a multiple of 16)
 */
void hwarm2_batch(long n_traj, long n_steps, double dt, double *xa, const double *p, double settle_tol,
                  double *settle, int n_threads, long block_size)
{
    const long n_blocks = (n_traj + block_size - 1) / block_size;
    const double tol2 = settle_tol * settle_tol;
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
