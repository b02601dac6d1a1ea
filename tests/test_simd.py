"""The SIMD batch kernel: generated from the SX graph, checked against CasADi's own evaluation.

References are independent of the kernel: CasADi's virtual machine evaluating
the symbolic RK4 step (``codegen.verify.reference_batch``, the time loop
a CasADi ``fold``), whole trajectories of ``aftc_sym.simulate``, and numpy's
``isfinite``. Built without fast-math and with ``pow`` kept, the kernel repeats
CasADi's operations one for one, so there the comparison is bit for bit.
"""

import re
import shutil
import subprocess
import warnings

import casadi as ca
import numpy as np
import pytest

from aftc_sym import AFTCLaw, ClosedLoop, NTSMSurface, Plant, paper_closed_loop, pendulum, simulate
from codegen import SETTLE_TOL
from codegen._generation import generate
from codegen.simd._generate import generate_simd
from codegen.simd import SimdBatch, StaleKernel
from codegen.verify import reference_batch, verify_simd

STRICT = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("simd-cache")


@pytest.fixture(scope="module")
def paper():
    return paper_closed_loop()


@pytest.fixture(scope="module")
def native(paper, cache):
    return SimdBatch(paper, cache_dir=cache)


@pytest.fixture(scope="module")
def exact(paper, cache):
    """Portable build, ``pow`` kept: CasADi's operations one for one."""
    return SimdBatch(paper, portable=True, cheap_powers=False, cache_dir=cache)


def _x0(n, seed=0, box=3.0, dim=2):
    return np.random.default_rng(seed).uniform(-box, box, size=(n, dim))


def _final(res):
    return np.hstack([res.x_final, res.b_hat_final])


def _ref_final(cl, xa):
    n = cl.n
    return np.hstack([xa[:, : 2 * n], xa[:, 3 * n:]])


def _scaled_error(got, want, x0):
    scale = np.maximum(np.abs(want), np.linalg.norm(x0, axis=1)[:, None])
    return np.max(np.abs(got - want) / scale)


# -- a two-channel plant of Remark 4, built here ------------------------------------

def _coupled2():
    """Two coupled damped oscillators; ``G`` full and parameter dependent, ``f`` with tanh."""
    P = {"k": 2.0, "c": 0.3, "e": 0.5, "g1": 1.5, "g2": 0.8, "gc": 0.4, "d_0": 0.2}

    def f(x1, x2, t, p):
        return ca.vertcat(-p["k"] * x1[0] + p["e"] * ca.tanh(x1[1] - x1[0]) - p["c"] * x2[0],
                          -p["k"] * x1[1] - p["e"] * ca.tanh(x1[1] - x1[0]) - p["c"] * x2[1])

    def g(x1, x2, t, p):
        return ca.vertcat(ca.horzcat(p["g1"], p["gc"]), ca.horzcat(0, p["g2"]))

    def d(x1, x2, t, p):
        return ca.vertcat(p["d_0"] * ca.sin(2 * t), p["d_0"] * ca.cos(t) * x2[0])

    return Plant(name="coupled2", n=2, params=P, f=f, g=g, d=d, x0=(0.5, -0.4, 0.0, 0.2))


def _coupled2_loop(switch="sign"):
    # alpha1 = (1/3, 3/4), alpha2 = (1/2, 6/7): a cube root, a quarter power, a square root and a
    # kept pow (6/7 has no cheaper exact form)
    surface = NTSMSurface(k1=[5.0, 4.0], k2=[10.0, 8.0], k3=[6.0, 6.0], k4=[2.0, 1.0], alpha1=[1 / 3, 0.75], n=2)
    law = AFTCLaw(surface, eta=[12.0, 10.0], kappa=[1.0, 0.5, 0.5], regressors="split_norm", switch=switch,
                  rho=0.05)
    return ClosedLoop(_coupled2(), law)


def _pendulum_loop(switch="sign"):
    law = AFTCLaw(NTSMSurface(k1=4.0, k2=8.0, k3=6.0, k4=1.0, alpha1=0.5), eta=10.0, kappa=(1.0, 0.1),
                  switch=switch, rho=0.02)
    return ClosedLoop(pendulum(), law)


