"""The n-dimensional form of Remark 4 (Eqs. 43-49) on a two-channel plant built here
(not the built-in manipulator ``arm2``, see test_arm2.py).

The plant is a two-link-like system ``M(q) q'' = -c q' - g0 sin(q) + U`` with the
configuration-dependent, non-diagonal mass matrix of a planar two-link arm, so
``G = M^-1`` is full and state dependent; ``det M = 2 - cos^2(q2)/4 >= 1.75``.
"""

import casadi as ca
import numpy as np
import pytest

from aftc_sym import AFTCLaw, ClosedLoop, NTSMSurface, Plant, simulate

P = {"m1": 3.0, "m2": 1.0, "mc": 0.5, "c": 0.2, "g0": 2.0, "d_0": 0.2, "d_1": 0.1, "d_2": 0.1}


def _mass_ca(x1, p):
    c2 = ca.cos(x1[1])
    m12 = p["m2"] + p["mc"] * c2
    return ca.vertcat(ca.horzcat(p["m1"] + 2 * p["mc"] * c2, m12), ca.horzcat(m12, p["m2"]))


def _twolink():
    def f(x1, x2, t, p):
        return ca.solve(_mass_ca(x1, p), -p["c"] * x2 - p["g0"] * ca.sin(x1))

    def g(x1, x2, t, p):
        return ca.inv(_mass_ca(x1, p))

    def d(x1, x2, t, p):
        return ca.vertcat(p["d_0"] * ca.sin(2 * t) + p["d_2"] * x2[0] * ca.cos(3 * t),
                          p["d_0"] * ca.cos(t) + p["d_1"] * ca.sin(x1[1]))

    return Plant(name="twolink", n=2, params=P, f=f, g=g, d=d, x0=(0.8, -0.6, 0.0, 0.5),
                 d_bound=(np.sqrt(2) * P["d_0"], P["d_1"], P["d_2"]),
                 description="two-link-like plant with a full mass matrix")


# numpy, written from the plant's equations and Eq. (46) -----------------------

def _mass_np(x1):
    c2 = np.cos(x1[1])
    m12 = P["m2"] + P["mc"] * c2
    return np.array([[P["m1"] + 2 * P["mc"] * c2, m12], [m12, P["m2"]]])


def _fgd_np(t, x1, x2):
    m = _mass_np(x1)
    f = np.linalg.solve(m, -P["c"] * x2 - P["g0"] * np.sin(x1))
    d = np.array([P["d_0"] * np.sin(2 * t) + P["d_2"] * x2[0] * np.cos(3 * t),
                  P["d_0"] * np.cos(t) + P["d_1"] * np.sin(x1[1])])
    return f, np.linalg.inv(m), d


GAINS = dict(k1=[5.0, 4.0], k2=[10.0, 8.0], k3=[10.0, 6.0], k4=[5.0, 2.0], alpha1=[0.5, 0.6])
ETA, KAPPA = [15.0, 12.0], [1.0, 0.5, 0.5]


def _sp(x, a):
    return np.sign(x) * np.abs(x) ** a


def _law_np(t, x1, x2, z, bh, switch="sign", rho=0.01):
    """Eq. (46) and Eqs. (47)-(49) in numpy; diagonal K_j, A_i, H as vectors."""
    k1, k2, k3, k4 = (np.array(GAINS[k]) for k in ("k1", "k2", "k3", "k4"))
    a1 = np.array(GAINS["alpha1"])
    a2 = 2 * a1 / (1 + a1)
    f, g, _ = _fgd_np(t, x1, x2)
    s = x2 + z                                                       # Eq. (44)
    eq = k1 * _sp(x1, a1) + k2 * _sp(x2, a2) + k3 * x1 + k4 * x1**3
    phi = np.array([1.0, np.linalg.norm(x1), np.linalg.norm(x2)])
    sw = np.sign(s) if switch == "sign" else s / (np.abs(s) + rho)
    u = -np.linalg.solve(g, f + eq + np.array(ETA) * s + (bh @ phi) * sw)   # Eq. (46)
    bh_dot = np.array(KAPPA) * np.linalg.norm(s) * phi                   # Eqs. (47)-(49)
    return u, s, eq, bh_dot


def _closed_loop(switch="sign"):
    surf = NTSMSurface(**GAINS, n=2)
    law = AFTCLaw(surf, eta=ETA, kappa=KAPPA, b_hat0=(0.0, 0.0, 0.0), switch=switch, rho=0.01,
                  regressors="split_norm")
    return ClosedLoop(_twolink(), law)


def test_plant_and_closed_loop_sizes():
    cl = _closed_loop()
    assert (cl.n, cl.layout.size_of("b_hat"), cl.nxa) == (2, 3, 9)
    assert cl.state_names == ("x1_0", "x1_1", "x2_0", "x2_1", "z_0", "z_1", "b0_hat", "b1_hat", "b2_hat")
    assert cl.name == "twolink_aftc"


