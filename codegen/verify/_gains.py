"""The SIMD kernel with per-trajectory gains against the symbolic loop with those gains compiled in.

The kernel that reads the controller's tunable gains at run time (what
``aftc tune`` and :func:`codegen.montecarlo.run_candidates` run) is checked
here on its own: every trajectory gets its own gains, drawn log-uniformly
over half to twice the model's value (uniformly over ``[0, 2 d]`` for a gain
that may be 0, ``[0, 0.5]`` where ``d = 0``), initial estimates included, and
its final state is compared with CasADi's evaluation of the RK4 step of the
closed loop rebuilt with those gains as constants
(:meth:`aftc_sym.Controller.with_gains`), one trajectory at a time. The
reference never sees ``p_gain``, so a gain read from the wrong column, or not
read at all, shows as a difference.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..simd._batch import SimdBatch
from ._common import Comparison

__all__ = ["draw_gains", "gain_rows", "SECTION"]

SECTION = "simd kernel vs casadi"
#: Relative to the trajectory's scale ``max(|reference|, ||x0||)``, as the other kernel rows.
RTOL = 1e-12


def draw_gains(ctrl, n: int, rng) -> np.ndarray:
    """``(n, n_gains)`` gains over ``ctrl.tunable_names()``, each trajectory its own (see the module)."""
    cols = []
    for g in ctrl.tunable_gains():
        if g.strict:
            cols.append(g.default * np.exp(rng.uniform(np.log(0.5), np.log(2.0), n)))
        else:
            cols.append(rng.uniform(0.0, 2.0 * g.default if g.default > 0 else 0.5, n))
    return np.column_stack(cols)


def _reference(cl, ctrl_gains: dict, x0, n_steps: int, dt: float) -> np.ndarray:
    """The final ``xa`` of one trajectory by CasADi's VM, the loop rebuilt with ``ctrl_gains`` compiled in."""
    tuned = cl.with_controller(cl.controller.with_gains(ctrl_gains))
    step = tuned.rk4_step_function()
    xa, k = ca.SX.sym("xa", tuned.nxa), ca.SX.sym("k")
    g = ca.Function("g", [ca.vertcat(xa, k)], [ca.vertcat(step(k * dt, xa, tuned.p_plant, tuned.p_model, dt),
                                                          k + 1)])
    s = g.fold(n_steps)(np.concatenate([tuned.initial_state(x0), [0.0]]))
    return np.asarray(s).ravel()[: tuned.nxa]


def gain_rows(cl, *, n_traj: int = 12, t_final: float = 1.0, dt: float = 1e-3, seed: int = 0, box=None,
              name: str | None = None, kernel: SimdBatch | None = None, **build) -> list:
    """Rows: each state of the kernel with per-trajectory gains against the loop with those gains compiled in.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> rows = gain_rows(paper_closed_loop(), n_traj=4, t_final=0.05, portable=True)
    >>> [r.name for r in rows][:2], all(r.passed for r in rows)
    (['hps_aftc_simd (gains per trajectory): x1', 'hps_aftc_simd (gains per trajectory): x2'], True)
    """
    from ._points import state_box

    name = cl.name if name is None else name
    sb = kernel or SimdBatch(cl, **build)
    rng = np.random.default_rng([seed, 17])
    bx = state_box(cl, box)
    x0 = rng.uniform(bx[:, 0], bx[:, 1], size=(n_traj, cl.nx))
    ctrl = cl.controller
    names = ctrl.tunable_names()
    G = draw_gains(ctrl, n_traj, rng)
    res = sb.batch(x0, t_final=t_final, dt=dt, progress=False, gains=G)
    got = np.hstack([res.x_final, *res.xc_final.values()])
    n_steps = SimdBatch._steps(float(t_final), float(dt))
    want = np.vstack([_reference(cl, dict(zip(names, G[j])), x0[j], n_steps, dt) for j in range(n_traj)])
    err = np.abs(got - want)
    scale = np.maximum(np.abs(want), np.linalg.norm(x0, axis=1)[:, None])
    scaled = np.where(np.isnan(err), np.inf, err / scale)
    varying = res.info["gains"]["per trajectory"] if isinstance(res.info["gains"], dict) else []
    note = (f"{n_traj} trajectories, each with its own gains ({', '.join(names)}; half to twice the model's), "
            f"{t_final:g} s, dt={dt:g}, kernel {res.info['build']} ({' '.join(res.info['flags'])}), gains read per "
            f"trajectory: {', '.join(varying) or 'none'}; reference: CasADi's RK4 step of the loop rebuilt with each "
            "trajectory's gains compiled in; error relative to max(|reference|, ||x0||)")
    rows = []
    for i, q in enumerate(cl.state_names):
        j = int(np.argmax(scaled[:, i]))
        worst = dict(where=f"trajectory {j}", x=[float(v) for v in x0[j]], t=float(t_final),
                     output=f"{q} at the end", value=float(got[j, i]), reference=float(want[j, i]),
                     gains={k: float(v) for k, v in zip(names, G[j])})
        rows.append(Comparison(SECTION, f"{name}_simd (gains per trajectory): {q}", n_traj, float(np.max(err[:, i])),
                               float(np.max(scaled[:, i])), bool(np.all(scaled[:, i] <= RTOL)),
                               f"rel {RTOL:g} of scale", note, worst=worst, repro="--only simd"))
    return rows
