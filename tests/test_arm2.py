"""The two-link manipulator ``arm2`` (Remark 4): physics checked apart from the controller, then the closed loop.

Independent references: the textbook matrices of Spong, Hutchinson and
Vidyasagar written again in numpy; the equations of motion derived here by
CasADi's automatic differentiation from the kinetic and potential energy of
the two links (centre-of-mass positions, no matrices); finite differences of
``M(q)``; the total energy along an RK4 run; a numpy implementation of the
law of Eq. (46) in error coordinates; CasADi's own evaluation of the
symbolic model against the generated C.
"""

from __future__ import annotations

import math
import shutil

import casadi as ca
import numpy as np
import pytest

import aftc_sym as A
from aftc_sym.models._arm2 import ARM2_PARAMS, arm2_coriolis, arm2_mass_matrix
from aftc_sym.studies._reproduce_arm2 import ARM2_PLANT_PARAMS, ARM2_SCENARIOS, arm2_scenario
from codegen.cli import main as aftc_main

P = dict(ARM2_PARAMS)
NAMES = tuple(P)


def _pvec(p):
    return np.array([p[k] for k in NAMES])


# -- numpy, from the textbook ------------------------------------------------------

def mass_np(q, p=P):
    c2 = np.cos(q[1])
    m11 = p["m1"] * p["lc1"] ** 2 + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2 + 2 * p["l1"] * p["lc2"] * c2) \
        + p["i1"] + p["i2"]
    m12 = p["m2"] * (p["lc2"] ** 2 + p["l1"] * p["lc2"] * c2) + p["i2"]
    m22 = p["m2"] * p["lc2"] ** 2 + p["i2"]
    return np.array([[m11, m12], [m12, m22]])


def coriolis_np(q, qd, p=P):
    h = -p["m2"] * p["l1"] * p["lc2"] * np.sin(q[1])
    return np.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])


def gravity_np(q, p=P):
    g2 = p["m2"] * p["lc2"] * p["g"] * np.cos(q[0] + q[1])
    return np.array([(p["m1"] * p["lc1"] + p["m2"] * p["l1"]) * p["g"] * np.cos(q[0]) + g2, g2])


def tau_d_np(t, q, qd, p=P):
    s, c = np.sin(p["d_w"] * t), np.cos(p["d_w"] * t)
    return p["d_0"] * np.array([s, c]) + p["d_q"] * c * q + p["d_v"] * s * qd


def energy_np(q, qd, p=P):
    """The issue's total energy, ``1/2 q'^T M q' + m1 g lc1 sin q1 + m2 g (l1 sin q1 + lc2 sin(q1 + q2))``."""
    return 0.5 * qd @ mass_np(q, p) @ qd + p["m1"] * p["g"] * p["lc1"] * np.sin(q[0]) \
        + p["m2"] * p["g"] * (p["l1"] * np.sin(q[0]) + p["lc2"] * np.sin(q[0] + q[1]))


def _random_params(rng):
    p = {k: v * rng.uniform(0.7, 1.3) for k, v in P.items()}
    p["fv1"], p["fv2"] = rng.uniform(0, 0.5, 2)
    return p


def _known(plant):
    x1, x2, t, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("t"), ca.SX.sym("p", plant.n_params)
    f, g, d = plant.expressions(x1, x2, t, p)
    return ca.Function("fgd", [t, x1, x2, p], [f, g, d])


# -- the plant's matrices -------------------------------------------------------------

