"""The discrete-time controller a microcontroller runs once per sample.

At the sample ``t_k`` the controller measures ``x_k = (X1, X2)``, holds its own
state ``xc_k`` (for the AFTC law ``(Z_k, Bh_k)``) and computes, with ``Ts`` the
sample period:

* ``U_k`` and ``S_k`` from the control law (Eqs. 16, 29 / 46 for AFTC), with
  ``F`` and ``G`` from the parameters it believes (``p_model``);
* ``xc_{k+1} = xc_k + Ts * xc'(t_k)`` -- the controller's state by forward
  Euler, using only values known at ``t_k``. For the AFTC law that is the
  integral of Eq. (16) and the adaptation of Eqs. (30)-(31); each increment of
  the estimates is >= 0, so they never decrease, exactly as in continuous time.

Forward Euler keeps the step causal (no value of ``t_{k+1}`` is needed) and has
no division, so it is safe at any ``Ts > 0``; its error is O(Ts) in the
controller's state, which the sliding-mode reaching term absorbs. The gains are
run-time inputs (tunable without regenerating C); exponents, the switch and the
regressors are fixed when the function is built, because they decide the
code's structure. A tracking loop also takes the reference values
``r = (R, R', R'')`` of the sample as an input.

The step is where a sample period exists, so it is where ``switch="implicit"``
(the backward-Euler projection of :mod:`aftc_sym.controllers._implicit`) is defined: the
controller sees ``Ts`` and its switching term becomes ``clip(S_k/(Ts K_k), -1, 1)``.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca

__all__ = ["controller_step_function"]


def controller_step_function(cl) -> ca.Function:
    """``(u, s, xc_next) = step(x, t, xc, Ts, k, p_model)``: one controller sample.

    Named ``<model>_step`` (``hps_aftc_step`` for the paper's example). With a
    reference, the inputs are ``(x, r, t, xc, Ts, k, p_model)``, ``r`` holding
    ``R, R', R''`` (3n values) of the sample.

    Parameters
    ----------
    cl : ClosedLoop
        The model (read through its controller, layout and sizes; this module
        sits below the closed loop, which calls it).

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> cl = paper_closed_loop()
    >>> f = controller_step_function(cl)
    >>> f.name(), f.name_in(), f.name_out()
    ('hps_aftc_step', ['x', 't', 'xc', 'Ts', 'k', 'p_model'], ['u', 's', 'xc_next'])
    >>> u, s, xc = f([-2, 1], 0, [0, 0, 0], 1e-3, cl.controller.gain_vector(), cl.p_model)
    >>> round(float(s), 12)
    1.0
    """
    ctrl = cl.controller
    n = cl.n
    x = ca.SX.sym("x", cl.nx)
    t = ca.SX.sym("t")
    xc = ca.SX.sym("xc", cl.nxc)
    ts = ca.SX.sym("Ts")
    k = ca.SX.sym("k", ctrl.n_gains)
    p = ca.SX.sym("p_model", cl.n_params)
    gains = ctrl.unpack_gains(k)
    parts = ctrl.state_layout.split(xc)
    ins, names = [x], ["x"]
    ref = None
    if cl.tracking:
        r = ca.SX.sym("r", 3 * n)
        ref = (r[:n], r[n:2 * n], r[2 * n:])
        ins, names = [x, r], ["x", "r"]
    ci = cl.control_inputs(t, cl.layout.get(x, "x1"), cl.layout.get(x, "x2"), parts, p, gains, ref=ref)
    ci = replace(ci, ts=ts)         # the implicit switch's projection is over this period
    u, s = ctrl.control(ci)
    rates = ctrl.state_rate(ci, s)
    xc_next = ca.vertcat(*[parts[b.name] + ts * rates[b.name] for b in ctrl.state_blocks()]) \
        if ctrl.state_blocks() else ca.SX(0, 1)
    return ca.Function(f"{cl.name}_step", ins + [t, xc, ts, k, p], [u, s, xc_next],
                       names + ["t", "xc", "Ts", "k", "p_model"], ["u", "s", "xc_next"])
