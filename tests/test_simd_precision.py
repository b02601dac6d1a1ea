"""The single-precision SIMD kernel against the double-precision symbolic model.

References are independent of the kernel: CasADi's virtual machine running the
symbolic RK4 step in double (``codegen.verify.reference_batch``), and the
double-precision kernel, itself checked against CasADi in ``test_simd.py``.
Tolerances come from the float epsilon ``2**-23``: started from the same
(float) initial states, every final quantity must stay within one epsilon of
the trajectory's scale ``max(|reference|, ||x0||)`` per RK4 step, and --
so that a kernel that silently computed in double would fail -- must differ
from the double reference by more than rounding in double does.
"""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import casadi as ca

from aftc_sym import AFTCLaw, ClosedLoop, NTSMSurface, ParameterError, Plant, paper_closed_loop, pendulum
from codegen.cli import main
from codegen.simd import SimdBatch
from codegen.simd._generate import generate_simd
from codegen.verify import reference_batch

EPS32 = float(np.finfo(np.float32).eps)
STRICT = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror")


def _coupled2_loop():
    """Two coupled damped oscillators under Remark 4 (as in test_simd.py): tanh, a full parameter-dependent
    ``G``, and the exponents 1/3, 3/4 (cube root, quarter power), 1/2 and 6/7 (a kept pow)."""
    P = {"k": 2.0, "c": 0.3, "e": 0.5, "g1": 1.5, "g2": 0.8, "gc": 0.4, "d_0": 0.2}

    def f(x1, x2, t, p):
        return ca.vertcat(-p["k"] * x1[0] + p["e"] * ca.tanh(x1[1] - x1[0]) - p["c"] * x2[0],
                          -p["k"] * x1[1] - p["e"] * ca.tanh(x1[1] - x1[0]) - p["c"] * x2[1])

    def g(x1, x2, t, p):
        return ca.vertcat(ca.horzcat(p["g1"], p["gc"]), ca.horzcat(0, p["g2"]))

    def d(x1, x2, t, p):
        return ca.vertcat(p["d_0"] * ca.sin(2 * t), p["d_0"] * ca.cos(t) * x2[0])

    plant = Plant(name="coupled2", n=2, params=P, f=f, g=g, d=d, x0=(0.5, -0.4, 0.0, 0.2))
    surface = NTSMSurface(k1=[5.0, 4.0], k2=[10.0, 8.0], k3=[6.0, 6.0], k4=[2.0, 1.0], alpha1=[1 / 3, 0.75], n=2)
    law = AFTCLaw(surface, eta=[12.0, 10.0], kappa=[1.0, 0.5, 0.5], regressors="split_norm")
    return ClosedLoop(plant, law)


def _pendulum_loop():
    law = AFTCLaw(NTSMSurface(k1=4.0, k2=8.0, k3=6.0, k4=1.0, alpha1=0.5), eta=10.0, kappa=(1.0, 0.1))
    return ClosedLoop(pendulum(), law)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("simd-f32-cache")


@pytest.fixture(scope="module")
def single(cache):
    return SimdBatch(paper_closed_loop(), precision="single", cache_dir=cache)


@pytest.fixture(scope="module")
def double(cache):
    return SimdBatch(paper_closed_loop(), cache_dir=cache)


def _float_states(n, seed, box=3.0, dim=2):
    """Initial states that are floats, so the kernel and the double reference start from the same numbers."""
    x0 = np.random.default_rng(seed).uniform(-box, box, size=(n, dim))
    return x0.astype(np.float32).astype(np.float64)


def _finals(res):
    return np.hstack([res.x_final, *res.xc_final.values()])


def _scaled_error(got, want, x0):
    scale = np.maximum(np.abs(want), np.linalg.norm(x0, axis=1)[:, None])
    return float(np.max(np.abs(got - want) / scale))


@pytest.mark.parametrize("steps", [1, 10, 100])
@pytest.mark.parametrize("make", [paper_closed_loop, _coupled2_loop], ids=["paper", "coupled2"])
def test_within_one_float_epsilon_per_step_of_the_symbolic_rk4(make, steps, cache):
    cl = make()
    sb = SimdBatch(cl, precision="single", cache_dir=cache)
    x0 = _float_states(64, seed=20 + steps, box=1.5 if cl.n > 1 else 3.0, dim=cl.nx)
    res = sb.batch(x0, t_final=steps * 1e-3, dt=1e-3, progress=False)
    xa, _ = reference_batch(cl, x0, t_final=steps * 1e-3, dt=1e-3)
    err = _scaled_error(_finals(res), xa, x0)
    assert res.info["precision"] == "single" and res.finite.all()
    assert err <= steps * EPS32
    # and it really is float: double rounding would stay near 1e-16
    assert err > EPS32 / 64