def test_plant_F_G_D_are_spongs_equations_solved_for_the_acceleration():
    fgd = _known(A.arm2())
    rng = np.random.default_rng(1)
    for _ in range(50):
        p = _random_params(rng)
        q, qd, t = rng.uniform(-math.pi, math.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(0, 10)
        f, g, d = (np.asarray(v) for v in fgd(t, q, qd, _pvec(p)))
        m = mass_np(q, p)
        fric = np.array([p["fv1"] * qd[0], p["fv2"] * qd[1]])
        np.testing.assert_allclose(f.ravel(), -np.linalg.solve(m, coriolis_np(q, qd, p) @ qd + gravity_np(q, p)
                                                              + fric), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g, np.linalg.inv(m), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d.ravel(), np.linalg.solve(m, tau_d_np(t, q, qd, p)), rtol=1e-12, atol=1e-12)


def test_equations_of_motion_follow_from_the_energy_of_the_links():
    # Lagrange from the links' centre-of-mass kinematics alone: no M, C or G written here.
    q, qd, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("p", len(NAMES))
    pp = dict(zip(NAMES, ca.vertsplit(p)))
    c1 = ca.vertcat(pp["lc1"] * ca.cos(q[0]), pp["lc1"] * ca.sin(q[0]))
    c2 = ca.vertcat(pp["l1"] * ca.cos(q[0]) + pp["lc2"] * ca.cos(q[0] + q[1]),
                    pp["l1"] * ca.sin(q[0]) + pp["lc2"] * ca.sin(q[0] + q[1]))
    v1, v2 = ca.jtimes(c1, q, qd), ca.jtimes(c2, q, qd)
    T = 0.5 * pp["m1"] * ca.dot(v1, v1) + 0.5 * pp["i1"] * qd[0] ** 2 + 0.5 * pp["m2"] * ca.dot(v2, v2) \
        + 0.5 * pp["i2"] * (qd[0] + qd[1]) ** 2
    V = pp["g"] * (pp["m1"] * c1[1] + pp["m2"] * c2[1])              # gravity along -y
    M = ca.hessian(T, qd)[0]
    # d/dt dT/dq' - dT/dq + dV/dq = tau:  M q'' + (d(dT/dq')/dq) q' - dT/dq + dV/dq = tau
    rest = ca.mtimes(ca.jacobian(ca.gradient(T, qd), q), qd) - ca.gradient(T, q) + ca.gradient(V, q)
    lag = ca.Function("lag", [q, qd, p], [M, rest])
    fgd = _known(A.arm2())
    rng = np.random.default_rng(2)
    for _ in range(50):
        pv = _pvec({**_random_params(rng), "fv1": 0.0, "fv2": 0.0})
        qv, qdv = rng.uniform(-math.pi, math.pi, 2), rng.uniform(-3, 3, 2)
        m, r = (np.asarray(v) for v in lag(qv, qdv, pv))
        f, g, _ = (np.asarray(v) for v in fgd(0.0, qv, qdv, pv))
        np.testing.assert_allclose(np.linalg.inv(g), m, rtol=1e-11, atol=1e-12)      # G_u = M^-1
        np.testing.assert_allclose(f.ravel(), -np.linalg.solve(m, r.ravel()), rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("params", [{}, {"m1": 0.3, "m2": 4.0, "lc2": 0.95, "i2": 0.01, "l1": 0.4}])
def test_mass_matrix_is_symmetric_positive_definite_over_the_whole_range_of_q2(params):
    p = {**P, **params}
    q2 = np.linspace(-math.pi, math.pi, 1441)
    mf = ca.Function("M", [q := ca.SX.sym("q", 2), ps := ca.SX.sym("p", len(NAMES))],
                     [arm2_mass_matrix(q, dict(zip(NAMES, ca.vertsplit(ps))))])
    lam_min = np.inf
    for v in q2:
        m = np.asarray(mf([0.3, v], _pvec(p)))
        assert m[0, 1] == m[1, 0]
        np.testing.assert_allclose(m, mass_np(np.array([0.3, v]), p), rtol=1e-14, atol=1e-15)
        lam = np.linalg.eigvalsh(m)
        lam_min = min(lam_min, lam[0])
        assert lam[0] > 0
    # M depends on cos q2 only, and det M = a - b cos^2 q2 with b > 0: smallest at q2 = 0
    a = (p["m1"] * p["lc1"] ** 2 + p["i1"]) * (p["m2"] * p["lc2"] ** 2 + p["i2"]) \
        + p["m2"] * p["l1"] ** 2 * (p["m2"] * p["lc2"] ** 2 + p["i2"])
    det_min = a - (p["m2"] * p["l1"] * p["lc2"]) ** 2
    assert det_min > 0
    np.testing.assert_allclose(np.linalg.det(mass_np(np.array([0.0, 0.0]), p)), det_min, rtol=1e-12)
    if not params:
        # the documented true bound uses lambda_min(M) over q2 (d_bound = d_0 / lambda_min)
        assert A.arm2().d_bound[0] == pytest.approx(P["d_0"] / lam_min, rel=1e-6)


def test_mdot_minus_2c_is_skew_symmetric_analytically_and_by_finite_differences():
    q, p = ca.SX.sym("q", 2), ca.SX.sym("p", len(NAMES))
    pp = dict(zip(NAMES, ca.vertsplit(p)))
    qd = ca.SX.sym("qd", 2)
    M = arm2_mass_matrix(q, pp)
    mdot = ca.reshape(ca.jtimes(ca.vec(M), q, qd), 2, 2)          # analytic dM/dt along q'
    n_an = ca.Function("N", [q, qd, p], [mdot - 2 * arm2_coriolis(q, qd, pp)])
    mf = ca.Function("M", [q, p], [M])
    cf = ca.Function("C", [q, qd, p], [arm2_coriolis(q, qd, pp)])
    rng = np.random.default_rng(3)
    for _ in range(50):
        pv = _pvec(_random_params(rng))
        qv, qdv = rng.uniform(-math.pi, math.pi, 2), rng.uniform(-3, 3, 2)
        n = np.asarray(n_an(qv, qdv, pv))
        np.testing.assert_allclose(n + n.T, 0, atol=1e-13)
        h = 1e-6
        mdot_fd = (np.asarray(mf(qv + h * qdv, pv)) - np.asarray(mf(qv - h * qdv, pv))) / (2 * h)
        n_fd = mdot_fd - 2 * np.asarray(cf(qv, qdv, pv))
        np.testing.assert_allclose(n_fd + n_fd.T, 0, atol=1e-8)
        np.testing.assert_allclose(n_fd, n, atol=1e-8)
        x = rng.normal(size=2)
        assert abs(x @ n @ x) < 1e-12 * (1 + np.abs(n).max())


# -- energy ------------------------------------------------------------------------------

def _energy_drift(tr, p=P):
    e = np.array([energy_np(x[:2], x[2:], p) for x in tr.x])
    return np.max(np.abs(e - e[0])), e


def test_energy_is_conserved_without_input_friction_and_disturbance(tmp_path, capsys):
    # through the command line at dt = 1e-3, then at dt/2: RK4's error falls by about 2^4
    out = tmp_path / "ol.csv"
    assert aftc_main(["simulate", "--model", "arm2", "--open-loop", "--no-disturbance", "--t-final", "3",
                      "--dt", "1e-3", "--out", str(out)]) == 0
    assert "open loop U = 0, no disturbance" in capsys.readouterr().out
    tr = A.Trajectory.load(out)
    assert np.all(tr.u == 0) and np.isnan(tr.s).all()
    drift, e = _energy_drift(tr)
    kinetic = max(0.5 * x[2:] @ mass_np(x[:2]) @ x[2:] for x in tr.x)
    assert kinetic > 10          # the arm falls and swings: the check is not of a resting arm
    assert drift < 1e-5 * kinetic
    cl = A.build_model("arm2").without_disturbance()
    drift_half, _ = _energy_drift(A.simulate_open_loop(cl, t_final=3.0, dt=5e-4, disturbance=False))
    assert 8 < drift / drift_half < 32
    # with the disturbance torque the energy is not conserved (the switch does something)
    drift_d, _ = _energy_drift(A.simulate_open_loop(A.build_model("arm2"), t_final=3.0, dt=1e-3))
    assert drift_d > 1e3 * drift


def test_viscous_friction_only_dissipates():
    cl = A.build_model("arm2", plant_params={"fv1": 0.3, "fv2": 0.2}).without_disturbance()
    tr = A.simulate_open_loop(cl, t_final=3.0, dt=1e-3, disturbance=False)
    p = {**P, "fv1": 0.3, "fv2": 0.2}
    e = np.array([energy_np(x[:2], x[2:], p) for x in tr.x])
    assert np.all(np.diff(e) < 1e-9)                     # dE/dt = -fv1 q1'^2 - fv2 q2'^2 <= 0
    assert e[-1] < e[0] - 1.0


# -- the law in error coordinates, against numpy ----------------------------------------

def _sp(x, a):
    return np.sign(x) * np.abs(x) ** a


def test_tracking_control_is_eq46_with_feed_forward_at_random_points():
    cl = A.build_model("arm2", reference={"kind": "quintic", "params": {"start": [-0.4, 0.9], "end": [0.6, 0.2],
                                                                         "duration": [2.0, 1.5], "t0": [0.5, 1.0]}})
    law = cl.controller
    g = law.gains()
    k1, k2, k3, k4, eta = g["k1"], g["k2"], g["k3"], g["k4"], g["eta"]
    a1 = law.surface.alpha1
    a2 = 2 * a1 / (1 + a1)
    kappa = g["kappa"]
    rhs = cl.rhs_function()
    out = cl.output_function()
    pm = _pvec({**P, "m2": 1.3})
    pp = _pvec(P)

    def ref_np(t):
        start, end, dur, t0 = np.array([-0.4, 0.9]), np.array([0.6, 0.2]), np.array([2.0, 1.5]), np.array([0.5, 1])
        tau = np.clip((t - t0) / dur, 0, 1)
        r = start + (end - start) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        rd = (end - start) / dur * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
        rdd = (end - start) / dur**2 * (60 * tau - 180 * tau**2 + 120 * tau**3)
        return r, rd, rdd

    rng = np.random.default_rng(4)
    pm_d = dict(zip(NAMES, pm))
    for _ in range(40):
        t = rng.uniform(0, 3)
        xa = np.concatenate([rng.uniform(-2, 2, 4), rng.uniform(-1, 1, 2), rng.uniform(0, 2, 3)])
        q, qd, z, bh = xa[:2], xa[2:4], xa[4:6], xa[6:9]
        r, rd, rdd = ref_np(t)
        e1, e2 = q - r, qd - rd
        m = mass_np(q, pm_d)
        f = -np.linalg.solve(m, coriolis_np(q, qd, pm_d) @ qd + gravity_np(q, pm_d))
        s = e2 + z                                                            # Eq. (44)
        eq = k1 * _sp(e1, a1) + k2 * _sp(e2, a2) + k3 * e1 + k4 * e1**3
        phi = np.array([1.0, np.linalg.norm(q), np.linalg.norm(qd)])         # regressors of the measured state
        u = -m @ (f - rdd + eq + eta * s + (bh @ phi) * np.sign(s))          # Eq. (46), G^-1 = M
        u_s, s_s = (np.asarray(v).ravel() for v in out(t, xa, pp, pm))
        np.testing.assert_allclose(s_s, s, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(u_s, u, rtol=1e-11, atol=1e-11)
        xdot = np.asarray(rhs(t, xa, pp, pm)).ravel()
        ptrue = dict(zip(NAMES, pp))
        mt = mass_np(q, ptrue)
        acc = np.linalg.solve(mt, u + tau_d_np(t, q, qd, ptrue) - coriolis_np(q, qd, ptrue) @ qd
                              - gravity_np(q, ptrue))
        np.testing.assert_allclose(xdot, np.concatenate([qd, acc, eq, kappa * np.linalg.norm(s) * phi]),
                                   rtol=1e-11, atol=1e-10)


# -- the closed loop: finite-time regulation and tracking ------------------------------------

@pytest.fixture(scope="module")
def scenario_runs():
    runs = {}
    for name in ARM2_SCENARIOS:
        cl, x0, t_final = arm2_scenario(name)
        runs[name] = (cl, A.simulate(cl, x0=x0, t_final=t_final, dt=1e-4))
    return runs


@pytest.mark.parametrize("name", sorted(ARM2_SCENARIOS))
def test_errors_reach_1e3_in_finite_time_and_stay(scenario_runs, name):
    cl, tr = scenario_runs[name]
    # the plant is the heavier one; the controller believes the nominal masses
    assert tr.info["params"]["m2"] == ARM2_PLANT_PARAMS["m2"] and tr.info["model_params"]["m2"] == 1.0
    sc = ARM2_SCENARIOS[name]
    if sc["reference"] is None:
        r = np.zeros((tr.t.size, 2))
        assert tr.ref is None
    else:
        pr = sc["reference"]["params"]
        w = 2 * np.pi * np.array(pr["frequency"])
        r = np.array(pr["offset"]) + np.array(pr["amplitude"]) * np.sin(np.outer(tr.t, w) + np.array(pr["phase"]))
        np.testing.assert_allclose(tr.ref[:, :2], r, rtol=0, atol=1e-14)
    err = np.linalg.norm(tr.x[:, :2] - r, axis=1)
    assert err[0] > 0.2                                  # it starts away from the reference
    above = np.nonzero(err >= 1e-3)[0]
    t_settle = tr.t[above[-1] + 1]
    assert t_settle < tr.t[-1] - 1.0                     # reached, and held for at least the last second
    assert err[tr.t >= t_settle].max() < 1e-3
    assert err[-int(0.5 / 1e-4):].max() < 1e-4           # and deep below it at the end
    assert np.all(np.diff(tr.b_hat, axis=0) >= 0)        # Eqs. (47)-(49): the estimates never decrease
    assert np.abs(tr.u).max() < 100                      # torques of tens of N m


def test_reproduce_example_arm2_writes_figures_and_a_summary_of_both_scenarios(tmp_path, capsys):
    out = tmp_path / "arm2"
    assert aftc_main(["reproduce", "--example", "arm2", "--out", str(out), "--dt", "1e-3", "--t-final", "2",
                      "--quiet"]) == 0
    import json

    s = json.loads((out / "summary.json").read_text())
    for name in ("regulation", "tracking"):
        e = s[name]
        for key in ("settle_time", "e_max_last_1s", "u_max", "b_hat_final", "t_final", "dt", "plant_params",
                    "model_params"):
            assert key in e, (name, key)
        assert (out / f"arm2_{name}.png").stat().st_size > 10_000
        assert e["plant_params"]["m1"] == 1.1 and e["model_params"]["m1"] == 1.0
        # the numbers are those of the scenario's own run
        cl, x0, _ = arm2_scenario(name)
        tr = A.simulate(cl, x0=x0, t_final=2.0, dt=1e-3)
        assert e["u_max"] == float(np.abs(tr.u).max())
        assert e["e_max_last_1s"] == float(tr.e1_norm[tr.t >= 1.0 - 1e-12].max())
        assert e["b_hat_final"] == tr.b_hat[-1].tolist()
    assert aftc_main(["reproduce", "--example", "pendulum", "--out", str(tmp_path / "x")]) == 2
    assert "--example must be one of ['arm2', 'hps']" in capsys.readouterr().err


# -- generated code ----------------------------------------------------------------------------

needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                              reason="no C compiler on PATH")


@needs_cc
@pytest.mark.parametrize("reference", [None, "committed tracking"])
def test_committed_code_against_the_symbolic_model(reference):
    from codegen.embedded import default_generated_dir
    from codegen.verify import run_verify

    cl = A.build_model("arm2")
    if reference is not None:
        import json

        man = json.loads((default_generated_dir(cl).parent / "arm2_aftc_track" / "MANIFEST.json").read_text())
        cl = A.ModelSpec.from_json(man["layout"]["spec"]).build()
        assert cl.tracking and cl.name == "arm2_aftc_track"
    rep = run_verify(cl, points=10, generated=default_generated_dir(cl).parent, cvodes=False,
                     simd_trajectories=200, t_final=1.0)
    assert rep.source.endswith(cl.name)                  # the committed folder, not a fresh generation
    assert rep.passed, [r for r in rep.failures()]
    sections = {r.section for r in rep.rows}
    assert {"functions", "trajectory", "batch"} <= sections and any("simd" in s for s in sections)
    step = next(r for r in rep.rows if r.name == f"{cl.name}_step: u" and "random points" in r.note)
    assert step.max_rel <= 1e-12
