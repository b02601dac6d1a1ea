/* fuzz_controller.c -- a libFuzzer target over a model's firmware wrapper and generated controller step.
 *
 * Model-independent: compile with clang -fsanitize=fuzzer,address,undefined -DAFTC_MODEL=<m>
 * -DAFTC_MODEL_UPPER=<M> (and -D<M>_F32 for single precision) with the model folder's <m>_controller.c
 * and <m>_step.c. (Any C99 compiler builds it too, with a main that calls LLVMFuzzerTestOneInput.)
 *
 * The input bytes are read as doubles after a flag byte: the sample period, then (as the flags say)
 * NP parameters for init, NK new gains, NX + NXC new limits, then samples of (t, x) -- and r, the
 * reference of the sample, for a tracking model (-DAFTC_NR=<3n>); any bit pattern is allowed (NaN,
 * inf, subnormals, 1e308). Every call is checked against the wrapper's contract, and a violation aborts
 * (__builtin_trap), which libFuzzer reports with the input that caused it:
 *   - init returns OK or E_ARG, and OK only for parameters within the plant's declared bounds;
 *   - set_gains and set_limits return OK or E_ARG; set_limits E_ARG exactly when a limit is not
 *     finite and > 0; after E_ARG nothing changed;
 *   - step returns OK, CAPPED, E_INPUT, E_IMPLAUSIBLE or E_RANGE (never another code);
 *     E_IMPLAUSIBLE exactly when every input is finite and some |x_i| > x_max[i], and it is counted;
 *   - after OK or CAPPED: the output is finite and equals the held output, every |xc_i| <= xc_max[i],
 *     and CAPPED exactly when some |xc_i| is at its cap;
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

#ifndef AFTC_MODEL_UPPER
#error "compile with -DAFTC_MODEL_UPPER=<MODEL NAME IN CAPITALS>"
#endif
#define AFTC_UP(suffix) AFTC_CAT(AFTC_MODEL_UPPER, suffix)

#ifndef AFTC_NR
#define AFTC_NR 0
#endif

typedef AFTC_FN(_real) real;
typedef AFTC_FN(_controller) controller;

#define OK 0
#define CAPPED 1
#define E_ARG (-1)
#define E_INPUT (-5)
#define E_RANGE (-6)
#define E_IMPLAUSIBLE (-7)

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

/* flags: 1 a lower bound, 2 an upper bound, 4 the ends excluded (see <m>_config.h) */
static int within(real v, real lo, real hi, unsigned char flags)
{
    const int open = (flags & 4) != 0;
    if ((flags & 1) && !(open ? v > lo : v >= lo)) return 0;
    if ((flags & 2) && !(open ? v < hi : v <= hi)) return 0;
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static controller c;
    static const real p_low[] = AFTC_UP(_P_LOW), p_high[] = AFTC_UP(_P_HIGH);
    static const unsigned char p_bounds[] = AFTC_UP(_P_BOUNDS);
    const size_t nxc = AFTC_UP(_NXC), nu = sizeof c.u_held / sizeof c.u_held[0];
    const size_t nk = sizeof c.k / sizeof c.k[0], np = sizeof c.p / sizeof c.p[0];
    const size_t nxs = sizeof c.x_max / sizeof c.x_max[0];
    double ts_raw;
    int rc;
    size_t i;
    uint8_t flags = 0;

    if (size < 1) return 0;
    flags = data[0];
    ++data;
    --size;
    ts_raw = take(&data, &size);
    if (flags & 4) {
        /* parameters from the input: init must refuse every one outside the plant's bounds */
        real p[sizeof c.p / sizeof c.p[0]];
        int inside = 1;
        for (i = 0; i < np; ++i) {
            p[i] = (real)take(&data, &size);
            if (!finite(p[i]) || !within(p[i], p_low[i], p_high[i], p_bounds[i])) inside = 0;
        }
        rc = AFTC_FN(_controller_init)(&c, (real)1e-3, NULL, p);
        CHECK(rc == OK || rc == E_ARG);
        CHECK(rc == OK ? inside : !inside);
        if (rc != OK) return 0;
    } else {
        /* half of the inputs get a valid period, so that the steps are reached */
        rc = AFTC_FN(_controller_init)(&c, (flags & 1) ? (real)ts_raw : (real)1e-3, NULL, NULL);
        CHECK(rc == OK || rc == E_ARG);
        if (rc != OK) return 0;
    }
    if (flags & 8) {
        /* new limits from the input, each scaled down (a sample is then often implausible) */
        real x_max[sizeof c.x_max / sizeof c.x_max[0]], xc_max[sizeof c.xc_max / sizeof c.xc_max[0]];
        real x_before[sizeof x_max / sizeof x_max[0]], xc_cap_before[sizeof xc_max / sizeof xc_max[0]];
        int ok = 1;
        for (i = 0; i < nxs; ++i) {
            x_max[i] = (real)take(&data, &size);
            if (!finite(x_max[i]) || !(x_max[i] > 0)) ok = 0;
        }
        for (i = 0; i < sizeof xc_max / sizeof xc_max[0]; ++i) xc_max[i] = c.xc_max[i];
        for (i = 0; i < nxc; ++i) {
            xc_max[i] = (real)take(&data, &size);
            if (!finite(xc_max[i]) || !(xc_max[i] > 0)) ok = 0;
        }
        memcpy(x_before, c.x_max, sizeof x_before);
        memcpy(xc_cap_before, c.xc_max, sizeof xc_cap_before);
        rc = AFTC_FN(_controller_set_limits)(&c, x_max, xc_max);
        CHECK(rc == OK || rc == E_ARG);
        CHECK(rc == OK ? ok : !ok);
        if (rc != OK) {
            CHECK(memcmp(x_before, c.x_max, sizeof x_before) == 0);
            CHECK(memcmp(xc_cap_before, c.xc_max, sizeof xc_cap_before) == 0);
        }
    }
    if (flags & 2) {
        real k[sizeof c.k / sizeof c.k[0]], k_before[sizeof c.k / sizeof c.k[0]];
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
        int all_finite, implausible = 0;
        unsigned long n_implausible = c.n_implausible;
        for (i = 0; i < nx; ++i) x[i] = (real)take(&data, &size);
#if AFTC_NR > 0
        real r[AFTC_NR];
        for (i = 0; i < AFTC_NR; ++i) r[i] = (real)take(&data, &size);
#endif
        all_finite = finite(t);
        for (i = 0; i < nx; ++i) all_finite = all_finite && finite(x[i]);
#if AFTC_NR > 0
        for (i = 0; i < AFTC_NR; ++i) all_finite = all_finite && finite(r[i]);
#endif
        for (i = 0; i < nx; ++i)
            if (finite(x[i]) && (x[i] > c.x_max[i] || -x[i] > c.x_max[i])) implausible = 1;
        memcpy(held, c.u_held, sizeof held);
        memcpy(xc, c.xc, sizeof xc);
#if AFTC_NR > 0
        rc = AFTC_FN(_controller_step)(&c, t, x, r, u, s);
#else
        rc = AFTC_FN(_controller_step)(&c, t, x, u, s);
#endif
        CHECK(rc == OK || rc == CAPPED || rc == E_INPUT || rc == E_IMPLAUSIBLE || rc == E_RANGE);
        CHECK((rc == E_INPUT) == !all_finite);
        CHECK((rc == E_IMPLAUSIBLE) == (all_finite && implausible));
        CHECK(c.n_implausible == n_implausible + (rc == E_IMPLAUSIBLE));
        if (rc == OK || rc == CAPPED) {
            int at_cap = 0;
            for (i = 0; i < nu; ++i) CHECK(finite(u[i]) && u[i] == c.u_held[i]);
            for (i = 0; i < nxc; ++i) {
                CHECK(finite(c.xc[i]) && c.xc[i] <= c.xc_max[i] && -c.xc[i] <= c.xc_max[i]);
                if (c.xc[i] == c.xc_max[i] || -c.xc[i] == c.xc_max[i]) at_cap = 1;
            }
            CHECK((rc == CAPPED) == at_cap);
        } else {
            CHECK(memcmp(u, held, sizeof held) == 0);
            CHECK(memcmp(xc, c.xc, sizeof xc) == 0);
            CHECK(memcmp(held, c.u_held, sizeof held) == 0);
        }
    }
    AFTC_FN(_controller_release)(&c);
    return 0;
}
