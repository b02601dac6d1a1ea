"""Property-based tests of the generated firmware wrapper: every finite sample equals the symbolic step, every
bad sample is refused as documented.

The wrapper (``<m>_controller.c``) and the generated step (``<m>_step.c`` or
``_f32``) of the committed model folders are compiled with a small C shim into
a shared library; hypothesis draws measurements, times, controller states,
sample periods and gains. The reference is the symbolic controller step
evaluated by CasADi (``cl.controller_step_function()``), and, for refused
samples, a twin controller that never saw the bad sample. The plausibility
limits (``|x_i| <= X_MAX_i``, the caps ``B_HAT_MAX_i`` of the estimates, the
plant's parameter bounds at init) are checked against the rule they are
documented by, recomputed here from the plant's box and declared bounds; the
libFuzzer contract (``fuzz_controller.c``) runs on a few thousand drawn inputs
with any C compiler, and fails on wrappers with a limit taken out.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import aftc_sym as A  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")

OK, CAPPED, E_ARG, E_INPUT, E_RANGE, E_IMPLAUSIBLE = 0, 1, -1, -5, -6, -7

SHIM = r"""
#include <string.h>
#include "{m}_controller.h"
#define N {M}_ATLEAST1
static {m}_controller ctl;
int shim_sizes(int *out) {{ out[0] = {M}_NX; out[1] = {M}_NXC; out[2] = {M}_NK; out[3] = {M}_NP; out[4] = {M}_NU;
    return (int)sizeof(ctl); }}
