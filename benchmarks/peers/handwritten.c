/*
 * The paper's closed loop written by hand in plain C: one trajectory after
 * another, classical RK4 with the controller re-evaluated in every stage.
 *
 * Plant, Eq. (50) (chaotic horizontal platform system) with the disturbance
 * d = d_x2 sin(d_w1 t) x2 + d_0 cos(d_w0 t);
 * surface, Eq. (16): s = x2 + z, z' = k1 x1^[1/2] + k2 x2^[2/3] + k3 x1 + k4 x1^3;
 * control, Eq. (29) with g = 1: u = -[f + z' + eta s + (b0h + b1h ||x||) sign(s)];
 * adaptation, Eqs. (30)-(31) with ||x|| restored: b0h' = kappa0 |s|,
 * b1h' = kappa1 |s| ||x||.
 *
 * The floating-point operations follow the order of the symbolic model's
 * expression graph (for example f = q cos(x1) sin(x1) - (a x2 + b sin(x1)) +
 * h cos(w t)), so with the same libm the results agree with the symbolic RK4
 * bit for bit; the sign law amplifies any difference in the last bit. Defining
 * HANDWRITTEN_CBRT replaces pow(|x|, 2/3) by cbrt(x*x), the cheaper exact form,
 * which changes results by rounding only.
 *
 * The plant parameters are a run-time array, as in the generated code; the
 * gains are the paper's constants, as in the generated code.
 */
#include <math.h>

/* Order of the plant parameters (the plant's param_names). */
enum { P_A, P_B, P_Q, P_H, P_W, P_DX2, P_DW1, P_D0, P_DW0, N_PARAMS };
enum { NXA = 5 };

/* Section 4 gains: k1..k4, eta, kappa0, kappa1 (printed "alpha1 = 0.05"). */
static const double K1 = 5.0, K2 = 10.0, K3 = 10.0, K4 = 5.0;
static const double ETA = 15.0, KAPPA0 = 1.0, KAPPA1 = 0.05;

static double sgn(double x) { return x < 0 ? -1.0 : (x > 0 ? 1.0 : 0.0); }

/* x^[1/2] of Eq. (6); alpha1 = 1/2. */
static double spow_half(double x) { return x == 0 ? 0.0 : sgn(x) * sqrt(fabs(x)); }

/* x^[2/3] of Eq. (6); alpha2 = 2 alpha1 / (1 + alpha1) = 2/3. */
static double spow_two_thirds(double x)
{
#ifdef HANDWRITTEN_CBRT
    return x == 0 ? 0.0 : sgn(x) * cbrt(x * x);
#else
    return x == 0 ? 0.0 : sgn(x) * pow(fabs(x), 2.0 / 3.0);
#endif
}

static void rhs(double t, const double *xa, const double *p, double *dx)
{
    const double x1 = xa[0], x2 = xa[1], z = xa[2], b0 = xa[3], b1 = xa[4];
    const double sx1 = sin(x1);
    /* Eq. (50): the dynamics known to the controller, and the disturbance. */
    const double f = p[P_Q] * cos(x1) * sx1 - (p[P_A] * x2 + p[P_B] * sx1) + p[P_H] * cos(p[P_W] * t);
    const double d = p[P_DX2] * sin(p[P_DW1] * t) * x2 + p[P_D0] * cos(p[P_DW0] * t);
    /* Eq. (16): integrand of z and the sliding variable. */
    const double zdot = K1 * spow_half(x1) + K2 * spow_two_thirds(x2) + K3 * x1 + K4 * (x1 * (x1 * x1));
    const double s = x2 + z;
    const double xnorm = sqrt(x1 * x1 + x2 * x2);
    /* Eq. (29), g = 1: u = -bracket. */
    const double bracket = f + zdot + ETA * s + (b0 + b1 * xnorm) * sgn(s);
    dx[0] = x2;
    dx[1] = (f + d) - bracket;
    dx[2] = zdot;
    dx[3] = KAPPA0 * fabs(s);           /* Eq. (30) */
    dx[4] = KAPPA1 * fabs(s) * xnorm;   /* Eq. (31) */
}

static void rk4_step(double t, double dt, double *x, const double *p)
{
    double k1[NXA], k2[NXA], k3[NXA], k4[NXA], xs[NXA];
    const double h2 = dt / 2, h6 = dt / 6;
    int i;
    rhs(t, x, p, k1);
    for (i = 0; i < NXA; ++i) xs[i] = x[i] + h2 * k1[i];
    rhs(t + h2, xs, p, k2);
    for (i = 0; i < NXA; ++i) xs[i] = x[i] + h2 * k2[i];
    rhs(t + h2, xs, p, k3);
    for (i = 0; i < NXA; ++i) xs[i] = x[i] + dt * k3[i];
    rhs(t + dt, xs, p, k4);
    for (i = 0; i < NXA; ++i) x[i] = x[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

/*
 * Simulate n_traj trajectories of n_steps RK4 steps from t = 0, t_k = k dt.
 *
 * x0: n_traj x 2 (x1, x2), row-major; z(0) and both estimates start at 0.
 * p: n_traj x N_PARAMS, row-major, or one row shared by all when p_stride = 0.
 * xa_final: n_traj x 5 (x1, x2, z, b0_hat, b1_hat), row-major.
 * settle: n_traj; the first time after which ||x|| < settle_tol holds to the
 * end, NaN where ||x|| >= settle_tol at the last step.
 */
void handwritten_batch(long n_traj, long n_steps, double dt, const double *x0, const double *p,
                       long p_stride, double settle_tol, double *xa_final, double *settle)
{
    const double tol2 = settle_tol * settle_tol;
    long j, k;
    int i;
    for (j = 0; j < n_traj; ++j) {
        const double *pj = p + j * p_stride;
        double x[NXA] = {0};
        long last_out;
        x[0] = x0[2 * j];
        x[1] = x0[2 * j + 1];
        last_out = (x[0] * x[0] + x[1] * x[1] >= tol2) ? 0 : -1;
        for (k = 0; k < n_steps; ++k) {
            rk4_step((double)k * dt, dt, x, pj);
            if (x[0] * x[0] + x[1] * x[1] >= tol2) last_out = k + 1;
        }
        for (i = 0; i < NXA; ++i) xa_final[NXA * j + i] = x[i];
        settle[j] = (last_out == n_steps) ? NAN : (double)(last_out + 1) * dt;
    }
}
