"""The symbolic closed loop against an independent numpy implementation of the paper.

The numpy equations live in ``conftest.py`` (written from the paper, not from
``aftc_sym``). Measured on the development machine: CVODES (reltol 1e-10,
abstol 1e-12) and scipy DOP853 (rtol 1e-12, atol 1e-14) differ by at most
about 5e-9 over 3 s; the CasADi RK4 and the numpy RK4 loop differ by at most
2.3e-16 over 5 s at dt = 1e-3.
"""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from aftc_sym import (AFTCLaw, ClosedLoop, NTSMSurface, ParameterError, SignLawNotSupported, hps,
                      paper_closed_loop, pendulum, simulate)


def _closed_loop(plant, switch, rho=0.01):
    if plant == "hps":
        return paper_closed_loop(switch=switch, rho=rho)
    law = AFTCLaw(NTSMSurface(k1=5, k2=10, k3=10, k4=5, alpha1=0.5), eta=15, kappa=(1.0, 0.05),
                  switch=switch, rho=rho)
    return ClosedLoop(pendulum(), law)


def _augmented(tr):
    return np.column_stack([tr.x, tr.z, tr.b_hat])


# -- (a) CVODES against scipy on the numpy equations, boundary layer ----------

@pytest.mark.parametrize("plant", ["hps", "pendulum"])
def test_cvodes_matches_scipy_on_independent_equations(plant, paper):
    t_final = 3.0   # reaching (~0.7 s) and most of the convergence of x; ||x(3)|| ~ 3e-4 on hps
    cl = _closed_loop(plant, "boundary", rho=0.01)
    tr = simulate(cl, t_final=t_final, dt=1e-2, method="cvodes")
    rhs, control = paper.make_closed_loop_rhs(plant, "boundary", 0.01)
    sol = solve_ivp(rhs, (0.0, t_final), cl.initial_state(), method="DOP853", t_eval=tr.t,
                    rtol=1e-12, atol=1e-14)
    assert sol.success
    ref = sol.y.T
    # both integrators are far tighter than this; it is ~20x the measured gap
    np.testing.assert_allclose(_augmented(tr), ref, rtol=0, atol=1e-7)
    # the outputs (u, s) too, evaluated by the numpy law on the numpy solution
    u_ref, s_ref = np.array([control(t, y) for t, y in zip(tr.t, ref)]).T
    np.testing.assert_allclose(tr.s[:, 0], s_ref, rtol=0, atol=1e-7)
    np.testing.assert_allclose(tr.u[:, 0], u_ref, rtol=0, atol=1e-5 * max(1.0, np.abs(u_ref).max()))
    # the run is not trivial: it goes from ||x|| = 2.2 (hps) or 1 (pendulum) towards 0
    assert tr.x_norm[0] >= 1.0 and tr.x_norm[-1] < 0.05 * tr.x_norm[0]


# -- (b) CasADi RK4 against a numpy RK4 loop, exact sign law ------------------

@pytest.mark.parametrize("plant", ["hps", "pendulum"])
def test_rk4_matches_numpy_rk4_with_sign_law(plant, paper):
    # 2 s at dt = 1e-3 covers the reaching phase (s crosses 0 near 0.7 s on hps) and more
    # than a second of quasi-sliding, where sign(s) changes between the stages of a step.
    # The two implementations differ only in rounding; that stays at 1e-16 unless some
    # stage lands within rounding of s = 0, which would show up as a jump of order
    # dt * b_hat ~ 1e-5 -- far above the tolerance, so the assertion is meaningful.
    # (Over 5 s the measured difference is still 2.3e-16.)
    dt, t_final = 1e-3, 2.0
    cl = _closed_loop(plant, "sign")
    tr = simulate(cl, t_final=t_final, dt=dt, method="rk4")
    rhs, control = paper.make_closed_loop_rhs(plant, "sign")
    ref = paper.rk4_numpy(rhs, cl.initial_state(), dt, int(round(t_final / dt)))
    np.testing.assert_allclose(tr.t, np.arange(ref.shape[0]) * dt, rtol=0, atol=0)
    np.testing.assert_allclose(_augmented(tr), ref, rtol=0, atol=1e-12)
    u_ref, s_ref = np.array([control(t, y) for t, y in zip(tr.t, ref)]).T
    np.testing.assert_allclose(tr.s[:, 0], s_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.u[:, 0], u_ref, rtol=1e-12, atol=1e-10)
    if plant == "hps":
        # the discontinuity was really exercised: in hundreds of steps s changes sign
        # between RK4 stages (quasi-sliding), yet no stage comes within 1e-9 of s = 0
        changes, closest = _stage_sign_changes(rhs, ref, dt)
        assert changes > 100
        assert closest > 1e-9