int shim_init(double ts, const double *k, const double *p)
{{
    {m}_real kr[N({M}_NK)], pr[{M}_NP];
    int i;
    for (i = 0; i < {M}_NK; ++i) kr[i] = k ? ({m}_real)k[i] : 0;
    for (i = 0; i < {M}_NP; ++i) pr[i] = p ? ({m}_real)p[i] : 0;
    return {m}_controller_init(&ctl, ({m}_real)ts, k ? kr : NULL, p ? pr : NULL);
}}
void shim_set_xc(const double *xc) {{ int i; for (i = 0; i < {M}_NXC; ++i) ctl.xc[i] = ({m}_real)xc[i]; }}
void shim_get(double *xc, double *u_held)
{{
    int i;
    for (i = 0; i < {M}_NXC; ++i) xc[i] = (double)ctl.xc[i];
    for (i = 0; i < {M}_NU; ++i) u_held[i] = (double)ctl.u_held[i];
}}
void shim_set_held(const double *u) {{ int i; for (i = 0; i < {M}_NU; ++i) ctl.u_held[i] = ({m}_real)u[i]; }}
int shim_set_limits(const double *x_max, const double *xc_max)
{{
    {m}_real xr[{M}_NX], cr[N({M}_NXC)];
    int i;
    for (i = 0; i < {M}_NX; ++i) xr[i] = x_max ? ({m}_real)x_max[i] : 0;
    for (i = 0; i < {M}_NXC; ++i) cr[i] = xc_max ? ({m}_real)xc_max[i] : 0;
    return {m}_controller_set_limits(&ctl, x_max ? xr : NULL, xc_max ? cr : NULL);
}}
void shim_limits(double *x_max, double *xc_max, unsigned long *counts)
{{
    int i;
    for (i = 0; i < {M}_NX; ++i) x_max[i] = (double)ctl.x_max[i];
    for (i = 0; i < {M}_NXC; ++i) xc_max[i] = (double)ctl.xc_max[i];
    counts[0] = ctl.n_implausible;
    counts[1] = ctl.n_capped;
}}
int shim_step(double t, const double *x, double *u, double *s)
{{
    {m}_real xr[{M}_NX], ur[{M}_NU], sr[{M}_NS];
    int i, rc;
    for (i = 0; i < {M}_NX; ++i) xr[i] = ({m}_real)x[i];
    rc = {m}_controller_step(&ctl, ({m}_real)t, xr, ur, sr);
    for (i = 0; i < {M}_NU; ++i) u[i] = (double)ur[i];
    for (i = 0; i < {M}_NS; ++i) s[i] = (double)sr[i];
    return rc;
}}
"""


class Shim:
    def __init__(self, model: str, precision: str, tmp: Path):
        folder = REPO / "generated" / model
        src = tmp / f"shim_{model}_{precision}.c"
        src.write_text(SHIM.format(m=model, M=model.upper()))
        lib = tmp / f"libshim_{model}_{precision}.so"
        step = folder / (f"{model}_step_f32.c" if precision == "single" else f"{model}_step.c")
        defs = [f"-D{model.upper()}_F32"] if precision == "single" else []
        subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-fPIC", "-shared", *defs,
                        f"-I{folder}", str(src), str(folder / f"{model}_controller.c"), str(step), "-lm", "-o",
                        str(lib)], check=True, capture_output=True, text=True)
        self.lib = ctypes.CDLL(str(lib))
        P = ctypes.c_void_p
        for name, args, res in (("shim_sizes", [P], ctypes.c_int), ("shim_init", [ctypes.c_double, P, P], ctypes.c_int),
                                ("shim_set_xc", [P], None), ("shim_get", [P, P], None), ("shim_set_held", [P], None),
                                ("shim_step", [ctypes.c_double, P, P, P], ctypes.c_int),
                                ("shim_set_limits", [P, P], ctypes.c_int), ("shim_limits", [P, P, P], None)):
            f = getattr(self.lib, name)
            f.argtypes, f.restype = args, res
        sizes = (ctypes.c_int * 5)()
        self.lib.shim_sizes(sizes)
        self.nx, self.nxc, self.nk, self.np_, self.nu = list(sizes)

    def init(self, ts, k=None, p=None):
        k = None if k is None else np.ascontiguousarray(k, dtype=float)
        p = None if p is None else np.ascontiguousarray(p, dtype=float)
        return self.lib.shim_init(ts, None if k is None else k.ctypes.data, None if p is None else p.ctypes.data)

    def set_xc(self, xc):
        xc = np.ascontiguousarray(xc, dtype=float)
        self.lib.shim_set_xc(xc.ctypes.data)

    def get(self):
        xc, u = np.zeros(max(self.nxc, 1)), np.zeros(self.nu)
        self.lib.shim_get(xc.ctypes.data, u.ctypes.data)
        return xc[: self.nxc], u

    def set_limits(self, x_max=None, xc_max=None):
        a = [None if v is None else np.ascontiguousarray(v, dtype=float) for v in (x_max, xc_max)]
        return self.lib.shim_set_limits(*(None if v is None else v.ctypes.data for v in a))

    def limits(self):
        x_max, xc_max, counts = np.zeros(self.nx), np.zeros(max(self.nxc, 1)), (ctypes.c_ulong * 2)()
        self.lib.shim_limits(x_max.ctypes.data, xc_max.ctypes.data, counts)
        return x_max, xc_max[: self.nxc], (counts[0], counts[1])

    def step(self, t, x):
        x = np.ascontiguousarray(x, dtype=float)
        u, s = np.zeros(self.nu), np.zeros(self.nu)
        rc = self.lib.shim_step(t, x.ctypes.data, u.ctypes.data, s.ctypes.data)
        return rc, u, s


MODELS = {"hps_aftc": A.paper_closed_loop(), "pendulum_aftc": A.build_model("pendulum")}


@pytest.fixture(scope="module", params=[(m, p) for m in MODELS for p in ("double", "single")],
                ids=lambda v: f"{v[0]}-{v[1]}")
def shim(request, tmp_path_factory):
    model, precision = request.param
    return model, precision, Shim(model, precision, tmp_path_factory.mktemp("shim"))


def _symbolic(cl, x, t, xc, ts, k=None, p=None):
    f = cl.controller_step_function()
    out = f.call({"x": x, "t": t, "xc": xc, "Ts": ts, "k": cl.controller.gain_vector() if k is None else k,
                  "p_model": cl.p_model if p is None else p})
    return (np.asarray(out["u"]).ravel(), np.asarray(out["s"]).ravel(), np.asarray(out["xc_next"]).ravel())


def _limits(cl):
    """The documented defaults, from the plant: |x_i| <= 10 max(|lo_i|, |hi_i|) of its box, and the estimate
    caps 1000 max(1, b_hat_i(0), d_bound_i) (no cap, 3e38, on the surface integrals z)."""
    x_max = 10 * np.abs(np.asarray(cl.plant.box, dtype=float)).max(axis=1)
    nz = cl.n
    b0 = cl.controller.initial_state()[nz:]
    caps = 1000 * np.maximum(1.0, np.maximum(b0, np.asarray(cl.plant.d_bound, dtype=float)))
    return x_max, np.concatenate([np.full(nz, 3e38), caps])


finite = st.floats(min_value=-29.9, max_value=29.9, allow_nan=False, allow_infinity=False)   # |x| <= 30: plausible
times = st.floats(min_value=0.0, max_value=1e4, allow_nan=False, allow_infinity=False)
periods = st.floats(min_value=1e-5, max_value=0.1, allow_nan=False, allow_infinity=False)
bad = st.sampled_from([math.nan, math.inf, -math.inf])
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@SETTINGS
@given(x1=finite, x2=finite, t=times, z=st.floats(-10, 10), b0=st.floats(0, 10), b1=st.floats(0, 10), ts=periods)
def test_every_finite_sample_equals_the_symbolic_step(shim, x1, x2, t, z, b0, b1, ts):
    model, precision, c = shim
    cl = MODELS[model]
    assert c.init(ts) == OK
    xc0 = np.array([z, b0, b1])
    c.set_xc(xc0)
    rc, u, s = c.step(t, [x1, x2])
    xc_next, held = c.get()
    if precision == "single":
        # inputs as the float controller sees them
        f32 = np.float32
        x1, x2, t, ts = float(f32(x1)), float(f32(x2)), float(f32(t)), float(f32(ts))
        xc0 = xc0.astype(np.float32).astype(float)
    ur, sr, xr = _symbolic(cl, [x1, x2], t, xc0, ts)
    _, cap = _limits(cl)
    over, near = xr >= cap, np.isclose(xr, cap, rtol=1e-4)
    xr = np.where(over, cap, xr)                   # an estimate stops at its cap, and the sample says so
    if precision == "double" or not near.any():    # float rounding may fall on either side of the cap
        assert rc == (CAPPED if over.any() else OK)
    assert rc in (OK, CAPPED)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(xc_next)) and np.array_equal(held, u)
    if precision == "double":
        np.testing.assert_allclose(u, ur, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s, sr, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(xc_next, xr, rtol=1e-12, atol=1e-14)
    else:
        # float rounding of terms as large as k4 x1^3, and of the time in h cos(w t) (float's spacing grows
        # with t: documented), relative to the largest term, unless sign(s) flips
        scale = 1 + 10 * (abs(x1) ** 3 + abs(x2) + abs(z)) + (b0 + b1) * (1 + math.hypot(x1, x2)) + 20 * (1 + t)
        if np.sign(s[0]) == np.sign(sr[0]):
            assert abs(u[0] - ur[0]) <= 1e-5 * scale
        np.testing.assert_allclose(xc_next, xr, rtol=1e-5, atol=1e-5 * scale * ts)


@SETTINGS
@given(x1=finite, x2=finite, t=times, which=st.sampled_from(["x1", "x2", "t"]), value=bad, ts=periods)
def test_a_non_finite_sample_is_refused_and_the_next_good_one_continues(shim, x1, x2, t, which, value, ts):
    model, precision, c = shim
    assert c.init(ts) == OK
    rc, u0, _ = c.step(0.0, [0.5, -0.25])                 # a good sample first: a held output exists
    assert rc == OK
    xc_before, held_before = c.get()
    args = {"x1": x1, "x2": x2, "t": t}
    args[which] = value
    rc, u, s = c.step(args["t"], [args["x1"], args["x2"]])
    xc_after, held_after = c.get()
    assert rc == E_INPUT
    assert np.array_equal(u, held_before) and np.array_equal(u, u0)     # the last finite output, held
    assert np.all(np.isnan(s))
    assert np.array_equal(xc_after, xc_before) and np.array_equal(held_after, held_before)
    # the next good sample continues from the untouched state: the symbolic step from xc_before
    rc_good, u_good, s_good = c.step(0.002, [0.4, -0.2])
    xc_good, _ = c.get()
    ts_c = float(np.float32(ts)) if precision == "single" else ts
    t_c = float(np.float32(0.002)) if precision == "single" else 0.002
    x_c = np.array([0.4, -0.2], dtype=np.float32).astype(float) if precision == "single" else [0.4, -0.2]
    ur, sr, xr = _symbolic(MODELS[model], x_c, t_c, xc_before, ts_c)
    tol = 1e-12 if precision == "double" else 1e-4
    assert rc_good == OK
    np.testing.assert_allclose(u_good, ur, rtol=tol, atol=tol)
    np.testing.assert_allclose(xc_good, xr, rtol=tol, atol=tol)


@SETTINGS
@given(e=st.floats(min_value=1, max_value=308), sign=st.sampled_from([1.0, -1.0]), t=times)
def test_a_sample_too_large_for_the_arithmetic_never_reaches_the_actuator(shim, e, sign, t):
    model, precision, c = shim
    assert c.init(1e-3) == OK
    big = 1.7e308 if precision == "double" else 3.4e38          # no plausibility limit: the arithmetic alone
    assert c.set_limits([big] * c.nx, [big] * c.nxc) == OK
    rc, u0, _ = c.step(0.0, [0.5, -0.25])
    xc_before, _ = c.get()
    x = sign * 10.0 ** e
    if precision == "single" and abs(x) > 3.4e38:
        x = sign * 3.0e38                               # the largest magnitudes a float measurement can hold
    rc, u, s = c.step(t, [x, -x])
    xc_after, held = c.get()
    assert rc in (OK, CAPPED, E_RANGE)
    assert np.all(np.isfinite(u))                        # never a non-finite command
    if rc == E_RANGE:
        assert np.array_equal(u, u0) and np.array_equal(xc_after, xc_before)
    else:
        assert np.all(np.isfinite(xc_after)) and np.array_equal(held, u)


@pytest.mark.parametrize("ts", [0.0, -1e-3, math.nan, math.inf, 1e300, 2.0])
def test_init_refuses_a_bad_sample_period(shim, ts):
    _, _, c = shim
    assert c.init(ts) == E_ARG


def test_init_refuses_bad_gains_and_parameters(shim):
    model, precision, c = shim
    cl = MODELS[model]
    k, p = cl.controller.gain_vector(), cl.p_model
    assert c.init(1e-3, k, p) == OK
    for i in range(k.size):
        for v in (math.nan, math.inf, 0.0, -1.0):        # every AFTC gain must be finite and > 0
            kk = k.copy()
            kk[i] = v
            assert c.init(1e-3, kk, p) == E_ARG, (i, v)
    for i in range(p.size):
        pp = p.copy()
        pp[i] = math.nan
        assert c.init(1e-3, k, pp) == E_ARG, i


def test_the_default_limits_are_the_documented_ones(shim):
    model, _, c = shim
    assert c.init(1e-3) == OK
    x_max, xc_max, counts = c.limits()
    want_x, want_xc = _limits(MODELS[model])
    np.testing.assert_allclose(x_max, want_x, rtol=1e-7)
    np.testing.assert_allclose(xc_max, want_xc, rtol=1e-7)
    assert counts == (0, 0)


@SETTINGS
@given(x1=st.floats(30.001, 1e30) | st.floats(-1e30, -30.001), x2=finite, t=times, swap=st.booleans())
def test_an_implausible_sample_is_refused_counted_and_the_next_good_one_continues(shim, x1, x2, t, swap):
    model, precision, c = shim
    cl = MODELS[model]
    assert c.init(1e-3) == OK
    rc, u0, _ = c.step(0.0, [0.5, -0.25])
    assert rc == OK
    xc_before, held_before = c.get()
    x = [x2, x1] if swap else [x1, x2]                 # either state beyond |x_i| <= 30
    if precision == "single" and abs(float(np.float32(x1))) <= 30:
        return                                         # rounded into the limit: a plausible float sample
    rc, u, s = c.step(t, x)
    xc_after, held_after = c.get()
    assert rc == E_IMPLAUSIBLE
    assert np.array_equal(u, u0) and np.all(np.isnan(s))
    assert np.array_equal(xc_after, xc_before) and np.array_equal(held_after, held_before)
    assert c.limits()[2] == (1, 0)
    rc, u, _ = c.step(0.002, [0.4, -0.2])
    ts, tt = (1e-3, 0.002) if precision == "double" else (float(np.float32(1e-3)), float(np.float32(0.002)))
    xg = [0.4, -0.2] if precision == "double" else np.array([0.4, -0.2], dtype=np.float32).astype(float)
    ur, _, xr = _symbolic(cl, xg, tt, xc_before, ts)
    tol = 1e-12 if precision == "double" else 1e-4
    assert rc == OK
    np.testing.assert_allclose(u, ur, rtol=tol, atol=tol)
    np.testing.assert_allclose(c.get()[0], xr, rtol=tol, atol=tol)


def test_the_glitch_of_the_issue_no_longer_raises_the_estimate_for_good(shim):
    # x1 = 100 once, on the paper's plant (box |x| <= 3): the symbolic step would take b0_hat from 0.085 to
    # thousands for good; the wrapper refuses the sample and keeps the estimates
    model, precision, c = shim
    cl = MODELS[model]
    assert c.init(1e-3) == OK
    xc = np.array([0.0, 0.085, 0.014])
    c.set_xc(xc)
    # what the law alone does with that sample: a command of millions, and z jumps to thousands, so that
    # every later sample has |s| in the thousands and b0_hat grows by about 5 a millisecond from then on
    u_glitch, _, xr = _symbolic(cl, [100.0, 0.0], 5.0, xc, 1e-3)
    _, _, xr = _symbolic(cl, [0.5, -0.25], 5.001, xr, 1e-3)
    assert abs(u_glitch[0]) > 1e6 and xr[1] > 50 * xc[1]
    rc, u, _ = c.step(5.0, [100.0, 0.0])
    assert rc == E_IMPLAUSIBLE and u[0] == 0.0               # nothing was applied before: the held 0
    rc, _, _ = c.step(5.001, [0.5, -0.25])
    assert rc == OK and c.get()[0][1] < 2 * xc[1]             # the next good sample adapts as if none came


def test_an_estimate_stops_at_its_cap_and_says_so(shim):
    model, precision, c = shim
    cl = MODELS[model]
    assert c.init(1e-3) == OK
    _, cap = _limits(cl)
    xc = np.array([5.0, cap[1] - 1e-6, 0.0])            # b0_hat just below its cap, |s| = 6: one sample takes it over
    c.set_xc(xc)
    x = [2.0, 1.0]
    _, _, xr = _symbolic(cl, x, 0.0, xc.astype(np.float32).astype(float) if precision == "single" else xc, 1e-3)
    assert xr[1] > cap[1] and xr[2] < cap[2]
    rc, u, _ = c.step(0.0, x)
    xc_after, held = c.get()
    assert rc == CAPPED and np.all(np.isfinite(u)) and np.array_equal(held, u)      # applied, and reported
    assert xc_after[1] == cap[1]
    np.testing.assert_allclose(xc_after[2], xr[2], rtol=1e-5, atol=1e-9)
    assert c.limits()[2] == (0, 1)
    # a lower cap set between samples brings the state to it; a bad one is refused and changes nothing
    assert c.set_limits(None, [3e38, 10.0, 10.0]) == OK
    assert c.get()[0][1] == 10.0
    for bad_value in (0.0, -1.0, math.nan, math.inf):
        assert c.set_limits([bad_value, 30.0], None) == E_ARG
        assert c.set_limits(None, [3e38, bad_value, 10.0]) == E_ARG
    x_max, xc_max, _ = c.limits()
    assert x_max.tolist() == [30.0, 30.0] and xc_max[1:].tolist() == [10.0, 10.0]
    # and a tighter plausibility limit refuses what the default accepted
    assert c.set_limits([1.0, 30.0], None) == OK
    assert c.step(0.001, [1.5, 0.0])[0] == E_IMPLAUSIBLE


@pytest.mark.parametrize("name,value,ok", [("l", 0.0, False), ("l", -0.5, False), ("m", 0.0, False),
                                           ("m", -1.0, False), ("c", -0.1, False), ("c", 0.0, True),
                                           ("l", 1e-6, True), ("m", 2.0, True), ("c", 1e300, True)])
def test_init_refuses_parameters_outside_the_plants_declared_bounds(name, value, ok, tmp_path_factory):
    # the pendulum declares l > 0, m > 0, c >= 0: l = 0 refused every sample afterwards, m = 0 gave u = 0
    c = _pendulum_shim(tmp_path_factory)
    cl = MODELS["pendulum_aftc"]
    p = cl.p_model.copy()
    p[list(cl.param_names).index(name)] = value
    assert c.init(1e-3, None, p) == (OK if ok else E_ARG)


_PENDULUM = {}


def _pendulum_shim(tmp_path_factory):
    if "shim" not in _PENDULUM:
        _PENDULUM["shim"] = Shim("pendulum_aftc", "double", tmp_path_factory.mktemp("shim_pendulum"))
    return _PENDULUM["shim"]


# -- the libFuzzer contract, with any C compiler ----------------------------------------------------------
_DRIVER = r"""
#include <stdint.h>
#include <stdio.h>
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int main(void)
{
    static uint8_t buf[1 << 16];
    unsigned long long n;
    long count = 0;
    while (fread(&n, sizeof n, 1, stdin) == 1) {
        if (n > sizeof buf || fread(buf, 1, (size_t)n, stdin) != n) return 2;
        LLVMFuzzerTestOneInput(buf, (size_t)n);
        ++count;
    }
    printf("%ld inputs\n", count);
    return 0;
}
"""


def _fuzz_inputs(n: int, seed: int) -> bytes:
    """Inputs as libFuzzer would mutate them towards: flag bytes, periods, glitches at the limits, raw bits."""
    import struct

    rng = np.random.default_rng(seed)
    special = [math.nan, math.inf, -math.inf, 1e308, -1e308, 100.0, -100.0, 30.0, 30.000001, 29.99, 0.0, -0.0,
               5e-324, 1e-3, 3e38, 1e4, 999.0, 1001.0, 1e30]
    out = []
    for _ in range(n):
        k = int(rng.integers(1, 80))
        r = rng.random(k)
        vals = np.where(r < 0.3, rng.choice(special, k), np.where(r < 0.7, rng.normal(0, 3, k), rng.normal(0, 50, k)))
        raw = np.frombuffer(rng.bytes(8 * k), dtype="<f8")
        vals = np.where(r > 0.9, raw, vals)
        if rng.random() < 0.7:
            vals[0] = rng.choice([1e-3, 1e-2, 1e-4])
        b = bytes([int(rng.integers(0, 16))]) + vals.astype("<f8").tobytes()
        out.append(struct.pack("<Q", len(b)) + b)
    return b"".join(out)


def _build_fuzz(tmp: Path, model: str, precision: str, wrapper: Path, *, werror: bool = True) -> Path:
    folder = REPO / "generated" / model
    (tmp / "driver.c").write_text(_DRIVER)
    exe = tmp / f"fuzz_{model}_{precision}_{wrapper.stem}"
    step = folder / (f"{model}_step_f32.c" if precision == "single" else f"{model}_step.c")
    defs = [f"-D{model.upper()}_F32"] if precision == "single" else []
    subprocess.run([CC, "-std=c99", "-O1", "-Wall", "-Wextra", "-pedantic", *(["-Werror"] if werror else []), *defs,
                    f"-DAFTC_MODEL={model}",
                    f"-DAFTC_MODEL_UPPER={model.upper()}", f"-I{folder}",
                    str(REPO / "codegen" / "embedded" / "fuzz_controller.c"), str(tmp / "driver.c"), str(wrapper),
                    str(step), "-lm", "-o", str(exe)], check=True, capture_output=True, text=True)
    return exe


@pytest.mark.parametrize("model", list(MODELS))
def test_the_fuzz_contract_holds_and_fails_on_a_wrapper_without_its_limits(model, tmp_path):
    inputs = _fuzz_inputs(2000, seed=7)
    wrapper = REPO / "generated" / model / f"{model}_controller.c"
    for precision in ("double", "single"):
        proc = subprocess.run([_build_fuzz(tmp_path, model, precision, wrapper)], input=inputs, capture_output=True)
        assert proc.returncode == 0 and proc.stdout.strip() == b"2000 inputs", (precision, proc.returncode)
    text = wrapper.read_text()
    planted = {
        # the plausibility check taken out; CAPPED reported as OK; parameters checked for finiteness only
        "no_x_max": text.replace("if (x[i] > c->x_max[i] || x[i] < -c->x_max[i]) {", "if (0) {"),
        "no_capped": text.replace(f"return {model.upper()}_CONTROLLER_CAPPED;", f"return {model.upper()}_CONTROLLER_OK;"),
        "no_bounds": text.replace(f"if (!{model}_params_ok(p != NULL ? p : {model}_p_model))",
                                  f"if (!{model}_all_finite(p != NULL ? p : {model}_p_model, {model.upper()}_NP))"),
    }
    for name, bad in planted.items():
        if name == "no_bounds" and not MODELS[model].plant.bounds:
            continue                                    # a plant without bounds: nothing to take out
        assert bad != text, name
        (tmp_path / f"{name}.c").write_text(bad)
        # (a planted wrapper may leave a helper unused: no -Werror for it)
        proc = subprocess.run([_build_fuzz(tmp_path, model, "double", tmp_path / f"{name}.c", werror=False)],
                              input=inputs, capture_output=True)
        assert proc.returncode != 0, name               # __builtin_trap: the contract caught it
