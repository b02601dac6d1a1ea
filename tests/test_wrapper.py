"""The ctypes wrapper: compiled results against the symbolic model, an independent numpy loop, and themselves."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import aftc_sym
from aftc_sym import ParameterError, controller_step_function, paper_closed_loop
from codegen import SETTLE_TOL, CompiledModel, CompilerNotFound, ShapeError, generate
from codegen.casadi_c import _wrapper

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


@pytest.fixture(scope="module")
def cl():
    return paper_closed_loop()


@pytest.fixture(scope="module")
def model(tmp_path_factory, cl):
    out = tmp_path_factory.mktemp("gen")
    generate(cl, out)
    return CompiledModel(out / "hps_aftc")


def _vm(f, *args):
    return [np.asarray(v).ravel() for v in f(*args)] if f.n_out() > 1 else [np.asarray(f(*args)).ravel()]


def test_metadata_comes_from_the_library(model, cl):
    ref = controller_step_function(cl)
    fn = model.functions["hps_aftc_step"]
    assert fn.name_in == ref.name_in() and fn.name_out == ref.name_out()
    assert [fn.shape_in(n) for n in fn.name_in] == [ref.size_in(i) for i in range(ref.n_in())]
    header = (model.folder / "hps_aftc_step.h").read_text()      # CasADi's own macros
    for kind in ("ARG", "RES", "IW", "W"):
        assert f"#define hps_aftc_step_SZ_{kind} {getattr(fn, 'sz_' + kind.lower())}\n" in header
    sim = model.functions["hps_aftc_sim"]
    assert sim.shape_in("t") == (1, 100) and sim.shape_out("xa") == (5, 100)
    assert model.functions["hps_aftc_step_f32"].dtype == np.float32


def test_controller_step_matches_symbolic_at_random_and_awkward_points(model, cl):
    ref = controller_step_function(cl)
    rng = np.random.default_rng(7)
    k0, p0 = model.gain_vector, cl.plant.p_nominal
    pts = [(rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 1)) for _ in range(40)]
    x = rng.uniform(-3, 3, 2)
    pts += [(np.zeros(2), rng.uniform(-5, 5, 1)), (np.array([0.0, x[1]]), rng.uniform(-5, 5, 1)),
            (x, -x[1:]),                                            # s = 0 exactly
            (np.array([1e6, -1e6]), np.array([3.0])), (np.array([-1e3, 1e3]), np.array([0.0]))]
    for xk, z in pts:
        xc = np.concatenate([z, rng.uniform(0, 2, 2)])
        t, ts = rng.uniform(0, 10), rng.uniform(1e-4, 1e-2)
        k = k0 * rng.uniform(0.5, 2, k0.size)
        got = model.controller_step(xk, t, xc, ts, k, p0)
        want = _vm(ref, xk, t, xc, ts, k, p0)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)
        got32 = model.controller_step(xk, t, xc, ts, k, p0, precision="single")
        for g, w in zip(got32, want):
            np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-4)


def test_rk4_step_matches_an_independent_numpy_rk4(model, paper):
    rhs, _ = paper.make_closed_loop_rhs()
    rng = np.random.default_rng(11)
    for _ in range(30):
        xa = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 1), rng.uniform(0, 2, 2)])
        t, dt = rng.uniform(0, 10), 1e-3
        want = paper.rk4_numpy(lambda tt, y: rhs(tt + t, y), xa, dt, 1)[1]
        np.testing.assert_allclose(model.rk4_step(t, xa, None, dt), want, rtol=1e-12, atol=1e-13)


def test_simulate_matches_symbolic_rk4(model, cl):
    ref = aftc_sym.simulate(cl, t_final=10.0, dt=1e-3, method="rk4")
    got = model.simulate(t_final=10.0, dt=1e-3)
    assert np.array_equal(got.t, ref.t)
    for key in ("x", "z", "s", "u", "b_hat"):
        a, b = getattr(got, key), getattr(ref, key)
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b)), key


def test_simulate_with_a_partial_last_chunk_and_params(model, cl):
    params = {"h": 9.0, "d_0": 0.3}
    ref = aftc_sym.simulate(cl, x0=[1.0, -0.5], t_final=0.257, dt=1e-3, params=params)
    got = model.simulate([1.0, -0.5], t_final=0.257, dt=1e-3, params=params)
    assert got.x.shape == ref.x.shape == (258, 2)
    np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-13)
    np.testing.assert_allclose(got.u, ref.u, rtol=1e-12, atol=1e-12)


def test_batch_equals_separate_single_runs(model):
    rng = np.random.default_rng(5)
    x0 = rng.uniform(-3, 3, (5, 2))
    res = model.batch(x0, t_final=6.0, dt=1e-3, threads=2, block=2, progress=False)
    assert res.x_final.shape == (5, 2) and res.b_hat_final.shape == (5, 2) and res.settle_time.shape == (5,)
    assert res.finite.all()
    for i in range(5):
        tr = model.simulate(x0[i], t_final=6.0, dt=1e-3)
        np.testing.assert_allclose(res.x_final[i], tr.x[-1], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(res.b_hat_final[i], tr.b_hat[-1], rtol=1e-12, atol=1e-15)
        want = tr.first_time_below(tr.x_norm, SETTLE_TOL)
        assert res.settle_time[i] == pytest.approx(want, abs=1e-12), i
    assert np.isfinite(res.settle_time).all()   # the paper's loop settles within 6 s


def test_batch_is_independent_of_threads_and_blocks(model):
    x0 = np.random.default_rng(9).uniform(-3, 3, (7, 2))
    runs = [model.batch(x0, t_final=0.5, dt=1e-3, threads=th, block=b, progress=False)
            for th, b in ((1, 64), (2, 1), (2, 3))]
    for r in runs[1:]:
        assert np.array_equal(r.x_final, runs[0].x_final) and np.array_equal(r.b_hat_final, runs[0].b_hat_final)


def test_batch_with_per_trajectory_params_matches_symbolic(model, cl):
    rng = np.random.default_rng(13)
    x0 = rng.uniform(-2, 2, (3, 2))
    names = cl.plant.param_names
    cases = [
        {"a": [1.0, 1.5, 2.0]},                               # state-dependent part only: time terms shared
        {"h": np.array([8.0, 11.0, 12.0]), "w": 2.0},         # time terms per trajectory
        cl.plant.p_nominal * rng.uniform(0.8, 1.2, (3, len(names))),
    ]
    shared = []
    for params in cases:
        res = model.batch(x0, t_final=0.5, dt=1e-3, params=params, threads=2, progress=False)
        shared.append(res.info["time_shared"])
        for i in range(3):
            if isinstance(params, dict):
                over = {k: (np.broadcast_to(v, (3,))[i]) for k, v in params.items()}
            else:
                over = dict(zip(names, params[i]))
            tr = aftc_sym.simulate(cl, x0=x0[i], t_final=0.5, dt=1e-3, params=over)
            np.testing.assert_allclose(res.x_final[i], tr.x[-1], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(res.b_hat_final[i], tr.b_hat[-1], rtol=1e-12, atol=1e-15)
    assert shared == [True, False, False]


def test_settle_time_is_nan_when_the_state_is_still_moving(model):
    # 0.2 s after starting at (-2, 1) the state is still far from the origin
    res = model.batch(np.array([[-2.0, 1.0]]), t_final=0.2, dt=1e-3, threads=1, progress=False)
    assert np.isnan(res.settle_time[0]) and np.linalg.norm(res.x_final[0]) > 0.1


def test_shape_errors_name_argument_expected_and_received(model):
    with pytest.raises(ShapeError, match=r"x0 must have shape \(N, 2\).*got \(3, 3\)"):
        model.batch(np.zeros((3, 3)), t_final=0.1, dt=1e-3)
    with pytest.raises(ShapeError, match=r"plant params must have shape \(2, 9\).*got \(2, 8\)"):
        model.batch(np.zeros((2, 2)), t_final=0.1, dt=1e-3, params=np.ones((2, 8)))
    with pytest.raises(ShapeError, match=r"plant params\['h'\] must be a scalar or have shape \(2,\), got \(3,\)"):
        model.batch(np.zeros((2, 2)), t_final=0.1, dt=1e-3, params={"h": [1, 2, 3]})
    with pytest.raises(ShapeError, match=r"hps_aftc_step: input 'x' must have shape \(2, 1\) or \(2,\), got \(3,\)"):
        model.controller_step([1, 2, 3], 0.0, [0, 0, 0], 1e-3)
    with pytest.raises(ShapeError, match=r"input 'xa' must have shape \(5, 1\) or \(5,\), got \(2, 2\)"):
        model.rk4_step(0.0, np.zeros((2, 2)))
    with pytest.raises(ParameterError, match=r"unknown plant parameter 'hh'.*known: \['a'"):
        model.batch(np.zeros((1, 2)), t_final=0.1, dt=1e-3, params={"hh": 1.0})
    with pytest.raises(ParameterError, match="x0 must be finite"):
        model.batch(np.array([[np.nan, 0.0]]), t_final=0.1, dt=1e-3)
    with pytest.raises(ParameterError, match="whole multiple of dt"):
        model.batch(np.zeros((1, 2)), t_final=0.10005, dt=1e-3)
    with pytest.raises(ParameterError, match=r"threads must be an integer in \[1, 1024\] \(MAX_THREADS\), got 0"):
        model.batch(np.zeros((1, 2)), t_final=0.1, dt=1e-3, threads=0)


def test_flags_are_recorded_and_shown(model):
    assert model.flags == model.library.flags
    assert "-std=c99" in model.flags and " ".join(model.flags) in model.describe()
    build = json.loads((model.library.path.parent / "build.json").read_text())
    assert build["flags"] == list(model.flags)
    res = model.batch(np.zeros((1, 2)), t_final=0.01, dt=1e-3, threads=1, progress=False)
    assert res.info["flags"] == list(model.flags) and res.info["backend"] == "casadi"
    assert res.info["wall_s"] > 0 and res.ns_per_step() > 0


def test_progress_bar_can_be_switched_off(model, monkeypatch, capsys):
    monkeypatch.setattr(_wrapper, "PROGRESS_MIN_WORK", 0)
    x0 = np.zeros((40, 2))
    model.batch(x0, t_final=0.01, dt=1e-3, threads=1, progress=False)
    assert capsys.readouterr().err == ""
    model.batch(x0, t_final=0.01, dt=1e-3, threads=1, progress=True)
    assert "hps_aftc batch" in capsys.readouterr().err


def test_missing_compiler_is_a_clear_error(model, tmp_path):
    with pytest.raises(CompilerNotFound, match="no C compiler found"):
        CompiledModel(model.folder, cc="no-such-compiler-aftc", cache_dir=tmp_path)


def test_for_closed_loop_caches_by_hash(tmp_path):
    cl = paper_closed_loop(switch="boundary", rho=0.05)
    a = CompiledModel.for_closed_loop(cl, cache_dir=tmp_path)
    b = CompiledModel.for_closed_loop(cl, cache_dir=tmp_path)
    assert a.folder == b.folder and b.library.cached
    assert a.layout["switch"] == "boundary" and a.layout["rho"] == 0.05


def test_saturated_controller_clips_at_the_limits(tmp_path):
    cl = paper_closed_loop(u_min=-20.0, u_max=20.0)
    m = CompiledModel.for_closed_loop(cl, cache_dir=tmp_path)
    assert m.name == "hps_aftc_sat"
    ref = controller_step_function(cl)
    for x in ([-2.0, 1.0], [2.0, -1.0], [0.01, 0.0]):
        u, s, xc = m.controller_step(x, 0.0, [0, 0, 0], 1e-3)
        np.testing.assert_allclose(u, np.asarray(ref(x, 0, [0, 0, 0], 1e-3, m.gain_vector, m.p_nominal)[0]).ravel(),
                                   rtol=1e-12)
        assert -20.0 <= u[0] <= 20.0
    # at (-2, 1), t = 0 the unlimited law of Eq. (29) asks for u = 28.7, more than the actuator gives
    u, _, _ = m.controller_step([-2.0, 1.0], 0.0, [0, 0, 0], 1e-3)
    assert u[0] == 20.0
