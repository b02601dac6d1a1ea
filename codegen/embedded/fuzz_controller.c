/* fuzz_controller.c -- a libFuzzer target over a model's firmware wrapper and generated controller step.
 *
 * Model-independent: compile with clang -fsanitize=fuzzer,address,undefined -DAFTC_MODEL=<m>
 * (and -D<M>_F32 for single precision) with the model folder's <m>_controller.c and <m>_step.c.
 *
 * The input bytes are read as doubles: the first gives the sample period, the next NK (when a flag
 * byte says so) new gains, then samples of (t, x) -- and r, the reference of the sample, for a
 * tracking model (-DAFTC_NR=<3n>) -- follow; any bit pattern is allowed (NaN, inf, subnormals, 1e308). Every call is checked against the wrapper's contract, and a violation aborts
 * (__builtin_trap), which libFuzzer reports with the input that caused it:
 *   - init and set_gains return OK or E_ARG;
 *   - step returns OK, E_INPUT or E_RANGE (never another code);
 *   - after OK: the output is finite, equals the held output, and the controller state is finite;
 *   - after a refusal: the output is the output held before, and the controller state is unchanged.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifndef AFTC_MODEL
#error "compile with -DAFTC_MODEL=<model name>"
#endif
#define AFTC_STR_(x) #x
#define AFTC_STR(x) AFTC_STR_(x)
#define AFTC_CAT_(a, b) a##b
#define AFTC_CAT(a, b) AFTC_CAT_(a, b)
#define AFTC_FN(suffix) AFTC_CAT(AFTC_MODEL, suffix)
#define AFTC_HEADER(suffix) AFTC_STR(AFTC_CAT(AFTC_MODEL, suffix))

#include AFTC_HEADER(_controller.h)

#ifndef AFTC_NR
#define AFTC_NR 0
#endif

typedef AFTC_FN(_real) real;
typedef AFTC_FN(_controller) controller;

#define OK 0
#define E_ARG (-1)
#define E_INPUT (-5)
#define E_RANGE (-6)

static int finite(real v)
{
    const real d = v - v;
    return d == d;
}

static double take(const uint8_t **data, size_t *size)
{
    double v = 0;
    if (*size >= sizeof v) {
        memcpy(&v, *data, sizeof v);
        *data += sizeof v;
        *size -= sizeof v;
    } else {
        *size = 0;
    }
    return v;
}

#define CHECK(cond) \
    do { \
        if (!(cond)) __builtin_trap(); \
    } while (0)

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static controller c;
    const size_t nxc = sizeof c.xc / sizeof c.xc[0], nu = sizeof c.u_held / sizeof c.u_held[0];
    const size_t nk = sizeof c.k / sizeof c.k[0];
    double ts_raw;
    int rc;
    uint8_t flags = 0;

    if (size < 1) return 0;
    flags = data[0];
    ++data;
    --size;
    ts_raw = take(&data, &size);
    /* half of the inputs get a valid period, so that the steps are reached */
    rc = AFTC_FN(_controller_init)(&c, (flags & 1) ? (real)ts_raw : (real)1e-3, NULL, NULL);
    CHECK(rc == OK || rc == E_ARG);
    if (rc != OK) return 0;
    if (flags & 2) {
        real k[sizeof c.k / sizeof c.k[0]], k_before[sizeof c.k / sizeof c.k[0]];
        size_t i;
        for (i = 0; i < nk; ++i) k[i] = (real)take(&data, &size);
        memcpy(k_before, c.k, sizeof k_before);
        rc = AFTC_FN(_controller_set_gains)(&c, k);
        CHECK(rc == OK || rc == E_ARG);
        if (rc != OK) CHECK(memcmp(k_before, c.k, sizeof k_before) == 0);
    }
    while (size > 0) {
        real x[2 * (sizeof c.u_held / sizeof c.u_held[0])];      /* X1, X2: n each, n = the inputs */
        real u[sizeof c.u_held / sizeof c.u_held[0]], s[sizeof c.u_held / sizeof c.u_held[0]];
        real held[sizeof c.u_held / sizeof c.u_held[0]], xc[sizeof c.xc / sizeof c.xc[0]];
        const size_t nx = 2 * nu;
        real t = (real)take(&data, &size);
        size_t i;
        for (i = 0; i < nx; ++i) x[i] = (real)take(&data, &size);
#if AFTC_NR > 0
        real r[AFTC_NR];
        for (i = 0; i < AFTC_NR; ++i) r[i] = (real)take(&data, &size);
#endif
        memcpy(held, c.u_held, sizeof held);
        memcpy(xc, c.xc, sizeof xc);
#if AFTC_NR > 0
        rc = AFTC_FN(_controller_step)(&c, t, x, r, u, s);
#else
        rc = AFTC_FN(_controller_step)(&c, t, x, u, s);
#endif
        CHECK(rc == OK || rc == E_INPUT || rc == E_RANGE);
        if (rc == OK) {
            for (i = 0; i < nu; ++i) CHECK(finite(u[i]) && u[i] == c.u_held[i]);
            for (i = 0; i < nxc; ++i) CHECK(finite(c.xc[i]));
        } else {
            CHECK(memcmp(u, held, sizeof held) == 0);
            CHECK(memcmp(xc, c.xc, sizeof xc) == 0);
            CHECK(memcmp(held, c.u_held, sizeof held) == 0);
        }
    }
    AFTC_FN(_controller_release)(&c);
    return 0;
}
