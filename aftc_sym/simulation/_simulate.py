"""Reference simulations of the symbolic closed loop.

Two integrators, both evaluating the CasADi Functions themselves:

* ``method="rk4"``: fixed-step classical RK4, the time loop inside CasADi
  (``mapaccum``). It integrates the exact ``sign`` law (each step simply sees a
  discontinuous right-hand side) and is the reference the compiled code is
  checked against.
* ``method="cvodes"``: SUNDIALS CVODES (BDF, Newton with the exact Jacobian
  CasADi provides) on an output grid. It needs a right-hand side that is at
  least continuous: with the exact ``sign`` law it stalls once sliding begins
  (on the paper's example near t = 0.76 s, "mxstep steps taken before reaching
  tout"), so it is offered only for the boundary layer of Remark 2.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..loop._closed_loop import ClosedLoop
from ._trajectory import Trajectory
from ..core._catalog import METHODS
from ..core._errors import AftcError, ModelTypeError
from ..core._validate import ParameterError, check_finite_scalar, reject_unknown
from ._steps import MAX_STEPS, check_memory, step_count

__all__ = ["simulate", "SignLawNotSupported", "METHODS", "time_grid", "step_count", "check_memory", "MAX_STEPS",
           "trajectory_from_states"]

class SignLawNotSupported(ParameterError):
    """CVODES was asked to integrate the discontinuous ``sign`` law."""


class IntegrationError(AftcError, RuntimeError):
    """CVODES stopped before the end of the horizon (too stiff, a non-finite right-hand side, ...)."""


def trajectory_row_bytes(cl: ClosedLoop) -> int:
    """Bytes a run of ``cl`` that keeps every step holds per step: t, the states, u, s and the reference,
    about four copies of each on the way (CasADi's result, numpy's, the trajectory, the written table)."""
    return 4 * 8 * (1 + cl.nxa + 2 * cl.n + (3 * cl.n if cl.tracking else 0))


def time_grid(t_final, dt, *, dt_name: str = "dt", row_bytes: int = 8) -> np.ndarray:
    """``k dt`` for ``k = 0 .. t_final/dt``; ``t_final`` must be a positive whole multiple of ``dt``.

    The grid is the length of a trajectory that keeps every step: ``row_bytes`` is what the caller
    stores per step, and a run that would not fit in the free memory is refused before anything is
    allocated (:func:`check_memory`), as is one of more than :data:`MAX_STEPS` steps.

    Examples
    --------
    >>> time_grid(0.003, 1e-3).tolist()
    [0.0, 0.001, 0.002, 0.003]
    """
    n_steps = step_count(t_final, dt, dt_name=dt_name)
    check_memory((n_steps + 1) * float(row_bytes),
                 f"a trajectory of {n_steps + 1:,} samples (t_final / {dt_name} = {t_final:g} / {float(dt):g})",
                 f"use a larger {dt_name} or a shorter t_final")
    return np.arange(n_steps + 1) * float(dt)


def _outputs(cl: ClosedLoop, t: np.ndarray, xa: np.ndarray, pp: np.ndarray, pm: np.ndarray):
    out = cl.output_function().map(t.size)
    u, s = out(ca.DM(t).T, ca.DM(xa.T), ca.repmat(ca.DM(pp), 1, t.size), ca.repmat(ca.DM(pm), 1, t.size))
    return np.asarray(u).T.reshape(t.size, cl.n), np.asarray(s).T.reshape(t.size, cl.n)


def _reference_values(cl: ClosedLoop, t: np.ndarray):
    if not cl.tracking:
        return None
    ts = ca.SX.sym("t")
    f = ca.Function("ref", [ts], [ca.vertcat(*cl.reference_terms(ts))]).map(t.size)
    return np.asarray(f(ca.DM(t).T)).T.reshape(t.size, 3 * cl.n)


def trajectory_from_states(cl: ClosedLoop, t, xa, pp, pm, info) -> Trajectory:
    """A :class:`Trajectory` from augmented states on a grid, with ``u`` and ``s`` evaluated symbolically."""
    u, s = _outputs(cl, t, xa, pp, pm)
    parts = cl.layout
    xc = {b.name: xa[:, parts.slice(b.name)] for b in cl.controller.state_blocks()}
    return Trajectory(t=t, x=xa[:, parts.slice("x")], u=u, s=s, xc=xc, info=info, ref=_reference_values(cl, t))


def simulate(cl: ClosedLoop, *, x0=None, t_final: float = 10.0, dt: float = 1e-4,
             method: str = "rk4", params=None, model_params=None, **options) -> Trajectory:
    """Simulate the closed loop from ``x0`` over ``[0, t_final]``.

    Parameters
    ----------
    cl : ClosedLoop
    x0 : sequence of float, optional
        Plant initial state ``(X1(0), X2(0))``; the plant's default if omitted.
        ``Z(0) = 0`` and ``Bh(0) = law.b_hat0``.
    t_final : float
        Horizon, a whole multiple of ``dt``.
    dt : float
        RK4 step; for CVODES the spacing of the output grid.
    method : {"rk4", "cvodes"}
    params : mapping of str to float, optional
        Overrides of the simulated plant's parameters ``p_plant`` (the truth,
        e.g. ``{"h": 11.0}``); the controller keeps its ``p_model``.
    model_params : mapping of str to float, optional
        Overrides of ``p_model``, the parameters the controller believes.
    reltol, abstol, max_num_steps : optional, CVODES only
        Defaults 1e-10, 1e-12, 100000.

    Returns
    -------
    Trajectory

    Raises
    ------
    SignLawNotSupported
        ``method="cvodes"`` with the exact ``sign`` law.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> tr = simulate(paper_closed_loop(), t_final=0.01, dt=1e-3)
    >>> tr.x.shape, tr.info["method"]
    ((11, 2), 'rk4')
    """
    if not isinstance(cl, ClosedLoop):
        raise ModelTypeError(f"cl must be a ClosedLoop, got {type(cl).__name__}")
    if method not in METHODS:
        raise ParameterError(f"method must be one of {METHODS}, got {method!r}")
    allowed = {"reltol", "abstol", "max_num_steps"} if method == "cvodes" else set()
    reject_unknown(f"simulate(method={method!r})", options, allowed)
    t = time_grid(t_final, dt, row_bytes=trajectory_row_bytes(cl))
    t_final, dt = float(t_final), float(dt)
    xa0 = cl.initial_state(x0)
    pp = cl.plant_vector(params)
    pm = cl.model_vector(model_params)
    names = cl.param_names
    info = dict(model=cl.name, controller=cl.controller.kind, method=method, switch=cl.controller.switch,
                rho=cl.controller.rho, dt=dt, t_final=t_final, x0=xa0[cl.layout.slice("x")].tolist(),
                params=dict(zip(names, pp.tolist())), model_params=dict(zip(names, pm.tolist())),
                units=list(cl.plant.units))

    if method == "rk4":
        step = cl.rk4_step_function()
        xa_s, t_s, dt_s = ca.MX.sym("xa", cl.nxa), ca.MX.sym("t"), ca.MX.sym("dt")
        pp_s, pm_s = ca.MX.sym("p_plant", pp.size), ca.MX.sym("p_model", pm.size)
        acc = ca.Function("acc", [xa_s, t_s, pp_s, pm_s, dt_s],
                          [step(t_s, xa_s, pp_s, pm_s, dt_s)]).mapaccum(t.size - 1)
        traj = acc(ca.DM(xa0), ca.DM(t[:-1]).T, ca.DM(pp), ca.DM(pm), dt)
        xa = np.vstack([xa0, np.asarray(traj).T])
        info["integrator"] = "casadi rk4 (mapaccum)"
        return trajectory_from_states(cl, t, xa, pp, pm, info)

    if cl.controller.switch == "sign":
        raise SignLawNotSupported(
            "CVODES cannot integrate the exact sign law: once sliding begins (near t = 0.76 s on the "
            "paper's example) it stops with 'mxstep steps taken before reaching tout'. Use "
            "switch='boundary' (Remark 2, s/(|s|+rho)) with CVODES, or method='rk4' for the exact law."
        )
    opts = {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 100000}
    for name in ("reltol", "abstol"):
        if name in options:
            opts[name] = check_finite_scalar(name, options[name], low=0)
    if "max_num_steps" in options:
        m = options["max_num_steps"]
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise ParameterError(f"max_num_steps must be an integer >= 1, got {m!r}")
        opts["max_num_steps"] = int(m)
    rhs = cl.rhs_function()
    ts, xs = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa)
    ps = ca.SX.sym("p", 2 * pp.size)
    dae = {"t": ts, "x": xs, "p": ps, "ode": rhs(ts, xs, ps[: pp.size], ps[pp.size:])}
    integ = ca.integrator(f"{cl.name}_cvodes", "cvodes", dae, 0.0, t[1:], opts)
    try:
        res = integ(x0=xa0, p=np.concatenate([pp, pm]))
    except RuntimeError as exc:
        raise IntegrationError(f"CVODES failed on {cl.name}: {str(exc).splitlines()[-1][:300]}") from None
    xa = np.vstack([xa0, np.asarray(res["xf"]).T])
    info["integrator"] = f"cvodes reltol={opts['reltol']:g} abstol={opts['abstol']:g}"
    return trajectory_from_states(cl, t, xa, pp, pm, info)
