"""Property-based tests of the generated firmware wrapper: every finite sample equals the symbolic step, every
bad sample is refused as documented.

The wrapper (``<m>_controller.c``) and the generated step (``<m>_step.c`` or
``_f32``) of the committed model folders are compiled with a small C shim into
a shared library; hypothesis draws measurements, times, controller states,
sample periods and gains. The reference is the symbolic controller step
evaluated by CasADi (``cl.controller_step_function()``), and, for refused
samples, a twin controller that never saw the bad sample.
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

OK, E_ARG, E_INPUT, E_RANGE = 0, -1, -5, -6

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
                                ("shim_step", [ctypes.c_double, P, P, P], ctypes.c_int)):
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


finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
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
    assert rc == OK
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
    rc, u0, _ = c.step(0.0, [0.5, -0.25])
    xc_before, _ = c.get()
    x = sign * 10.0 ** e
    if precision == "single" and abs(x) > 3.4e38:
        x = sign * 3.0e38                               # the largest magnitudes a float measurement can hold
    rc, u, s = c.step(t, [x, -x])
    xc_after, held = c.get()
    assert rc in (OK, E_RANGE)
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