# -- the kernel against CasADi's symbolic RK4 ------------------------------------------

@pytest.mark.parametrize("switch", ["sign", "boundary"])
def test_exact_build_equals_casadi_bit_for_bit(switch, cache):
    cl = paper_closed_loop(switch=switch)
    sb = SimdBatch(cl, portable=True, cheap_powers=False, cache_dir=cache)
    x0 = _x0(21, seed=1)
    res = sb.batch(x0, t_final=1.0, dt=1e-3, progress=False)
    xa, settle = reference_batch(cl, x0, t_final=1.0, dt=1e-3)
    np.testing.assert_array_equal(_final(res), _ref_final(cl, xa))
    np.testing.assert_array_equal(res.settle_time, settle)


def test_actuator_limits(cache):
    cl = paper_closed_loop(u_min=-20.0, u_max=20.0)
    x0 = _x0(12, seed=14)
    xa, _ = reference_batch(cl, x0, t_final=1.0, dt=1e-3)
    exact = SimdBatch(cl, portable=True, cheap_powers=False, cache_dir=cache).batch(x0, t_final=1.0, dt=1e-3,
                                                                                     progress=False)
    np.testing.assert_array_equal(_final(exact), _ref_final(cl, xa))
    fast = SimdBatch(cl, cache_dir=cache).batch(x0, t_final=1.0, dt=1e-3, progress=False)
    assert _scaled_error(_final(fast), _ref_final(cl, xa), x0) < 1e-12


@pytest.mark.parametrize("switch", ["sign", "boundary"])
def test_native_build_close_to_casadi(switch, cache):
    cl = paper_closed_loop(switch=switch)
    sb = SimdBatch(cl, cache_dir=cache)
    x0 = _x0(40, seed=2)
    res = sb.batch(x0, t_final=2.0, dt=1e-3, progress=False)
    xa, settle = reference_batch(cl, x0, t_final=2.0, dt=1e-3)
    assert res.finite.all()
    assert _scaled_error(_final(res), _ref_final(cl, xa), x0) < 1e-12
    np.testing.assert_array_equal(res.settle_time, settle)


def test_per_trajectory_params(exact, paper, cache):
    x0 = _x0(19, seed=3)
    rng = np.random.default_rng(4)
    p = np.tile(paper.plant.p_nominal, (19, 1))
    names = paper.plant.param_names
    for k, lo, hi in (("a", 1.0, 1.6), ("h", 8.0, 14.0), ("w", 1.2, 2.4)):
        p[:, names.index(k)] = rng.uniform(lo, hi, 19)
    res = exact.batch(x0, t_final=1.0, dt=1e-3, params=p, progress=False)
    assert res.info["varying"] == ["a", "h", "w"]
    xa, _ = reference_batch(paper, x0, t_final=1.0, dt=1e-3, params=p)
    np.testing.assert_array_equal(_final(res), _ref_final(paper, xa))
    # the same batch through a kernel that reads more parameters per trajectory: the same numbers
    wide = SimdBatch(paper, portable=True, cheap_powers=False, varying=("a", "b", "h", "w", "d_0"), cache_dir=cache)
    as_dict = {k: p[:, names.index(k)] for k in ("a", "h", "w")}
    again = wide.batch(x0, t_final=1.0, dt=1e-3, params=as_dict, progress=False)
    assert again.info["varying"] == ["a", "b", "h", "w", "d_0"]
    np.testing.assert_array_equal(_final(again), _final(res))


def test_params_given_per_trajectory_but_equal_use_the_shared_kernel(native, paper):
    x0 = _x0(8, seed=5)
    p = np.tile(paper.plant.p_nominal, (8, 1))
    a = native.batch(x0, t_final=0.2, dt=1e-3, params=p, progress=False)
    b = native.batch(x0, t_final=0.2, dt=1e-3, progress=False)
    assert a.info["varying"] == [] and a.info["digest"] == b.info["digest"]
    np.testing.assert_array_equal(_final(a), _final(b))


