"""The discrete-time controller a microcontroller runs once per sample.

At the sample ``t_k`` the controller measures ``x_k = (X1, X2)``, holds its own
state ``xc_k = (Z_k, Bh_k)`` and computes, with ``Ts`` the sample period:

* ``S_k = X2_k + Z_k`` (Eq. 16) and ``U_k`` from Eq. (29) / (46);
* ``Z_{k+1} = Z_k + Ts * (K1 X1^[A1] + K2 X2^[A2] + K3 X1 + K4 X1^3)`` -- the
  integral of Eq. (16) by forward Euler, using only values known at ``t_k``;
* ``Bh_{k+1} = Bh_k + Ts * kappa ||S_k|| phi(x_k)`` -- Eqs. (30)-(31) by forward
  Euler. Each increment is >= 0, so the estimates never decrease, exactly as in
  continuous time.

Forward Euler keeps the step causal (no value of ``t_{k+1}`` is needed) and has
no division, so it is safe at any ``Ts > 0``; its error is O(Ts) in ``Z`` and
``Bh``, which the sliding-mode reaching term absorbs. The gains are run-time
inputs (tunable without regenerating C); the exponents ``alpha1, alpha2``, the
switch and the regressors are fixed when the function is built, because they
decide the code's structure.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ._closed_loop import ClosedLoop

__all__ = ["controller_step_function", "gain_layout", "gain_vector"]


def gain_layout(cl: ClosedLoop) -> list:
    """``[(name, size), ...]``: the order of the run-time gain vector ``k``."""
    n, nb = cl.n, cl.nb
    return [("k1", n), ("k2", n), ("k3", n), ("k4", n), ("eta", n), ("kappa", nb), ("rho", 1)]


def gain_vector(cl: ClosedLoop) -> np.ndarray:
    """The law's numeric gains packed in :func:`gain_layout` order."""
    g = cl.law.gains()
    return np.concatenate([np.atleast_1d(g[name]) for name, _ in gain_layout(cl)])


def controller_step_function(cl: ClosedLoop) -> ca.Function:
    """``(u, s, xc_next) = step(x, t, xc, Ts, k, p)``: one controller sample.

    Named ``<model>_step`` (``hps_aftc_step`` for the paper's example).

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> cl = paper_closed_loop()
    >>> f = controller_step_function(cl)
    >>> f.name(), f.name_in(), f.name_out()
    ('hps_aftc_step', ['x', 't', 'xc', 'Ts', 'k', 'p'], ['u', 's', 'xc_next'])
    >>> u, s, xc = f([-2, 1], 0, [0, 0, 0], 1e-3, gain_vector(cl), cl.plant.p_nominal)
    >>> round(float(s), 12)
    1.0
    """
    n, nb = cl.n, cl.nb
    x = ca.SX.sym("x", 2 * n)
    t = ca.SX.sym("t")
    xc = ca.SX.sym("xc", n + nb)
    ts = ca.SX.sym("Ts")
    k = ca.SX.sym("k", sum(size for _, size in gain_layout(cl)))
    p = ca.SX.sym("p", cl.plant.n_params)
    gains, i = {}, 0
    for name, size in gain_layout(cl):
        gains[name] = k[i : i + size]
        i += size
    x1, x2 = x[:n], x[n:]
    z, bh = xc[:n], xc[n:]
    f, g, _ = cl.plant.expressions(x1, x2, t, p)   # the disturbance is not the controller's
    u, s = cl.law.control(x1, x2, z, bh, f, g, gains)
    z_next = z + ts * cl.law.surface.equivalent_term(x1, x2, gains)      # Eq. (16)
    bh_next = bh + ts * cl.law.adaptation(x1, x2, s, gains)               # Eqs. (30)-(31)
    return ca.Function(f"{cl.name}_step", [x, t, xc, ts, k, p], [u, s, ca.vertcat(z_next, bh_next)],
                       ["x", "t", "xc", "Ts", "k", "p"], ["u", "s", "xc_next"])
