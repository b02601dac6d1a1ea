"""The generated firmware: wrapper, configuration, C plant and loop, host and Cortex-M4F runs against the model.

References are independent of the C under test: the CasADi sampled-data loop
(itself checked here against a numpy loop written from the paper), the
CasADi controller step evaluated in Python, and the paper's constants.

The generated code is taken from the committed ``generated/hps_aftc``; set
``AFTC_GENERATED_DIR`` to test another generation. The host tests skip only
without a C compiler, the Cortex-M4F tests only without ``arm-none-eabi-gcc``
or ``qemu-system-arm``.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from aftc_sym import controller_step_function, discrete_closed_loop, paper_closed_loop
from codegen._build import BuildError, CompilerNotFound, find_compiler
from codegen.cli import main as aftc_main
from codegen.embedded import (DOUBLE_RTOL, F32_BOUNDS, HEAP_SYMBOLS, HOST_CFLAGS, M4_DOUBLE_RTOL, build_host,
                              build_m4, config_header, default_generated_dir, f32_violations, instructions_per_step,
                              object_sizes, parse_output, run_host, run_qemu, sign_disagreements, trajectory_errors,
                              undefined_symbols)

CL = paper_closed_loop()
GEN = os.environ.get("AFTC_GENERATED_DIR") or str(default_generated_dir(CL))
M4_PRINT_EVERY = 10


def _have_cc() -> bool:
    try:
        find_compiler()
        return True
    except CompilerNotFound:
        return False


needs_cc = pytest.mark.skipif(not _have_cc(), reason="no host C compiler (cc/gcc) on PATH")
needs_m4 = pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None,
    reason="arm-none-eabi-gcc or qemu-system-arm not on PATH "
           "(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")


@pytest.fixture(scope="module")
def reference():
    return discrete_closed_loop(CL, t_final=10.0, ts=1e-3)


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    d = tmp_path_factory.mktemp("embedded-host")
    builds = {p: build_host(GEN, d, precision=p) for p in ("double", "float")}
    return {p: (b, parse_output(run_host(b))) for p, b in builds.items()}


@pytest.fixture(scope="module")
def m4(tmp_path_factory):
    d = tmp_path_factory.mktemp("embedded-m4")
    out = {}
    for p in ("double", "float"):
        b = build_m4(GEN, d, precision=p, print_every=M4_PRINT_EVERY)
        out[p] = (b, parse_output(run_qemu(b, timeout=120)[0]))
    return out


def _subsample(tr, every):
    idx = np.r_[np.arange(0, tr.t.size - 1, every), tr.t.size - 1]
    return type(tr)(t=tr.t[idx], x=tr.x[idx], u=tr.u[idx], s=tr.s[idx], xc={k: v[idx] for k, v in tr.xc.items()})


# -- the configuration header -------------------------------------------------

def test_config_header_is_current():
    text = (default_generated_dir(CL) / "hps_aftc_config.h").read_text()
    assert text.endswith(config_header(CL)), "hps_aftc_config.h is stale: run `aftc codegen`"


def _macro(text, name):
    m = re.search(rf"^#define {name} (.+?)(?:\s+/\*.*)?$", text, re.M)
    assert m, name
    return m.group(1)


def test_config_header_holds_the_papers_values(paper):
    text = (default_generated_dir(CL) / "hps_aftc_config.h").read_text()
    values = lambda name: [float(v) for v in _macro(text, name).strip("{}").split(",")]  # noqa: E731
    s, law = paper.surface, paper.law
    assert values("HPS_AFTC_K_DEFAULT")[:7] == [s["k1"], s["k2"], s["k3"], s["k4"], law["eta"], law["kappa0"],
                                                law["kappa1"]]
    assert values("HPS_AFTC_K_LOW") == [0.0] * 8 and values("HPS_AFTC_K_STRICT") == [1.0] * 8   # all gains > 0
    assert values("HPS_AFTC_P_MODEL")[:5] == [paper.hps[k] for k in ("a", "b", "q", "h", "w")]
    assert values("HPS_AFTC_P_PLANT") == values("HPS_AFTC_P_MODEL")
    assert values("HPS_AFTC_X0") == list(paper.x0)
    assert values("HPS_AFTC_XC0") == [0.0, 0.0, 0.0]                # z(0) = 0, b_hat(0) = 0
    assert [int(_macro(text, f"HPS_AFTC_{n}")) for n in ("NX", "NXC", "NU")] == [2, 3, 1]


# -- the Python reference itself, against numpy written from the paper ---------

def test_discrete_loop_matches_numpy_loop(paper):
    ts, n_steps = 1e-3, 2000
    tr = discrete_closed_loop(CL, t_final=n_steps * ts, ts=ts)
    s_, law, sp = paper.surface, paper.law, paper.sp
    x, xc = np.array(paper.x0), np.zeros(3)
    for k in range(n_steps + 1):
        t = k * ts
        x1, x2 = x
        z, b0, b1 = xc
        s = x2 + z                                                                   # Eq. (16)
        eq = s_["k1"] * sp(x1, s_["a1"]) + s_["k2"] * sp(x2, s_["a2"]) + s_["k3"] * x1 + s_["k4"] * x1 ** 3
        xn = math.hypot(x1, x2)
        u = -(paper.hps_f(t, x1, x2) + eq + law["eta"] * s + (b0 + b1 * xn) * np.sign(s))   # Eq. (29)
        np.testing.assert_allclose([x1, x2, s, u, z, b0, b1], tr.as_table()[k, 1:], rtol=1e-9, atol=1e-11,
                                   err_msg=f"sample {k}")
        xc = xc + ts * np.array([eq, law["kappa0"] * abs(s), law["kappa1"] * abs(s) * xn])  # Eqs. (16), (30)-(31)
        rhs = lambda tt, y: np.array([y[1], paper.hps_f(tt, *y) + paper.hps_d(tt, *y) + u])  # noqa: E731
        k1 = rhs(t, x)
        k2 = rhs(t + ts / 2, x + ts / 2 * k1)
        k3 = rhs(t + ts / 2, x + ts / 2 * k2)
        k4 = rhs(t + ts, x + ts * k3)
        x = x + ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


# -- host ---------------------------------------------------------------------

@needs_cc
def test_host_double_matches_python_loop(host, reference):
    _, tr = host["double"]
    assert tr.info["precision"] == "double"
    for e in trajectory_errors(tr, reference):
        assert e.max_scaled <= DOUBLE_RTOL, e


@needs_cc
def test_host_build_is_strict(host):
    b, _ = host["double"]
    for cmd in b.commands:
        assert all(f in cmd for f in HOST_CFLAGS), cmd
    assert "-Werror" in HOST_CFLAGS and "-pedantic" in HOST_CFLAGS and "-std=c99" in HOST_CFLAGS


@needs_cc
@pytest.mark.parametrize("precision", ["double", "float"])
def test_controller_objects_reference_no_heap(host, precision):
    b, _ = host[precision]
    step = undefined_symbols(b.controller_objects["step"])
    wrapper = undefined_symbols(b.controller_objects["wrapper"])
    assert "sqrt" in step or "sqrtf" in step       # nm sees the math the controller does need
    assert "hps_aftc_step" + ("_f32" if precision == "float" else "") in wrapper
    assert not (step | wrapper) & set(HEAP_SYMBOLS)


@needs_cc
def test_host_float_within_documented_error(host, reference):
    _, tr = host["float"]
    assert tr.info["precision"] == "float"
    assert f32_violations(tr, reference) == []
    # It really ran in single precision: the estimates carry float rounding.
    assert np.max(np.abs(tr.b_hat - reference.b_hat)) > 1e-9
    assert np.all(tr.b_hat == tr.b_hat.astype(np.float32))


@needs_cc
def test_f32_bounds_detect_a_wrong_trajectory(host, reference):
    _, tr = host["float"]
    x2_scale = np.max(np.abs(reference.x2))
    bad = type(tr)(t=tr.t, x=tr.x + np.array([0.0, 2 * F32_BOUNDS["x2"] * x2_scale]), u=tr.u, s=tr.s, xc=tr.xc)
    assert any(v.startswith("x2") for v in f32_violations(bad, reference))
    assert sign_disagreements(reference, reference).sum() == 0


@needs_cc
def test_f32_bound_on_s_is_relative_to_its_terms(host, reference):
    # s = x2 + z: an error of s is measured against the largest of s, x2 and z (float resolves a sum to the
    # size of its terms), so an error of 3 bounds of that scale fails and one of half a bound passes
    _, tr = host["float"]
    scale = max(np.max(np.abs(reference.s)), np.max(np.abs(reference.x2)), np.max(np.abs(reference.xc["z"])))
    for factor, fails in ((3.0, True), (0.5, False)):
        s = reference.s.copy()
        s[len(s) // 2] += factor * F32_BOUNDS["s"] * scale * np.sign(s[len(s) // 2] + 1e-300)
        bad = type(tr)(t=reference.t, x=reference.x, u=reference.u, s=s, xc=reference.xc)
        assert any(v.startswith("s") for v in f32_violations(bad, reference)) is fails


@needs_cc
def test_host_replay_of_measurements_matches_controller_function(host, reference):
    b, _ = host["double"]
    rows = np.column_stack([reference.t, reference.x])[:500].tolist()
    measured = "".join(f"{t!r},{x1!r},{x2!r}\n" for t, x1, x2 in rows)
    tr = parse_output(run_host(b, ["--replay", "0.001"], stdin=measured))
    np.testing.assert_array_equal(tr.x, reference.x[:500])
    np.testing.assert_allclose(tr.u, reference.u[:500], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(tr.b_hat, reference.b_hat[:500], rtol=1e-13, atol=1e-15)


@needs_cc
def test_main_host_rejects_bad_arguments(host):
    b, _ = host["double"]
    for args in (["0"], ["10", "-1"], ["10", "abc"], ["1", "0.001", "2"], ["1", "0.001", "2", "x"]):
        proc = subprocess.run([str(b.program), *args], capture_output=True, text=True, check=False)
        assert proc.returncode == 2 and "usage" in proc.stderr, args


_WRAPPER_PROGRAM = r"""
#include <math.h>
#include <stdio.h>
#include "hps_aftc_controller.h"
int main(void)
{
    static hps_aftc_controller c;
    const hps_aftc_real k[HPS_AFTC_NK] = {%(k)s}, p[HPS_AFTC_NP] = {%(p)s};
    hps_aftc_real x[HPS_AFTC_NX], u, s;
    int i;
    printf("%%d %%d %%d\n", hps_aftc_controller_init(&c, 0.0, NULL, NULL),
           hps_aftc_controller_init(&c, NAN, NULL, NULL), hps_aftc_controller_init(NULL, 1e-3, NULL, NULL));
    if (hps_aftc_controller_init(&c, %(ts)r, k, p) != HPS_AFTC_CONTROLLER_OK) return 1;
    printf("%%d\n", hps_aftc_controller_step(&c, 0.0, NULL, &u, &s));
    for (i = 0; i < %(n)d; ++i) {
        x[0] = -1.5 + 0.1 * i; x[1] = 0.8 - 0.07 * i;
        if (hps_aftc_controller_step(&c, 0.01 * i, x, &u, i %% 2 ? &s : NULL) != 0) return 1;
        printf("%%.17g %%.17g %%.17g %%.17g %%.17g\n", u, i %% 2 ? s : 0.0, c.xc[0], c.xc[1], c.xc[2]);
    }
    hps_aftc_controller_reset(&c);
    printf("%%.17g %%.17g %%.17g\n", c.xc[0], c.xc[1], c.xc[2]);
    hps_aftc_controller_release(&c);
    return 0;
}
"""


@needs_cc
def test_wrapper_passes_gains_and_parameters_in_the_functions_order(tmp_path):
    k0 = CL.controller.gain_vector()
    k = k0 * np.linspace(0.7, 1.4, k0.size)
    p = CL.plant.p_nominal * np.linspace(1.2, 0.8, CL.plant.n_params)
    ts, n = 2e-3, 25
    src = tmp_path / "wrapper_check.c"
    c_list = lambda v: ", ".join(repr(float(e)) for e in v)  # noqa: E731
    src.write_text(_WRAPPER_PROGRAM % dict(k=c_list(k), p=c_list(p), ts=ts, n=n))
    exe = tmp_path / "wrapper_check"
    cmd = [find_compiler(), *HOST_CFLAGS, f"-I{GEN}", str(src), os.path.join(GEN, "hps_aftc_controller.c"),
           os.path.join(GEN, "hps_aftc_step.c"), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BuildError(proc.stderr)
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    assert lines[0].split() == ["-1", "-1", "-1"]       # Ts = 0, Ts = NaN, NULL controller: E_ARG
    assert lines[1] == "-1"                             # NULL measurement
    got = np.array([[float(v) for v in ln.split()] for ln in lines[2 : 2 + n]])
    f = controller_step_function(CL)
    xc = np.zeros(3)
    for i in range(n):
        out = f.call({"x": [-1.5 + 0.1 * i, 0.8 - 0.07 * i], "t": 0.01 * i, "xc": xc, "Ts": ts, "k": k,
                      "p_model": p})
        xc = np.asarray(out["xc_next"]).ravel()
        want = [float(out["u"]), float(out["s"]) if i % 2 else 0.0, *xc]
        np.testing.assert_allclose(got[i], want, rtol=1e-14, atol=1e-15, err_msg=f"sample {i}")
    assert [float(v) for v in lines[2 + n].split()] == [0.0, 0.0, 0.0]   # reset: back to XC0


# -- the command line -----------------------------------------------------------
@needs_cc
def test_embedded_command_host_only(capsys, tmp_path):
    gen = tmp_path / "generated"
    shutil.copytree(GEN, gen / "hps_aftc")
    report = tmp_path / "report.json"
    assert aftc_main(["embedded", "--host-only", "--generated", str(gen), "--report", str(report)]) == 0
    out = capsys.readouterr().out
    assert "host double vs Python" in out and "all checks passed" in out
    assert set(json.loads(report.read_text())) == {"hps_aftc"}


@needs_cc
def test_embedded_command_fails_on_a_perturbed_controller(tmp_path, capsys, rehash_manifest):
    # u off by 1e-9 (relative ~3e-11 of max |u|) must already break the 1e-12 check.
    gen = tmp_path / "generated"
    shutil.copytree(GEN, gen / "hps_aftc")
    step = gen / "hps_aftc" / "hps_aftc_step.c"
    code = step.read_text()
    assert code.count("res[0][0]=") == 1
    step.write_text(code.replace("res[0][0]=", "res[0][0]=1e-9+"))
    rehash_manifest(gen / "hps_aftc", "hps_aftc_step.c")
    assert aftc_main(["embedded", "--host-only", "--generated", str(gen), "--report",
                      str(tmp_path / "r.json")]) == 1
    assert "host double vs Python: u relative error" in capsys.readouterr().out


# -- Cortex-M4F under QEMU ------------------------------------------------------

@needs_m4
def test_m4_double_matches_host(m4, host):
    _, tr = m4["double"]
    assert tr.info["source"] == "cortex-m4f" and tr.t.size == 10000 // M4_PRINT_EVERY + 1
    for e in trajectory_errors(tr, _subsample(host["double"][1], M4_PRINT_EVERY)):
        assert e.max_scaled <= M4_DOUBLE_RTOL, e


@needs_m4
def test_m4_float_within_documented_error(m4, reference):
    _, tr = m4["float"]
    assert tr.info["precision"] == "float"
    assert f32_violations(tr, _subsample(reference, M4_PRINT_EVERY)) == []


@needs_m4
@pytest.mark.parametrize("precision", ["double", "float"])
def test_m4_controller_objects(m4, precision):
    b, tr = m4[precision]
    assert not (undefined_symbols(b.controller_objects["step"], nm="arm-none-eabi-nm")
                | undefined_symbols(b.controller_objects["wrapper"], nm="arm-none-eabi-nm")) & set(HEAP_SYMBOLS)
    sizes = object_sizes(b.controller_objects.values())
    assert all(s["text"] > 0 for s in sizes.values())
    # The controller keeps no static state: everything lives in the caller's struct.
    assert all(s["data"] + s["bss"] == 0 for s in sizes.values())
    real = 8 if precision == "double" else 4
    assert tr.info["sizeof_controller"] >= real * (3 + 3 + 8 + 9 + 1 + 2)   # xc, xc_next, k, p, ts, u_held, u_new


@needs_m4
@pytest.mark.parametrize("precision", ["double", "float"])
def test_m4_instruction_count_is_measured(m4, precision):
    _, tr = m4[precision]
    count = instructions_per_step(tr.info["count"])
    # The clock is calibrated on a loop of known length: QEMU's -icount shift=0 and the
    # mps2-an386 processor clock (25 MHz) give one SysTick tick per 40 instructions.
    assert count["instructions_per_tick"] == pytest.approx(40, rel=1e-3)
    assert count["steps_counted"] == 1000
    # float: the FPU does the arithmetic, libm the three trig calls and the powers;
    # double: software floating point (the FPv4-SP-D16 has single precision only)
    lo, hi = (200, 2000) if precision == "float" else (5000, 50000)
    assert lo < count["instructions_per_step"] < hi


def test_parse_output_rejects_truncated_or_failed_runs():
    head = '# {"source": "x"}\nt,x1,x2,s,u,z,b0_hat,b1_hat\n0,1,2,3,4,5,6,7\n'
    with pytest.raises(ValueError, match="truncated"):
        parse_output(head)
    with pytest.raises(ValueError, match="reported"):
        parse_output(head + "# error: hps_aftc_controller_init: bad\n")
    tr = parse_output(head + "# end 1 samples\n")
    assert tr.b_hat.tolist() == [[6.0, 7.0]] and tr.z.tolist() == [[5.0]] and tr.u.tolist() == [[4.0]]

