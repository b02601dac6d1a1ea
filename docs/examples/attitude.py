"""Three-axis attitude of a rigid body in Euler angles: a user model with n = 3 and a matrix input gain.

``X1 = (roll, pitch, yaw)`` (Z-Y-X Euler angles, rad), ``X2`` their rates,
``U`` the body torque (N m). With the body rates ``w = W(X1)^-1 X2`` and
Euler's equation ``J w' = -w x (J w) + tau + tau_d``, the angles obey

    X1'' = W' w + W J^-1 (-w x (J w)) + W J^-1 (tau + tau_d)

so ``F = W' w - W J^-1 (w x J w)``, the input gain ``G = W J^-1`` (a 3 x 3
matrix that depends on the state) and the disturbance ``D = W J^-1 tau_d``.
``W`` maps body rates to Euler-angle rates and is singular at ``|pitch| =
pi/2`` (gimbal lock): the model is valid only for ``|pitch| < pi/2``, which
its ``box`` keeps well inside, and it declares no magnitude points.

Run it with ``aftc ... --model docs/examples/attitude.py:model``.
"""

import casadi as ca
import numpy as np

import aftc_sym as A

# Parameter names are lower-case identifiers ([a-z][a-z0-9_]*): "jx", not "Jx".
PARAMS = {
    "jx": 0.082, "jy": 0.085, "jz": 0.138,     # principal inertias, kg m^2
    "d_0": 0.02, "d_w": 2.0, "d_v": 0.005,     # disturbance torque: N m, rad/s, N m s/rad
}
#: Pitch stays within +-1 rad in the declared box (the singularity is at +-pi/2 = +-1.571).
BOX = ((-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0))


def euler_rate_matrix(eta):
    """``W``: Euler-angle rates from body rates, ``X1' = W(X1) w`` (Z-Y-X angles)."""
    sr, cr = ca.sin(eta[0]), ca.cos(eta[0])
    tp, cp = ca.tan(eta[1]), ca.cos(eta[1])
    return ca.vertcat(ca.horzcat(1, sr * tp, cr * tp),
                      ca.horzcat(0, cr, -sr),
                      ca.horzcat(0, sr / cp, cr / cp))


def body_rates(eta, eta_dot):
    """``w = W^-1 X2`` (``W^-1`` in closed form, no solve needed: it is regular for ``|pitch| < pi/2``)."""
    sr, cr = ca.sin(eta[0]), ca.cos(eta[0])
    sp, cp = ca.sin(eta[1]), ca.cos(eta[1])
    w_inv = ca.vertcat(ca.horzcat(1, 0, -sp),
                       ca.horzcat(0, cr, sr * cp),
                       ca.horzcat(0, -sr, cr * cp))
    return ca.mtimes(w_inv, eta_dot)


def euler_rate_matrix_dot(eta, eta_dot):
    """``W'`` along the motion (``W`` depends on roll and pitch only)."""
    sr, cr = ca.sin(eta[0]), ca.cos(eta[0])
    sp, cp = ca.sin(eta[1]), ca.cos(eta[1])
    tp = sp / cp
    rd, pd = eta_dot[0], eta_dot[1]
    sec2 = 1 / cp ** 2
    return ca.vertcat(
        ca.horzcat(0, cr * tp * rd + sr * sec2 * pd, -sr * tp * rd + cr * sec2 * pd),
        ca.horzcat(0, -sr * rd, -cr * rd),
        ca.horzcat(0, cr / cp * rd + sr * sp * sec2 * pd, -sr / cp * rd + cr * sp * sec2 * pd))


def _inertia(p):
    return ca.diag(ca.vertcat(p["jx"], p["jy"], p["jz"]))


def f(x1, x2, t, p):
    w = body_rates(x1, x2)
    gyro = ca.cross(w, ca.mtimes(_inertia(p), w))                   # w x (J w)
    jinv_gyro = ca.vertcat(gyro[0] / p["jx"], gyro[1] / p["jy"], gyro[2] / p["jz"])
    return ca.mtimes(euler_rate_matrix_dot(x1, x2), w) - ca.mtimes(euler_rate_matrix(x1), jinv_gyro)


def g(x1, x2, t, p):
    # the matrix input gain G = W J^-1 (3 x 3, state-dependent)
    return ca.mtimes(euler_rate_matrix(x1), ca.diag(ca.vertcat(1 / p["jx"], 1 / p["jy"], 1 / p["jz"])))


def disturbance_torque(x1, x2, t, p):
    """``tau_d``: a bounded sinusoid on each axis plus a rate-proportional part, ``||tau_d|| <= sqrt(3) d_0 +
    d_v ||w||``."""
    s, c = ca.sin(p["d_w"] * t), ca.cos(p["d_w"] * t)
    return p["d_0"] * ca.vertcat(s, c, ca.sin(2 * p["d_w"] * t)) + p["d_v"] * c * body_rates(x1, x2)


def d(x1, x2, t, p):
    tau = disturbance_torque(x1, x2, t, p)
    return ca.mtimes(euler_rate_matrix(x1), ca.vertcat(tau[0] / p["jx"], tau[1] / p["jy"], tau[2] / p["jz"]))


def _d_bound():
    """``||D|| <= ||W J^-1|| (sqrt(3) d_0 + d_v ||W^-1|| ||X2||)`` over the box's roll and pitch (on a grid)."""
    r, q = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    jinv = np.diag([1 / PARAMS["jx"], 1 / PARAMS["jy"], 1 / PARAMS["jz"]])
    wj, wi = 0.0, 0.0
    for a, b in zip(r.ravel(), q.ravel()):
        w = np.array(ca.Function("w", [], [euler_rate_matrix(ca.DM([a, b, 0.0]))])()["o0"])
        wj, wi = max(wj, np.linalg.norm(w @ jinv, 2)), max(wi, np.linalg.norm(np.linalg.inv(w), 2))
    # regressors (1, ||X1||, ||X2||) of Remark 4
    return (wj * np.sqrt(3) * PARAMS["d_0"], 0.0, wj * PARAMS["d_v"] * wi)


def model():
    plant = A.Plant(
        name="attitude", n=3, params=PARAMS, f=f, g=g, d=d,
        x0=(0.4, -0.3, 0.6, 0.0, 0.0, 0.0),
        d_bound=_d_bound(),
        description="rigid-body attitude in Z-Y-X Euler angles, valid for |pitch| < pi/2",
        units=("rad", "rad/s", "N m"),
        box=BOX, horizon=8.0,
        bounds={"jx": (0, None), "jy": (0, None), "jz": (0, None)},
    )
    # One surface gain per axis (or one value for all three); alpha2 follows alpha1 (Theorem 1).
    surface = A.NTSMSurface(k1=4.0, k2=8.0, k3=8.0, k4=2.0, alpha1=0.5, n=3)
    # kappa has one entry per regressor, not per axis: "split_norm" is (1, ||X1||, ||X2||), so three.
    law = A.AFTCLaw(surface, eta=(10.0, 10.0, 8.0), kappa=(5.0, 1.0, 1.0), regressors="split_norm")
    return A.ClosedLoop(plant, law)
