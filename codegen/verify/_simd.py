"""The SIMD kernel against CasADi's own generated code, over a batch of any model.

:func:`verify_simd` runs the kernel and an independent reference from the same
initial states -- CasADi's C code of the same RK4 step exactly as CasADi
writes it (``fold`` over the steps, ``map`` over the trajectories), or the
toolkit's compiled batch -- and measures the differences; :func:`simd_sections`
turns them into rows of ``aftc verify``. The kernel verified is the committed
one when the model folder holds it, so ``aftc verify`` checks what
``generated/`` ships.

The single-precision kernel is checked against the double-precision
reference (:func:`single_precision_rows`): step by step from the same float
state (:mod:`codegen.verify._f32_steps`), and by its settled verdicts where
they are clear (:mod:`codegen.verify._verdicts`).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from aftc_sym import ParameterError, paper_closed_loop
from aftc_sym.simulation._metrics import default_dwell

from .._batch_result import SETTLE_TOL
from ..simd._batch import SimdBatch, available_cpus
from ._common import Comparison, VerifyContext
from ._f32_steps import step_rows
from ._generated_map import run_generated as _run_generated
from ._points import state_box
from ._verdicts import SETTLE_TOLS, final_window, verdict_rows

__all__ = ["reference_batch", "verify_simd", "SimdVerifyReport", "simd_sections", "single_precision_rows", "SECTION",
           "SECTION_F32"]

SECTION = "simd kernel vs casadi"
#: The single-precision rows are in the same section, named ``<m>_simd_f32: ...``.
SECTION_F32 = SECTION

def _reference_function(cl, n_steps: int, settle_tols, window_from: int = 0) -> ca.Function:
    """One trajectory over ``n_steps`` RK4 steps, settle indices carried along, with CasADi's step.

    State ``(xa, settle_1, ..., settle_m, wmin, k)``, one settle index per
    tolerance of ``settle_tols``; each follows the kernel's definition (1 +
    the last step index with ``||x|| >= tol``), ``t = k dt`` as on the
    kernel's grid; ``wmin`` is the smallest ``||x||`` from step
    ``window_from`` on (the final window of the verdicts).
    """
    tols = tuple(np.atleast_1d(np.asarray(settle_tols, dtype=float)))
    m = len(tols) + 1
    step = cl.rk4_step_function()
    s = ca.SX.sym("s", cl.nxa + m + 1)
    n_p = cl.n_params
    p = ca.SX.sym("p", 2 * n_p)             # p_plant, then p_model
    dt = ca.SX.sym("dt")
    xa, k = s[: cl.nxa], s[cl.nxa + m]
    xn = step(k * dt, xa, p[:n_p], p[n_p:], dt)
    n2 = ca.sumsqr(cl.layout.get(xn, "x"))
    # not (n2 < tol^2): a NaN norm counts as not settled, as in the kernel (whose weights for one
    # tolerance, settle_weights(tol), make its test this one)
    idx = [ca.if_else(n2 < tol ** 2, s[cl.nxa + i], k + 2) for i, tol in enumerate(tols)]
    wmin = ca.if_else(k + 1 >= window_from, ca.fmin(s[cl.nxa + m - 1], ca.sqrt(n2)), s[cl.nxa + m - 1])
    g = ca.Function("g", [s, p, dt], [ca.vertcat(xn, *idx, wmin, k + 1)], ["s", "p", "dt"], ["s_next"])
    acc = g.fold(n_steps)
    S, Pm, D = ca.MX.sym("s", cl.nxa + m + 1), ca.MX.sym("p", 2 * n_p), ca.MX.sym("dt")
    return ca.Function(f"{cl.name}_ref", [S, Pm, D], [acc(S, ca.repmat(Pm, 1, n_steps), ca.repmat(D, 1, n_steps))],
                       ["s0", "p", "dt"], ["s_final"])


def reference_batch(cl, x0, *, t_final, dt, params=None, model_params=None, compiled=False, threads=None,
                    cache_dir=None, settle_tol=None, window_from=None):
    """Final augmented states and settle times by CasADi (its VM, or its generated C when ``compiled``).

    ``params`` / ``model_params``: ``p_plant`` / ``p_model`` as one row or one
    row per trajectory (default: the model's). Returns ``(xa_final (N, nxa),
    settle_time (N,))``; the settle time follows :data:`codegen.SETTLE_TOL`
    like the kernel's, or ``settle_tol``: one tolerance, or a sequence of
    them for settle times ``(N, m)`` from the same run. With ``window_from``
    (a step index) a third array: the smallest ``||x||`` from that step on.
    """
    x0 = np.asarray(x0, dtype=float)
    n_traj = x0.shape[0]
    n_steps = SimdBatch._steps(float(t_final), float(dt))

    def rows(P, default):
        P = default if P is None else np.asarray(P, dtype=float)
        return np.tile(P, (n_traj, 1)) if P.ndim == 1 else P

    p = np.hstack([rows(params, cl.p_plant), rows(model_params, cl.p_model)])
    tols = np.atleast_1d(np.asarray(SETTLE_TOL if settle_tol is None else settle_tol, dtype=float))
    m = tols.size + 1
    f = _reference_function(cl, n_steps, tols, 0 if window_from is None else int(window_from))
    threads = threads or available_cpus()
    s0 = np.zeros((n_traj, cl.nxa + m + 1))
    for j in range(n_traj):
        s0[j, : cl.nxa] = cl.initial_state(x0[j])
    for i, tol in enumerate(tols):
        s0[:, cl.nxa + i] = (~(np.sum(x0 ** 2, axis=1) < tol ** 2)).astype(float)
    s0[:, cl.nxa + m - 1] = np.linalg.norm(x0, axis=1) if window_from in (None, 0) else np.inf
    if compiled:
        out = _run_generated(f, s0, p, float(dt), threads, cache_dir)
    else:
        out = np.asarray(f.map(n_traj, "thread", threads)(s0.T, p.T, float(dt)))
    out = out.T
    idx = out[:, cl.nxa: cl.nxa + m - 1]
    entry = np.where(idx <= n_steps, idx * float(dt), np.nan)
    # the kernels' verdict: below from the entry to the end for at least the default dwell
    horizon = n_steps * float(dt)
    dwell = default_dwell(horizon)
    settle = np.where(horizon - entry >= dwell - 1e-9 * max(horizon, 1.0), entry, np.nan)
    settle = settle[:, 0] if np.ndim(settle_tol) == 0 else settle
    if window_from is None:
        return out[:, : cl.nxa], settle
    return out[:, : cl.nxa], settle, out[:, cl.nxa + m - 1]


class SimdVerifyReport(dict):
    """Result of :func:`verify_simd`: a dict with a ``table()`` for printing and ``ok``."""

    @property
    def ok(self) -> bool:
        return bool(self["ok"])

    def table(self) -> str:
        lines = [f"{self['model']}: SIMD kernel versus CasADi's generated code ({self['reference']}): "
                 f"{self['n_traj']} trajectories, "
                 f"t_final={self['t_final']}, dt={self['dt']}, {self['switch']} law, "
                 f"kernel {self['kernel_build']} ({' '.join(self['kernel_flags'])})",
                 f"{'quantity':<10} {'max abs':>10} {'max rel':>10} {'> rtol':>7} {'max scaled':>11} {'> rtol':>7}"]
        for q, r in self["quantities"].items():
            lines.append(f"{q:<10} {r['max_abs']:10.3e} {r['max_rel']:10.3e} {r['n_beyond']:7d} "
                         f"{r['max_scaled']:11.3e} {r['n_beyond_scaled']:7d}")
        lines.append(f"trajectories beyond {self['rtol']:g} relative: {self['n_beyond']}; beyond {self['rtol']:g} "
                     f"of max(|reference|, ||x0||): {self['n_beyond_scaled']}; largest absolute difference "
                     f"{self['worst_abs']:.3e}")
        lines.append(f"settle times equal: {self['settle_equal']} of {self['n_traj']}; "
                     f"largest difference {self['settle_max_diff']:.3e} s")
        lines.append(f"kernel {self['kernel_wall_s']:.2f} s, reference {self['reference_wall_s']:.2f} s")
        return "\n".join(lines)


def verify_simd(n_traj: int = 10000, *, cl=None, t_final: float | None = None, dt: float = 1e-3,
                rtol: float = 1e-12, seed: int = 0, box=None, portable: bool = False, threads=None,
                reference: str = "casadi", kernel: SimdBatch | None = None, cache_dir=None,
                reference_cache: dict | None = None) -> SimdVerifyReport:
    """Compare the SIMD kernel with CasADi's own generated code over a batch of a model.

    ``cl`` is the model (default the paper's example); the initial states are
    uniform in ``box`` (default the plant's ``box``, seeded) and the horizon
    ``t_final`` defaults to the plant's ``horizon``.

    ``reference="casadi"`` is CasADi's C code of the same RK4 step (``fold``
    over the steps, ``map`` over the trajectories) exactly as CasADi writes
    it, compiled with :data:`codegen.DEFAULT_CFLAGS`;
    ``reference="compiled-model"`` is :meth:`codegen.CompiledModel.batch`
    (CasADi's code after the toolkit's exact passes; the same numbers, found
    bit for bit equal here, in less than half the time). ``reference_cache``
    (a dict) keeps the reference run for another kernel of the same model and
    inputs.

    The kernel rounds differently: fast-math contracts multiply-adds,
    reassociates, and ``cbrt(x*x)`` replaces ``pow(x, 2/3)``. Under the
    ``sign`` law the final state sits in the chattering band at the origin,
    ``|x1|`` down to 1e-12, where a relative difference measures the rounding
    of the last increments (absolute differences near 1e-20), not an error of
    the state; so the report counts differences beyond ``rtol`` both relative
    to the reference value and relative to the trajectory's scale
    ``max(|reference|, ||x0||)``, and passes on the latter. ``sign(s)`` would
    amplify a difference if ``s`` sat within rounding of 0 at some step and
    the two codes took different branches.

    Examples
    --------
    >>> r = verify_simd(40, t_final=0.05, portable=True)
    >>> sorted(r["quantities"])
    ['b0_hat', 'b1_hat', 'x1', 'x2', 'z']
    """
    if reference not in ("casadi", "compiled-model"):
        raise ParameterError(f"reference must be 'casadi' or 'compiled-model', got {reference!r}")
    cl = (kernel.cl if kernel is not None else paper_closed_loop()) if cl is None else cl
    t_final = cl.plant.horizon if t_final is None else t_final
    sb = kernel or SimdBatch(cl, portable=portable, cache_dir=cache_dir)
    rng = np.random.default_rng(seed)
    bx = np.asarray(cl.plant.box if box is None else (box if np.ndim(box) == 2 else [box] * cl.nx), dtype=float)
    x0 = rng.uniform(bx[:, 0], bx[:, 1], size=(n_traj, cl.nx))
    res = sb.batch(x0, t_final=t_final, dt=dt, threads=threads, progress=False)
    got = np.hstack([res.x_final, *res.xc_final.values()])
    t0 = time.perf_counter()
    key = (cl.name, n_traj, float(t_final), float(dt), seed, bx.tobytes(), reference)
    if reference_cache is not None and key in reference_cache:
        want, ref_settle, t_ref = reference_cache[key]
    else:
        if reference == "casadi":
            ref_xa, ref_settle = reference_batch(cl, x0, t_final=t_final, dt=dt, compiled=True, threads=threads,
                                                 cache_dir=cache_dir)
            want = ref_xa
        else:
            from ..casadi_c._wrapper import CompiledModel
            ref = CompiledModel.for_closed_loop(cl, cache_dir=cache_dir).batch(x0, t_final=t_final, dt=dt,
                                                                               threads=threads, progress=False)
            want, ref_settle = np.hstack([ref.x_final, *ref.xc_final.values()]), ref.settle_time
        t_ref = time.perf_counter() - t0
        if reference_cache is not None:
            reference_cache[key] = (want, ref_settle, t_ref)
    labels = list(cl.state_names)
    err = np.abs(got - want)
    rel = err / np.maximum(np.abs(want), 1e-300)
    # The states end at the origin (|x1| down to 1e-12), where a relative difference measures
    # rounding of the increments rather than of the state: also compare against the scale of
    # the trajectory, max(|reference|, ||x0||).
    scale = np.maximum(np.abs(want), np.linalg.norm(x0, axis=1)[:, None])
    scaled = err / scale
    beyond, beyond_scaled = rel > rtol, scaled > rtol
    # the worst trajectory of every quantity (relative to its scale; a NaN is the worst of all)
    wi = np.argmax(np.where(np.isnan(scaled), np.inf, scaled), axis=0)
    quantities = {lab: dict(max_abs=float(err[:, i].max()), max_rel=float(rel[:, i].max()),
                            n_beyond=int(beyond[:, i].sum()), max_scaled=float(scaled[:, i].max()),
                            n_beyond_scaled=int(beyond_scaled[:, i].sum()), worst_index=int(wi[i]),
                            worst_value=float(got[wi[i], i]), worst_reference=float(want[wi[i], i]))
                  for i, lab in enumerate(labels)}
    any_beyond = beyond.any(axis=1)
    same_settle = (res.settle_time == ref_settle) | (np.isnan(res.settle_time) & np.isnan(ref_settle))
    diff_settle = np.abs(res.settle_time - ref_settle)
    # the worst trajectory of the settle times: a changed verdict (NaN on one side) before any difference
    key = np.where(np.isnan(res.settle_time) != np.isnan(ref_settle), np.inf, np.nan_to_num(diff_settle, nan=0.0))
    js = int(np.argmax(key)) if key.size else 0
    report = SimdVerifyReport(
        model=cl.name, n_traj=n_traj, t_final=t_final, dt=dt, switch=cl.controller.switch, rtol=rtol,
        quantities=quantities, n_beyond=int(any_beyond.sum()), n_beyond_scaled=int(beyond_scaled.any(axis=1).sum()),
        worst_abs=float(err.max()), beyond_rows=np.nonzero(any_beyond)[0].tolist(),
        settle_equal=int(same_settle.sum()),
        verdict_equal=int((np.isnan(res.settle_time) == np.isnan(ref_settle)).sum()),
        settle_max_diff=float(np.nanmax(diff_settle)) if np.any(~np.isnan(diff_settle)) else 0.0,
        settle_worst=dict(where=f"trajectory {js}", x=[float(v) for v in x0[js]], t=float(t_final),
                          output="settle time", value=float(res.settle_time[js]), reference=float(ref_settle[js])),
        all_finite=bool(res.finite.all()), x0=x0, kernel_build=res.info["build"], kernel_flags=res.info["flags"],
        kernel_wall_s=res.info["wall_s"], reference=reference, reference_wall_s=t_ref, tied=res.info["tied"],
    )
    report["ok"] = bool(report["all_finite"] and report["n_beyond_scaled"] == 0)
    return report


def simd_sections(ctx: VerifyContext) -> list:
    """Rows for two kernels: the model folder's (its own ``p_model``, as ``generated/`` ships it) and the
    one batches run when ``p_model = p_plant`` (tied); each final quantity relative to the trajectory's
    scale, and the settle times; the kernel with per-trajectory gains (:func:`codegen.verify._gains.gain_rows`);
    then the single-precision kernel (:func:`single_precision_rows`).

    ``ctx.options``: ``only`` (``"simd"``, ``"f32"``), ``box``, and the build (``portable``,
    ``vector_width``).
    """
    n_traj = int(ctx.options.get("simd_trajectories", 10000))
    only = ctx.options.get("only")
    if n_traj == 0 or (only is not None and not {"simd", "f32"} & set(only)):
        return []
    folder = getattr(ctx.model, "folder", None)
    committed = folder is not None and (folder / f"{ctx.model.name}_simd.c").is_file()
    dt = 1e-3
    t_final = ctx.options.get("t_final", ctx.cl.plant.horizon)
    box = ctx.options.get("box")
    build = dict(portable=bool(ctx.options.get("portable", False)), vector_width=ctx.options.get("vector_width"))
    cache: dict = {}
    rows = []
    kernels = []
    if only is None or "simd" in only:
        kernels.append(("general", SimdBatch(ctx.cl, source=folder if committed else None, tie=False, **build)))
        if np.array_equal(ctx.cl.p_plant, ctx.cl.p_model):
            kernels.append(("tied", SimdBatch(ctx.cl, tie=True, **build)))
    for label, kernel in kernels:
        rep = verify_simd(n_traj, cl=ctx.cl, t_final=t_final, dt=dt, rtol=1e-12, seed=ctx.seed, box=box,
                          reference="compiled-model", kernel=kernel, reference_cache=cache)
        xs = ctx.cl.layout.labels("x")
        x_abs = max(rep["quantities"][q]["max_abs"] for q in xs)
        what = ("committed kernel" if committed else "kernel") + " with its own p_model" if label == "general" \
            else "kernel for p_model = p_plant"
        note = (f"{what}: {n_traj} trajectories, {t_final:g} s, dt={dt:g}, {rep['kernel_build']} "
                f"({' '.join(rep['kernel_flags'])}); error relative to max(|reference|, ||x0||). "
                f"{rep['n_beyond']} trajectories differ beyond 1e-12 relative to the value itself, by at most "
                f"{x_abs:.1e} absolute in the states")
        sfx = "" if label == "general" else " (tied)"
        for q, r in rep["quantities"].items():
            j = r["worst_index"]
            worst = dict(where=f"trajectory {j}", x=[float(v) for v in rep["x0"][j]], t=float(t_final),
                         output=f"{q} at the end", value=r["worst_value"], reference=r["worst_reference"])
            rows.append(Comparison(SECTION, f"{ctx.model.name}_simd{sfx}: {q}", n_traj, r["max_abs"],
                                   r["max_scaled"], r["n_beyond_scaled"] == 0, "rel 1e-12 of scale", note,
                                   worst=worst, repro="--only simd"))
        # settle times are grid times: any difference is a whole step, so they must be equal -- except for a
        # controller that amplifies rounding near the origin (TSM's |x1|^(q/p-1)): there two correct
        # implementations part once the state is within ~1e-8 of 0, and only the verdicts must agree
        ctrl = ctx.cl.controller
        if ctrl.rounding_sensitive:
            rows.append(Comparison(SECTION, f"{ctx.model.name}_simd{sfx}: settled", n_traj, rep["settle_max_diff"],
                                   rep["settle_max_diff"] / max(t_final, 1e-300),
                                   rep["verdict_equal"] == n_traj, "same verdicts",
                                   note + f"; {ctrl.rounding_note}: settle times equal for {rep['settle_equal']} of "
                                          f"{n_traj}, verdicts (settled or not) compared",
                                   worst=rep["settle_worst"], repro="--only simd"))
        else:
            rows.append(Comparison(SECTION, f"{ctx.model.name}_simd{sfx}: settle_time", n_traj,
                                   rep["settle_max_diff"], rep["settle_max_diff"] / max(t_final, 1e-300),
                                   rep["settle_equal"] == n_traj and rep["all_finite"], "equal, all finite", note,
                                   worst=rep["settle_worst"], repro="--only simd"))
    if (only is None or "simd" in only) and ctx.cl.controller.tunable_gains():
        # the kernel that reads the gains at run time, each trajectory its own (codegen.verify._gains)
        from ._gains import gain_rows

        rows += gain_rows(ctx.cl, t_final=min(1.0, float(t_final)), dt=dt, seed=ctx.seed, box=box,
                          name=ctx.model.name, **build)
    if only is None or "f32" in only:
        rows += single_precision_rows(ctx.cl, n_traj, t_final=t_final, dt=dt, seed=ctx.seed, box=box,
                                      name=ctx.model.name, **build)
    return rows


def single_precision_rows(cl, n_traj: int, *, t_final: float, dt: float = 1e-3, seed: int = 0, box=None,
                          threads=None, kernel: SimdBatch | None = None, name: str | None = None, cache_dir=None,
                          portable: bool = False, vector_width=None) -> list:
    """Rows for the single-precision kernel against CasADi's double-precision code.

    * ``steps``: every step of some trajectories from the same float state
      (:mod:`codegen.verify._f32_steps`), steps near a switching surface
      counted, not failed;
    * ``settled``: over the whole horizon from the double rows' initial
      states, the verdicts compared where they are clear, or the settled
      fractions where most are marginal (:mod:`codegen.verify._verdicts`).
    """
    name = cl.name if name is None else name
    sb = kernel or SimdBatch(cl, precision="single", cache_dir=cache_dir, portable=portable,
                             vector_width=vector_width)
    rng = np.random.default_rng(seed)
    bx = state_box(cl, box)
    x0 = rng.uniform(bx[:, 0], bx[:, 1], size=(n_traj, cl.nx))      # as verify_simd draws them
    x0f = x0.astype(np.float32).astype(np.float64)
    flags = f"{sb.kernel.build} ({' '.join(sb.flags)}), {sb.vector.width}-bit vectors"
    rows = step_rows(cl, sb, x0f, t_final=t_final, dt=dt, name=name, note=f"kernel {flags}", threads=threads,
                     cache_dir=cache_dir, repro="--only f32")
    n_steps = SimdBatch._steps(float(t_final), float(dt))
    _, ref_settle, ref_wmin = reference_batch(
        cl, x0, t_final=t_final, dt=dt, compiled=True, threads=threads, cache_dir=cache_dir, settle_tol=SETTLE_TOLS,
        window_from=n_steps - int(round(final_window(t_final) / dt)))
    got = sb.batch(x0, t_final=t_final, dt=dt, threads=threads, progress=False)
    rows += verdict_rows(SECTION_F32, f"{name}_simd_f32", got.settle_time, got.finite, ref_settle, ref_wmin,
                         t_final=t_final,
                         note=f"{n_traj} trajectories, {t_final:g} s, dt={dt:g}, the double rows' initial states, "
                              f"kernel {flags}", repro="--only f32", x0=x0)
    return rows
