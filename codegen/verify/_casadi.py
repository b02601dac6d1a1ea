"""Compiled versus symbolic for CasADi's generated code: functions, one trajectory, the batch, CVODES.

Each section evaluates the compiled library of a model folder and CasADi's
virtual machine running the symbolic layer's own Functions on the same inputs;
the model is the one given (any plant, any controller), never rebuilt from an
example. See :mod:`codegen.verify._common` for the error measures.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import aftc_sym
from aftc_sym import ClosedLoop

from ..casadi_c._functions import model_functions, reference_functions
from ..casadi_c._wrapper import CompiledModel
from ._common import (ATOL, ATOL_F32, RTOL, RTOL_CVODES, RTOL_F32, Comparison, VerifyContext, compare_arrays,
                      compare_signals)

__all__ = ["function_points", "verify_functions", "verify_trajectory", "verify_batch", "verify_cvodes",
           "casadi_sections"]


# -- input points -------------------------------------------------------------------

def function_points(cl: ClosedLoop, points: int, seed: int = 0) -> list:
    """``(label, x, t, xc)`` tuples: ``points`` random ones and the awkward ones.

    ``xc`` is the controller state in its layout (for AFTC: ``z`` uniform in
    [-5, 5], estimates in [0, 2]). Awkward: ``x = 0``; ``x1 = 0``; ``x2 = 0``;
    ``s = 0`` where the controller has a ``z`` block (``z = -x2``, so the
    switch sees exactly zero); ``t = 0`` with zero estimates; large states
    (``|x| = 1e3`` and ``1e6``, all sign combinations).

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> pts = function_points(paper_closed_loop(), 3)
    >>> [p[0] for p in pts][:4], pts[0][3].shape
    (['random', 'random', 'random', 'x = 0'], (3,))
    """
    rng = np.random.default_rng(seed)
    n, nx = cl.n, cl.nx
    clay = cl.controller.state_layout

    def rand_xc(zero_estimates=False, z=None):
        xc = np.zeros(clay.size)
        for b in clay.blocks:
            sl = clay.slice(b.name)
            if b.name == "b_hat":
                xc[sl] = 0.0 if zero_estimates else rng.uniform(0, 2, b.size)
            elif b.name == "z" and z is not None:
                xc[sl] = z
            else:
                xc[sl] = rng.uniform(-5, 5, b.size)
        return xc

    out = []
    for _ in range(points):
        out.append(("random", rng.uniform(-3, 3, nx), float(rng.uniform(0, 10)), rand_xc()))
    x = rng.uniform(-3, 3, nx)
    x1, x2 = cl.layout.get(x, "x1"), cl.layout.get(x, "x2")
    out.append(("x = 0", np.zeros(nx), float(rng.uniform(0, 10)), rand_xc()))
    out.append(("x = 0, z = 0", np.zeros(nx), 0.0, rand_xc(z=np.zeros(n))))
    out.append(("x1 = 0", np.concatenate([np.zeros(n), x2]), float(rng.uniform(0, 10)), rand_xc()))
    out.append(("x2 = 0", np.concatenate([x1, np.zeros(n)]), float(rng.uniform(0, 10)), rand_xc()))
    if "z" in clay:
        out.append(("s = 0", x.copy(), float(rng.uniform(0, 10)), rand_xc(z=-x2.copy())))
    out.append(("t = 0, b_hat = 0", x.copy(), 0.0, rand_xc(zero_estimates=True)))
    for mag in (1e3, 1e6):
        for s1 in (1, -1):
            for s2 in (1, -1):
                xl = np.concatenate([np.full(n, s1 * mag), np.full(n, s2 * mag)])
                out.append((f"|x| = {mag:g}", xl, float(rng.uniform(0, 10)), rand_xc()))
    return out


def _reference_input(cl: ClosedLoop, t: float) -> np.ndarray | None:
    if not cl.tracking:
        return None
    ts = ca.SX.sym("t")
    return np.asarray(ca.Function("r", [ts], [ca.vertcat(*cl.reference_terms(ts))])(t)).ravel()


# -- sections ---------------------------------------------------------------------------

def _vm(f: ca.Function, **kw) -> dict:
    res = f.call({k: ca.DM(np.atleast_1d(np.asarray(v, dtype=float)).reshape(f.size_in(k), order="F"))
                  for k, v in kw.items()})
    return {k: np.asarray(v).reshape(f.size_out(k), order="F") for k, v in res.items()}


def verify_functions(cl: ClosedLoop, model: CompiledModel, *, points: int = 100, seed: int = 0) -> list:
    """Each compiled function against the symbolic one at random and awkward points."""
    ref = reference_functions(cl)
    mf = model_functions(cl, name=model.name, chunk=model.functions[f"{model.name}_sim"].shape_in("t")[1])
    m = model.name
    rng = np.random.default_rng(seed + 1)
    p_nom = cl.plant.p_nominal
    k_nom = model.gain_vector
    acc: dict = {}

    def add(fname, out_name, a, b, note):
        acc.setdefault((fname, out_name, note), ([], []))
        acc[(fname, out_name, note)][0].append(np.ravel(a))
        acc[(fname, out_name, note)][1].append(np.ravel(b))

    pts = function_points(cl, points, seed)
    for label, x, t, xc in pts:
        note = "awkward" if label != "random" else "random"
        xa = np.concatenate([x, xc])
        # The plant's truth and the controller's model drawn apart: every path must keep them apart.
        pp = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        pm = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        k = k_nom * rng.uniform(0.5, 2.0, k_nom.size)
        ts = float(rng.uniform(1e-4, 1e-2))
        dt = float(rng.uniform(1e-4, 1e-2))
        step_in = dict(x=x, t=t, xc=xc, Ts=ts, k=k, p_model=pm)
        r_in = _reference_input(cl, t)
        if r_in is not None:
            step_in["r"] = r_in
        r = _vm(ref["step"], **step_in)
        for prec, fname in (("double", f"{m}_step"), ("single", f"{m}_step_f32")):
            c = model.functions[fname](**step_in)
            for o in ref["step"].name_out():
                add(fname, o, c[o], r[o], note)
        args = dict(t=t, xa=xa, p_plant=pp, p_model=pm)
        r = _vm(ref["rk4"], dt=dt, **args)
        c = model.functions[f"{m}_rk4"](dt=dt, **args)
        add(f"{m}_rk4", "xa_next", c["xa_next"], r["xa_next"], note)
        tt_sym = _vm(mf.rk4_time, t=t, p_plant=pp, p_model=pm, dt=dt)["tt"]
        tt_c = model.functions[f"{m}_rk4_time"](t=t, p_plant=pp, p_model=pm, dt=dt)["tt"]
        add(f"{m}_rk4_time", "tt", tt_c, tt_sym, note)
        c = model.functions[f"{m}_rk4_core"](dt=dt, tt=tt_c, **args)
        add(f"{m}_rk4_core", "xa_next (tt from rk4_time)", c["xa_next"], r["xa_next"], note)
        r = _vm(ref["out"], **args)
        c = model.functions[f"{m}_out"](**args)
        for o in ("u", "s"):
            add(f"{m}_out", o, c[o], r[o], note)

    # <m>_sim: a chunk of steps against the symbolic RK4 step and outputs applied in turn.
    sim = model.functions[f"{m}_sim"]
    chunk = sim.shape_in("t")[1]
    for label, x, t, xc in pts[:: max(1, len(pts) // 8)]:
        if np.max(np.abs(x)) > 100:
            continue  # large states leave the model's domain within a few steps
        xa = np.concatenate([x, xc])
        pp = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        pm = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        dt = float(rng.uniform(1e-4, 2e-3))
        ts = t + np.arange(chunk) * dt
        c = sim(xa0=xa, t=ts, p_plant=pp, p_model=pm, dt=dt)
        xs, us, ss = np.empty((cl.nxa, chunk)), np.empty((cl.n, chunk)), np.empty((cl.n, chunk))
        cur = xa
        for j in range(chunk):
            o = _vm(ref["out"], t=ts[j], xa=cur, p_plant=pp, p_model=pm)
            us[:, j], ss[:, j] = o["u"].ravel(), o["s"].ravel()
            cur = _vm(ref["rk4"], t=ts[j], xa=cur, p_plant=pp, p_model=pm, dt=dt)["xa_next"].ravel()
            xs[:, j] = cur
        note = "awkward" if label != "random" else "random"
        add(f"{m}_sim", f"xa ({chunk} steps)", c["xa"], xs, note)
        add(f"{m}_sim", "u", c["u"], us, note)
        add(f"{m}_sim", "s", c["s"], ss, note)

    rows = []
    for (fname, out_name, note), (a, b) in acc.items():
        f32 = fname.endswith("_f32")
        rows.append(compare_arrays("functions", f"{fname}: {out_name}", np.concatenate(a), np.concatenate(b),
                                   rtol=RTOL_F32 if f32 else RTOL, atol=ATOL_F32 if f32 else ATOL,
                                   note=f"{note} points" + (", single precision vs double symbolic" if f32 else "")))
    rows.sort(key=lambda r: r.note)  # stable: one block per kind of point
    return rows


def verify_trajectory(cl: ClosedLoop, model: CompiledModel, *, t_final: float = 10.0, dt: float = 1e-3,
                      x0=None) -> list:
    """One whole compiled trajectory against ``aftc_sym.simulate(method="rk4")``."""
    ref = aftc_sym.simulate(cl, x0=x0, t_final=t_final, dt=dt, method="rk4")
    got = model.simulate(x0, t_final=t_final, dt=dt)
    note = f"{cl.controller.describe()}, dt={dt:g}, t in [0, {t_final:g}]"
    rows = [compare_signals("trajectory", f"{model.name}_sim: {k}", getattr(got, k), getattr(ref, k), note=note)
            for k in ("x", "s", "u")]
    rows += [compare_signals("trajectory", f"{model.name}_sim: {k}", got.xc[k], ref.xc[k], note=note)
             for k in ref.xc]
    return rows


def verify_batch(cl: ClosedLoop, model: CompiledModel, *, n: int = 4, t_final: float = 1.0, dt: float = 1e-3,
                 seed: int = 0, threads: int = 2) -> list:
    """The batch entry, with per-trajectory states and parameters, against ``aftc_sym.simulate``."""
    rng = np.random.default_rng(seed + 2)
    x0 = rng.uniform(-3, 3, (n, cl.nx))
    names = cl.param_names
    PP = cl.plant.p_nominal * rng.uniform(0.8, 1.2, (n, len(names)))
    PM = cl.plant.p_nominal * rng.uniform(0.8, 1.2, (n, len(names)))
    res = model.batch(x0, t_final=t_final, dt=dt, params=PP, model_params=PM, threads=threads, progress=False)
    xf, xcf = [], {k: [] for k in res.xc_final}
    for i in range(n):
        tr = aftc_sym.simulate(cl, x0=x0[i], t_final=t_final, dt=dt, params=dict(zip(names, PP[i])),
                               model_params=dict(zip(names, PM[i])))
        xf.append(tr.x[-1])
        for k in xcf:
            xcf[k].append(tr.xc[k][-1])
    note = f"{n} trajectories, own x0, plant and model parameters, t in [0, {t_final:g}]"
    rows = [compare_arrays("batch", f"{model.name}_batch: x_final", res.x_final, np.array(xf), note=note)]
    rows += [compare_arrays("batch", f"{model.name}_batch: {k}_final", res.xc_final[k], np.array(v), note=note)
             for k, v in xcf.items()]
    return rows


def verify_cvodes(cl_boundary: ClosedLoop, *, t_final: float = 10.0, dt: float = 1e-3, cache_dir=None) -> list:
    """The compiled fixed-step boundary-layer run against the CVODES reference."""
    if cl_boundary.controller.switch == "sign":
        raise aftc_sym.ParameterError("verify_cvodes needs a continuous law (switch='boundary' or none)")
    model = CompiledModel.for_closed_loop(cl_boundary, cache_dir=cache_dir)
    ref = aftc_sym.simulate(cl_boundary, t_final=t_final, dt=dt, method="cvodes")
    got = model.simulate(t_final=t_final, dt=dt)
    ctrl = cl_boundary.controller
    # a law with fractional powers of exponent < 1 in U (TSM, NTSM) is not Lipschitz at 0, and RK4 loses its
    # order there: such a controller declares a wider tolerance (and the reason, in the note)
    rtol = max(RTOL_CVODES, ctrl.rk4_rtol)
    note = f"{ctrl.describe()}: compiled RK4 dt={dt:g} vs {ref.info['integrator']}" \
        + (f"; {ctrl.rk4_note}" if rtol > RTOL_CVODES else "")
    rows = [compare_signals("rk4 vs cvodes", f"{model.name}_sim: {k}", getattr(got, k), getattr(ref, k),
                            rtol=rtol, note=note) for k in ("x", "s", "u")]
    rows += [compare_signals("rk4 vs cvodes", f"{model.name}_sim: {k}", got.xc[k], ref.xc[k], rtol=rtol,
                             note=note) for k in ref.xc]
    return rows


def casadi_sections(ctx: VerifyContext) -> list:
    """The sections of the CasADi-generated code: functions, trajectory, batch, CVODES.

    CVODES runs the same model with the boundary layer of Remark 2 in place of
    the ``sign`` law (it cannot integrate a discontinuous right-hand side).
    """
    rows = verify_functions(ctx.cl, ctx.model, points=ctx.points, seed=ctx.seed)
    t_final = ctx.options.get("t_final", 10.0)
    rows += verify_trajectory(ctx.cl, ctx.model, t_final=t_final)
    rows += verify_batch(ctx.cl, ctx.model, seed=ctx.seed)
    if ctx.options.get("cvodes", True):
        cl = ctx.cl
        if cl.controller.switch == "sign":
            cl = cl.with_options(switch="boundary")
        rows += verify_cvodes(cl, t_final=t_final)
    return rows
