"""Theorems 1 and 2 of the paper, checked numerically.

Theorem 1 is checked on the sliding dynamics of Eq. (19), written in numpy and
integrated with scipy; Theorem 2 on the full closed loop of the paper's example
(exact sign law, RK4, dt = 1e-4, 10 s). Measured on the development machine:
V1 decreases strictly; its decrease matches the integral of k2 |x2|^(1+a2) to
2e-7 (relative, trapezoid at 1e-4); going from ||x|| = 1e-6 to 1e-9 takes
0.138 s on the NTSM surface and 3.759 s on the linear one (ratio 0.037).
"""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, solve_ivp

from aftc_sym import NTSMSurface, hps

K1, K2, K3, K4 = 5.0, 10.0, 10.0, 5.0


def _sp(x, a):
    return np.sign(x) * np.abs(x) ** a


def _sliding(a1, a2):
    """Eq. (19): x1' = x2, x2' = -k1 x1^[a1] - k2 x2^[a2] - k3 x1 - k4 x1^3."""
    def rhs(t, x):
        return [x[1], -K1 * _sp(x[0], a1) - K2 * _sp(x[1], a2) - K3 * x[0] - K4 * x[0] ** 3]
    return rhs


def _v1(x1, x2, a1):
    """Eq. (20)."""
    return K1 / (a1 + 1) * np.abs(x1) ** (a1 + 1) + x2**2 / 2 + K3 / 2 * x1**2 + K4 / 4 * x1**4


# -- Theorem 1 ----------------------------------------------------------------

def test_sliding_dynamics_of_the_symbolic_surface_is_eq19():
    # on s = 0, x2' = -z' = -(integrand of Eq. 16): the surface's term is Eq. (19)'s right side
    surf = NTSMSurface(k1=K1, k2=K2, k3=K3, k4=K4, alpha1=0.5)
    x1, x2 = ca.SX.sym("x1"), ca.SX.sym("x2")
    f = ca.Function("eq", [x1, x2], [-surf.equivalent_term(x1, x2)])
    rng = np.random.default_rng(1)
    for a, b in rng.uniform(-3, 3, size=(50, 2)):
        assert float(f(a, b)) == pytest.approx(_sliding(0.5, 2 / 3)(0, [a, b])[1], rel=1e-14, abs=1e-14)


@pytest.mark.parametrize("x0", [(-2.0, 1.0), (1.0, 0.0), (0.0, 2.0), (3.0, -4.0), (0.01, -0.02)])
def test_theorem1_v1_decreases_by_the_dissipation_integral(x0):
    a1, a2 = 0.5, 2 / 3
    surf = NTSMSurface(k1=K1, k2=K2, k3=K3, k4=K4, alpha1=a1)
    t = np.linspace(0.0, 3.0, 30001)
    sol = solve_ivp(_sliding(a1, a2), (0.0, t[-1]), x0, method="DOP853", t_eval=t, rtol=1e-12, atol=1e-14)
    assert sol.success
    x1, x2 = sol.y
    v1 = surf.lyapunov_v1(x1[:, None], x2[:, None])
    np.testing.assert_allclose(v1, _v1(x1, x2, a1), rtol=1e-13, atol=0)
    # Eq. (21): V1' = -k2 |x2|^(1+a2) <= 0 -- never increases beyond rounding
    assert np.diff(v1).max() <= 1e-12 * v1[0]
    # V1(t) - V1(0) = -int_0^t k2 |x2|^(1+a2) dt (trapezoid error ~1e-7 at this grid)
    dissipated = cumulative_trapezoid(K2 * np.abs(x2) ** (1 + a2), t, initial=0.0)
    np.testing.assert_allclose(v1 - v1[0], -dissipated, rtol=0, atol=1e-6 * (v1[0] - v1[-1]))
    assert v1[-1] < 1e-3 * v1[0]


