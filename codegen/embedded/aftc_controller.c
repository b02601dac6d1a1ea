/* aftc_controller.c -- static-work wrapper of the generated hps_aftc controller step.
 *
 * Uses only the generated code's public interface: the function itself, its
 * _work, _n_in/_n_out, _name_in/_name_out, _sparsity_in/_sparsity_out,
 * _incref/_decref and _checkout/_release. See aftc_controller.h.
 */
#include "aftc_controller.h"

#include <stddef.h>
#include <string.h>

#define GEN HPS_AFTC_GENERATED

/* Compile-time checks (a negative array size stops the build): the wrapper
 * stores one pointer per input and output. */
typedef char hps_aftc_check_sz_arg[HPS_AFTC_SZ_ARG >= HPS_AFTC_STEP_N_IN ? 1 : -1];
typedef char hps_aftc_check_sz_res[HPS_AFTC_SZ_RES >= HPS_AFTC_STEP_N_OUT ? 1 : -1];

static const hps_aftc_real k_paper[HPS_AFTC_NK] = HPS_AFTC_K_PAPER;
static const hps_aftc_real p_nominal[HPS_AFTC_NP] = HPS_AFTC_P_NOMINAL;
static const hps_aftc_real xc0[HPS_AFTC_NXC] = HPS_AFTC_XC0;

/* A CasADi sparsity pattern is {nrow, ncol, colind[ncol+1], row[nnz]}, or
 * {nrow, ncol, 1} when dense. The wrapper passes plain arrays, so every input
 * and output must be a dense column of the configured length. */
static int is_dense_column(const casadi_int *sp, casadi_int n)
{
    if (sp == NULL || sp[0] != n || sp[1] != 1) return 0;
    return sp[2] == 1 || sp[3] == n;   /* dense flag, or colind = {0, n} */
}

