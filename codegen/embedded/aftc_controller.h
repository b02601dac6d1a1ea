/* aftc_controller.h -- the hps_aftc controller with statically sized work arrays.
 *
 * One call per sample, no heap, no CasADi runtime: the wrapper owns the
 * controller state (z, b0_hat, b1_hat), the gains, the plant parameters and
 * the work arrays of the generated function, all sized at compile time
 * (work sizes from the generated header's hps_aftc_step_SZ_* macros, vector
 * sizes from hps_aftc_config.h).
 *
 * Precision: by default it wraps the double-precision hps_aftc_step
 * (generated/hps_aftc/hps_aftc_step.c). Compile every file that includes this
 * header with -DHPS_AFTC_F32 to wrap the single-precision hps_aftc_step_f32
 * (hps_aftc_step_f32.c) instead; hps_aftc_real is then float. One program
 * uses one precision.
 *
 *     static hps_aftc_controller ctl;
 *     if (hps_aftc_controller_init(&ctl, 1e-3, NULL, NULL) != HPS_AFTC_CONTROLLER_OK) fault();
 *     every Ts:  read x; hps_aftc_controller_step(&ctl, t, x, &u, &s); write u;
 */
#ifndef HPS_AFTC_CONTROLLER_H
#define HPS_AFTC_CONTROLLER_H

#ifdef HPS_AFTC_F32
#include "hps_aftc_step_f32.h"
#define HPS_AFTC_GENERATED(suffix) hps_aftc_step_f32##suffix
#ifndef hps_aftc_step_f32_SZ_W
#error "hps_aftc_step_f32.h defines no hps_aftc_step_f32_SZ_* work sizes; regenerate it with the CasADi version the project pins"
#endif
#else
#include "hps_aftc_step.h"
#define HPS_AFTC_GENERATED(suffix) hps_aftc_step##suffix
#ifndef hps_aftc_step_SZ_W
#error "hps_aftc_step.h defines no hps_aftc_step_SZ_* work sizes; regenerate it with the CasADi version the project pins"
#endif
#endif
#include "hps_aftc_config.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The generated controller's real type: double, or float under HPS_AFTC_F32. */
#ifdef HPS_AFTC_F32
typedef float hps_aftc_real;
#else
typedef double hps_aftc_real;
#endif

/* C99 has no zero-length arrays; a generated function may need no iw or w. */
#define HPS_AFTC_ATLEAST1(n) ((n) > 0 ? (n) : 1)
#define HPS_AFTC_SZ_ARG HPS_AFTC_GENERATED(_SZ_ARG)
#define HPS_AFTC_SZ_RES HPS_AFTC_GENERATED(_SZ_RES)
#define HPS_AFTC_SZ_IW HPS_AFTC_GENERATED(_SZ_IW)
#define HPS_AFTC_SZ_W HPS_AFTC_GENERATED(_SZ_W)

/* Return codes */
#define HPS_AFTC_CONTROLLER_OK 0
#define HPS_AFTC_CONTROLLER_E_ARG (-1)   /* NULL controller/input, or Ts not > 0 */
#define HPS_AFTC_CONTROLLER_E_SIZE (-2)  /* generated work or vector sizes exceed the arrays here */
#define HPS_AFTC_CONTROLLER_E_NAME (-3)  /* generated inputs/outputs are not the ones configured */
#define HPS_AFTC_CONTROLLER_E_EVAL (-4)  /* the generated function reported a failure */

/* Everything the controller needs between samples. Allocate it statically
 * (or on a stack that lives as long as the control loop); it holds no
 * pointers between calls, so it may be copied. Read xc for telemetry; write
 * k or p between samples to retune (same layout as at init). */
typedef struct hps_aftc_controller {
    hps_aftc_real xc[HPS_AFTC_NXC];       /* z, b0_hat, b1_hat before the next sample */
    hps_aftc_real k[HPS_AFTC_NK];         /* gains, see hps_aftc_config.h */
    hps_aftc_real p[HPS_AFTC_NP];         /* plant parameters (the controller's f, g) */
    hps_aftc_real ts;                     /* sample period, s */
    /* private: */
    hps_aftc_real xc_next[HPS_AFTC_NXC];
    const hps_aftc_real *arg[HPS_AFTC_ATLEAST1(HPS_AFTC_SZ_ARG)];
    hps_aftc_real *res[HPS_AFTC_ATLEAST1(HPS_AFTC_SZ_RES)];
    casadi_int iw[HPS_AFTC_ATLEAST1(HPS_AFTC_SZ_IW)];
    hps_aftc_real w[HPS_AFTC_ATLEAST1(HPS_AFTC_SZ_W)];
    int mem;
} hps_aftc_controller;

/* Check the generated code against the configured sizes and names, then set
 * the gains k (NULL: the paper's, HPS_AFTC_K_PAPER), the parameters p (NULL:
 * HPS_AFTC_P_NOMINAL), the sample period ts and the initial controller state
 * HPS_AFTC_XC0. Returns HPS_AFTC_CONTROLLER_OK or a negative code. */
int hps_aftc_controller_init(hps_aftc_controller *c, hps_aftc_real ts,
                             const hps_aftc_real *k, const hps_aftc_real *p);

/* Restart from HPS_AFTC_XC0 (z = 0, estimates at their initial values). */
void hps_aftc_controller_reset(hps_aftc_controller *c);

/* One sample at time t with the measured state x = (x1, x2): writes the
 * control input u (HPS_AFTC_NU values, apply it until the next sample) and,
 * if s is not NULL, the sliding variable; then advances the controller state.
 * On failure the state is left unchanged. */
int hps_aftc_controller_step(hps_aftc_controller *c, hps_aftc_real t, const hps_aftc_real *x,
                             hps_aftc_real *u, hps_aftc_real *s);

/* Release what init acquired from the generated code (nothing for this model,
 * but the generated interface asks for it). */
void hps_aftc_controller_release(hps_aftc_controller *c);

/* Text for a return code, for logs. */
const char *hps_aftc_controller_strerror(int code);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* HPS_AFTC_CONTROLLER_H */
