"""``aftc verify`` on the plant's own domain: points from the box, tolerances from an error model, and
checks that still fail on wrong code.

The user's n = 3 model is the README's example file, ``docs/examples/attitude.py`` (Euler angles, valid
for |pitch| < pi/2 only). Independent references: numpy for the points' properties, a rotation-matrix
rigid body for the attitude model's physics, and a bit flipped in generated C for the wrong code.
"""

from __future__ import annotations

import hashlib
import json
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

import aftc_sym
from aftc_sym import ModelSpec, paper_closed_loop
from codegen import CompiledModel
from codegen.cli import main
from codegen.verify import function_points, run_verify, verify_functions
from codegen.verify._error_model import EPS64, PerturbedReference
from codegen.verify._verdicts import verdict_rows

REPO = Path(__file__).resolve().parents[1]
ATTITUDE = f"{REPO / 'docs' / 'examples' / 'attitude.py'}:model"
TRACK = {"kind": "sine", "params": {"amplitude": [0.5, 0.4], "frequency": [0.2, 0.4], "offset": [0.0, 0.8],
                                    "phase": [1.5707963267948966]}}
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


def _model(which):
    if which == "attitude":
        return ModelSpec(ATTITUDE).build()
    if which == "arm2_track":
        return ModelSpec("arm2", reference=TRACK).build()
    return ModelSpec(which).build()


@pytest.fixture(scope="module")
def attitude():
    return _model("attitude")


# -- the points ------------------------------------------------------------------------------------

def test_points_stay_in_the_box_and_reach_its_corners(attitude):
    cl = attitude
    bx = np.asarray(cl.plant.box)
    pts = function_points(cl, 20)
    xs = np.array([p.x for p in pts])
    assert np.all(xs >= bx[:, 0]) and np.all(xs <= bx[:, 1])
    assert np.max(np.abs(xs[:, 1])) == 1.0 < np.pi / 2          # pitch never near gimbal lock
    corners = {tuple(p.x) for p in pts if p.label == "corner"}
    assert len(corners) == 2 ** 6                                # every corner of the 6-dimensional box
    assert not any(p.group == "magnitude" for p in pts)          # the model declares none
    z = {p.label: p for p in pts if p.group == "special"}
    assert np.all(z["x = 0"].x == 0) and np.all(z["x1 = 0"].x[:3] == 0) and np.all(z["x2 = 0"].x[3:] == 0)
    s = z["s = 0"].x[3:] + z["s = 0"].xc[:3]                    # S = X2 + Z, Eq. (16)
    assert np.all(s == 0)
    # the controller's declared ranges: Z mirrors the X2 box, the estimates from b_hat(0) up
    xc = np.array([p.xc for p in pts])
    assert np.all(xc[:, :3] >= -1) and np.all(xc[:, :3] <= 1) and np.all(xc[:, 3:] >= 0)


def test_box_override_and_magnitudes_only_where_declared():
    cl = paper_closed_loop()
    pts = function_points(cl, 10, box=(0.5, 1.0))
    inside = [p for p in pts if p.group != "magnitude"]
    assert all(np.all((p.x >= 0.5) & (p.x <= 1.0)) for p in inside)
    assert not any(p.label.startswith("x") and "= 0" in p.label for p in pts)   # 0 is not in that box
    assert {p.label for p in pts if p.group == "magnitude"} == {"|x| = 1000", "|x| = 1e+06"}
    with pytest.raises(aftc_sym.ParameterError, match="magnitudes"):
        aftc_sym.Plant(name="p", n=1, params={}, f=lambda *a: 0, g=lambda *a: 1, d=lambda *a: 0, magnitudes=(-1,))


def test_tracking_s_zero_point_is_exactly_on_the_surface():
    cl = _model("arm2_track")
    p = next(p for p in function_points(cl, 0) if p.label == "s = 0")
    s = np.asarray(cl.output_function()(p.t, np.concatenate([p.x, p.xc]), cl.p_plant, cl.p_model)[1]).ravel()
    assert np.all(s == 0)


# -- the error model -------------------------------------------------------------------------------