@pytest.mark.parametrize("make", [_pendulum_loop, _coupled2_loop], ids=["pendulum", "coupled2"])
def test_other_plants(make, cache):
    cl = make()
    x0 = _x0(13, seed=6, box=1.5, dim=2 * cl.n)
    xa, settle = reference_batch(cl, x0, t_final=0.8, dt=1e-3)
    # the general kernel (p_plant and p_model apart) repeats the reference's operations
    exact = SimdBatch(cl, portable=True, cheap_powers=False, tie=False, cache_dir=cache)
    res = exact.batch(x0, t_final=0.8, dt=1e-3, progress=False)
    assert res.info["tied"] is False
    np.testing.assert_array_equal(_final(res), _ref_final(cl, xa))
    np.testing.assert_array_equal(res.settle_time, settle)
    # the kernel for p_model = p_plant merges the plant's F with the controller's copy; CasADi
    # simplifies the merged graph (G U with U = -G^-1 [...]), so the last bits may differ
    for fast in (SimdBatch(cl, portable=True, cheap_powers=False, cache_dir=cache), SimdBatch(cl, cache_dir=cache)):
        out = fast.batch(x0, t_final=0.8, dt=1e-3, progress=False)
        assert out.info["tied"] is True
        assert _scaled_error(_final(out), _ref_final(cl, xa), x0) < 1e-12


def test_powers_get_cheaper_exact_forms():
    src = generate_simd(_coupled2_loop())
    assert "pow(" in src.c                        # 6/7 has no cheaper exact form
    assert "cbrt(" in src.c and "sqrt(sqrt(" in src.c
    assert src.counts["pow_rewritten"] == 2 * 4    # 1/3 and 3/4 in each of the four stages
    plain = generate_simd(_coupled2_loop(), cheap_powers=False)
    assert "cbrt(" not in plain.c and plain.counts["pow_rewritten"] == 0


# -- structure of the generated C ------------------------------------------------------------

def _sections(c_text):
    """(statements before the time loop, per-step statements, trajectory-loop statements) of the block."""
    block = c_text[c_text.index("_simd_block(long long lo"):]
    step_part = block[block.index("const double mark"):]
    inner_start = step_part.index("for (j = lo; j < hi; ++j) {")
    once = re.findall(r"const double (c\d+) = (.*);", block[: block.index("for (k = 0; ; ++k)")])
    step = re.findall(r"const double (h\d+) = (.*);", step_part[:inner_start])
    traj = re.findall(r"const double (w\d+) = (.*);", step_part[inner_start:])
    return once, step, traj


@pytest.mark.parametrize("tied", [False, True])
def test_time_only_terms_are_hoisted(paper, tied):
    once, step, traj = _sections(generate_simd(paper, tied=tied).c)
    # the three time functions of the plant at t, t + dt/2 and t + dt: once per step, not per trajectory;
    # the general kernel also has the controller's own h cos(w t) (its p_model), the tied one merges it
    assert sum("cos(" in e for _, e in step) == (6 if tied else 9) and sum("sin(" in e for _, e in step) == 3
    assert any("(c" in e and "/" in e for _, e in once)               # dt/2, dt/6
    # nothing in the trajectory loop could have been computed outside it
    for name, expr in traj:
        assert re.search(r"\bx_\d+\[j\]|\b[qm]_\d+\[j\]|\bw\d+\b", expr), (name, expr)
    for _, expr in step:
        assert "[j]" not in expr and not re.search(r"\bw\d+\b", expr)


def test_varying_frequency_moves_its_cosine_into_the_loop(paper):
    _, step, traj = _sections(generate_simd(paper, varying=("w",), tied=True).c)
    # h cos(w t) now depends on the trajectory; the disturbance's sin(3t), cos(2t) stay hoisted
    assert sum("cos(" in e for _, e in step) == 3 and sum("sin(" in e for _, e in step) == 3
    assert sum("cos(" in e for _, e in traj) >= 3
    # a plant frequency that varies leaves the controller's model (shared) hoisted, and vice versa
    _, step, traj = _sections(generate_simd(paper, varying=("w",)).c)
    assert sum("cos(" in e for _, e in step) == 6 and sum("cos(" in e for _, e in traj) >= 3
    _, step, traj = _sections(generate_simd(paper, varying_model=("w",)).c)
    assert sum("cos(" in e for _, e in step) == 6 and any("m_0[j]" in e for _, e in traj)