def test_verdicts_settle_times_and_estimates_against_the_double_kernel(single, double):
    # The paper's box over its whole horizon. Every trajectory keeps its settled / not-settled verdict
    # (the point of the single-precision option); settle times and final estimates may move by the
    # chattering at the origin: on 10,000 trajectories (README) by at most 0.029 s and 1.7e-4 relative,
    # here allowed 0.1 s and 1e-3.
    x0 = np.random.default_rng(31).uniform(-3, 3, size=(256, 2))
    s = single.batch(x0, t_final=10.0, dt=1e-3, progress=False)
    d = double.batch(x0, t_final=10.0, dt=1e-3, progress=False)
    np.testing.assert_array_equal(s.settled, d.settled)
    assert s.settled.all()
    assert np.max(np.abs(s.settle_time - d.settle_time)) <= 0.1
    assert np.max(np.abs(s.b_hat_final - d.b_hat_final) / d.b_hat_final) <= 1e-3
    assert not np.array_equal(s.b_hat_final, d.b_hat_final)


def test_per_trajectory_parameters_and_history_in_single_precision(single):
    cl = paper_closed_loop()
    names = cl.param_names
    x0 = _float_states(24, seed=40)
    p = np.tile(cl.p_plant, (24, 1))
    rng = np.random.default_rng(41)
    for k, lo, hi in (("a", 1.0, 1.6), ("w", 1.2, 2.4)):
        p[:, names.index(k)] = rng.uniform(lo, hi, 24)
    p = p.astype(np.float32).astype(np.float64)
    res = single.batch(x0, t_final=0.05, dt=1e-3, params=p, progress=False, history={"index": [5, 2], "every": 10})
    assert res.info["varying"] == ["a", "w"] and res.info["precision"] == "single"
    xa, _ = reference_batch(cl, x0, t_final=0.05, dt=1e-3, params=p)
    assert _scaled_error(_finals(res), xa, x0) <= 50 * EPS32
    h = res.history
    assert h["x"].dtype == np.float64 and h["x"].shape == (2, 6, 2)
    np.testing.assert_array_equal(h["x"][:, 0], x0[[5, 2]])
    np.testing.assert_array_equal(h["x"][:, -1], res.x_final[[5, 2]])


def test_results_do_not_depend_on_threads_or_blocks(single):
    x0 = np.random.default_rng(7).uniform(-3, 3, size=(77, 2))
    one = single.batch(x0, t_final=0.5, dt=1e-3, threads=1, progress=False)
    for threads, block in ((2, 16), (2, None), (3, 48)):
        other = single.batch(x0, t_final=0.5, dt=1e-3, threads=threads, block=block, progress=False)
        np.testing.assert_array_equal(_finals(other), _finals(one))
        np.testing.assert_array_equal(other.settle_time, one.settle_time)


def test_settle_index_and_nonfinite_bits_in_float(single):
    x0 = np.array([[2e-4, -3e-4], [-2.0, 1.0], [0.5, 0.5]])
    res = single.batch(x0, t_final=0.5, dt=1e-3, progress=False)
    assert res.settle_time[0] == 0.0 and np.isnan(res.settle_time[1])
    vals = np.array([0.0, -0.0, 1.0, 1e-45, 3.4e38, np.inf, -np.inf, np.nan], dtype=np.float32)
    xa = np.ascontiguousarray(np.vstack([vals, np.zeros_like(vals)]))
    bad = np.zeros(vals.size, dtype=np.uint8)
    assert single.kernel.nonfinite(vals.size, 2, xa.ctypes.data, bad.ctypes.data) == 3
    np.testing.assert_array_equal(bad.astype(bool), ~np.isfinite(vals))


