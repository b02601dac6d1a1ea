"""The closed loop's right-hand side as plain Python on floats, for numba, scipy and python-control.

The same equations as ``handwritten.c`` and in the same order of operations:
Eq. (50) with its disturbance, Eq. (16), Eq. (29) with ``g = 1``, Eqs. (30)-(31)
with ``||x||`` restored. The gains are closure constants (numba freezes them
at compile time, as the generated C has them as literals).
"""

from __future__ import annotations

import math

__all__ = ["make_rhs"]


def make_rhs(gains: dict, switch: str):
    """``rhs(t, x1, x2, z, b0, b1, p) -> 5-tuple``; ``p`` indexable in the HPS order.

    ``switch`` is ``"sign"`` (the paper's law) or ``"boundary"`` (Remark 2,
    ``s / (|s| + rho)``).
    """
    k1, k2, k3, k4 = gains["k1"], gains["k2"], gains["k3"], gains["k4"]
    a2 = gains["alpha2"]
    eta, kappa0, kappa1, rho = gains["eta"], gains["kappa0"], gains["kappa1"], gains["rho"]
    if gains["alpha1"] != 0.5:
        raise ValueError(f"alpha1 must be 0.5 for these peers (they use sqrt), got {gains['alpha1']}")
    boundary = switch == "boundary"
    if switch not in ("sign", "boundary"):
        raise ValueError(f"switch must be 'sign' or 'boundary', got {switch!r}")

    def rhs(t, x1, x2, z, b0, b1, p):
        sx1 = math.sin(x1)
        # Eq. (50): p = (a, b, q, h, w, d_x2, d_w1, d_0, d_w0).
        f = p[2] * math.cos(x1) * sx1 - (p[0] * x2 + p[1] * sx1) + p[3] * math.cos(p[4] * t)
        d = p[5] * math.sin(p[6] * t) * x2 + p[7] * math.cos(p[8] * t)
        # Eq. (16), x^[1/2] and x^[2/3] of Eq. (6).
        sp1 = 0.0 if x1 == 0 else math.copysign(math.sqrt(abs(x1)), x1)
        sp2 = 0.0 if x2 == 0 else math.copysign(math.pow(abs(x2), a2), x2)
        zdot = k1 * sp1 + k2 * sp2 + k3 * x1 + k4 * (x1 * (x1 * x1))
        s = x2 + z
        xnorm = math.sqrt(x1 * x1 + x2 * x2)
        if boundary:
            sw = s / (abs(s) + rho)                       # Remark 2
        else:
            sw = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
        bracket = f + zdot + eta * s + (b0 + b1 * xnorm) * sw   # Eq. (29), u = -bracket
        return x2, (f + d) - bracket, zdot, kappa0 * abs(s), kappa1 * abs(s) * xnorm

    return rhs
