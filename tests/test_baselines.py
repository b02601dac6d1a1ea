"""The baseline controllers against their textbook formulas and properties.

References independent of the code under test: the control laws written again
in numpy from the formulas of the comparison (``u = -G^-1 (F + N + eta s + K
sign s)``), analytic solutions on each sliding surface of an undisturbed double
integrator (the linear surface's ``exp(-c t)``, TSM's and NTSM's finite-time
solutions), the closed form of the double integrator's Riccati equation, and
the AFTC law with its adaptation switched off by other means.
"""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pytest

import aftc_sym as A
from aftc_sym import (CONTROLLERS, FastTerminalSMC, FixedBoundAFTC, LinearSMC, LQRFeedback, NonsingularTSM,
                      ParameterError, TerminalSMC, build_model, lqr_gains, make_controller, simulate)

ETA, K = 15.0, 1.0


def hps_f(t, x1, x2):
    """Known dynamics of Eq. (50)."""
    return -4 / 3 * x2 - 3.776 * np.sin(x1) + 4.6e-6 * np.cos(x1) * np.sin(x1) + 34 / 3 * np.cos(1.8 * t)


def sp(x, a):
    return np.sign(x) * np.abs(x) ** a


# numpy forms of the laws for the paper's plant (g = 1), from the formulas of the comparison
def u_smc(t, x1, x2, c=2.0):
    s = x2 + c * x1
    return -(hps_f(t, x1, x2) + c * x2 + ETA * s + K * np.sign(s))


def u_tsm(t, x1, x2, beta=2.0, qp=0.6):
    s = x2 + beta * sp(x1, qp)
    return -(hps_f(t, x1, x2) + beta * qp * np.abs(x1) ** (qp - 1) * x2 + ETA * s + K * np.sign(s))


def u_ftsm(t, x1, x2, alpha=2.0, beta=2.0, qp=0.6):
    s = x2 + alpha * x1 + beta * sp(x1, qp)
    return -(hps_f(t, x1, x2) + alpha * x2 + beta * qp * np.abs(x1) ** (qp - 1) * x2 + ETA * s + K * np.sign(s))


def u_ntsm(t, x1, x2, beta=2.0, pq=5 / 3):
    s = x1 + sp(x2, pq) / beta
    return -(hps_f(t, x1, x2) + beta / pq * sp(x2, 2 - pq) + ETA * s + K * np.sign(s))


def u_lqr(t, x1, x2, kp=30.0, kd=17.0):
    return -hps_f(t, x1, x2) - kp * x1 - kd * x2


NUMPY_LAWS = {"smc": u_smc, "tsm": u_tsm, "ftsm": u_ftsm, "ntsm": u_ntsm, "lqr": u_lqr}


@pytest.mark.parametrize("name", sorted(NUMPY_LAWS))
def test_control_law_against_numpy(name):
    cl = build_model("hps", controller=name)
    out = cl.output_function()
    rng = np.random.default_rng(3)
    for _ in range(50):
        t = rng.uniform(0, 10)
        x = rng.uniform(-3, 3, 2)
        u, _ = out(t, x, cl.p_plant, cl.p_model)
        want = NUMPY_LAWS[name](t, x[0], x[1])
        assert float(u) == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_aftc_fixed_is_the_law_with_adaptation_off():
    """Frozen bounds = the AFTC law started at those bounds with kappa so small that they cannot move."""
    fixed = build_model("hps", controller="aftc_fixed")
    assert fixed.state_names == ("x1", "x2", "z")
    assert fixed.controller.bounds.tolist() == [0.1, 0.2]              # the plant's true bounds
    slow = build_model("hps", kappa=(1e-300, 1e-300), b_hat0=(0.1, 0.2))
    a = simulate(fixed, t_final=3.0, dt=1e-3)
    b = simulate(slow, t_final=3.0, dt=1e-3)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-10)
    assert np.all(b.b_hat == [0.1, 0.2])


# -- the textbook property of each surface, on an undisturbed double integrator x'' = u ---------------

def _double_integrator():
    return A.Plant(name="dint", n=1, params={"zero": 0.0}, f=lambda x1, x2, t, p: p["zero"] * x1,
                   g=lambda x1, x2, t, p: 1.0, d=lambda x1, x2, t, p: 0.0, x0=(1.0, -2.0))