def _stage_sign_changes(rhs, xa, dt):
    """Number of RK4 steps whose four stages see both signs of s, and the smallest |s| seen."""
    changes, closest = 0, np.inf
    for k in range(xa.shape[0] - 1):
        t, y = k * dt, xa[k]
        s1 = rhs(t, y)
        y2 = y + dt / 2 * s1
        s2 = rhs(t + dt / 2, y2)
        y3 = y + dt / 2 * s2
        y4 = y + dt * rhs(t + dt / 2, y3)
        ss = np.array([v[1] + v[2] for v in (y, y2, y3, y4)])
        changes += np.ptp(np.sign(ss)) > 0
        closest = min(closest, np.abs(ss).min())
    return changes, closest


def test_parameter_overrides_reach_plant_and_controller(paper):
    # d_0 changes the disturbance only (the controller never sees it): the state changes.
    # h changed in the plant and in the controller's model alike changes f, which the
    # controller cancels: the state stays, u shifts by -(delta f).
    cl = paper_closed_loop(switch="boundary")
    dt, n = 1e-3, 500
    base_rhs, _ = paper.make_closed_loop_rhs("hps", "boundary", 0.01)

    def rhs_d0(t, xa):
        out = base_rhs(t, xa)
        out[1] += (0.5 - 0.1) * np.cos(2 * t)     # d = 0.2 sin(3t) x2 + d_0 cos(2t)
        return out

    tr = simulate(cl, t_final=n * dt, dt=dt, params={"d_0": 0.5})
    assert tr.info["params"]["d_0"] == 0.5
    ref = paper.rk4_numpy(rhs_d0, cl.initial_state(), dt, n)
    np.testing.assert_allclose(_augmented(tr), ref, rtol=0, atol=1e-12)
    base = simulate(cl, t_final=n * dt, dt=dt)
    assert np.abs(_augmented(base) - ref).max() > 1e-4

    tr_h = simulate(cl, t_final=n * dt, dt=dt, params={"h": 9.0}, model_params={"h": 9.0})
    np.testing.assert_allclose(_augmented(tr_h), _augmented(base), rtol=0, atol=1e-12)
    delta_f = paper.hps_f(tr_h.t, tr_h.x[:, 0], tr_h.x[:, 1], dict(paper.hps, h=9.0)) - \
        paper.hps_f(tr_h.t, tr_h.x[:, 0], tr_h.x[:, 1])
    np.testing.assert_allclose(tr_h.u[:, 0] - base.u[:, 0], -delta_f, rtol=0, atol=1e-9)


# -- (c) finite Jacobian of the closed-loop rhs at the singular points --------

def _special_points():
    b = [0.3, 0.1]
    return {
        "x=0": [0.0, 0.0, 0.0] + b,
        "x=0,z!=0": [0.0, 0.0, 0.2] + b,
        "x1=0": [0.0, 0.7, -0.2] + b,
        "x2=0": [-0.4, 0.0, 0.1] + b,
        "s=0": [0.5, -0.3, 0.3] + b,
        "s=0,x2=0": [0.5, 0.0, 0.0] + b,
        "b_hat=0,x=0": [0.0, 0.0, 0.0, 0.0, 0.0],
    }


