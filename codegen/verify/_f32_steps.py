"""The single-precision kernel step by step: each float step against one double step from the same float state.

Whole float trajectories cannot be compared with double ones under the sign
law: once a trajectory slides, ``S = X2 + Z`` is the difference of two
numbers of order 1 that float resolves only to ``~eps32``, so the sign of
``S`` -- and ``U``, by twice the switching gain -- follows the rounding, and
the trajectories part for ever after one such step. A step is a fair test of
the float code: the kernel runs with its history kept (every state of some
trajectories), and every step ``k -> k + 1`` is recomputed in double by
CasADi's generated C of the symbolic RK4 step from the float state at step
``k`` (the double reference is independent of the kernel).

An element passes when ``|float - double| <= max(STEP_EPS * eps32 * scale,
STEP_SENS_FACTOR * sens)``, ``scale = max(|double|, ||x0||)`` (one rounding of
the state per step, with room for the stages') and ``sens`` the double
step's own sensitivity to one float ulp of its inputs (the state and the
parameters, which the kernel rounds to float; not ``t``, which the kernel
keeps in double for the terms of time alone; :data:`STEP_PERTURBATIONS`
copies, each element times ``1 + j eps32``, ``j`` in ``{-1, 1}`` at random), as in
:mod:`codegen.verify._error_model`. A well-conditioned step moves by about
one ulp under that, so the fixed bound is the binding one; where the step is ill-conditioned in
float -- a tracking error ``E1 = X1 - R`` of two numbers of order 1 under
the square root of Eq. (16) -- the tolerance widens, and the row counts the
steps it widened. A step whose reference passes within
``NEAR_S * eps32 * max|xa|`` of a switching surface at any of the four RK4
stages (``|S_i|`` that small) can take the other branch of ``sign`` in
float: such steps are counted and their largest error reported, not failed.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ._common import Comparison
from ..simd._batch import available_cpus
from ._error_model import EPS32
from ._generated_map import run_generated as _run_generated

__all__ = ["STEP_EPS", "NEAR_S", "STEP_BUDGET", "STEP_PERTURBATIONS", "STEP_SENS_FACTOR", "step_function",
           "step_rows"]

#: A float step may differ from the double step from the same state by this many float epsilons of the scale.
STEP_EPS = 2.0
#: ``|S|`` below this many float epsilons of the stage's largest state magnitude is "near the surface".
NEAR_S = 16.0
#: The error model of a step: copies of the inputs, each element moved by up to one float ulp, and the
#: factor on the largest change seen.
STEP_PERTURBATIONS = 4
STEP_SENS_FACTOR = 2.0
#: Stored history elements (trajectories x steps x (states + outputs)) of the step-by-step check.
STEP_BUDGET = 4_000_000


def step_function(cl) -> ca.Function:
    """``[xa_next; near] = f([xa; t], [p_plant; p_model], dt)``: the symbolic RK4 step and the smallest
    ``|S_i| / max|xa|`` over its four stages."""
    rk4, rhs, out = cl.rk4_step_function(), cl.rhs_function(), cl.output_function()
    s = ca.SX.sym("s", cl.nxa + 1)
    n_p = cl.n_params
    p = ca.SX.sym("p", 2 * n_p)
    dt = ca.SX.sym("dt")
    xa, t = s[: cl.nxa], s[cl.nxa]
    pp, pm = p[:n_p], p[n_p:]
    k1 = rhs(t, xa, pp, pm)
    k2 = rhs(t + dt / 2, xa + dt / 2 * k1, pp, pm)
    k3 = rhs(t + dt / 2, xa + dt / 2 * k2, pp, pm)
    stages = ((t, xa), (t + dt / 2, xa + dt / 2 * k1), (t + dt / 2, xa + dt / 2 * k2), (t + dt, xa + dt * k3))
    near = ca.inf
    for ts, xs in stages:
        sv = out(ts, xs, pp, pm)[1]
        near = ca.fmin(near, ca.mmin(ca.fabs(sv)) / ca.fmax(ca.mmax(ca.fabs(xs)), 1e-300))
    return ca.Function(f"{cl.name}_f32_step_ref", [s, p, dt], [ca.vertcat(rk4(t, xa, pp, pm, dt), near)],
                       ["s", "p", "dt"], ["s_next"])


def step_rows(cl, sb, x0: np.ndarray, *, t_final: float, dt: float, name: str, note: str, threads=None,
              cache_dir=None, repro: str = "") -> list:
    """The step-by-step row of the float kernel ``sb`` over the trajectories from ``x0`` (float values)."""
    n_steps = int(round(t_final / dt))
    width = cl.nxa + 2 * cl.n
    m = int(min(x0.shape[0], max(8, STEP_BUDGET // ((n_steps + 1) * width))))
    x0 = x0[:m]
    res = sb.batch(x0, t_final=t_final, dt=dt, threads=threads, progress=False,
                   history={"index": list(range(m)), "every": 1})
    h = res.history
    xa = np.concatenate([h["x"]] + [h[b.name] for b in cl.controller.state_blocks()], axis=2)   # (m, R, nxa)
    t = np.asarray(h["t"], dtype=float)
    R = xa.shape[1]
    cur = xa[:, :-1].reshape(-1, cl.nxa)
    nxt = xa[:, 1:].reshape(-1, cl.nxa)
    tt = np.tile(t[:-1], m)
    s0 = np.hstack([cur, tt[:, None]])
    p = np.tile(np.concatenate([cl.p_plant, cl.p_model]), (s0.shape[0], 1))
    # the base inputs, then STEP_PERTURBATIONS copies with the state and parameters moved by a float ulp
    rng = np.random.default_rng(0)
    s_all, p_all = [s0], [p]
    keep_t = np.ones(s0.shape[1])
    keep_t[-1] = 0.0
    for _ in range(STEP_PERTURBATIONS):
        s_all.append(s0 * (1 + rng.choice((-1.0, 1.0), s0.shape) * EPS32 * keep_t))
        p_all.append(p * (1 + rng.choice((-1.0, 1.0), p.shape) * EPS32))
    out = _run_generated(step_function(cl), np.vstack(s_all), np.vstack(p_all), float(dt), threads or available_cpus(),
                         cache_dir, chunk=4096).T.reshape(STEP_PERTURBATIONS + 1, s0.shape[0], cl.nxa + 1)
    ref, near_rel = out[0, :, : cl.nxa], out[0, :, cl.nxa]
    with np.errstate(invalid="ignore"):
        sens = np.max(np.abs(out[1:, :, : cl.nxa] - ref[None]), axis=0)
    sens = np.where(np.isfinite(sens), sens, np.inf)
    x0n = np.repeat(np.linalg.norm(x0, axis=1), R - 1)[:, None]
    scale = np.maximum(np.abs(ref), x0n)
    tol = np.maximum(STEP_EPS * EPS32 * scale, STEP_SENS_FACTOR * sens)
    # "ill-conditioned": the error model's bound more than twice the fixed one (not one ulp of rounding of it)
    widened = np.any(STEP_SENS_FACTOR * sens > 2 * STEP_EPS * EPS32 * scale, axis=1)
    with np.errstate(invalid="ignore"):
        err = np.abs(nxt - ref) / scale
        excess = np.abs(nxt - ref) / tol
    err = np.where(np.isfinite(err), err, np.inf)
    excess = np.where(np.isfinite(excess), excess, np.inf)
    near = near_rel < NEAR_S * EPS32
    per_step = err.max(axis=1)
    checked = ~near
    worst_eps = float(per_step[checked].max() / EPS32) if checked.any() else 0.0
    near_eps = float(per_step[near].max() / EPS32) if near.any() else 0.0
    ok = bool(np.all(excess[checked] <= 1.0)) and bool(np.isfinite(nxt).all())
    worst = None
    if checked.any():
        idx = np.nonzero(checked)[0]
        i = int(idx[np.argmax(excess[idx].max(axis=1))])
        j, k = divmod(i, R - 1)
        e = int(np.argmax(excess[i]))
        worst = dict(where=f"trajectory {j}, step {k}", x=[float(v) for v in cur[i, : cl.nx]],
                     xc=[float(v) for v in cur[i, cl.nx:]], t=float(tt[i]),
                     output=f"{cl.state_names[e]} after the step", value=float(nxt[i, e]),
                     reference=float(ref[i, e]), tolerance=float(tol[i, e]))
    return [Comparison(
        "simd kernel vs casadi", f"{name}_simd_f32: steps", int(checked.sum()), float(np.abs(nxt - ref)[checked].max())
        if checked.any() else 0.0, worst_eps * EPS32, ok, f"max({STEP_EPS:g}eps32 sc,{STEP_SENS_FACTOR:g}sens)",
        f"{note}; {m} trajectories x {R - 1} steps, each from the float state against one double RK4 step "
        f"(CasADi's C) from it, relative to max(|reference|, ||x0||): largest {worst_eps:.2f} float epsilons; "
        f"{int(np.sum(widened & checked))} steps ill-conditioned (tolerance widened by the error model); "
        f"{int(near.sum())} steps with |S| < {NEAR_S:g} eps32 max|xa| at an RK4 stage counted, not failed "
        f"(largest {near_eps:.3g} eps32 among them)", worst=worst, repro=repro)]