def test_linear_surface_decays_exponentially_at_rate_c():
    c = 2.0
    cl = A.ClosedLoop(_double_integrator(), LinearSMC(c=c, switch="boundary"))
    tr = simulate(cl, x0=(1.0, -c), t_final=3.0, dt=1e-3)            # on s = 0
    np.testing.assert_allclose(tr.x1[:, 0], np.exp(-c * tr.t), rtol=1e-9, atol=0)
    # never reaches 0 in finite time: the decade times are ln(10)/c apart
    assert tr.x1[-1, 0] > 0


def test_terminal_surface_reaches_zero_in_finite_time():
    """On s = x2 + beta x1^[q/p] = 0: x1^(1-q/p) = x1(0)^(1-q/p) - (1-q/p) beta t, zero at T = 1.25 s."""
    beta, qp = 2.0, 0.6
    cl = A.ClosedLoop(_double_integrator(), TerminalSMC(beta=beta, q_p=qp, switch="boundary"))
    tr = simulate(cl, x0=(1.0, -beta), t_final=2.0, dt=1e-4)
    T = 1.0 / ((1 - qp) * beta)
    early = tr.t <= 0.9 * T
    want = (1.0 - (1 - qp) * beta * tr.t[early]) ** (1 / (1 - qp))
    np.testing.assert_allclose(tr.x1[early, 0], want, rtol=1e-6, atol=1e-9)
    assert np.max(np.linalg.norm(tr.x[tr.t >= T + 0.05], axis=1)) < 1e-6


def test_nonsingular_tsm_finite_time_and_finite_control_at_x1_zero():
    beta, pq = 2.0, 5 / 3
    cl = A.ClosedLoop(_double_integrator(), NonsingularTSM(beta=beta, p_q=pq, switch="boundary"))
    # on s = 0: x2 = -(beta x1)^[q/p], so x1^(1-q/p) falls linearly and reaches 0 at T
    qp = 1 / pq
    x0 = (1.0, -(beta * 1.0) ** qp)
    tr = simulate(cl, x0=x0, t_final=2.5, dt=1e-4)
    rate = (1 - qp) * beta ** qp
    T = 1.0 / rate
    early = tr.t <= 0.9 * T
    np.testing.assert_allclose(tr.x1[early, 0], (1.0 - rate * tr.t[early]) ** (1 / (1 - qp)), rtol=1e-6,
                               atol=1e-9)
    assert np.max(np.linalg.norm(tr.x[tr.t >= T + 0.1], axis=1)) < 1e-6
    # the control is finite where TSM's is not
    out = cl.output_function()
    for x in ((0.0, 1.0), (0.0, -1.0), (0.0, 0.0), (1.0, 0.0)):
        assert np.isfinite(float(out(0.0, x, cl.p_plant, cl.p_model)[0]))


@pytest.mark.parametrize("name", ["tsm", "ftsm"])
def test_tsm_control_is_infinite_on_x1_zero(name):
    """Remark 1: the equivalent term beta (q/p) |x1|^(q/p-1) x2 stays in the baseline, unregularised."""
    cl = build_model("hps", controller=name)
    out = cl.output_function()
    u_pos = float(out(0.0, [0.0, 1.0], cl.p_plant, cl.p_model)[0])
    u_neg = float(out(0.0, [0.0, -1.0], cl.p_plant, cl.p_model)[0])
    assert u_pos == -math.inf and u_neg == math.inf
    # the run from there is non-finite from its first step (reported, not hidden)
    tr = simulate(cl, x0=(0.0, 1.0), t_final=0.01, dt=1e-3)
    assert not tr.finite
    assert A.trajectory_metrics(tr)["nonfinite_at"] == 0.0


def test_lqr_gains_are_the_riccati_solution():
    for q, r in (((900.0, 229.0), 1.0), ((4.0, 1.0), 0.5), ((1.0, 10.0), 2.0)):
        kp, kd = lqr_gains(q, r)
        assert kp == pytest.approx(math.sqrt(q[0] / r), rel=1e-10)
        assert kd == pytest.approx(math.sqrt(q[1] / r + 2 * math.sqrt(q[0] / r)), rel=1e-10)
    law = LQRFeedback()
    assert (law.gain_kp, law.gain_kd) == pytest.approx((30.0, 17.0), rel=1e-10)     # poles -2 and -15
    # on the feedback-linearised plant: e1'' + 17 e1' + 30 e1 = 0 from (1, 0)
    cl = A.ClosedLoop(_double_integrator(), law)
    tr = simulate(cl, x0=(1.0, 0.0), t_final=2.0, dt=1e-3)
    want = (15 * np.exp(-2 * tr.t) - 2 * np.exp(-15 * tr.t)) / 13
    np.testing.assert_allclose(tr.x1[:, 0], want, rtol=0, atol=1e-9)   # RK4 error (15 dt)^4/120


