"""The two-link planar manipulator of Remark 4: ``M(q) q'' + C(q, q') q' + G(q) = tau + tau_d``.

Convention of Spong, Hutchinson and Vidyasagar (*Robot Modeling and
Control*, Sec. 7.4): ``q1`` is the angle of link 1 from the horizontal ``x``
axis, ``q2`` the angle of link 2 relative to link 1, gravity along ``-y``;
link ``i`` has mass ``m_i``, length ``l_i``, its centre of mass at ``lc_i``
from its joint and inertia ``i_i`` about the centre of mass:

    M11 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos q2) + i1 + i2
    M12 = M21 = m2 (lc2^2 + l1 lc2 cos q2) + i2
    M22 = m2 lc2^2 + i2
    C   = [[h q2', h (q1' + q2')], [-h q1', 0]],   h = -m2 l1 lc2 sin q2
    G   = [(m1 lc1 + m2 l1) g cos q1 + m2 lc2 g cos(q1 + q2), m2 lc2 g cos(q1 + q2)]

with viscous friction ``-diag(fv1, fv2) q'`` (0 by default). In the form of
Eq. (43), ``X1 = q``, ``X2 = q'``: ``F = -M^-1 (C q' + G + fv q')``,
``G_u = M^-1`` and the disturbance ``D = M^-1 tau_d``; ``M`` is never
inverted by hand, every ``M^-1`` is a CasADi ``solve``. The controller
computes ``F`` and ``G_u`` with the parameters it believes (``p_model``); the
disturbance torque belongs to the plant alone:

    tau_d = d_0 (sin(d_w t), cos(d_w t)) + d_q cos(d_w t) q + d_v sin(d_w t) q'

a bounded sinusoid plus terms in the joint angles and rates, so that
``||tau_d|| <= d_0 + d_q ||q|| + d_v ||q'||`` and ``||D||`` is bounded by
the same three terms over the smallest eigenvalue of ``M``: the bound of
Remark 4 with the regressors ``(1, ||X1||, ||X2||)``. Setting ``d_0 = d_q =
d_v = 0`` removes it.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..loop._closed_loop import ClosedLoop
from ..controllers._law import AFTCLaw
from ..plants._plants import Plant
from ..controllers._surface import NTSMSurface

__all__ = ["ARM2_PARAMS", "arm2", "arm2_law", "arm2_model", "arm2_mass_matrix", "arm2_coriolis", "arm2_gravity",
           "arm2_energy", "arm2_min_mass_eigenvalue"]

#: Nominal parameters: m = 1 kg, l = 1 m, lc = l/2, i = m l^2 / 12 (uniform rods), g = 9.81 m/s^2;
#: viscous friction 0; disturbance amplitudes (N m, N m/rad, N m s/rad) and frequency (rad/s).
ARM2_PARAMS = {
    "m1": 1.0, "m2": 1.0, "l1": 1.0, "l2": 1.0, "lc1": 0.5, "lc2": 0.5, "i1": 1.0 / 12, "i2": 1.0 / 12,
    "g": 9.81, "fv1": 0.0, "fv2": 0.0, "d_0": 0.5, "d_w": 3.0, "d_q": 0.5, "d_v": 0.2,
}


def arm2_mass_matrix(q, p):
    """``M(q)`` (2 x 2, SX), Spong's convention."""
    c2 = ca.cos(q[1])
    m22 = p["m2"] * p["lc2"] ** 2 + p["i2"]
    m12 = m22 + p["m2"] * p["l1"] * p["lc2"] * c2
    m11 = p["m1"] * p["lc1"] ** 2 + p["i1"] + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2 + 2 * p["l1"] * p["lc2"] * c2) \
        + p["i2"]
    return ca.vertcat(ca.horzcat(m11, m12), ca.horzcat(m12, m22))


def arm2_coriolis(q, qd, p):
    """``C(q, q')`` (2 x 2, SX) with the Christoffel symbols, so that ``M' - 2C`` is skew-symmetric."""
    h = -p["m2"] * p["l1"] * p["lc2"] * ca.sin(q[1])
    return ca.vertcat(ca.horzcat(h * qd[1], h * (qd[0] + qd[1])), ca.horzcat(-h * qd[0], 0))


def arm2_gravity(q, p):
    """``G(q) = dP/dq`` (2, SX), ``P`` the potential energy of :func:`arm2_energy`."""
    g12 = p["m2"] * p["lc2"] * p["g"] * ca.cos(q[0] + q[1])
    return ca.vertcat((p["m1"] * p["lc1"] + p["m2"] * p["l1"]) * p["g"] * ca.cos(q[0]) + g12, g12)


def arm2_energy(q, qd, p):
    """Total energy ``1/2 q'^T M q' + m1 g lc1 sin q1 + m2 g (l1 sin q1 + lc2 sin(q1 + q2))`` (SX)."""
    kinetic = 0.5 * ca.dot(qd, ca.mtimes(arm2_mass_matrix(q, p), qd))
    potential = p["m1"] * p["g"] * p["lc1"] * ca.sin(q[0]) \
        + p["m2"] * p["g"] * (p["l1"] * ca.sin(q[0]) + p["lc2"] * ca.sin(q[0] + q[1]))
    return kinetic + potential