def _cc():
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on PATH")
    return cc


@pytest.mark.parametrize("make", [paper_closed_loop, _pendulum_loop, _coupled2_loop],
                         ids=["paper", "pendulum", "coupled2"])
def test_generated_c_is_strict_c99_and_prefixed(make, tmp_path):
    cc = _cc()
    src = generate_simd(make())
    (tmp_path / src.c_name).write_text(src.c)
    (tmp_path / src.h_name).write_text(src.h)
    for extra in ((), ("-fopenmp",), ("-O3", "-march=native", "-ffast-math", "-fopenmp")):
        obj = tmp_path / "k.o"
        proc = subprocess.run([cc, *STRICT, "-O2", *extra, "-c", str(tmp_path / src.c_name), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("no nm on PATH")
    out = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout
    # defined symbols, without the assembler's local constant labels (.LC0, ...)
    defined = [ln.split()[-1] for ln in out.splitlines()
               if len(ln.split()) == 3 and ln.split()[1] != "U" and not ln.split()[-1].startswith(".")]
    assert defined and all(s.startswith(f"{src.name}_simd_") for s in defined), defined
    undefined = {ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 2}
    assert not undefined & {"malloc", "calloc", "realloc", "free"}


def _fake_cc(tmp_path, reject):
    cc = _cc()
    script = tmp_path / "cc-without"
    script.write_text(f"""#!/bin/sh
for a in "$@"; do
  case "$a" in {reject}) echo "cc: error: unrecognized option '$a'" >&2; exit 1;; esac
done
exec {cc} "$@"
""")
    script.chmod(0o755)
    return str(script)


def test_falls_back_without_openmp_and_says_so(paper, tmp_path):
    sb = SimdBatch(paper, cc=_fake_cc(tmp_path, "-fopenmp"), cache_dir=tmp_path / "cache")
    assert "-fopenmp" not in sb.flags and "-ffast-math" in sb.flags
    assert any("without OpenMP" in n for n in sb.kernel.notes)
    res = sb.batch(_x0(5, seed=12), t_final=0.05, dt=1e-3, threads=2, progress=False)
    assert res.info["threads"] == 1 and any("without OpenMP" in n for n in res.info["notes"])


def test_falls_back_to_portable_when_the_native_build_fails(paper, tmp_path):
    sb = SimdBatch(paper, cc=_fake_cc(tmp_path, "-march=*"), cache_dir=tmp_path / "cache")
    assert sb.kernel.build == "portable" and "-march=native" not in sb.flags
    assert any("portable" in n for n in sb.kernel.notes)
    res = sb.batch(_x0(5, seed=13), t_final=0.05, dt=1e-3, progress=False)
    assert res.info["build"] == "portable" and res.finite.all()


def test_native_build_calls_vector_math(native, cache):
    # glibc's vector entry points are used only under full -ffast-math: the point of the native build
    assert native.kernel.build == "native"
    assert any(s.startswith("_ZGV") and s.endswith("_cbrt") for s in native.kernel.vector_math)
    # with actuator limits the plant's f no longer cancels, so sin(x1) and cos(x1) stay in the loop;
    # they must not be fused into a scalar sincos
    limited = SimdBatch(paper_closed_loop(u_min=-20.0, u_max=20.0), cache_dir=cache)
    for fn in ("sin", "cos"):
        assert any(s.startswith("_ZGV") and s.endswith(f"v_{fn}") for s in limited.kernel.vector_math), fn


# -- behaviour of the batch --------------------------------------------------------------------

def test_results_do_not_depend_on_threads_or_blocks(native):
    x0 = _x0(53, seed=7)
    one = native.batch(x0, t_final=0.5, dt=1e-3, threads=1, progress=False)
    for threads, block in ((2, 16), (2, None), (3, 48)):
        other = native.batch(x0, t_final=0.5, dt=1e-3, threads=threads, block=block, progress=False)
        np.testing.assert_array_equal(_final(other), _final(one))
        np.testing.assert_array_equal(other.settle_time, one.settle_time)


def test_settle_time_matches_full_trajectory(native, paper):
    x0 = np.array([[-2.0, 1.0], [1.5, -0.5], [0.3, 0.2], [2e-4, -3e-4], [-3.0, -3.0]])
    res = native.batch(x0, t_final=4.0, dt=1e-3, progress=False)
    for j, x in enumerate(x0):
        tr = simulate(paper, x0=x, t_final=4.0, dt=1e-3)
        want = tr.first_time_below(tr.x_norm, SETTLE_TOL)
        assert res.settle_time[j] == pytest.approx(want, abs=1e-12) or (np.isnan(want) and np.isnan(res.settle_time[j]))
    assert res.settle_time[3] == 0.0                  # starts inside the ball and stays
    short = native.batch(x0[:1], t_final=0.5, dt=1e-3, progress=False)
    assert np.isnan(short.settle_time[0])             # still outside the ball at the end


def test_nonfinite_trajectories_are_flagged_under_fast_math(native, paper):
    assert "-ffast-math" in native.flags
    x0 = np.array([[-2.0, 1.0], [1e200, -1e200], [0.5, 0.5], [0.1, 0.0]])
    # the disturbance (which the control cannot cancel, unlike f) overflows the state of row 3
    d_0 = np.full(4, paper.plant.params["d_0"])
    d_0[3] = 1e308
    with pytest.warns(RuntimeWarning, match=r"2 of 4 trajectories ended with a non-finite state \(rows \[1, 3\]\)"):
        res = native.batch(x0, t_final=0.01, dt=1e-3, params={"d_0": d_0}, progress=False)
    np.testing.assert_array_equal(res.finite, [True, False, True, False])
    np.testing.assert_array_equal(res.finite, np.isfinite(_final(res)).all(axis=1))
    assert np.isnan(res.settle_time[[1, 3]]).all() and res.info["n_nonfinite"] == 2


def test_bit_test_of_the_fast_math_build(native):
    vals = np.array([0.0, -0.0, 1.0, -2.5, 5e-324, 1.7976931348623157e308, np.inf, -np.inf, np.nan, -np.nan])
    xa = np.ascontiguousarray(np.vstack([vals, np.zeros_like(vals)]))
    bad = np.zeros(vals.size, dtype=np.uint8)
    n = native.kernel.nonfinite(vals.size, 2, xa.ctypes.data, bad.ctypes.data)
    np.testing.assert_array_equal(bad.astype(bool), ~np.isfinite(vals))
    assert n == 4


def test_inputs_are_checked(native):
    with pytest.raises(ValueError, match=r"x0 must be finite; rows \[1\]"):
        native.batch(np.array([[0.0, 0.0], [np.nan, 1.0]]), t_final=0.01, dt=1e-3, progress=False)
    with pytest.raises(ValueError, match=r"params must be finite"):
        native.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, params={"a": [1.0, np.inf]}, progress=False)
    with pytest.raises(ValueError, match=r"x0 must have shape \(N, 2\)"):
        native.batch(np.zeros((3, 3)), t_final=0.01, dt=1e-3, progress=False)
    with pytest.raises(ValueError, match="whole multiple of dt"):
        native.batch(np.zeros((1, 2)), t_final=0.0105, dt=1e-3, progress=False)
    with pytest.raises(ValueError, match=r"unknown plant parameter\(s\) \['zz'\]"):
        native.batch(np.zeros((1, 2)), t_final=0.01, dt=1e-3, params={"zz": 1.0}, progress=False)
    with pytest.raises(ValueError, match=r"plant params must be None, a dict, or have shape \(2, 9\)"):
        native.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, params=np.ones((2, 3)), progress=False)
    with pytest.raises(ValueError, match=r"history\['index'\] must be distinct"):
        native.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, history={"index": [2]}, progress=False)
    with pytest.raises(ValueError, match="unknown key"):
        native.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, history={"index": [0], "stride": 2}, progress=False)
    with pytest.raises(ValueError, match=r"threads must be an integer in \[1, 1024\]"):
        native.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, threads=0, progress=False)


