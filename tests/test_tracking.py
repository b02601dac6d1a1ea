"""Trajectory tracking: references, the law in error coordinates, every back end, regulation unchanged.

References are checked against their closed forms in numpy and by finite
differences; the law against numpy (Eq. 29 / 46 with ``-R''`` inside the
bracket); regulation through the tracking path (``R = 0``) against the
paper's run bit for bit; CVODES against RK4; the compiled batch, the SIMD
kernel and the firmware against CasADi's evaluation of the symbolic model.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

import aftc_sym as A
from aftc_sym import ParameterError, Quintic, SetPoint, Sinusoid, make_reference
from codegen.cli import main as aftc_main

needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                              reason="no C compiler on PATH")
needs_m4 = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None,
                              reason="arm-none-eabi-gcc or qemu-system-arm not on PATH")


def _eval(ref, t):
    ts = ca.SX.sym("t")
    f = ca.Function("r", [ts], list(ref.terms(ts)))
    return [np.asarray(v).ravel() for v in f(float(t))]


# -- the references ------------------------------------------------------------------------------

def test_sinusoid_setpoint_and_quintic_match_their_closed_forms():
    rng = np.random.default_rng(0)
    sine = Sinusoid(amplitude=(0.5, 0.3), frequency=(0.2, 1.5), offset=(0.1, -0.7), phase=(0.0, 2.0))
    sp = SetPoint(value=(0.25, -1.5))
    qu = Quintic(start=(-0.4, 0.9), end=(0.6, 0.2), duration=(2.0, 1.5), t0=(0.5, 1.0))
    for t in rng.uniform(0, 5, 30):
        w = 2 * math.pi * np.array([0.2, 1.5])
        arg = w * t + np.array([0.0, 2.0])
        a = np.array([0.5, 0.3])
        want = [np.array([0.1, -0.7]) + a * np.sin(arg), a * w * np.cos(arg), -a * w**2 * np.sin(arg)]
        for got, exp in zip(_eval(sine, t), want):
            np.testing.assert_allclose(got, exp, rtol=1e-14, atol=1e-14)
        for got, exp in zip(_eval(sp, t), [np.array([0.25, -1.5]), np.zeros(2), np.zeros(2)]):
            assert np.array_equal(got, exp)
        tau = np.clip((t - np.array([0.5, 1.0])) / np.array([2.0, 1.5]), 0, 1)
        d, T = np.array([1.0, -0.7]), np.array([2.0, 1.5])
        want = [np.array([-0.4, 0.9]) + d * (10 * tau**3 - 15 * tau**4 + 6 * tau**5),
                d / T * 30 * tau**2 * (1 - tau)**2, d / T**2 * 60 * tau * (1 - tau) * (1 - 2 * tau)]
        for got, exp in zip(_eval(qu, t), want):
            np.testing.assert_allclose(got, exp, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("ref", [Sinusoid(amplitude=(0.5, 0.3), frequency=(0.2, 1.5), offset=0.3, phase=1.0),
                                 Quintic(start=(-0.4, 0.9), end=(0.6, 0.2), duration=(2.0, 1.5), t0=(0.5, 1.0))])
def test_derivatives_are_the_derivatives_by_finite_differences(ref):
    h = 1e-5
    for t in np.linspace(0.05, 4.0, 40):
        r_m, rd_m, _ = _eval(ref, t - h)
        r_p, rd_p, _ = _eval(ref, t + h)
        _, rd, rdd = _eval(ref, t)
        np.testing.assert_allclose((r_p - r_m) / (2 * h), rd, atol=1e-8)
        np.testing.assert_allclose((rd_p - rd_m) / (2 * h), rdd, atol=1e-6)


def test_quintic_is_a_rest_to_rest_move_with_continuous_acceleration():
    qu = Quintic(start=-0.4, end=0.6, duration=2.0, t0=0.5, n=1)
    r0, rd0, rdd0 = _eval(qu, 0.5)
    r1, rd1, rdd1 = _eval(qu, 2.5)
    assert (r0[0], rd0[0], rdd0[0]) == (-0.4, 0.0, 0.0)
    assert r1[0] == pytest.approx(0.6, abs=1e-15) and abs(rd1[0]) < 1e-15 and abs(rdd1[0]) < 1e-13
    for t_edge in (0.5, 2.5):                           # no jump in R, R', R'' across either end
        a, b = _eval(qu, t_edge - 1e-7), _eval(qu, t_edge + 1e-7)
        for x, y in zip(a, b):
            assert abs(x[0] - y[0]) < 1e-5
    assert _eval(qu, 1.5)[0][0] == pytest.approx(0.1)    # half-way


@pytest.mark.parametrize("make, words", [
    (lambda: Sinusoid(amplitude=-0.1, frequency=1.0), ["amplitude", ">= 0", "-0.1"]),
    (lambda: Sinusoid(amplitude=0.1, frequency=-2.0), ["frequency", ">= 0", "-2.0"]),
    (lambda: Quintic(start=0, end=1, duration=0.0), ["duration", "> 0", "0.0"]),
    (lambda: Quintic(start=0, end=1, duration=1.0, t0=-1.0), ["t0", ">= 0", "-1.0"]),
    (lambda: SetPoint(value=math.nan), ["value", "finite"]),
    (lambda: make_reference("sine", n=2, amplitude=(1, 2, 3)), ["amplitude", "n = 2", "got 3"]),
    (lambda: make_reference("ramp"), ["reference must be one of", "'ramp'"]),
    (lambda: A.ClosedLoop(A.hps(), A.AFTCLaw(A.NTSMSurface()), reference=SetPoint(value=(0, 0))),
     ["reference dimension", "plant.n = 1", "2"]),
])
def test_bad_references_are_refused_naming_the_parameter(make, words):
    with pytest.raises(ParameterError) as err:
        make()
    for w in words:
        assert w in str(err.value)


def test_reference_options_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert aftc_main(["simulate", "--reference", "sine", "--ref-param", "amplitude=0.5", "--ref-param",
                      "frequency=0.25", "--t-final", "1", "--dt", "1e-3", "--out", str(out)]) == 0
    assert "||E||" in capsys.readouterr().out       # the settle line speaks of the tracking error
    tr = A.Trajectory.load(out)
    assert tr.info["model"] == "hps_aftc_track"
    np.testing.assert_allclose(tr.ref[:, 0], 0.5 * np.sin(2 * math.pi * 0.25 * tr.t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(tr.e[:, 0], tr.x[:, 0] - tr.ref[:, 0], rtol=0, atol=0)
    for argv, words in (
        (["--ref-param", "amplitude=1"], ["--ref-param needs --reference"]),
        (["--reference", "sine", "--ref-param", "amplitude=1", "--ref-param", "amplitude=2"], ["given twice"]),
        (["--reference", "quintic", "--ref-param", "duration=-1"], ["duration must be > 0", "-1.0"]),
        (["--reference", "sine", "--ref-param", "omega=1"], ["unknown keyword", "'omega'", "allowed"]),
    ):
        assert aftc_main(["simulate", "--out", str(out), *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(w in err for w in words), err


def test_the_reference_is_part_of_the_spec_and_rebuilds_in_another_process(tmp_path):
    ref = {"kind": "sine", "params": {"amplitude": 0.5, "frequency": [0.2, 0.4]}}
    cl = A.build_model("arm2", reference=ref)
    assert cl.name == "arm2_aftc_track" and cl.tracking
    spec = cl.spec
    assert spec.reference["params"]["amplitude"] == [0.5, 0.5]          # recorded per axis
    assert A.ModelSpec.from_json(json.loads(json.dumps(spec.to_json()))) == spec
    assert "reference" not in A.build_model("arm2").spec.to_json()       # regulation specs unchanged
    blob = tmp_path / "spec.pkl"
    blob.write_bytes(pickle.dumps(spec))
    code = ("import pickle, sys, casadi as ca, numpy as np; spec = pickle.load(open(sys.argv[1], 'rb')); "
            "cl = spec.build(); t = ca.SX.sym('t'); "
            "print(cl.name, np.asarray(ca.Function('r', [t], [ca.vertcat(*cl.reference_terms(t))])(0.625)).ravel()"
            ".tolist())")
    out = subprocess.run([sys.executable, "-c", code, str(blob)], capture_output=True, text=True, check=True).stdout
    name, values = out.split(" ", 1)
    assert name == "arm2_aftc_track"
    w = 2 * math.pi * np.array([0.2, 0.4])
    np.testing.assert_allclose(json.loads(values), np.concatenate([0.5 * np.sin(w * 0.625), 0.5 * w *
                                                                   np.cos(w * 0.625), -0.5 * w**2 *
                                                                   np.sin(w * 0.625)]), rtol=1e-14)


# -- regulation through the tracking path: the paper's numbers unchanged ------------------------------

@pytest.mark.parametrize("zero, t_final", [(SetPoint(value=0.0, n=1), 10.0),
                                           (Sinusoid(amplitude=0.0, frequency=0.3, n=1), 2.0)])
def test_scalar_tracking_with_zero_reference_is_the_papers_run_bit_for_bit(paper_sign_run, zero, t_final):
    cl = A.paper_closed_loop().with_reference(zero)
    assert cl.tracking and cl.name == "hps_aftc_track"
    tr = A.simulate(cl, t_final=t_final, dt=1e-4)
    k = tr.t.size
    for name in ("x", "u", "s"):
        assert np.array_equal(getattr(tr, name), getattr(paper_sign_run, name)[:k]), name
    assert np.array_equal(tr.b_hat, paper_sign_run.b_hat[:k]) and np.array_equal(tr.z, paper_sign_run.z[:k])
    assert np.array_equal(tr.e1_norm, np.abs(paper_sign_run.x[:k, 0]))
    if t_final == 10.0:
        # the paper's numbers (README: settle time 2.48 s, b_hat(10) = 0.0846, 0.0142)
        assert round(tr.first_time_below(tr.x_norm, 1e-3), 2) == 2.48
        assert np.round(tr.b_hat[-1], 4).tolist() == [0.0846, 0.0142]


def test_the_controller_step_with_r_equal_to_zero_is_the_regulation_step_bit_for_bit():
    cl = A.paper_closed_loop()
    reg = cl.controller_step_function()
    trk = cl.with_reference(SetPoint(value=0.0, n=1)).controller_step_function()
    assert trk.name_in() == ["x", "r", "t", "xc", "Ts", "k", "p_model"]
    rng = np.random.default_rng(5)
    for _ in range(200):
        x, t, xc = rng.uniform(-3, 3, 2), rng.uniform(0, 10), np.concatenate([rng.uniform(-5, 5, 1),
                                                                            rng.uniform(0, 2, 2)])
        if rng.uniform() < 0.3:
            xc[0] = -x[1]                                  # s = 0 exactly
        args = dict(x=x, t=t, xc=xc, Ts=1e-3, k=cl.controller.gain_vector(), p_model=cl.p_model)
        a, b = reg.call(args), trk.call({**args, "r": np.zeros(3)})
        for k in ("u", "s", "xc_next"):
            assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k
    # and the sampled-data loop the firmware is checked against
    d_reg = A.discrete_closed_loop(cl, t_final=2.0)
    d_trk = A.discrete_closed_loop(cl.with_reference(SetPoint(value=0.0, n=1)), t_final=2.0)
    assert np.array_equal(d_reg.x, d_trk.x) and np.array_equal(d_reg.u, d_trk.u)


def test_scalar_tracking_law_is_eq29_with_the_feed_forward(paper):
    ref = Sinusoid(amplitude=0.8, frequency=0.3, offset=0.2, phase=0.5, n=1)
    cl = A.paper_closed_loop().with_reference(ref)
    out, rhs = cl.output_function(), cl.rhs_function()
    su, law = paper.surface, paper.law
    p = cl.p_plant
    rng = np.random.default_rng(6)
    for _ in range(50):
        t = rng.uniform(0, 10)
        xa = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(0, 2, 2)])
        x1, x2, z, b0, b1 = xa
        w = 2 * math.pi * 0.3
        r, rd, rdd = 0.2 + 0.8 * math.sin(w * t + 0.5), 0.8 * w * math.cos(w * t + 0.5), \
            -0.8 * w * w * math.sin(w * t + 0.5)
        e1, e2 = x1 - r, x2 - rd
        eq = su["k1"] * paper.sp(e1, su["a1"]) + su["k2"] * paper.sp(e2, su["a2"]) + su["k3"] * e1 \
            + su["k4"] * e1**3
        s = e2 + z
        xn = math.hypot(x1, x2)                                      # the regressor: the measured state
        u = -(paper.hps_f(t, x1, x2) - rdd + eq + law["eta"] * s + (b0 + b1 * xn) * np.sign(s))
        u_s, s_s = (float(v) for v in out(t, xa, p, p))
        assert s_s == pytest.approx(s, abs=1e-14)
        assert u_s == pytest.approx(u, rel=1e-12, abs=1e-12)
        xdot = np.asarray(rhs(t, xa, p, p)).ravel()
        want = [x2, paper.hps_f(t, x1, x2) + paper.hps_d(t, x1, x2) + u, eq, law["kappa0"] * abs(s),
                law["kappa1"] * abs(s) * xn]
        np.testing.assert_allclose(xdot, want, rtol=1e-12, atol=1e-12)


# -- every back end ------------------------------------------------------------------------------------

@pytest.mark.parametrize("model, ref, x0", [
    ("hps", {"kind": "sine", "params": {"amplitude": 0.5, "frequency": 0.25}}, None),
    ("arm2", {"kind": "quintic", "params": {"start": [-0.5, 0.8], "end": [0.3, 1.2], "duration": 1.5}},
     (-0.5, 0.8, 0.0, 0.0)),
])
def test_cvodes_and_rk4_agree_on_a_tracking_run(model, ref, x0):
    cl = A.build_model(model, reference=ref, switch="boundary", rho=0.05)
    rk = A.simulate(cl, x0=x0, t_final=2.0, dt=1e-4)
    cv = A.simulate(cl, x0=x0, t_final=2.0, dt=1e-2, method="cvodes")
    np.testing.assert_allclose(cv.x, rk.x[::100], rtol=0, atol=2e-6 * np.abs(rk.x).max())
    np.testing.assert_allclose(cv.ref, rk.ref[::100], rtol=0, atol=1e-12)   # the two grids round k dt apart
    assert rk.e1_norm[-1] < 0.05 * rk.e1_norm.max()       # and it tracks


@needs_cc
def test_compiled_batch_and_simd_kernel_of_a_scalar_tracking_model(tmp_path):
    from codegen import CompiledModel, generate
    from codegen.simd._batch import SimdBatch

    cl = A.build_model("hps", reference={"kind": "sine", "params": {"amplitude": 0.5, "frequency": 0.25,
                                                                     "offset": 0.1}})
    generate(cl, tmp_path)
    model = CompiledModel(tmp_path / cl.name)
    rng = np.random.default_rng(8)
    x0 = rng.uniform(-2, 2, (12, 2))
    want = np.array([A.simulate(cl, x0=x, t_final=2.0, dt=1e-3).x[-1] for x in x0])
    got_c = model.batch(x0, t_final=2.0, dt=1e-3, threads=2, progress=False).x_final
    np.testing.assert_allclose(got_c, want, rtol=1e-12, atol=1e-14)
    got_s = SimdBatch(cl).batch(x0, t_final=2.0, dt=1e-3, threads=2, progress=False).x_final
    np.testing.assert_allclose(got_s, want, rtol=1e-12, atol=1e-12)
    # the generated step takes r, and the compiled one agrees with the symbolic one
    fn = model.functions[f"{cl.name}_step"]
    assert fn.name_in[:2] == ["x", "r"]
    ref = cl.controller_step_function()
    args = dict(x=[0.3, -0.2], r=[0.1, 0.4, -0.2], t=1.2, xc=[0.05, 0.3, 0.1], Ts=1e-3,
                k=cl.controller.gain_vector(), p_model=cl.p_model)
    c, s = fn(**args), ref.call(args)
    for k in ("u", "s", "xc_next"):
        np.testing.assert_allclose(np.ravel(c[k]), np.ravel(np.asarray(s[k])), rtol=1e-13, atol=1e-15)


def _committed_track():
    from codegen.embedded import default_generated_dir

    folder = default_generated_dir(A.build_model("arm2")).parent / "arm2_aftc_track"
    man = json.loads((folder / "MANIFEST.json").read_text())
    return A.ModelSpec.from_json(man["layout"]["spec"]).build(), folder


@needs_cc
def test_firmware_loop_with_the_reference_per_sample_matches_casadi(tmp_path):
    from codegen.embedded import check_embedded

    cl, folder = _committed_track()
    m4 = shutil.which("arm-none-eabi-gcc") is not None and shutil.which("qemu-system-arm") is not None
    rep = check_embedded(cl, folder, tmp_path, m4=m4, t_final=2.0, print_every=5)
    assert not rep.failures, rep.failures
    assert "r_0" in rep.columns and "rdd_1" in rep.columns
    labels = [r[0] for r in rep.rows]
    assert "host double vs Python" in labels
    row = next(r for r in rep.rows if r[0] == "host double vs Python")
    assert max(row[2].values()) <= 1e-12                  # every column, relative to its scale
    if m4:
        assert rep.summary()["float"]["instructions_per_step"] > 0


_R_PROGRAM = r"""
#include <math.h>
#include <stdio.h>
#include "arm2_aftc_track_controller.h"
int main(void)
{
    static arm2_aftc_track_controller c;
    const arm2_aftc_track_real x[ARM2_AFTC_TRACK_NX] = {0.3, 1.0, 0.1, -0.2};
    arm2_aftc_track_real r[ARM2_AFTC_TRACK_NR] = {0.5, 1.2, 0.0, 0.0, -0.7, -2.5}, u[2], s[2], xc0;
    int rc;
    if (arm2_aftc_track_controller_init(&c, 1e-3, NULL, NULL) != ARM2_AFTC_TRACK_CONTROLLER_OK) return 1;
    printf("%d\n", arm2_aftc_track_controller_step(&c, 0.0, x, NULL, u, s));     /* NULL r */
    rc = arm2_aftc_track_controller_step(&c, 0.0, x, r, u, s);
    printf("%d %.17g %.17g %.17g %.17g\n", rc, u[0], u[1], s[0], s[1]);
    xc0 = c.xc[0];
    r[3] = NAN;
    rc = arm2_aftc_track_controller_step(&c, 1e-3, x, r, u, s);
    printf("%d %.17g %.17g %d %d\n", rc, u[0], u[1], s[0] != s[0], c.xc[0] == xc0);
    return 0;
}
"""


@needs_cc
def test_firmware_wrapper_refuses_a_missing_or_non_finite_reference(tmp_path):
    from codegen._build import find_compiler
    from codegen.embedded import HOST_CFLAGS

    cl, folder = _committed_track()
    src = tmp_path / "r_check.c"
    src.write_text(_R_PROGRAM)
    exe = tmp_path / "r_check"
    cmd = [find_compiler(), *HOST_CFLAGS, f"-I{folder}", str(src), os.path.join(folder, f"{cl.name}_controller.c"),
           os.path.join(folder, f"{cl.name}_step.c"), "-lm", "-o", str(exe)]
    subprocess.run(cmd, capture_output=True, text=True, check=True)
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    assert lines[0] == "-1"                                      # E_ARG: no reference given
    rc, u0, u1, s0, s1 = lines[1].split()
    f = cl.controller_step_function()
    want = f.call({"x": [0.3, 1.0, 0.1, -0.2], "r": [0.5, 1.2, 0.0, 0.0, -0.7, -2.5], "t": 0.0,
                   "xc": cl.controller.initial_state(), "Ts": 1e-3, "k": cl.controller.gain_vector(),
                   "p_model": cl.p_model})
    assert rc == "0"
    np.testing.assert_allclose([float(u0), float(u1)], np.asarray(want["u"]).ravel(), rtol=1e-14)
    np.testing.assert_allclose([float(s0), float(s1)], np.asarray(want["s"]).ravel(), rtol=1e-14, atol=1e-16)
    rc, h0, h1, s_nan, kept = lines[2].split()
    assert rc == "-5" and s_nan == "1" and kept == "1"           # E_INPUT: state unchanged, NaN s
    assert [float(h0), float(h1)] == [float(u0), float(u1)]      # the last good torque held