def arm2_min_mass_eigenvalue(p=None) -> float:
    """The smallest eigenvalue of ``M(q)`` over all ``q2`` (``M`` depends on ``q2`` alone), numerically."""
    p = {**ARM2_PARAMS, **(p or {})}
    q2 = np.linspace(0.0, 2 * math.pi, 3601)
    c2 = np.cos(q2)
    m22 = p["m2"] * p["lc2"] ** 2 + p["i2"]
    m12 = m22 + p["m2"] * p["l1"] * p["lc2"] * c2
    m11 = p["m1"] * p["lc1"] ** 2 + p["i1"] + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2 + 2 * p["l1"] * p["lc2"] * c2) \
        + p["i2"]
    tr, det = m11 + m22, m11 * m22 - m12 ** 2
    return float(np.min(tr / 2 - np.sqrt(tr ** 2 / 4 - det)))


def arm2() -> Plant:
    """The two-link planar manipulator as a plant of Eq. (43), ``X1 = (q1, q2)``, ``X2 = (q1', q2')``.

    Examples
    --------
    >>> p = arm2()
    >>> p.n, p.param_names[:9]
    (2, ('m1', 'm2', 'l1', 'l2', 'lc1', 'lc2', 'i1', 'i2', 'g'))
    """

    def f(q, qd, t, p):
        friction = ca.vertcat(p["fv1"] * qd[0], p["fv2"] * qd[1])
        # F = -M^-1 (C q' + G + fv q'), by a linear solve
        return -ca.solve(arm2_mass_matrix(q, p), ca.mtimes(arm2_coriolis(q, qd, p), qd) + arm2_gravity(q, p)
                         + friction)

    def g(q, qd, t, p):
        return ca.solve(arm2_mass_matrix(q, p), ca.SX.eye(2))          # G_u = M^-1, by a linear solve

    def d(q, qd, t, p):
        s, c = ca.sin(p["d_w"] * t), ca.cos(p["d_w"] * t)
        tau_d = p["d_0"] * ca.vertcat(s, c) + p["d_q"] * c * q + p["d_v"] * s * qd
        return ca.solve(arm2_mass_matrix(q, p), tau_d)                  # D = M^-1 tau_d

    lam = arm2_min_mass_eigenvalue()
    return Plant(
        name="arm2",
        n=2,
        params=ARM2_PARAMS,
        f=f, g=g, d=d,
        x0=(-0.5, 0.8, 0.0, 0.0),
        # ||D|| <= ||M^-1|| ||tau_d|| <= (d_0 + d_q ||q|| + d_v ||q'||) / lambda_min(M)
        d_bound=(ARM2_PARAMS["d_0"] / lam, ARM2_PARAMS["d_q"] / lam, ARM2_PARAMS["d_v"] / lam),
        description="two-link planar manipulator (Spong), M(q) q'' + C q' + G(q) = tau + tau_d",
        units=("rad", "rad/s", "N m"),
        box=((-1.5, 1.5), (-1.5, 1.5), (-1.0, 1.0), (-1.0, 1.0)),
        horizon=5.0,
        # masses, lengths and inertias > 0; viscous friction >= 0
        bounds={**{k: (0, None) for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "i1", "i2")},
                "fv1": (0, None, False), "fv2": (0, None, False)},
    )


def arm2_law(*, switch: str = "sign", rho: float = 0.01) -> AFTCLaw:
    """The AFTC law of Remark 4 for the manipulator (Eqs. 44-49, regressors ``(1, ||X1||, ||X2||)``).

    Per joint ``k1 = 4, k2 = 8, k3 = 8, k4 = 2``, ``alpha1 = 1/2`` (so
    ``alpha2 = 2/3``), ``eta = 10``; adaptation ``kappa = (50, 5, 5)``,
    ``b_hat(0) = 0``. ``kappa0`` is large because the constant part of the
    bound has to reach ``||M^-1 tau_d||``, which the smallest eigenvalue of
    ``M`` (0.066 kg m^2 at ``q2 = 0``) makes about 15 times the disturbance
    torque; with a smaller ``kappa0`` the second joint leaves the sliding
    surface every half period of the disturbance for several seconds.
    """
    surface = NTSMSurface(k1=4.0, k2=8.0, k3=8.0, k4=2.0, alpha1=0.5, n=2)
    return AFTCLaw(surface, eta=10.0, kappa=(50.0, 5.0, 5.0), b_hat0=(0.0, 0.0, 0.0), switch=switch, rho=rho,
                   regressors="split_norm")


def arm2_model() -> ClosedLoop:
    """The built-in model ``arm2``: the manipulator under :func:`arm2_law`, regulation to ``q = 0``."""
    return ClosedLoop(arm2(), arm2_law())