def test_history(native):
    x0 = _x0(30, seed=8)
    every = 25
    res = native.batch(x0, t_final=0.5, dt=1e-3, history={"index": [17, 3], "every": every}, progress=False)
    h = res.history
    np.testing.assert_array_equal(h["index"], [17, 3])
    np.testing.assert_allclose(h["t"], np.arange(21) * every * 1e-3)
    assert h["x"].shape == (2, 21, 2) and h["b_hat"].shape == (2, 21, 2) and h["u"].shape == (2, 21, 1)
    np.testing.assert_array_equal(h["x"][:, 0], x0[[17, 3]])
    np.testing.assert_array_equal(h["x"][:, -1], res.x_final[[17, 3]])
    np.testing.assert_array_equal(h["s"], h["x"][..., 1:] + h["z"])          # s = x2 + z, Eq. (16)
    # an intermediate record is the final state of a shorter run
    mid = native.batch(x0, t_final=0.2, dt=1e-3, progress=False)
    np.testing.assert_array_equal(h["x"][:, 8], mid.x_final[[17, 3]])
    # keeping a history changes nothing else
    plain = native.batch(x0, t_final=0.5, dt=1e-3, progress=False)
    np.testing.assert_array_equal(_final(plain), _final(res))


def test_result_info_and_save(native, tmp_path):
    res = native.batch(_x0(5, seed=9), t_final=0.05, dt=1e-3, threads=1, progress=False,
                       history={"index": [0], "every": 10})
    info = res.info
    assert info["backend"] == "simd" and info["threads"] == 1 and info["n_steps"] == 50
    assert info["flags"] == list(native.flags) and info["wall_s"] > 0 and res.ns_per_step() > 0
    with np.load(res.save(tmp_path / "r.npz")) as data:
        np.testing.assert_array_equal(data["x_final"], res.x_final)
        assert "history_x" in data and '"backend": "simd"' in str(data["options"])


