"""The sampled-data closed loop: the discrete controller of a microcontroller on the continuous plant.

At every sample ``t_k = k Ts`` the controller step (``controller_step_function``:
forward-Euler ``z`` and estimates, Eqs. (16), (29)-(31)) reads the plant state
``x_k`` and returns ``u_k``; ``u_k`` is then held constant (zero-order hold,
what a DAC or PWM register does) while the plant of Eq. (14), disturbance
included, is advanced over ``[t_k, t_k + Ts]`` by one classical RK4 step.

Within a sample the held input makes the plant's right-hand side smooth, so
one RK4 step per sample is accurate (local error O(Ts^5)); the sign law's
discontinuity falls on the sample instants, where RK4 restarts anyway. This
is the reference that the C example in ``codegen/embedded`` (``plant_hps.c``,
the same scheme written by hand) is checked against: everything here is
evaluated from the symbolic CasADi Functions, the single source of truth.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from aftc_sym import ClosedLoop, Trajectory, controller_step_function
from aftc_sym._controller_step import gain_vector
from aftc_sym._validate import ParameterError, as_vector, check_finite_scalar

__all__ = ["discrete_closed_loop", "plant_zoh_rk4_function"]


def plant_zoh_rk4_function(cl: ClosedLoop) -> ca.Function:
    """``x_next = step(t, x, u, p, h)``: one RK4 step of the plant with ``u`` held.

    Named ``<plant>_zoh_rk4`` (``hps_zoh_rk4`` for the paper's example).

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> f = plant_zoh_rk4_function(paper_closed_loop())
    >>> f.name(), f.name_in(), f.name_out()
    ('hps_zoh_rk4', ['t', 'x', 'u', 'p', 'h'], ['x_next'])
    """
    n = cl.n
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
    p = ca.SX.sym("p", cl.plant.n_params)
    f = ca.Function("f", [t, x, u, p], [cl.plant.open_loop_rhs(x, t, p, u)])   # Eq. (14), d included
    k1 = f(t, x, u, p)
    k2 = f(t + h / 2, x + h / 2 * k1, u, p)
    k3 = f(t + h / 2, x + h / 2 * k2, u, p)
    k4 = f(t + h, x + h * k3, u, p)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"{cl.plant.name}_zoh_rk4", [t, x, u, p, h], [x_next],
                       ["t", "x", "u", "p", "h"], ["x_next"])


def _sample_function(cl: ClosedLoop, ts: float, k: np.ndarray, p: np.ndarray) -> ca.Function:
    """``(x_next, xc_next, u, s) = sample(x, xc, t)``: controller, then the held-input plant step."""
    ctrl = controller_step_function(cl)
    plant = plant_zoh_rk4_function(cl)
    x = ca.SX.sym("x", 2 * cl.n)
    xc = ca.SX.sym("xc", cl.n + cl.nb)
    t = ca.SX.sym("t")
    out = ctrl.call({"x": x, "t": t, "xc": xc, "Ts": ts, "k": ca.DM(k), "p": ca.DM(p)})
    x_next = plant.call({"t": t, "x": x, "u": out["u"], "p": ca.DM(p), "h": ts})["x_next"]
    return ca.Function("sample", [ca.vertcat(x, xc), t],
                       [ca.vertcat(x_next, out["xc_next"]), out["u"], out["s"]])


def discrete_closed_loop(cl: ClosedLoop, *, x0=None, t_final: float = 10.0, ts: float = 1e-3,
                         params=None, gains=None) -> Trajectory:
    """Run the sampled-data loop over ``[0, t_final]`` with sample period ``ts``.

    Parameters
    ----------
    cl : ClosedLoop
    x0 : sequence of float, optional
        Plant initial state; the plant's default if omitted. The controller
        starts from ``z = 0`` and ``law.b_hat0``.
    t_final : float
        Horizon, a positive whole multiple of ``ts``.
    ts : float
        Sample period (also the plant's RK4 step), > 0.
    params : mapping of str to float, optional
        Plant parameter overrides, seen by the plant and the controller alike.
    gains : sequence of float, optional
        The controller's run-time gain vector (``gain_layout`` order); the
        law's own gains if omitted.

    Returns
    -------
    Trajectory
        Row ``k`` holds ``t_k``, the measured ``x_k``, the controller state
        ``(z_k, b_hat_k)`` before the step, and the ``u_k``, ``s_k`` it computed.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> tr = discrete_closed_loop(paper_closed_loop(), t_final=0.005, ts=1e-3)
    >>> tr.t.tolist()
    [0.0, 0.001, 0.002, 0.003, 0.004, 0.005]
    >>> float(tr.s[0, 0]) == float(tr.x[0, 1])     # z(0) = 0, so s(0) = x2(0)
    True
    """
    t_final = check_finite_scalar("t_final", t_final, low=0)
    ts = check_finite_scalar("ts", ts, low=0)
    n_steps = int(round(t_final / ts))
    if n_steps < 1 or abs(n_steps * ts - t_final) > 1e-9 * max(1.0, t_final):
        raise ParameterError(f"t_final must be a positive whole multiple of ts = {ts}, got t_final = {t_final}")
    p = cl.plant.param_vector(params)
    k = gain_vector(cl) if gains is None else as_vector("gains", gains, gain_vector(cl).size)
    xa0 = cl.initial_state(x0)
    x0v, xc0 = xa0[: 2 * cl.n], xa0[2 * cl.n :]
    # t_k = k * ts (a product, not a running sum), exactly as the C loop computes it.
    t = np.arange(n_steps + 1) * ts

    sample = _sample_function(cl, ts, k, p)
    acc = sample.mapaccum(n_steps)
    states, u, s = acc(ca.DM(np.concatenate([x0v, xc0])), ca.DM(t[:-1]).T)
    states = np.hstack([np.concatenate([x0v, xc0])[:, None], np.asarray(states)])
    # The controller also runs at the last sample, so every row has its u and s.
    _, u_last, s_last = sample(ca.DM(states[:, -1]), t[-1])
    u = np.hstack([np.asarray(u), np.asarray(u_last)]).T
    s = np.hstack([np.asarray(s), np.asarray(s_last)]).T
    n = cl.n
    info = dict(model=cl.name, method="sampled-data", integrator="controller step + ZOH RK4 (casadi mapaccum)",
                switch=cl.law.switch, rho=cl.law.rho, ts=ts, t_final=t_final, x0=x0v.tolist(),
                params=dict(zip(cl.plant.param_names, p.tolist())), gains=k.tolist())
    return Trajectory(t=t, x=states[: 2 * n].T.copy(), z=states[2 * n : 3 * n].T.copy(), s=s, u=u,
                      b_hat=states[3 * n :].T.copy(), info=info)
