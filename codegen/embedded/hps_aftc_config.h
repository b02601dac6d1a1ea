/* hps_aftc_config.h -- compile-time sizes of hps_aftc_step and the paper's values.
 * Written by aftc 0.1.0 (python -m codegen.embedded --write-config) from the
 * symbolic model; content hash fe9040ba619745c0. Do not edit: the tests regenerate it and
 * fail on any difference. */
#ifndef HPS_AFTC_CONFIG_H
#define HPS_AFTC_CONFIG_H

#define HPS_AFTC_STEP_N_IN 6
#define HPS_AFTC_STEP_IN_X 0
#define HPS_AFTC_STEP_IN_T 1
#define HPS_AFTC_STEP_IN_XC 2
#define HPS_AFTC_STEP_IN_TS 3
#define HPS_AFTC_STEP_IN_K 4
#define HPS_AFTC_STEP_IN_P 5
#define HPS_AFTC_STEP_N_OUT 3
#define HPS_AFTC_STEP_OUT_U 0
#define HPS_AFTC_STEP_OUT_S 1
#define HPS_AFTC_STEP_OUT_XC_NEXT 2

/* Names the generated function must report (checked at init) */
#define HPS_AFTC_STEP_NAMES_IN {"x", "t", "xc", "Ts", "k", "p"}
#define HPS_AFTC_STEP_NAMES_OUT {"u", "s", "xc_next"}

/* Dimensions (every input and output is a dense column) */
#define HPS_AFTC_NX 2   /* x: measured plant state x1, x2 */
#define HPS_AFTC_NXC 3  /* xc: controller state z, b0_hat, b1_hat */
#define HPS_AFTC_NK 8   /* k: gains k1, k2, k3, k4, eta, kappa0, kappa1, rho */
#define HPS_AFTC_NP 9   /* p: plant parameters a, b, q, h, w, d_x2, d_w1, d_0, d_w0 */
#define HPS_AFTC_NU 1   /* u: control input */
#define HPS_AFTC_NS 1   /* s: sliding variable */

/* The paper's example: gains, nominal parameters, initial states */
#define HPS_AFTC_K_PAPER {5.0, 10.0, 10.0, 5.0, 15.0, 1.0, 0.05, 0.01}
#define HPS_AFTC_P_NOMINAL {1.3333333333333333, 3.776, 4.6e-06, 11.333333333333334, 1.8, 0.2, 3.0, 0.1, 2.0}
#define HPS_AFTC_XC0 {0.0, 0.0, 0.0}
#define HPS_AFTC_X0 {-2.0, 1.0}

/* Positions in p, for C code that simulates the plant */
#define HPS_P_A 0
#define HPS_P_B 1
#define HPS_P_Q 2
#define HPS_P_H 3
#define HPS_P_W 4
#define HPS_P_D_X2 5
#define HPS_P_D_W1 6
#define HPS_P_D_0 7
#define HPS_P_D_W0 8

#endif /* HPS_AFTC_CONFIG_H */
