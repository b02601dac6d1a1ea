"""A model the toolkit has never seen, through every command; the plant's truth apart from the controller's model.

The model is a Duffing oscillator with an input gain of 2, written to a file
in the test (``PATH.py:FUNCTION``). References are independent of the code
under test: a numpy RK4 of the closed loop written here from Eqs. (14), (16),
(29)-(31) (controller with ``p_model``, plant with ``p_plant``), the symbolic
RK4 (``aftc_sym.simulate``) for the compiled back ends, and the C compiler and
``nm`` for the generated code.
"""

from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import aftc_sym
from aftc_sym import ModelSpec, Trajectory, simulate
from codegen import CompiledModel, SimdBatch, model_hash
from codegen.cli import main

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")
STRICT = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror")
REPO = Path(__file__).resolve().parents[1]

DUFFING = textwrap.dedent('''
    import casadi as ca
    import aftc_sym as A

    P = {"delta": 0.3, "alpha": -1.0, "beta": 1.0, "gamma": 0.5, "omega": 1.2, "b": 2.0, "d_0": 0.1, "d_x2": 0.1}


    def model():
        plant = A.Plant(
            name="duffing", n=1, params=P,
            f=lambda x1, x2, t, p: (-p["delta"] * x2 - p["alpha"] * x1 - p["beta"] * x1**3
                                    + p["gamma"] * ca.cos(p["omega"] * t)),
            g=lambda x1, x2, t, p: p["b"],
            d=lambda x1, x2, t, p: p["d_0"] * ca.sin(2 * t) + p["d_x2"] * x2 * ca.cos(3 * t),
            x0=(1.0, 0.0), d_bound=(0.1, 0.1), units=("m", "m/s", "N"), horizon=5.0)
        law = A.AFTCLaw(A.NTSMSurface(k1=4, k2=8, k3=6, k4=2, alpha1=0.6), eta=12, kappa=(1.0, 0.1))
        return A.ClosedLoop(plant, law)
''')
P = {"delta": 0.3, "alpha": -1.0, "beta": 1.0, "gamma": 0.5, "omega": 1.2, "b": 2.0, "d_0": 0.1, "d_x2": 0.1}
GAINS = dict(k1=4.0, k2=8.0, k3=6.0, k4=2.0, a1=0.6, a2=2 * 0.6 / 1.6, eta=12.0, kappa0=1.0, kappa1=0.1)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("user-model")
    (d / "duffing.py").write_text(DUFFING)
    return f"{d / 'duffing.py'}:model"