def test_error_model_widens_only_where_the_function_is_ill_conditioned():
    import casadi as ca

    from codegen.verify import compare_arrays

    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ca.sign(x - 1) + x], ["x"], ["y"])
    pr = PerturbedReference(f)
    rng = np.random.default_rng(0)
    ref_at_1, sens_at_1 = pr(rng, EPS64, x=1.0)           # on the switch: a few ulps flip the sign
    ref_at_3, sens_at_3 = pr(rng, EPS64, x=3.0)
    assert sens_at_1["y"][0] >= 1.0 and sens_at_3["y"][0] < 1e-14
    ok = compare_arrays("f", "y", [1.0 + 1.0], ref_at_1["y"], sens=sens_at_1["y"])   # the other branch
    assert ok.passed and ok.worst["widened"] == 1
    # the same difference where the function is well-conditioned is an error
    bad = compare_arrays("f", "y", ref_at_3["y"] * (1 + 1e-9), ref_at_3["y"], sens=sens_at_3["y"])
    assert not bad.passed and bad.worst["widened"] == 0


# -- verify passes: the five models, the default build; the 256-bit and portable kernels ------------------

SMALL = dict(points=2, cvodes=False, simd_trajectories=16, t_final=1.0)


@pytest.mark.parametrize("which", ["pendulum", "arm2_track", "attitude"])
def test_verify_passes_on_the_default_build(which):
    # hps and arm2 with the default build: tests/test_verify.py and tests/test_arm2.py
    rep = run_verify(_model(which), generated=REPO / "generated", **SMALL)
    assert rep.passed, "\n".join(f"{r.name}: {r.worst}" for r in rep.failures())
    assert any(r.name.endswith("_simd_f32: steps") for r in rep.rows)


@pytest.mark.parametrize("which", ["hps", "arm2_track", "attitude"])
@pytest.mark.parametrize("build", [dict(vector_width=256), dict(portable=True)], ids=["256-bit", "portable"])
def test_verify_simd_passes_on_other_builds(which, build):
    rep = run_verify(_model(which), generated=REPO / "generated", only=["simd", "f32"], **SMALL, **build)
    assert rep.passed, "\n".join(f"{r.name}: {r.worst}" for r in rep.failures())
    f32 = next(r for r in rep.rows if r.name.endswith("steps"))
    assert ("256-bit" in f32.note) if "vector_width" in build else ("portable" in f32.note)


# -- and fails on wrong code -----------------------------------------------------------------------------

def _plant_a_bit(folder: Path, function: str) -> str:
    """Flip the lowest bit of the first digit of the first floating literal in ``function``'s C body.

    The edited file's hash goes into the manifest, as a generator that wrote it so would have: the folder
    is whole, and the comparison under test (not the manifest check) has to catch the fault.
    """
    for c_file in folder.glob("*.c"):
        text = c_file.read_text()
        head = text.find(f"/* {function}:(")
        if head < 0:
            continue
        m = re.compile(r"=(\d)\.\d+e[-+]\d+;").search(text, head)
        i = m.start(1)
        flipped = chr(ord(text[i]) ^ 1)                       # '6' -> '7': one bit of the source
        c_file.write_text(text[:i] + flipped + text[i + 1:])
        man_path = folder / "MANIFEST.json"
        man = json.loads(man_path.read_text())
        man["files"][c_file.name]["sha256"] = hashlib.sha256(c_file.read_bytes()).hexdigest()
        man_path.write_text(json.dumps(man, indent=2) + "\n")
        return f"{m.group(0)} -> ={flipped}{m.group(0)[2:]}"
    raise AssertionError(f"no {function} in {folder}")


def test_a_planted_single_bit_error_is_caught(tmp_path, capsys):
    folder = tmp_path / "hps_aftc"
    shutil.copytree(REPO / "generated" / "hps_aftc", folder)
    what = _plant_a_bit(folder, "hps_aftc_rk4")
    rows = verify_functions(paper_closed_loop(), CompiledModel(folder, cache_dir=tmp_path), points=5)
    failed = {r.name for r in rows if not r.passed}
    assert "hps_aftc_rk4: xa_next" in failed, what
    assert "hps_aftc_step: u" not in failed and "hps_aftc_out: u" not in failed     # the others untouched
    # the command line names the worst point and a command that reproduces it, and that command fails again
    assert main(["verify", "--generated", str(tmp_path), "--points", "5", "--only", "functions"]) == 1
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("FAIL functions / hps_aftc_rk4: xa_next"))
    block = out[out.index(line):]
    assert "worst: " in block and "x = [" in block and "reference" in block
    repro = next(ln for ln in block.splitlines() if ln.strip().startswith("reproduce: "))
    args = shlex.split(repro.split("reproduce: aftc ", 1)[1])
    assert "--point-index" in args
    assert main(args) == 1
    assert "FAIL functions / hps_aftc_rk4: xa_next" in capsys.readouterr().out