def _times_to_levels(rhs, x0, levels):
    """First times at which ||x|| falls to each level (scipy events, atol far below the levels)."""
    events = []
    for level in levels:
        ev = (lambda lv: lambda t, x: np.log(np.hypot(x[0], x[1]) / lv))(level)
        ev.direction = -1
        events.append(ev)
    events[-1].terminal = True
    sol = solve_ivp(rhs, (0.0, 60.0), x0, method="DOP853", rtol=1e-12, atol=1e-22, events=events)
    assert sol.status == 1, "last level not reached"
    return np.array([te[0] for te in sol.t_events])


def test_theorem1_convergence_is_finite_time():
    x0 = (1.0, 0.0)
    levels = [1e-6, 1e-9, 1e-12]
    t_ntsm = _times_to_levels(_sliding(0.5, 2 / 3), x0, levels)
    t_lin = _times_to_levels(_sliding(1.0, 1.0), x0, levels[:2])   # alpha1 = alpha2 = 1
    d_ntsm = np.diff(t_ntsm)
    d_lin = t_lin[1] - t_lin[0]
    # linear surface: x'' + k2 x' + (k1 + k3) x = 0, slowest rate lambda; a factor 1000 takes ln(1000)/lambda
    lam = K2 / 2 - np.sqrt(K2**2 / 4 - (K1 + K3))
    assert d_lin == pytest.approx(np.log(1000) / lam, rel=1e-3)
    # NTSM: a small fraction of the linear time (measured 0.037)
    assert d_ntsm[0] < d_lin / 10
    # and the hallmark of finite time: by the homogeneity of Eq. (22) (degree (a1-1)/2 for
    # weights (1, (1+a1)/2)) each further factor 1000 in ||x|| takes 1000^(-(1-a1)/(1+a1)) = 1/10
    # of the time of the previous one, so the remaining times form a convergent geometric series.
    assert d_ntsm[1] / d_ntsm[0] == pytest.approx(1000 ** (-1 / 3), rel=0.01)


# -- Theorem 2, on the paper's example ------------------------------------------

B0, B1 = 0.1, 0.2                 # true bounds of the paper's disturbance
KAPPA0, KAPPA1, ETA = 1.0, 0.05, 15.0


def _v2(tr):
    """Eq. (32) with the factor 1/(2 kappa1) of the corrections, true b0, b1."""
    s, bh = tr.s[:, 0], tr.b_hat
    return 0.5 * s**2 + (bh[:, 0] - B0) ** 2 / (2 * KAPPA0) + (bh[:, 1] - B1) ** 2 / (2 * KAPPA1)


def test_theorem2_estimates_never_decrease_and_stay_below_the_lyapunov_bound(paper_sign_run):
    tr = paper_sign_run
    assert np.all(np.isfinite(tr.b_hat))
    assert np.all(np.diff(tr.b_hat, axis=0) >= 0)          # Eqs. (30)-(31): increments >= 0
    assert tr.b_hat[-1, 0] > tr.b_hat[0, 0]                 # and they did adapt
    # Eq. (36): V2 never increases, so (b_i_hat - b_i)^2 / (2 kappa_i) <= V2(0), i.e.
    # b_i_hat <= b_i + sqrt(2 kappa_i V2(0)) -- a bound from the paper, not from the run.
    v2_0 = _v2(tr)[0]
    assert tr.b_hat[:, 0].max() <= B0 + np.sqrt(2 * KAPPA0 * v2_0)
    assert tr.b_hat[:, 1].max() <= B1 + np.sqrt(2 * KAPPA1 * v2_0)


def test_theorem2_v2_is_non_increasing(paper_sign_run):
    tr = paper_sign_run
    v2 = _v2(tr)
    dt = tr.t[1] - tr.t[0]
    d_max = B0 + B1 * tr.x_norm.max()
    # per step, the discretised sign law can only add the order of (dt * |d|max)^2
    assert np.diff(v2).max() <= (dt * d_max) ** 2
    # integrated form of Eq. (36): V2(t) - V2(0) <= -eta int s^2
    dissipated = cumulative_trapezoid(ETA * tr.s[:, 0] ** 2, tr.t, initial=0.0)
    assert np.max(v2 - v2[0] + dissipated) <= 1e-6