static int check_generated(void)
{
    static const char *const names_in[HPS_AFTC_STEP_N_IN] = HPS_AFTC_STEP_NAMES_IN;
    static const char *const names_out[HPS_AFTC_STEP_N_OUT] = HPS_AFTC_STEP_NAMES_OUT;
    static const casadi_int dims_in[HPS_AFTC_STEP_N_IN] = {
        [HPS_AFTC_STEP_IN_X] = HPS_AFTC_NX, [HPS_AFTC_STEP_IN_T] = 1, [HPS_AFTC_STEP_IN_XC] = HPS_AFTC_NXC,
        [HPS_AFTC_STEP_IN_TS] = 1, [HPS_AFTC_STEP_IN_K] = HPS_AFTC_NK, [HPS_AFTC_STEP_IN_P] = HPS_AFTC_NP};
    static const casadi_int dims_out[HPS_AFTC_STEP_N_OUT] = {
        [HPS_AFTC_STEP_OUT_U] = HPS_AFTC_NU, [HPS_AFTC_STEP_OUT_S] = HPS_AFTC_NS,
        [HPS_AFTC_STEP_OUT_XC_NEXT] = HPS_AFTC_NXC};
    casadi_int sz_arg, sz_res, sz_iw, sz_w, i;

    if (GEN(_work)(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0) return HPS_AFTC_CONTROLLER_E_EVAL;
    /* The arrays were sized from the generated header's macros; this catches a
     * header and a source that come from different generations. */
    if (sz_arg > HPS_AFTC_SZ_ARG || sz_res > HPS_AFTC_SZ_RES || sz_iw > HPS_AFTC_SZ_IW || sz_w > HPS_AFTC_SZ_W)
        return HPS_AFTC_CONTROLLER_E_SIZE;
    if (GEN(_n_in)() != HPS_AFTC_STEP_N_IN || GEN(_n_out)() != HPS_AFTC_STEP_N_OUT)
        return HPS_AFTC_CONTROLLER_E_NAME;
    for (i = 0; i < HPS_AFTC_STEP_N_IN; ++i) {
        const char *name = GEN(_name_in)(i);
        if (name == NULL || strcmp(name, names_in[i]) != 0) return HPS_AFTC_CONTROLLER_E_NAME;
        if (!is_dense_column(GEN(_sparsity_in)(i), dims_in[i])) return HPS_AFTC_CONTROLLER_E_SIZE;
    }
    for (i = 0; i < HPS_AFTC_STEP_N_OUT; ++i) {
        const char *name = GEN(_name_out)(i);
        if (name == NULL || strcmp(name, names_out[i]) != 0) return HPS_AFTC_CONTROLLER_E_NAME;
        if (!is_dense_column(GEN(_sparsity_out)(i), dims_out[i])) return HPS_AFTC_CONTROLLER_E_SIZE;
    }
    return HPS_AFTC_CONTROLLER_OK;
}

int hps_aftc_controller_init(hps_aftc_controller *c, hps_aftc_real ts,
                             const hps_aftc_real *k, const hps_aftc_real *p)
{
    int rc;
    if (c == NULL || !(ts > 0)) return HPS_AFTC_CONTROLLER_E_ARG;   /* !(>) also rejects NaN */
    rc = check_generated();
    if (rc != HPS_AFTC_CONTROLLER_OK) return rc;
    memset(c, 0, sizeof *c);
    memcpy(c->k, k != NULL ? k : k_paper, sizeof c->k);
    memcpy(c->p, p != NULL ? p : p_nominal, sizeof c->p);
    c->ts = ts;
    hps_aftc_controller_reset(c);
    GEN(_incref)();
    c->mem = GEN(_checkout)();
    return c->mem < 0 ? HPS_AFTC_CONTROLLER_E_EVAL : HPS_AFTC_CONTROLLER_OK;
}

void hps_aftc_controller_reset(hps_aftc_controller *c)
{
    if (c != NULL) memcpy(c->xc, xc0, sizeof c->xc);
}

int hps_aftc_controller_step(hps_aftc_controller *c, hps_aftc_real t, const hps_aftc_real *x,
                             hps_aftc_real *u, hps_aftc_real *s)
{
    hps_aftc_real s_local[HPS_AFTC_NS];
    if (c == NULL || x == NULL || u == NULL) return HPS_AFTC_CONTROLLER_E_ARG;
    /* Pointers are set on every call, so the struct holds none between calls. */
    c->arg[HPS_AFTC_STEP_IN_X] = x;
    c->arg[HPS_AFTC_STEP_IN_T] = &t;
    c->arg[HPS_AFTC_STEP_IN_XC] = c->xc;
    c->arg[HPS_AFTC_STEP_IN_TS] = &c->ts;
    c->arg[HPS_AFTC_STEP_IN_K] = c->k;
    c->arg[HPS_AFTC_STEP_IN_P] = c->p;
    c->res[HPS_AFTC_STEP_OUT_U] = u;
    c->res[HPS_AFTC_STEP_OUT_S] = s != NULL ? s : s_local;
    c->res[HPS_AFTC_STEP_OUT_XC_NEXT] = c->xc_next;   /* not xc: outputs must not alias inputs */
    if (GEN()(c->arg, c->res, c->iw, c->w, c->mem) != 0) return HPS_AFTC_CONTROLLER_E_EVAL;
    memcpy(c->xc, c->xc_next, sizeof c->xc);
    return HPS_AFTC_CONTROLLER_OK;
}

void hps_aftc_controller_release(hps_aftc_controller *c)
{
    if (c == NULL) return;
    GEN(_release)(c->mem);
    GEN(_decref)();
}

const char *hps_aftc_controller_strerror(int code)
{
    switch (code) {
    case HPS_AFTC_CONTROLLER_OK: return "ok";
    case HPS_AFTC_CONTROLLER_E_ARG: return "invalid argument (NULL pointer, or Ts not > 0)";
    case HPS_AFTC_CONTROLLER_E_SIZE: return "generated code needs larger arrays than hps_aftc_config.h gives";
    case HPS_AFTC_CONTROLLER_E_NAME: return "generated inputs/outputs differ from hps_aftc_config.h";
    case HPS_AFTC_CONTROLLER_E_EVAL: return "generated function failed";
    default: return "unknown return code";
    }
}