def test_time_and_time_only_terms_stay_in_double():
    # t = k dt from the step index (not accumulated in float); the once- and per-step values in double,
    # rounded to float for the trajectory loop, which is all float
    c = generate_simd(paper_closed_loop(), tied=True, precision="single").c
    assert "const double t = (double)k*dt;" in c and not re.search(r"\bt\s*\+=", c)
    block = c[c.index("_simd_f32_block(long long lo"):]
    step_part = block[block.index("const int mark"):]
    inner = step_part.index("for (j = lo; j < hi; ++j) {")
    end = step_part.index("settle[j] = (q1 < 0.25f) & (q2 < 0.25f) ? settle[j] : mark;")
    step, loop = step_part[:inner], step_part[inner:end]
    # h cos(w t) and the disturbance's time functions at t, t + dt/2, t + dt: double, then rounded
    assert len(re.findall(r"const double h\d+ = (?:sin|cos)\(", step)) == 9
    assert re.search(r"const float fh\d+ = \(float\)h\d+;", step)
    assert "double" not in loop and "const float w" in loop


def _cc():
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on PATH")
    return cc


@pytest.mark.parametrize("make", [paper_closed_loop, _pendulum_loop, _coupled2_loop],
                         ids=["paper", "pendulum", "coupled2"])
def test_single_kernel_is_strict_c99_without_double_promotion(make, tmp_path):
    cc = _cc()
    for tied in (True, False):
        src = generate_simd(make(), precision="single", tied=tied)
        assert src.c_name.endswith("_simd_f32.c")
        (tmp_path / src.c_name).write_text(src.c)
        (tmp_path / src.h_name).write_text(src.h)
        obj = tmp_path / "k.o"
        for extra in ((), ("-fopenmp",), ("-O3", "-march=native", "-ffast-math", "-fopenmp")):
            proc = subprocess.run([cc, *STRICT, "-Wdouble-promotion", "-Wfloat-conversion", "-O2", *extra, "-c",
                                   str(tmp_path / src.c_name), "-o", str(obj)], capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr
        nm = shutil.which("nm")
        if nm is None:
            continue
        out = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout
        defined = [ln.split()[-1] for ln in out.splitlines()
                   if len(ln.split()) == 3 and ln.split()[1] != "U" and not ln.split()[-1].startswith(".")]
        assert defined and all(s.startswith(f"{src.name}_simd_f32_") for s in defined), defined


def test_invalid_precision_and_options_are_rejected(cache):
    with pytest.raises(ParameterError, match=r"precision must be one of 'double', 'single', got 'half'"):
        SimdBatch(precision="half", cache_dir=cache)
    with pytest.raises(ParameterError, match=r"precision must be one of 'double', 'single', got 32"):
        generate_simd(paper_closed_loop(), precision=32)
    with pytest.raises(ParameterError, match=r"source: committed kernels are double precision"):
        SimdBatch(precision="single", source="generated/hps_aftc", cache_dir=cache)


def test_single_rejects_values_beyond_the_float_range(single):
    with pytest.raises(ParameterError, match=r"x0 must be within the float range .* rows \[1\]"):
        single.batch(np.array([[0.0, 0.0], [1e39, 0.0]]), t_final=0.01, dt=1e-3, progress=False)
    with pytest.raises(ParameterError, match=r"params must be within the float range"):
        single.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, params={"d_0": [0.1, 1e300]}, progress=False)


def test_aftc_batch_precision_option(tmp_path, capsys):
    args = ["batch", "--n", "12", "--seed", "9", "--t-final", "0.05", "--dt", "1e-3", "--no-progress"]
    assert main([*args, "--precision", "single", "--out", str(tmp_path / "s.npz")]) == 0
    printed = capsys.readouterr().out
    assert "single precision;" in printed and "vectors" in printed
    assert main([*args, "--backend", "casadi", "--out", str(tmp_path / "c.npz")]) == 0
    with np.load(tmp_path / "s.npz") as s, np.load(tmp_path / "c.npz") as c:
        assert json.loads(str(s["options"]))["precision"] == "single"
        # the kernel rounds x0 to float (half an epsilon), then one epsilon per step
        x0 = c["x0"]
        err = _scaled_error(np.hstack([s["x_final"], s["b_hat_final"]]), np.hstack([c["x_final"], c["b_hat_final"]]),
                            x0)
        assert EPS32 / 64 < err <= 51 * EPS32
    assert main([*args, "--precision", "single", "--backend", "casadi", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--precision single applies to --backend simd and to the firmware loop" in capsys.readouterr().err
