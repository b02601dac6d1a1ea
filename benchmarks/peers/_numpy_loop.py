"""numpy: RK4 vectorised over the batch, one Python iteration per time step.

Each state component is an array over the trajectories; the functions of time
alone (``h cos(w t)`` and the disturbance's) are Python scalars computed once
per stage, as a numpy user would write it. Same equations and order as
``handwritten.c``; numpy's own ``sin``/``cos``/``power`` loops may differ from
libm in the last bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._base import Peer, RunResult

__all__ = ["NumpyBatch"]


def _rhs(t, x1, x2, z, b0, b1, p, g):
    sx1 = np.sin(x1)
    # Eq. (50); p = (a, b, q, h, w, d_x2, d_w1, d_0, d_w0).
    f = p[2] * np.cos(x1) * sx1 - (p[0] * x2 + p[1] * sx1) + p[3] * math.cos(p[4] * t)
    d = p[5] * math.sin(p[6] * t) * x2 + p[7] * math.cos(p[8] * t)
    # Eq. (16) with x^[1/2], x^[2/3] of Eq. (6) (np.sign is 0 at 0, as the signed power).
    zdot = (g["k1"] * (np.sign(x1) * np.sqrt(np.abs(x1))) + g["k2"] * (np.sign(x2) * np.power(np.abs(x2), g["alpha2"]))
            + g["k3"] * x1 + g["k4"] * (x1 * (x1 * x1)))
    s = x2 + z
    xnorm = np.sqrt(x1 * x1 + x2 * x2)
    bracket = f + zdot + g["eta"] * s + (b0 + b1 * xnorm) * np.sign(s)    # Eq. (29), u = -bracket
    abs_s = np.abs(s)
    return x2, (f + d) - bracket, zdot, g["kappa0"] * abs_s, g["kappa1"] * abs_s * xnorm


@dataclass
class NumpyBatch(Peer):
    def bind(self, problem, x0, n_steps):
        p = tuple(float(v) for v in problem.p)
        g = problem.gains
        dt = problem.dt
        tol2 = problem.settle_tol ** 2

        def work():
            x = [x0[:, 0].copy(), x0[:, 1].copy(), np.zeros(len(x0)), np.zeros(len(x0)), np.zeros(len(x0))]
            last_out = np.where(x[0] * x[0] + x[1] * x[1] >= tol2, 0, -1)
            h2, h6 = dt / 2, dt / 6
            for k in range(n_steps):
                t = k * dt
                k1 = _rhs(t, *x, p, g)
                k2 = _rhs(t + h2, *[xi + h2 * ki for xi, ki in zip(x, k1)], p, g)
                k3 = _rhs(t + h2, *[xi + h2 * ki for xi, ki in zip(x, k2)], p, g)
                k4 = _rhs(t + dt, *[xi + dt * ki for xi, ki in zip(x, k3)], p, g)
                x = [xi + h6 * (a + 2 * b + 2 * c + e) for xi, a, b, c, e in zip(x, k1, k2, k3, k4)]
                last_out[x[0] * x[0] + x[1] * x[1] >= tol2] = k + 1
            settle = np.where(last_out == n_steps, np.nan, (last_out + 1) * dt)
            return RunResult(np.stack(x, axis=1), settle)

        return work