@pytest.mark.parametrize("switch", ["sign", "boundary"])
def test_control_is_eq46_at_random_points(switch):
    cl = _closed_loop(switch)
    t, xa, p = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa), ca.SX.sym("p", cl.plant.n_params)
    parts = cl.split(xa)
    x1, x2 = parts["x1"], parts["x2"]
    ci = cl.control_inputs(t, x1, x2, {"z": parts["z"], "b_hat": parts["b_hat"]}, p, cl.law.numeric_gains())
    u, s = cl.law.control(ci)
    fun = ca.Function("law2", [t, xa, p], [u, s, cl.law.adaptation(x1, x2, s)])
    rhs = cl.rhs_function()
    rng = np.random.default_rng(7)
    for _ in range(40):
        pt = np.concatenate([rng.uniform(-2, 2, 6), rng.uniform(0, 1, 3)])
        if rng.uniform() < 0.3:
            pt[rng.integers(0, 4)] = 0.0     # a channel exactly at 0
        tt = rng.uniform(0, 10)
        u_s, s_s, bd_s = (np.asarray(v).ravel() for v in fun(tt, pt, cl.plant.p_nominal))
        u_n, s_n, eq_n, bd_n = _law_np(tt, pt[0:2], pt[2:4], pt[4:6], pt[6:9], switch)
        np.testing.assert_allclose(s_s, s_n, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(u_s, u_n, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bd_s, bd_n, rtol=1e-14, atol=1e-15)
        # and the closed-loop rhs: X2' = F + D + G U, Z' = Eq. (44) integrand
        f_n, g_n, d_n = _fgd_np(tt, pt[0:2], pt[2:4])
        ref = np.concatenate([pt[2:4], f_n + d_n + g_n @ u_n, eq_n, bd_n])
        np.testing.assert_allclose(np.asarray(rhs(tt, pt, cl.plant.p_nominal, cl.plant.p_nominal)).ravel(), ref,
                                   rtol=1e-12, atol=1e-11)


def test_two_channel_closed_loop_converges():
    cl = _closed_loop("sign")
    tr = simulate(cl, t_final=5.0, dt=1e-3, method="rk4")
    assert np.all(np.isfinite(tr.x)) and np.all(np.isfinite(tr.u))
    assert np.all(np.diff(tr.b_hat, axis=0) >= 0)          # Eqs. (47)-(49): never decrease
    assert np.all(tr.b_hat[-1] > 0)
    # both channels start away from 0 and end near it
    assert np.all(np.abs(tr.x[0, [0, 1]]) >= 0.5)
    late = tr.t >= 4.0
    assert np.abs(tr.x[late]).max() < 1e-2
    # S' = D - H S - (B . phi) sign(S) since G G^-1 = I, so d||S||^2/2 <= ||S|| ||D|| - min(eta) ||S||^2:
    # after reaching, ||S|| stays inside ||D||max / min(eta) (10% added for the RK4 chatter)
    d_max = cl.plant.d_bound[0] + cl.plant.d_bound[1] * np.linalg.norm(tr.x[:, :2], axis=1).max() \
        + cl.plant.d_bound[2] * np.linalg.norm(tr.x[:, 2:], axis=1).max()
    assert tr.s_norm[tr.t >= 2.0].max() <= 1.1 * d_max / min(ETA)
    # Assumption of Remark 4 holds along the run with the stated bounds
    d = np.array([_fgd_np(t, x[:2], x[2:])[2] for t, x in zip(tr.t[::50], tr.x[::50])])
    xs = tr.x[::50]
    bound = (cl.plant.d_bound[0] + cl.plant.d_bound[1] * np.linalg.norm(xs[:, :2], axis=1)
             + cl.plant.d_bound[2] * np.linalg.norm(xs[:, 2:], axis=1))
    assert np.all(np.linalg.norm(d, axis=1) <= bound + 1e-15)


def test_two_channel_rk4_matches_numpy_rk4():
    # one code path for n = 2: CasADi RK4 against a numpy RK4 of the numpy equations
    # (measured difference 2.2e-16 over 0.3 s)
    cl = _closed_loop("boundary")
    dt, n_steps = 1e-3, 300
    tr = simulate(cl, t_final=n_steps * dt, dt=dt)

    def rhs(t, xa):
        u, s, eq, bd = _law_np(t, xa[0:2], xa[2:4], xa[4:6], xa[6:9], "boundary")
        f, g, d = _fgd_np(t, xa[0:2], xa[2:4])
        return np.concatenate([xa[2:4], f + d + g @ u, eq, bd])

    xa = cl.initial_state()
    ref = [xa]
    for k in range(n_steps):
        t = k * dt
        s1 = rhs(t, xa)
        s2 = rhs(t + dt / 2, xa + dt / 2 * s1)
        s3 = rhs(t + dt / 2, xa + dt / 2 * s2)
        s4 = rhs(t + dt, xa + dt * s3)
        xa = xa + dt / 6 * (s1 + 2 * s2 + 2 * s3 + s4)
        ref.append(xa)
    got = np.column_stack([tr.x, tr.z, tr.b_hat])
    np.testing.assert_allclose(got, np.array(ref), rtol=0, atol=1e-11)