def test_theorem2_s_reaches_a_neighbourhood_of_zero_and_stays(paper_sign_run):
    tr = paper_sign_run
    s = np.abs(tr.s[:, 0])
    # d|s|/dt <= |d| - eta |s| - (b0h + b1h||x||) <= b0 + b1||x|| - eta|s|: outside
    # (b0 + b1 sup||x||)/eta, |s| decreases. With the RK4 chatter (~dt |d|) added:
    after = tr.t >= 1.0
    radius = (B0 + B1 * tr.x_norm[after].max()) / ETA + tr.info["dt"] * (B0 + B1 * tr.x_norm.max())
    assert s[after].max() <= radius
    assert radius < 1e-2
    # s reached 0 (it changes sign) well before 1 s, from s(0) = x2(0) = 1
    crossing = tr.t[np.argmax(np.sign(tr.s[:, 0]) != np.sign(tr.s[0, 0]))]
    assert 0 < crossing < 1.0
    assert tr.first_time_below(s, 1e-2) < 1.0


def test_theorem2_reaching_time_bound_of_eq42(paper_sign_run):
    # Eq. (42): T <= 2 V3(0)^(1/2) / beta, V3 of Eq. (37). beta_0 and beta_1 carry |s| and
    # ||x||, so the paper's beta is state dependent (and vanishes at s = 0); what is tested
    # here is the paper's expression evaluated at t = 0, with b_i* the Eq. (36) bounds
    # (so b_i* > b_i and b_i_hat <= b_i*, Eq. 28) and gamma_i = kappa_i / 2 (kappa_i > gamma_i).
    tr = paper_sign_run
    s0, xn0 = abs(tr.s[0, 0]), tr.x_norm[0]
    v2_0 = _v2(tr)[0]
    b0s, b1s = B0 + np.sqrt(2 * KAPPA0 * v2_0), B1 + np.sqrt(2 * KAPPA1 * v2_0)
    g0, g1 = KAPPA0 / 2, KAPPA1 / 2
    bh0 = tr.b_hat[0]
    v3_0 = 0.5 * s0**2 + (bh0[0] - b0s) ** 2 / (2 * g0) + (bh0[1] - b1s) ** 2 / (2 * g1)
    beta_s = (b0s - B0) + (b1s - B1) * xn0
    beta_0 = -s0 + KAPPA0 / g0 * s0
    beta_1 = -s0 * xn0 + KAPPA1 / g1 * s0 * xn0
    beta = min(np.sqrt(2) * beta_s, beta_0 * np.sqrt(2 * g0), beta_1 * np.sqrt(2 * g1))
    t_bound = 2 * np.sqrt(v3_0) / beta
    crossing = tr.t[np.argmax(np.sign(tr.s[:, 0]) != np.sign(tr.s[0, 0]))]
    # measured: s first crosses 0 at 0.76 s, the bound is 11.0 s -- satisfied, but loose
    assert np.isfinite(t_bound) and t_bound > 0
    assert crossing <= t_bound


def test_assumption1_holds_along_the_run(paper_sign_run):
    # |d| <= b0 + b1 ||x|| (Eq. 15 with the norm) with the true bounds, evaluating the
    # plant's own D symbolically and the paper's formula in numpy
    tr = paper_sign_run
    plant = hps()
    x1, x2, t = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t")
    p = ca.SX.sym("p", plant.n_params)
    dfun = ca.Function("d", [x1, x2, t, p], [plant.expressions(x1, x2, t, p)[2]]).map(tr.t.size)
    d_sym = np.asarray(dfun(tr.x[:, 0][None, :], tr.x[:, 1][None, :], tr.t[None, :],
                            ca.repmat(ca.DM(plant.p_nominal), 1, tr.t.size))).ravel()
    d_np = 0.2 * np.sin(3 * tr.t) * tr.x[:, 1] + 0.1 * np.cos(2 * tr.t)
    np.testing.assert_allclose(d_sym, d_np, rtol=0, atol=1e-15)
    assert plant.d_bound == (B0, B1)
    assert np.all(np.abs(d_np) <= B0 + B1 * tr.x_norm + 1e-15)