# -- the kernel in a generated model folder -------------------------------------------------

@pytest.fixture(scope="module")
def folder(paper, tmp_path_factory):
    out = tmp_path_factory.mktemp("generated")
    manifest = generate(paper, out, generators=["codegen.simd._generate:simd_generator"])
    assert sorted(manifest["files"]) == ["hps_aftc_simd.c", "hps_aftc_simd.h"]
    return out / "hps_aftc"


def test_generated_files_carry_the_folder_header_and_are_deterministic(paper, folder, tmp_path):
    text = (folder / "hps_aftc_simd.c").read_text()
    assert text.startswith("/* hps_aftc_simd.c -- generated by aftc ")
    assert re.search(r"Model hps_aftc, SHA-256 of its functions and generation options:\n \*   [0-9a-f]{64}", text)
    assert "simd generator" in text.splitlines()[0]
    generate(paper, tmp_path, generators=["codegen.simd._generate:simd_generator"])
    for name in ("hps_aftc_simd.c", "hps_aftc_simd.h"):
        assert (tmp_path / "hps_aftc" / name).read_bytes() == (folder / name).read_bytes()


def test_build_from_generated_folder(paper, native, folder, cache):
    sb = SimdBatch(paper, source=folder, cache_dir=cache)
    x0 = _x0(9, seed=10)
    np.testing.assert_array_equal(_final(sb.batch(x0, t_final=0.3, dt=1e-3, progress=False)),
                                  _final(native.batch(x0, t_final=0.3, dt=1e-3, progress=False)))
    with pytest.raises(StaleKernel, match="regenerate"):
        SimdBatch(paper_closed_loop(eta=14.0), source=folder, cache_dir=cache)


def test_progress_bar_does_not_change_results(native):
    x0 = _x0(4, seed=11)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = native.batch(x0, t_final=0.05, dt=1e-3, progress=True)
    b = native.batch(x0, t_final=0.05, dt=1e-3, progress=False)
    np.testing.assert_array_equal(_final(a), _final(b))


def test_verify_simd_against_both_references(cache):
    a = verify_simd(48, t_final=0.5, reference="casadi", cache_dir=cache)
    b = verify_simd(48, t_final=0.5, reference="compiled-model", cache_dir=cache)
    assert a.ok and b.ok and a["settle_equal"] == 48
    # the two references are CasADi's code with and without the toolkit's exact passes: same numbers
    assert a["quantities"] == b["quantities"]
    assert "beyond 1e-12" in a.table()
    with pytest.raises(ValueError, match="reference must be"):
        verify_simd(8, t_final=0.01, reference="numpy", cache_dir=cache)
