"""The comparison: generated baselines against their symbolic versions, python-control against CVODES,
and ``aftc compare`` from the command line (the singularity entry included)."""

from __future__ import annotations

import json
import shutil

import control
import numpy as np
import pytest

import aftc_sym as A
from aftc_sym import CONTROLLERS, build_model, simulate
from codegen import CompiledModel, SimdBatch
from codegen.cli import main

needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                              reason="no C compiler on PATH")
BASELINES = [c for c in CONTROLLERS if c != "aftc"]


@needs_cc
@pytest.mark.parametrize("name", BASELINES)
def test_generated_baseline_against_symbolic(name, tmp_path):
    """The generated step, output, RK4 step, simulator and SIMD kernel of every baseline, to 1e-12."""
    cl = build_model("hps", controller=name)
    model = CompiledModel.for_closed_loop(cl, cache_dir=tmp_path)
    rng = np.random.default_rng(1)
    out, rk4, step = cl.output_function(), cl.rk4_step_function(), cl.controller_step_function()
    k, pm, pp = cl.controller.gain_vector(), cl.p_model, cl.p_plant
    for _ in range(20):
        t = rng.uniform(0, 10)
        xa = np.concatenate([rng.uniform(-3, 3, 2), rng.uniform(-2, 2, cl.nxc)])
        x, xc = xa[:2], xa[2:]
        u, s = model.output(t, xa)
        u_ref, s_ref = out(t, xa, pp, pm)
        np.testing.assert_allclose(u, np.asarray(u_ref).ravel(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s, np.asarray(s_ref).ravel(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(model.rk4_step(t, xa, dt=1e-3), np.asarray(rk4(t, xa, pp, pm, 1e-3)).ravel(),
                                   rtol=1e-12, atol=1e-14)
        got = model.controller_step(x, t, xc, 1e-3)
        want = step(x, t, xc, 1e-3, k, pm)
        for g, w in zip(got, want):
            np.testing.assert_allclose(np.ravel(g), np.asarray(w).ravel(), rtol=1e-12, atol=1e-14)
    tr = model.simulate(t_final=2.0, dt=1e-3)
    ref = simulate(cl, t_final=2.0, dt=1e-3)
    np.testing.assert_allclose(tr.x, ref.x, rtol=1e-12, atol=1e-12)
    # the SIMD kernel over trajectories away from the TSM singular line
    x0 = rng.uniform(-3, 3, (64, 2))
    res = SimdBatch(cl).batch(x0, t_final=1.0, dt=1e-3, progress=False)
    want = np.array([simulate(cl, x0=x0[i], t_final=1.0, dt=1e-3).x[-1] for i in range(0, 64, 16)])
    np.testing.assert_allclose(res.x_final[::16], want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", ["aftc", "smc", "lqr", "aftc_fixed"])
def test_python_control_closed_loop_against_cvodes(name):
    """control.interconnect of the exported plant and controller, run by solve_ivp, against CVODES."""
    opts = {} if name == "lqr" else {"switch": "boundary"}
    cl = build_model("hps", controller=name, **opts)
    sys = A.closed_loop_system(cl)
    T = np.linspace(0.0, 5.0, 501)
    resp = control.input_output_response(sys, T, 0, cl.initial_state(), solve_ivp_method="LSODA",
                                         solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    ref = simulate(cl, t_final=5.0, dt=1e-2, method="cvodes")
    np.testing.assert_allclose(resp.outputs[:2].T, ref.x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(resp.outputs[2], ref.u[:, 0], rtol=0, atol=1e-5)
    assert sys.output_labels == ["x1", "x2", "u"]


def test_python_control_plant_linearisation_and_params():
    cl = build_model("hps")
    plant = A.plant_system(cl)
    lin = control.linearize(plant, [0.0, 0.0], [0.0])
    # Eq. (50) at the origin: d/dx1 of -b sin x1 + q cos x1 sin x1 is -b + q; d/dx2 of -a x2 is -a
    np.testing.assert_allclose(lin.A, [[0, 1], [-3.776 + 4.6e-6, -4 / 3]], atol=1e-8)
    np.testing.assert_allclose(lin.B, [[0], [1]], atol=1e-12)
    # parameters by name: the plant's truth, and the controller's with the model_ prefix
    lin11 = control.linearize(plant, [0.0, 0.0], [0.0], params={"a": 2.0})
    assert lin11.A[1, 1] == pytest.approx(-2.0, abs=1e-8)
    ctrl = A.controller_system(cl)
    assert ctrl.state_labels == ["z", "b0_hat", "b1_hat"] and ctrl.input_labels == ["x1", "x2"]
    y0 = ctrl.output(0.0, np.zeros(3), [-2.0, 1.0])
    y1 = ctrl.output(0.0, np.zeros(3), [-2.0, 1.0], params={"model_h": 0.0})
    # u = -(F + ...): taking h cos(w t) out of the controller's F moves u by +h at t = 0
    assert float(y1[0] - y0[0]) == pytest.approx(34 / 3, rel=1e-12)
    static = A.controller_system(build_model("hps", controller="lqr"))
    assert static.nstates == 0


def test_aftc_compare_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = main(["compare", "--controllers", "aftc,tsm,ntsm,smc,lqr", "--t-final", "4", "--dt", "1e-3",
               "--gain", "smc.c=3", "--gain", "k_sw=2", "--out", str(out), "--quiet"])
    assert rc == 0
    data = json.loads((out / "comparison.json").read_text())
    assert list(data["controllers"]) == ["aftc", "tsm", "ntsm", "smc", "lqr"]
    c = data["controllers"]
    assert c["smc"]["options"]["c"] == [3.0] and c["smc"]["options"]["k_sw"] == [2.0]
    assert c["tsm"]["options"]["k_sw"] == [2.0] and "k_sw" not in c["aftc"]["options"]
    for m in c.values():
        assert set(A.METRICS) <= set(m)
    # the numbers are those of a run of the same controller
    tr = simulate(build_model("hps", controller="smc", c=3, k_sw=2), t_final=4.0, dt=1e-3)
    assert c["smc"]["settle_time"] == pytest.approx(A.trajectory_metrics(tr)["settle_time"])
    assert c["aftc"]["b_hat_final"] is not None and c["smc"]["b_hat_final"] is None
    # the singularity entry: TSM infinite at t = 0 on x1 = 0, stopped; NTSM and AFTC finite
    sg = data["singularity"]
    assert sg["x0"] == [0.0, 1.0]
    assert sg["tsm"]["u_at_t0"] == "-inf" and sg["tsm"]["singular"] and sg["tsm"]["nonfinite_at"] == 0.0
    for name in ("aftc", "ntsm", "smc", "lqr"):
        assert isinstance(sg[name]["u_at_t0"], float) and not sg[name]["singular"]
    assert data["settings"]["dt"] == 1e-3 and data["settings"]["switch"] == "sign"
    md = (out / "comparison.md").read_text()
    assert "| `tsm` | -inf | yes | 0 |" in md
    for f in ("comparison_states.png", "comparison_control.png", "comparison_sliding.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, message", [
    (["--controllers", "aftc,nosuch"], "unknown controller 'nosuch'"),
    (["--controllers", "aftc,aftc"], "must not repeat"),
    (["--gain", "nosuch=1"], "no compared controller has an option 'nosuch'"),
    (["--gain", "lqr.c=1"], "unknown keyword"),
    (["--gain", "foo.c=1"], "'foo' is not among the compared controllers"),
    (["--controller", "smc"], "use --controllers"),
    (["--singular-x0", "1", "1"], "x1 = 0, x2 != 0"),
    (["--gain", "smc.c=-1"], "c must be > 0"),
])
def test_aftc_compare_bad_input(argv, message, tmp_path, capsys):
    rc = main(["compare", "--t-final", "0.01", "--dt", "1e-3", "--out", str(tmp_path / "o"), "--quiet", *argv])
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o" / "comparison.json").exists()


def test_controller_option_on_other_commands(tmp_path, capsys):
    out = tmp_path / "tsm.csv"
    assert main(["simulate", "--controller", "tsm", "--x0", "0", "1", "--t-final", "0.01", "--dt", "1e-3",
                 "--out", str(out)]) == 4                       # diverged: the file is written, exit 4
    assert "non-finite (singular) from t = 0 s" in capsys.readouterr().out
    assert main(["simulate", "--controller", "smc", "--gain", "c=3", "--gain", "c=4", "--t-final", "0.01",
                 "--out", str(tmp_path / "x.csv")]) == 2
    assert "--gain c given twice" in capsys.readouterr().err
    assert main(["simulate", "--controller", "lqr", "--eta", "3", "--t-final", "0.01",
                 "--out", str(tmp_path / "y.csv")]) == 2
    assert "unknown keyword(s) ['eta']" in capsys.readouterr().err
    assert main(["batch", "--controller", "ntsm", "--gain", "beta=3", "--n", "50", "--t-final", "1",
                 "--out", str(tmp_path / "b.npz")]) == 0
    assert "hps_ntsm" in capsys.readouterr().out