@pytest.mark.parametrize("plant", ["hps", "pendulum"])
@pytest.mark.parametrize("switch", ["sign", "boundary"])
def test_rhs_jacobian_is_finite_at_singular_points(plant, switch):
    cl = _closed_loop(plant, switch)
    rhs = cl.rhs_function()
    t, xa, p = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa), ca.SX.sym("p", cl.plant.n_params)
    jac = ca.Function("rhs_jac", [t, xa, p], [ca.jacobian(rhs(t, xa, p, p), xa), ca.jacobian(rhs(t, xa, p, p), p)])
    for label, point in _special_points().items():
        for tt in (0.0, 0.37):
            jx, jp = (np.asarray(v) for v in jac(tt, point, cl.plant.p_nominal))
            assert np.all(np.isfinite(jx)), (label, tt, jx)
            assert np.all(np.isfinite(jp)), (label, tt, jp)
    out = cl.output_function()
    jo = ca.Function("out_jac", [t, xa, p], [ca.jacobian(ca.vertcat(*out(t, xa, p, p)), xa)])
    for label, point in _special_points().items():
        assert np.all(np.isfinite(np.asarray(jo(0.1, point, cl.plant.p_nominal)))), label


@pytest.mark.parametrize("plant", ["hps", "pendulum"])
def test_rhs_jacobian_matches_finite_differences_of_numpy_rhs(plant, paper):
    # at a generic point the symbolic Jacobian is the true one
    cl = _closed_loop(plant, "boundary")
    rhs = cl.rhs_function()
    t, xa, p = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa), ca.SX.sym("p", cl.plant.n_params)
    jac = ca.Function("rhs_jac", [t, xa, p], [ca.jacobian(rhs(t, xa, p, p), xa)])
    np_rhs, _ = paper.make_closed_loop_rhs(plant, "boundary", 0.01)
    pt, tt = np.array([-0.8, 0.6, 0.05, 0.2, 0.1]), 0.4
    h = 1e-6
    fd = np.column_stack([(np_rhs(tt, pt + h * e) - np_rhs(tt, pt - h * e)) / (2 * h) for e in np.eye(5)])
    np.testing.assert_allclose(np.asarray(jac(tt, pt, cl.plant.p_nominal)), fd, rtol=1e-6, atol=1e-6)
    # and rhs values agree with the numpy rhs exactly up to rounding
    np.testing.assert_allclose(np.asarray(rhs(tt, pt, cl.plant.p_nominal, cl.plant.p_nominal)).ravel(), np_rhs(tt, pt),
                               rtol=1e-14, atol=1e-14)


# -- (d) CVODES started exactly at the origin --------------------------------

@pytest.mark.parametrize("plant", ["hps", "pendulum"])
def test_cvodes_from_origin_succeeds_and_stays_near_zero(plant):
    cl = _closed_loop(plant, "boundary")
    tr = simulate(cl, x0=[0.0, 0.0], t_final=2.0, dt=1e-2, method="cvodes")
    assert np.all(np.isfinite(_augmented(tr)))
    b0, b1 = cl.plant.d_bound
    eta = float(cl.law.eta[0])
    # |s| can never leave (b0 + b1 ||x||)/eta: s' = d - eta s - (...)sw(s) with |d| <= b0 + b1||x||
    # and s(0) = 0. Without the controller the forcing (h = 11.3 on hps) moves x by O(1).
    assert np.abs(tr.s).max() <= (b0 + b1 * tr.x_norm.max()) / eta * (1 + 1e-6)
    assert tr.x_norm.max() < 1e-2