def test_clear_verdicts_must_agree_and_marginal_ones_compare_fractions():
    t_final = 10.0
    # 10 clearly settled, 10 clearly not: one clear verdict changed fails
    ref = np.array([[2.0, 1.5, 1.0]] * 10 + [[np.nan] * 3] * 10)
    wmin = np.array([1e-5] * 10 + [5e-3] * 10)
    got = ref[:, 1].copy()
    assert verdict_rows("s", "k", got, np.ones(20, bool), ref, wmin, t_final=t_final, note="")[0].passed
    got[3] = np.nan
    row = verdict_rows("s", "k", got, np.ones(20, bool), ref, wmin, t_final=t_final, note="")[0]
    assert not row.passed and row.worst["where"] == "trajectory 3"
    # all marginal (chattering across the tolerance at the end): per trajectory not applicable; a kernel
    # that settles all of them where the reference settles half fails the paired test
    ref = np.array([[np.nan, 9.8, 9.0]] * 50 + [[np.nan, np.nan, 9.0]] * 50)
    wmin = np.full(100, 8e-4)
    same = ref[:, 1][::-1].copy()                   # as many settled, other trajectories
    rows = verdict_rows("s", "k", same, np.ones(100, bool), ref, wmin, t_final=t_final, note="")
    assert rows[0].tolerance == "not applicable" and rows[1].passed
    rows = verdict_rows("s", "k", np.full(100, 9.9), np.ones(100, bool), ref, wmin, t_final=t_final, note="")
    assert not rows[1].passed


# -- the example model is a correct rigid body ------------------------------------------------------------

def _rot(eta):
    r, p, y = eta
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx                                                    # Z-Y-X: body to world


def test_attitude_model_is_euler_s_equation_in_euler_angles(attitude):
    # A torque-driven rigid body integrated as a rotation matrix and body rates (RK4 in numpy, no Euler
    # angles) ends where the model's open loop, integrated in Euler angles, ends.
    cl = attitude
    p = cl.plant.params
    J = np.diag([p["jx"], p["jy"], p["jz"]])
    tau = np.array([0.01, -0.02, 0.015])
    eta0, w0 = np.array([0.3, -0.4, 0.5]), np.array([0.2, 0.1, -0.3])

    def body(y):
        R, w = y[:9].reshape(3, 3), y[9:]
        wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.concatenate([(R @ wx).ravel(), np.linalg.solve(J, tau - np.cross(w, J @ w))])

    y = np.concatenate([_rot(eta0).ravel(), w0])
    dt, steps = 1e-3, 1000
    for _ in range(steps):
        k1 = body(y)
        k2 = body(y + dt / 2 * k1)
        k3 = body(y + dt / 2 * k2)
        k4 = body(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    R = y[:9].reshape(3, 3)
    want = np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])])

    import casadi as ca

    sr, cr, sp, cp = np.sin(eta0[0]), np.cos(eta0[0]), np.sin(eta0[1]), np.cos(eta0[1])
    W = np.array([[1, sr * sp / cp, cr * sp / cp], [0, cr, -sr], [0, sr / cp, cr / cp]])
    x = ca.SX.sym("x", 6)
    rhs = ca.Function("rhs", [x], [cl.plant.open_loop_rhs(x, 0.0, ca.DM(cl.p_plant), ca.DM(tau),
                                                          disturbance=False)])
    xs = np.concatenate([eta0, W @ w0])
    for _ in range(steps):
        k1 = np.asarray(rhs(xs)).ravel()
        k2 = np.asarray(rhs(xs + dt / 2 * k1)).ravel()
        k3 = np.asarray(rhs(xs + dt / 2 * k2)).ravel()
        k4 = np.asarray(rhs(xs + dt * k3)).ravel()
        xs = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.max(np.abs(xs[:3] - want)) < 1e-12           # measured: 8.9e-16 rad
