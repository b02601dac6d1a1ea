"""Compiled versus symbolic for CasADi's generated code: functions, one trajectory, the batch, CVODES.

Each section evaluates the compiled library of a model folder and CasADi's
virtual machine running the symbolic layer's own Functions on the same inputs;
the model is the one given (any plant, any controller), never rebuilt from an
example. See :mod:`codegen.verify._common` for the error measures.
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

import aftc_sym
from aftc_sym import ClosedLoop, ParameterError

from ..casadi_c._functions import model_functions, reference_functions
from ..casadi_c._wrapper import CompiledModel
from ._common import (ATOL, ATOL_F32, RTOL, RTOL_CVODES, RTOL_F32, VerifyContext, compare_arrays,
                      compare_signals)
from ._error_model import EPS32, EPS64, SENS_FACTOR, PerturbedReference
from ._points import GROUPS, function_points, state_box

__all__ = ["function_points", "verify_functions", "verify_trajectory", "verify_batch", "verify_cvodes",
           "casadi_sections"]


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


def _draw_inputs(cl: ClosedLoop, gain_vector, pts, seed: int) -> list:
    """Per point the inputs besides the state: ``p_plant``, ``p_model``, gains ``k``, ``Ts``, ``dt``.

    Drawn for every point in order, whatever point is evaluated, so that
    ``--point-index I`` evaluates exactly the inputs of the full run.
    """
    rng = np.random.default_rng(seed + 1)
    p_nom = cl.plant.p_nominal
    out = []
    for _ in pts:
        # the plant's truth and the controller's model drawn apart: every path must keep them apart
        pp = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        pm = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        k = gain_vector * rng.uniform(0.5, 2.0, gain_vector.size)
        out.append(dict(pp=pp, pm=pm, k=k, Ts=float(rng.uniform(1e-4, 1e-2)), dt=float(rng.uniform(1e-4, 1e-2))))
    return out


def _flat(v) -> np.ndarray:
    return np.asarray(v, dtype=float).ravel(order="F")


def _short(v) -> list:
    return [float(f"{x:.17g}") for x in np.atleast_1d(np.asarray(v, dtype=float)).ravel()]


def verify_functions(cl: ClosedLoop, model: CompiledModel, *, points: int = 100, seed: int = 0, box=None,
                     point_index: int | None = None) -> list:
    """Each compiled function against the symbolic one at the points of :func:`function_points`.

    Tolerances follow the error model of :mod:`codegen.verify._error_model`;
    every row records its worst element (:attr:`Comparison.worst`) and the
    ``aftc verify`` options that reproduce it (``--only functions
    --point-index I``). ``point_index`` evaluates that point alone (the
    ``<m>_sim`` chunks are then skipped).
    """
    ref = reference_functions(cl)
    mf = model_functions(cl, name=model.name, chunk=model.functions[f"{model.name}_sim"].shape_in("t")[1])
    m = model.name
    pts = function_points(cl, points, seed, box=box)
    draws = _draw_inputs(cl, np.asarray(model.gain_vector, dtype=float), pts, seed)
    if point_index is not None and not 0 <= point_index < len(pts):
        raise ParameterError(f"point_index must be in [0, {len(pts) - 1}] ({len(pts)} points with points={points}), "
                             f"got {point_index}")
    rng = np.random.default_rng(seed + 3)               # the perturbations of the error model
    perturbed = {k: PerturbedReference(f) for k, f in (("step", ref["step"]), ("rk4", ref["rk4"]),
                                                        ("out", ref["out"]), ("rk4_time", mf.rk4_time))}
    acc: dict = {}

    def add(fname, out_name, group, index, a, b, sens=None):
        e = acc.setdefault((fname, out_name, group), dict(a=[], b=[], sens=[], where=[]))
        a, b = _flat(a), _flat(b)
        e["a"].append(a)
        e["b"].append(b)
        e["sens"].append(np.zeros(b.size) if sens is None else _flat(sens))
        e["where"] += [(index, j) for j in range(b.size)]

    chosen = range(len(pts)) if point_index is None else [point_index]
    for i in chosen:
        pt, dr = pts[i], draws[i]
        x, t, xc = pt.x, pt.t, pt.xc
        xa = np.concatenate([x, xc])
        step_in = dict(x=x, t=t, xc=xc, Ts=dr["Ts"], k=dr["k"], p_model=dr["pm"])
        r_in = _reference_input(cl, t)
        if r_in is not None:
            step_in["r"] = r_in
        for fname, eps in ((f"{m}_step", EPS64), (f"{m}_step_f32", EPS32)):
            r, sens = perturbed["step"](rng, eps, **step_in)
            c = model.functions[fname](**step_in)
            for o in ref["step"].name_out():
                add(fname, o, pt.group, i, c[o], r[o], sens[o])
        args = dict(t=t, xa=xa, p_plant=dr["pp"], p_model=dr["pm"])
        r, sens = perturbed["rk4"](rng, EPS64, dt=dr["dt"], **args)
        c = model.functions[f"{m}_rk4"](dt=dr["dt"], **args)
        add(f"{m}_rk4", "xa_next", pt.group, i, c["xa_next"], r["xa_next"], sens["xa_next"])
        tin = dict(t=t, p_plant=dr["pp"], p_model=dr["pm"], dt=dr["dt"])
        tt, tsens = perturbed["rk4_time"](rng, EPS64, **tin)
        tt_c = model.functions[f"{m}_rk4_time"](**tin)["tt"]
        add(f"{m}_rk4_time", "tt", pt.group, i, tt_c, tt["tt"], tsens["tt"])
        c = model.functions[f"{m}_rk4_core"](dt=dr["dt"], tt=tt_c, **args)
        add(f"{m}_rk4_core", "xa_next (tt from rk4_time)", pt.group, i, c["xa_next"], r["xa_next"], sens["xa_next"])
        r, sens = perturbed["out"](rng, EPS64, **args)
        c = model.functions[f"{m}_out"](**args)
        for o in ("u", "s"):
            add(f"{m}_out", o, pt.group, i, c[o], r[o], sens[o])

    # <m>_sim: a chunk of steps against the symbolic RK4 step and outputs applied in turn (inside the box:
    # magnitude points leave the model's domain within a few steps)
    sim = model.functions[f"{m}_sim"]
    chunk = sim.shape_in("t")[1]
    rng_sim = np.random.default_rng(seed + 4)
    in_box = [i for i, p in enumerate(pts) if p.group != "magnitude"]
    for i in (in_box[:: max(1, len(in_box) // 8)] if point_index is None else []):
        pt, dr = pts[i], draws[i]
        xa = np.concatenate([pt.x, pt.xc])
        dt = float(rng_sim.uniform(1e-4, 2e-3))
        ts = pt.t + np.arange(chunk) * dt
        c = sim(xa0=xa, t=ts, p_plant=dr["pp"], p_model=dr["pm"], dt=dt)
        xs, us, ss = np.empty((cl.nxa, chunk)), np.empty((cl.n, chunk)), np.empty((cl.n, chunk))
        cur = xa
        for j in range(chunk):
            o = _vm(ref["out"], t=ts[j], xa=cur, p_plant=dr["pp"], p_model=dr["pm"])
            us[:, j], ss[:, j] = o["u"].ravel(), o["s"].ravel()
            cur = _vm(ref["rk4"], t=ts[j], xa=cur, p_plant=dr["pp"], p_model=dr["pm"], dt=dt)["xa_next"].ravel()
            xs[:, j] = cur
        add(f"{m}_sim", f"xa ({chunk} steps)", pt.group, i, c["xa"], xs)
        add(f"{m}_sim", "u", pt.group, i, c["u"], us)
        add(f"{m}_sim", "s", pt.group, i, c["s"], ss)

    counts = {g: sum(p.group == g for p in pts) for g in GROUPS}
    notes = {"random": f"{counts['random']} random points in the plant's box and the controller's ranges",
             "box": f"{counts['box']} corners and faces of the box",
             "special": "special points: " + ", ".join(dict.fromkeys(p.label for p in pts if p.group == "special")),
             "magnitude": "magnitude points the plant declares valid: "
                          + ", ".join(f"{v:g}" for v in cl.plant.magnitudes)}
    rows = []
    for (fname, out_name, group), e in acc.items():
        f32 = fname.endswith("_f32")
        sim_row = fname == f"{m}_sim"
        row = compare_arrays("functions", f"{fname}: {out_name}", np.concatenate(e["a"]), np.concatenate(e["b"]),
                             rtol=RTOL_F32 if f32 else RTOL, atol=ATOL_F32 if f32 else ATOL,
                             sens=None if sim_row else np.concatenate(e["sens"]), factor=SENS_FACTOR,
                             note=notes[group] + (", single precision vs double symbolic" if f32 else ""))
        w = row.worst
        if w is not None:
            pi, j = e["where"][w["index"]]
            pt = pts[pi]
            w = dict(w, point=pi, label=pt.label, x=_short(pt.x), t=float(pt.t), xc=_short(pt.xc),
                     output=f"{out_name}[{j}]")
        repro = "--only functions" + ("" if sim_row else f" --point-index {w['point'] if w else 0}")
        rows.append(replace(row, worst=w, repro=repro))
    order = {g: i for i, g in enumerate(GROUPS)}
    rows.sort(key=lambda r: order[next(g for g in GROUPS if r.note.startswith(notes[g]))])
    return rows


def _signal_worst(rows, t, what: str, repro: str) -> list:
    """Rows of whole-signal comparisons with their worst sample's time attached."""
    out = []
    for r in rows:
        w = r.worst
        if w is not None:
            i = w["index"][0]
            w = dict(w, t=float(t[i]), output=f"{r.name.split(': ')[-1]}{list(w['index'][1:]) or ''}", where=what)
        out.append(replace(r, worst=w, repro=repro))
    return out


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
    x0_text = _short(cl.plant.x0 if x0 is None else x0)
    return _signal_worst(rows, ref.t, f"trajectory from x0 = {x0_text}", "--only trajectory")