@pytest.mark.parametrize("plant", ["hps", "pendulum"])
def test_cvodes_from_origin_without_disturbance_stays_exactly_at_origin(plant):
    # with d = 0 the origin is an equilibrium of the closed loop; the law cancels f exactly
    cl = _closed_loop(plant, "boundary")
    tr = simulate(cl, x0=[0.0, 0.0], t_final=1.0, dt=1e-2, method="cvodes", params={"d_0": 0.0, "d_x2": 0.0})
    np.testing.assert_array_equal(_augmented(tr)[:, :3], 0.0)
    np.testing.assert_array_equal(tr.b_hat, np.tile(cl.law.b_hat0, (tr.t.size, 1)))


# -- (e) the exact sign law and CVODES ----------------------------------------

def test_cvodes_refuses_sign_law_with_pointer_to_alternatives():
    with pytest.raises(SignLawNotSupported, match=r"(?s)boundary.*rk4") as err:
        simulate(paper_closed_loop(switch="sign"), t_final=1.0, dt=1e-2, method="cvodes")
    assert isinstance(err.value, ParameterError) and isinstance(err.value, ValueError)
    assert "Remark 2" in str(err.value) or "s/(|s|+rho)" in str(err.value)


def test_raw_cvodes_really_fails_on_sign_law():
    # independent confirmation of the claim behind SignLawNotSupported
    cl = paper_closed_loop(switch="sign")
    rhs = cl.rhs_function()
    t, xa, p = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa), ca.SX.sym("p", cl.plant.n_params)
    dae = {"t": t, "x": xa, "p": p, "ode": rhs(t, xa, p, p)}
    grid = np.arange(1, 151) * 0.01
    integ = ca.integrator("raw_sign", "cvodes", dae, 0.0, grid,
                          {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 10000})
    with pytest.raises(RuntimeError, match=r"mxstep|CV_TOO_MUCH_WORK"):
        integ(x0=cl.initial_state(), p=cl.plant.p_nominal)
    # the same integrator on the boundary layer goes through
    clb = paper_closed_loop(switch="boundary")
    rhs_b = clb.rhs_function()
    dae_b = {"t": t, "x": xa, "p": p, "ode": rhs_b(t, xa, p, p)}
    integ_b = ca.integrator("raw_boundary", "cvodes", dae_b, 0.0, grid,
                            {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 10000})
    assert np.all(np.isfinite(np.asarray(integ_b(x0=clb.initial_state(), p=clb.plant.p_nominal)["xf"])))


def test_hps_plant_expressions_match_numpy(paper):
    # F, G, D of Eq. (50) against the numpy formulas at random points
    plant = hps()
    x1, x2, t = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t")
    p = ca.SX.sym("p", plant.n_params)
    f = ca.Function("fgd", [x1, x2, t, p], list(plant.expressions(x1, x2, t, p)))
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b, tt = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 10)
        F, G, D = (float(np.asarray(v).item()) for v in f(a, b, tt, plant.p_nominal))
        assert F == pytest.approx(paper.hps_f(tt, a, b), rel=1e-14, abs=1e-14)
        assert G == 1.0
        assert D == pytest.approx(paper.hps_d(tt, a, b), rel=1e-14, abs=1e-15)


def test_actuator_limits_clip_the_law(paper):
    # u_min/u_max are an explicit clip of Eq. (29)'s u, nothing else changes
    lo, hi = -3.0, 4.0
    cl = paper_closed_loop(switch="boundary", u_min=lo, u_max=hi)
    out = cl.output_function()
    _, control = paper.make_closed_loop_rhs("hps", "boundary", 0.01)
    rng = np.random.default_rng(3)
    clipped = 0
    for _ in range(50):
        pt = np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(0, 1, 2)])
        tt = rng.uniform(0, 10)
        u, s = (float(np.asarray(v).item()) for v in out(tt, pt, cl.plant.p_nominal, cl.plant.p_nominal))
        u_ref, s_ref = control(tt, pt)
        assert s == pytest.approx(s_ref, rel=1e-14, abs=1e-15)
        assert u == pytest.approx(float(np.clip(u_ref, lo, hi)), rel=1e-13, abs=1e-13)
        clipped += not lo <= u_ref <= hi
    assert clipped > 10           # the limits were active at many of the points