@pytest.fixture(scope="module")
def generated(model_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("user-generated")
    assert main(["codegen", "--model", model_file, "--out", str(out), "--quiet"]) == 0
    return out


def _numpy_loop(x0, t_final, dt, pp, pm):
    """RK4 of the closed loop written from the paper: the controller knows pm, the plant is pp."""
    g = GAINS

    def sp(x, a):
        return np.sign(x) * np.abs(x) ** a

    def f(t, x1, x2, p):
        return -p["delta"] * x2 - p["alpha"] * x1 - p["beta"] * x1 ** 3 + p["gamma"] * np.cos(p["omega"] * t)

    def rhs(t, y):
        x1, x2, z, b0, b1 = y
        eq = g["k1"] * sp(x1, g["a1"]) + g["k2"] * sp(x2, g["a2"]) + g["k3"] * x1 + g["k4"] * x1 ** 3   # Eq. (16)
        s = x2 + z
        xn = np.hypot(x1, x2)
        u = -(f(t, x1, x2, pm) + eq + g["eta"] * s + (b0 + b1 * xn) * np.sign(s)) / pm["b"]          # Eq. (29)
        d = pp["d_0"] * np.sin(2 * t) + pp["d_x2"] * x2 * np.cos(3 * t)
        return np.array([x2, f(t, x1, x2, pp) + d + pp["b"] * u, eq, g["kappa0"] * abs(s),
                         g["kappa1"] * abs(s) * xn])                                                # Eqs. (30)-(31)

    n = int(round(t_final / dt))
    y = np.array([*x0, 0.0, 0.0, 0.0])
    out = [y]
    for k in range(n):
        t = k * dt
        k1 = rhs(t, y)
        k2 = rhs(t + dt / 2, y + dt / 2 * k1)
        k3 = rhs(t + dt / 2, y + dt / 2 * k2)
        k4 = rhs(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(y)
    return np.array(out)


def test_simulate_a_model_file_matches_numpy(model_file, tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--model", model_file, "--t-final", "2", "--dt", "1e-3", "--out", str(out),
                 "--plot", str(tmp_path / "run.png")]) == 0
    assert "wrote" in capsys.readouterr().out
    tr = Trajectory.load(out)
    ref = _numpy_loop((1.0, 0.0), 2.0, 1e-3, P, P)
    np.testing.assert_allclose(tr.x, ref[:, :2], rtol=0, atol=1e-10)
    np.testing.assert_allclose(tr.b_hat, ref[:, 3:], rtol=0, atol=1e-10)
    assert tr.info["model"] == "duffing_aftc" and tr.info["units"] == ["m", "m/s", "N"]
    assert (tmp_path / "run.png").stat().st_size > 20_000


def test_mismatch_between_plant_and_model_is_simulated_as_numpy_does(model_file, generated):
    cl = aftc_sym.load_model(model_file)
    pp = dict(P, delta=0.5, b=1.6, gamma=0.8)          # the truth differs from what the controller believes
    ref = _numpy_loop((1.0, 0.0), 3.0, 1e-3, pp, P)
    tr = simulate(cl, t_final=3.0, dt=1e-3, params={k: pp[k] for k in ("delta", "b", "gamma")})
    np.testing.assert_allclose(np.column_stack([tr.x, tr.z, tr.b_hat]), ref, rtol=0, atol=1e-10)
    nominal = simulate(cl, t_final=3.0, dt=1e-3)
    assert np.max(np.abs(nominal.x - tr.x)) > 1e-3       # the mismatch changes the trajectory
    # the controller that knows the truth is the other reference
    both = simulate(cl, t_final=3.0, dt=1e-3, params={"b": 1.6}, model_params={"b": 1.6})
    np.testing.assert_allclose(np.column_stack([both.x, both.z, both.b_hat]),
                               _numpy_loop((1.0, 0.0), 3.0, 1e-3, dict(P, b=1.6), dict(P, b=1.6)), atol=1e-10)
    # compiled: the generated simulator and the batch entry keep the two parameter sets apart
    m = CompiledModel(generated / "duffing_aftc")
    got = m.simulate(t_final=3.0, dt=1e-3, params={k: pp[k] for k in ("delta", "b", "gamma")})
    np.testing.assert_allclose(got.x, tr.x, rtol=0, atol=1e-12)
    res = m.batch(np.array([[1.0, 0.0]] * 3), t_final=3.0, dt=1e-3, params={"b": np.array([2.0, 1.6, 2.0])},
                  model_params={"b": np.array([2.0, 2.0, 1.6])}, progress=False)
    for i, (b_plant, b_model) in enumerate(((2.0, 2.0), (1.6, 2.0), (2.0, 1.6))):
        want = _numpy_loop((1.0, 0.0), 3.0, 1e-3, dict(P, b=b_plant), dict(P, b=b_model))[-1]
        np.testing.assert_allclose(res.x_final[i], want[:2], rtol=0, atol=1e-10)


def test_generated_code_is_strict_c99_prefixed_and_heap_free(generated, tmp_path):
    folder = generated / "duffing_aftc"
    man = json.loads((folder / "MANIFEST.json").read_text())
    assert man["layout"]["spec"]["model"].endswith("duffing.py:model")
    assert man["layout"]["param_names"] == list(P) and man["layout"]["units"] == ["m", "m/s", "N"]
    assert all(name.startswith("duffing_aftc_") for name in man["files"])
    cc = shutil.which("cc") or shutil.which("gcc")
    for src in sorted(folder.glob("*.c")):
        for extra in ((), ("-DDUFFING_AFTC_F32",)):
            obj = tmp_path / (src.stem + "".join(extra) + ".o")
            proc = subprocess.run([cc, *STRICT, *extra, f"-I{folder}", "-c", str(src), "-o", str(obj)],
                                  capture_output=True, text=True)
            assert proc.returncode == 0, proc.stderr
            nm = subprocess.run(["nm", "--defined-only", "-g", str(obj)], capture_output=True, text=True,
                                check=True).stdout.split()
            exported = [s for s in nm[2::3]]
            assert exported and all(s.startswith("duffing_aftc_") for s in exported), (src.name, exported)
            undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout
            assert "malloc" not in undefined and "free" not in undefined


def test_verify_passes_on_the_model_file(model_file, generated, capsys):
    assert main(["verify", "--model", model_file, "--generated", str(generated), "--points", "10",
                 "--simd-trajectories", "200"]) == 0
    out = capsys.readouterr().out
    assert f"compiled code from {generated / 'duffing_aftc'}" in out
    assert "duffing_aftc_step: u" in out and "duffing_aftc_simd (tied): x1" in out and "FAIL" not in out


@pytest.mark.parametrize("backend", ["casadi", "simd"])
def test_batch_of_the_model_file_equals_the_symbolic_rk4(model_file, backend, tmp_path, capsys):
    out = tmp_path / "b.npz"
    assert main(["batch", "--model", model_file, "--n", "12", "--seed", "4", "--box", "-1.5", "1.5",
                 "--t-final", "1", "--dt", "1e-3", "--backend", backend, "--out", str(out), "--no-progress"]) == 0
    cl = aftc_sym.load_model(model_file)
    with np.load(out) as d:
        x0, xf, bf = d["x0"], d["x_final"], d["b_hat_final"]
    for i in range(x0.shape[0]):
        tr = simulate(cl, x0=x0[i], t_final=1.0, dt=1e-3)
        want = np.concatenate([tr.x[-1], tr.b_hat[-1]])
        got = np.concatenate([xf[i], bf[i]])
        scale = max(np.linalg.norm(x0[i]), 1.0)
        assert np.max(np.abs(got - want)) <= 1e-12 * scale, (backend, i, got - want)


def test_firmware_loop_of_the_model_file_on_the_host(model_file, generated, tmp_path, capsys):
    report = tmp_path / "report.json"
    assert main(["embedded", "--model", model_file, "--generated", str(generated), "--host-only",
                 "--report", str(report)]) == 0
    out = capsys.readouterr().out
    assert "duffing_aftc" in out and "all checks passed" in out
    assert list(json.loads(report.read_text())) == ["duffing_aftc"]


def test_two_models_side_by_side_in_one_program(model_file, generated, tmp_path):
    # The paper's controller and the user's in one firmware: every symbol carries its model's prefix.
    prog = tmp_path / "both.c"
    prog.write_text(textwrap.dedent("""
        #include <stdio.h>
        #include "hps_aftc_controller.h"
        #include "duffing_aftc_controller.h"
        int main(void)
        {
            static hps_aftc_controller a;
            static duffing_aftc_controller b;
            double x[2] = {-2.0, 1.0}, ua, ub, sa, sb;
            if (hps_aftc_controller_init(&a, 1e-3, NULL, NULL) || duffing_aftc_controller_init(&b, 1e-3, NULL, NULL))
                return 1;
            if (hps_aftc_controller_step(&a, 0.0, x, &ua, &sa) || duffing_aftc_controller_step(&b, 0.0, x, &ub, &sb))
                return 1;
            printf("%.17g %.17g\\n", ua, ub);
            return 0;
        }
    """))
    hps = REPO / "generated" / "hps_aftc"
    duff = generated / "duffing_aftc"
    cc = shutil.which("cc") or shutil.which("gcc")
    exe = tmp_path / "both"
    subprocess.run([cc, *STRICT, f"-I{hps}", f"-I{duff}", str(prog), str(hps / "hps_aftc_controller.c"),
                    str(hps / "hps_aftc_step.c"), str(duff / "duffing_aftc_controller.c"),
                    str(duff / "duffing_aftc_step.c"), "-lm", "-o", str(exe)], check=True)
    ua, ub = (float(v) for v in subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split())
    for u, cl in ((ua, aftc_sym.paper_closed_loop()), (ub, aftc_sym.load_model(model_file))):
        f = cl.controller_step_function()
        want = float(f([-2, 1], 0, cl.controller.initial_state(), 1e-3, cl.controller.gain_vector(), cl.p_model)[0])
        assert u == pytest.approx(want, rel=1e-14), cl.name


def test_the_spec_of_a_model_file_rebuilds_in_another_process(model_file, tmp_path):
    spec = ModelSpec(model_file, options={"eta": 20.0}, plant_params={"b": 1.5})
    blob = tmp_path / "spec.pkl"
    blob.write_bytes(pickle.dumps(spec))
    code = ("import pickle, sys; from codegen import model_hash; "
            "cl = pickle.load(open(sys.argv[1], 'rb')).build(); print(model_hash(cl))")
    out = subprocess.run([sys.executable, "-c", code, str(blob)], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout.strip() == model_hash(spec.build())
    cl = spec.build()
    assert cl.controller.eta.tolist() == [20.0] and cl.p_plant[list(P).index("b")] == 1.5
    assert cl.p_model[list(P).index("b")] == 2.0


@pytest.mark.parametrize("case, text, fn, words", [
    ("missing file", None, "model", ("does not exist",)),
    ("no such function", "def other():\n    pass\n", "model", ("defines no function 'model'", "other")),
    ("raises on import", "raise RuntimeError('broken at import')\n", "model", ("RuntimeError", "broken at import")),
    ("raises while building", "def model():\n    raise ValueError('no plant')\n", "model",
     ("model() raised ValueError", "no plant")),
    ("returns something else", "def model():\n    return 42\n", "model", ("returned int", "ClosedLoop")),
    ("not a function", "model = 3\n", "model", ("is not a function", "type int")),
])
def test_model_file_errors_exit_2_naming_file_and_function(case, text, fn, words, tmp_path, capsys):
    path = tmp_path / "m.py"
    if text is not None:
        path.write_text(text)
    for command in (["simulate", "--out", str(tmp_path / "x.csv")], ["codegen", "--out", str(tmp_path / "g")],
                    ["batch", "--n", "2", "--out", str(tmp_path / "b.npz")]):
        rc = main([command[0], "--model", f"{path}:{fn}", *command[1:]])
        err = capsys.readouterr().err
        assert rc == 2, (case, command, err)
        assert str(path) in err and "Traceback" not in err
        for w in words:
            assert w in err, (case, w, err)
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "b.npz").exists()