def verify_batch(cl: ClosedLoop, model: CompiledModel, *, n: int = 4, t_final: float = 1.0, dt: float = 1e-3,
                 seed: int = 0, threads: int = 2, box=None) -> list:
    """The batch entry, with per-trajectory states and parameters, against ``aftc_sym.simulate``.

    Initial states are drawn from the plant's box (or ``box``).
    """
    rng = np.random.default_rng(seed + 2)
    bx = state_box(cl, box)
    x0 = rng.uniform(bx[:, 0], bx[:, 1], (n, cl.nx))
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
    note = f"{n} trajectories, own x0 from the box, plant and model parameters, t in [0, {t_final:g}]"
    rows = [compare_arrays("batch", f"{model.name}_batch: x_final", res.x_final, np.array(xf), note=note)]
    rows += [compare_arrays("batch", f"{model.name}_batch: {k}_final", res.xc_final[k], np.array(v), note=note)
             for k, v in xcf.items()]
    out = []
    for r in rows:
        w = r.worst
        if w is not None:
            width = r.n // n
            j = w["index"] // width
            w = dict(w, x=_short(x0[j]), t=float(t_final), output=f"{r.name.split(': ')[-1]}[{w['index'] % width}]",
                     where=f"trajectory {j}")
        out.append(replace(r, worst=w, repro="--only batch"))
    return out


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
    return _signal_worst(rows, ref.t, f"trajectory from x0 = {_short(cl_boundary.plant.x0)}", "--only cvodes")


def casadi_sections(ctx: VerifyContext) -> list:
    """The sections of the CasADi-generated code: functions, trajectory, batch, CVODES.

    CVODES runs the same model with the boundary layer of Remark 2 in place of
    the ``sign`` law (it cannot integrate a discontinuous right-hand side).
    ``ctx.options["only"]`` (a set of section names) selects some of them.
    """
    only = ctx.options.get("only")
    box = ctx.options.get("box")

    def wanted(name):
        return only is None or name in only

    rows = []
    if wanted("functions"):
        rows += verify_functions(ctx.cl, ctx.model, points=ctx.points, seed=ctx.seed, box=box,
                                 point_index=ctx.options.get("point_index"))
    t_final = ctx.options.get("t_final", 10.0)
    if wanted("trajectory"):
        rows += verify_trajectory(ctx.cl, ctx.model, t_final=t_final)
    if wanted("batch"):
        rows += verify_batch(ctx.cl, ctx.model, seed=ctx.seed, box=box)
    if ctx.options.get("cvodes", True) and wanted("cvodes"):
        cl = ctx.cl
        if cl.controller.switch == "sign":
            cl = cl.with_options(switch="boundary")
        rows += verify_cvodes(cl, t_final=t_final)
    return rows