# -- the framework: every controller through one interface ------------------------------------------------

@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_settles_the_paper_example(name):
    cl = build_model("hps", controller=name)
    tr = simulate(cl, t_final=10.0, dt=1e-3)
    m = A.trajectory_metrics(tr)
    assert tr.finite and not m["singular"]
    if name == "lqr":
        # no robust term: the disturbance leaves a band, ||x|| does not get below 1e-3
        assert m["settle_time"] is None
        assert A.trajectory_metrics(tr, settle_tol=1e-2)["settle_time"] is not None
    else:
        assert m["settle_time"] is not None and m["settle_time"] < 5.0


def test_baselines_share_the_models_options():
    cl = build_model("hps", controller="smc", eta=20, switch="boundary", rho=0.05, u_max=50, c=3)
    ctrl = cl.controller
    assert (ctrl.eta.tolist(), ctrl.switch, ctrl.rho, ctrl.u_max.tolist(), ctrl.c.tolist()) == \
        ([20.0], "boundary", 0.05, [50.0], [3.0])
    assert cl.name == "hps_smc_bl_sat"
    # the spec rebuilds it
    assert cl.spec.build().controller.c.tolist() == [3.0]
    # a shared option carried over from the AFTC model when switching
    assert A.replace_controller(build_model("hps", eta=20), "tsm").spec.build().controller.eta.tolist() == [20.0]
    # an n = 2 plant: the element-wise forms
    arm = build_model("arm2", controller="ntsm")
    assert arm.controller.n == 2 and arm.controller.gain_labels() == ("beta0", "beta1", "eta0", "eta1", "k_sw0",
                                                                      "k_sw1", "rho")
    assert simulate(arm, t_final=0.01, dt=1e-3).finite


@pytest.mark.parametrize("make, message", [
    (lambda: LinearSMC(c=0), "c must be > 0"),
    (lambda: LinearSMC(k_sw=-1), "k_sw must be >= 0"),
    (lambda: LinearSMC(eta=0), "eta must be > 0"),
    (lambda: TerminalSMC(q_p=1.0), "q_p must be in (0, 1)"),
    (lambda: FastTerminalSMC(alpha=-2), "alpha must be > 0"),
    (lambda: NonsingularTSM(p_q=2.0), "p_q must be in (1, 2)"),
    (lambda: NonsingularTSM(p_q=0.9), "p_q must be in (1, 2)"),
    (lambda: LQRFeedback(q=(1.0, 0.0)), "q must be > 0"),
    (lambda: LQRFeedback(r=0), "r must be in (0"),
    (lambda: LinearSMC(switch="tanh"), "switch must be one of"),
    (lambda: build_model("hps", controller="aftc_fixed", bounds=(-0.1, 0.2)), "bounds must be >= 0"),
    (lambda: build_model("hps", controller="smc", kappa=(1, 1)), "unknown keyword"),
    (lambda: build_model("hps", controller="nosuch"), "unknown controller 'nosuch'"),
    (lambda: build_model("pendulum", controller="aftc_fixed", regressors="split_norm"), "needs bounds"),
])
def test_bad_baseline_parameters(make, message):
    with pytest.raises((ParameterError, TypeError, ValueError), match=re.escape(message)):
        make()


def test_make_controller_without_an_aftc_model_builds_the_paper_law():
    cl = A.ClosedLoop(A.hps(), LinearSMC())
    ctrl = make_controller("aftc", cl.controller, cl.plant)
    assert isinstance(ctrl, A.AFTCLaw) and ctrl.eta.tolist() == [15.0]
    fixed = make_controller("aftc_fixed", cl.controller, cl.plant)
    assert isinstance(fixed, FixedBoundAFTC) and fixed.bounds.tolist() == [0.1, 0.2]


def test_gain_bounds_and_vector_layout():
    for name in CONTROLLERS:
        ctrl = build_model("hps", controller=name).controller
        low, strict = ctrl.gain_minimum_vector()
        k = ctrl.gain_vector()
        assert k.size == ctrl.n_gains == len(ctrl.gain_labels())
        ok = np.where(strict, k > low, k >= low)
        assert ok.all(), name
        # the symbolic unpacking sees the same values
        parts = ctrl.unpack_gains(ca.DM(k))
        for gname, v in ctrl.gains().items():
            np.testing.assert_array_equal(np.asarray(parts[gname]).ravel(), np.atleast_1d(v))
