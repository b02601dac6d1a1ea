"""The plant alone, ``U = 0``: the physics check of a new plant and a look at what the controller is up against.

An undisturbed, frictionless mechanism conserves its energy; the open loop of
the paper's example is the chaotic HPS of Eq. (50) (Figs. 1-2).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..core._validate import ParameterError
from ._simulate import METHODS, IntegrationError, time_grid, trajectory_row_bytes
from ._trajectory import Trajectory

__all__ = ["simulate_open_loop"]


def simulate_open_loop(cl, *, x0=None, t_final: float, dt: float, method: str = "rk4", disturbance: bool = True,
                       params=None) -> Trajectory:
    """The plant of ``cl`` alone with ``U = 0`` (``cl.open_loop_function``), by RK4 or CVODES.

    Parameters
    ----------
    cl : ClosedLoop
        Its plant is integrated; the controller is not used.
    x0 : array_like, optional
        Plant state ``(X1, X2)`` at ``t = 0``; default the plant's.
    t_final, dt : float
        Horizon and RK4 step (CVODES: output spacing); ``t_final`` a whole multiple of ``dt``.
    method : {"rk4", "cvodes"}
    disturbance : bool
        False takes the plant's disturbance ``D`` out.
    params : mapping, optional
        ``p_plant`` overrides (name -> value).

    Returns
    -------
    Trajectory
        ``u = 0``, no controller state, ``s`` NaN (there is no sliding
        variable without a controller); ``info["open_loop"]`` is True.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> tr = simulate_open_loop(load_model("hps"), t_final=0.01, dt=1e-3)
    >>> tr.t.size, tr.info["open_loop"], float(abs(tr.u).max())
    (11, True, 0.0)
    """
    if method not in METHODS:
        raise ParameterError(f"method must be one of {list(METHODS)}, got {method!r}")
    t = time_grid(t_final, dt, row_bytes=trajectory_row_bytes(cl))
    x0 = np.asarray(cl.initial_state(x0)[cl.layout.slice("x")], dtype=float)
    pp = cl.plant_vector(params)
    f = cl.open_loop_function(disturbance=disturbance)
    nx = cl.nx
    if method == "rk4":
        ts, xs, ps, h = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("p", pp.size), ca.SX.sym("dt")
        k1 = f(ts, xs, ps)
        k2 = f(ts + h / 2, xs + h / 2 * k1, ps)
        k3 = f(ts + h / 2, xs + h / 2 * k2, ps)
        k4 = f(ts + h, xs + h * k3, ps)
        step = ca.Function("ol_rk4", [xs, ts, ps, h], [xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        traj = step.mapaccum(t.size - 1)(ca.DM(x0), ca.DM(t[:-1]).T, ca.DM(pp), float(dt))
        x = np.vstack([x0, np.asarray(traj).T])
        integrator = "casadi rk4 (mapaccum)"
    else:
        ts, xs, ps = ca.SX.sym("t"), ca.SX.sym("x", nx), ca.SX.sym("p", pp.size)
        opts = {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 100000}
        integ = ca.integrator(f"{cl.plant.name}_open_loop_cvodes", "cvodes",
                              {"t": ts, "x": xs, "p": ps, "ode": f(ts, xs, ps)}, 0.0, t[1:], opts)
        try:
            res = integ(x0=x0, p=pp)
        except RuntimeError as exc:
            raise IntegrationError(f"CVODES failed on the open loop of {cl.plant.name}: "
                                   f"{str(exc).splitlines()[-1][:300]}") from None
        x = np.vstack([x0, np.asarray(res["xf"]).T])
        integrator = f"cvodes reltol={opts['reltol']:g} abstol={opts['abstol']:g}"
    n = cl.n
    info = dict(model=cl.name, plant=cl.plant.name, method=method, integrator=integrator, open_loop=True,
                disturbance=bool(disturbance), dt=float(dt), t_final=float(t_final), x0=x0.tolist(),
                params=dict(zip(cl.param_names, pp.tolist())), units=list(cl.plant.units))
    return Trajectory(t=t, x=x, u=np.zeros((t.size, n)), s=np.full((t.size, n), np.nan), xc={}, info=info)
