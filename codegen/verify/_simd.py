"""The SIMD kernel against CasADi's own generated code, over a batch of any model.

:func:`verify_simd` runs the kernel and an independent reference from the same
initial states -- CasADi's C code of the same RK4 step exactly as CasADi
writes it (``fold`` over the steps, ``map`` over the trajectories), or the
toolkit's compiled batch -- and measures the differences; :func:`simd_sections`
turns them into rows of ``aftc verify``. The kernel verified is the committed
one when the model folder holds it, so ``aftc verify`` checks what
``generated/`` ships.

The single-precision kernel is checked against the same double-precision
reference (:func:`single_precision_rows`): over one step and over 100 steps
its error must stay within one float epsilon of the trajectory's scale per
step (rounding that accumulates, nothing more), and over the whole horizon
every trajectory must keep its settled / not-settled verdict unless it is
still converging at the horizon (see :data:`MARGINAL`).
"""

from __future__ import annotations

import ctypes
import hashlib
import threading
import time

import casadi as ca
import numpy as np

from aftc_sym import ParameterError, paper_closed_loop
from aftc_sym.simulation._metrics import default_dwell, settle_weights

from .._batch_result import SETTLE_TOL
from .._build import DEFAULT_CFLAGS, compile_shared
from .._cache import subfolder, trusted_root, write_if_changed
from ..simd._batch import SimdBatch, available_cpus
from ._common import Comparison, VerifyContext

__all__ = ["reference_batch", "verify_simd", "SimdVerifyReport", "simd_sections", "single_precision_rows", "SECTION",
           "SECTION_F32", "F32_STEPS"]

SECTION = "simd kernel vs casadi"
#: The single-precision rows are in the same section, named ``<m>_simd_f32: ...``.
SECTION_F32 = SECTION
#: Horizons (RK4 steps) of the single-precision error checks; each allows one float epsilon per step.
F32_STEPS = (1, 100)
EPS_F32 = float(np.finfo(np.float32).eps)
#: A trajectory whose final ``||x||`` (reference) lies within these factors of the settle tolerance is
#: still converging at the horizon: under the sign law its state then sits in the sliding band, where
#: float and double chatter differently and ``||x||`` differs by up to a factor of about 2 (measured on
#: the test suite's Duffing model, 10,000 trajectories of 5 s: 0.26 to 1.9). Its verdict may change with
#: the precision; it is counted, not failed.
MARGINAL = (0.5, 2.0)
_P = ctypes.c_void_p

def _reference_function(cl, n_steps: int, settle_tol: float) -> ca.Function:
    """One trajectory over ``n_steps`` RK4 steps, settle index carried along, with CasADi's step.

    State ``(xa, settle, k)``; ``settle`` follows the kernel's definition (1 + the
    last step index with ``||x|| >= tol``), ``t = k dt`` as on the kernel's grid.
    """
    step = cl.rk4_step_function()
    s = ca.SX.sym("s", cl.nxa + 2)
    n_p = cl.n_params
    p = ca.SX.sym("p", 2 * n_p)             # p_plant, then p_model
    dt = ca.SX.sym("dt")
    xa, idx, k = s[: cl.nxa], s[cl.nxa], s[cl.nxa + 1]
    xn = step(k * dt, xa, p[:n_p], p[n_p:], dt)
    x = cl.layout.get(xn, "x")
    h = x.numel() // 2
    a, b = ca.sumsqr(x[:h]), ca.sumsqr(x[h:])
    w = settle_weights(settle_tol)
    # the kernel's test (q1 < 1 and q2 < 1): a NaN norm counts as not settled, as in the kernel
    below = ca.logic_and(w[0] * a + w[1] * b < 1, w[2] * a + w[3] * b < 1)
    g = ca.Function("g", [s, p, dt], [ca.vertcat(xn, ca.if_else(below, idx, k + 2), k + 1)],
                    ["s", "p", "dt"], ["s_next"])
    acc = g.fold(n_steps)
    S, Pm, D = ca.MX.sym("s", cl.nxa + 2), ca.MX.sym("p", 2 * n_p), ca.MX.sym("dt")
    return ca.Function(f"{cl.name}_ref", [S, Pm, D], [acc(S, ca.repmat(Pm, 1, n_steps), ca.repmat(D, 1, n_steps))],
                       ["s0", "p", "dt"], ["s_final"])


def reference_batch(cl, x0, *, t_final, dt, params=None, model_params=None, compiled=False, threads=None,
                    cache_dir=None):
    """Final augmented states and settle times by CasADi (its VM, or its generated C when ``compiled``).

    ``params`` / ``model_params``: ``p_plant`` / ``p_model`` as one row or one
    row per trajectory (default: the model's). Returns ``(xa_final (N, nxa),
    settle_time (N,))``; the settle time follows :data:`codegen.SETTLE_TOL`
    like the kernel's.
    """
    x0 = np.asarray(x0, dtype=float)
    n_traj = x0.shape[0]
    n_steps = SimdBatch._steps(float(t_final), float(dt))

    def rows(P, default):
        P = default if P is None else np.asarray(P, dtype=float)
        return np.tile(P, (n_traj, 1)) if P.ndim == 1 else P

    p = np.hstack([rows(params, cl.p_plant), rows(model_params, cl.p_model)])
    f = _reference_function(cl, n_steps, SETTLE_TOL)
    threads = threads or available_cpus()
    s0 = np.zeros((n_traj, cl.nxa + 2))
    for j in range(n_traj):
        s0[j, : cl.nxa] = cl.initial_state(x0[j])
    w = settle_weights(SETTLE_TOL)
    h = x0.shape[1] // 2
    a, b = np.sum(x0[:, :h] ** 2, axis=1), np.sum(x0[:, h:] ** 2, axis=1)
    s0[:, cl.nxa] = (~((w[0] * a + w[1] * b < 1) & (w[2] * a + w[3] * b < 1))).astype(float)
    if compiled:
        out = _run_generated(f, s0, p, float(dt), threads, cache_dir)
    else:
        out = np.asarray(f.map(n_traj, "thread", threads)(s0.T, p.T, float(dt)))
    out = out.T
    idx = out[:, cl.nxa]
    entry = np.where(idx <= n_steps, idx * float(dt), np.nan)
    # the kernels' verdict: below from the entry to the end for at least the default dwell
    dwell = default_dwell(n_steps * float(dt))
    settle = np.where(n_steps * float(dt) - entry >= dwell - 1e-9 * max(n_steps * float(dt), 1.0), entry, np.nan)
    return out[:, : cl.nxa], settle


def _run_generated(f: ca.Function, s0: np.ndarray, p: np.ndarray, dt: float, threads: int, cache_dir) -> np.ndarray:
    """Evaluate ``f`` over the columns of ``s0``/``p`` in CasADi's generated C, one chunk per thread.

    CasADi's ``map`` with OpenMP needs a CasADi built with it; instead the
    generated serial ``map`` is called through ctypes from ``threads`` Python
    threads (ctypes releases the GIL), each with its own work arrays.
    """
    n_traj = s0.shape[0]
    chunk = -(-n_traj // threads)
    name = f"{f.name()}_map{chunk}"
    fm = f.map(name, "serial", chunk, [2], [])      # dt shared by every column
    folder = subfolder(trusted_root(cache_dir), "simd-ref")
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int",
                                        "casadi_real": "double"})
    cg.add(fm)
    text = cg.dump()
    c_path = folder / f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.c"
    write_if_changed(c_path, text)
    lib = ctypes.CDLL(str(compile_shared([c_path], name=c_path.stem.replace("-", "_"), flags=DEFAULT_CFLAGS,
                                         cache_dir=cache_dir, exports=[name, f"{name}_work"]).path))
    fn, work = getattr(lib, name), getattr(lib, f"{name}_work")
    LL = ctypes.c_longlong
    sz = [LL() for _ in range(4)]
    work.argtypes = [ctypes.POINTER(LL)] * 4
    work(*[ctypes.byref(v) for v in sz])
    n_arg, n_res, n_iw, n_w = (v.value for v in sz)
    fn.argtypes = [_P, _P, _P, _P, ctypes.c_int]
    fn.restype = ctypes.c_int
    nxs = s0.shape[1]
    out = np.zeros((n_traj, nxs))
    sp = np.vstack([s0, np.repeat(s0[:1], chunk * threads - n_traj, axis=0)])
    pp = np.vstack([p, np.repeat(p[:1], chunk * threads - n_traj, axis=0)])
    res_all = np.zeros((chunk * threads, nxs))
    dt_arr = np.array([dt])
    status = []

    def run(c):
        lo = c * chunk
        s_c, p_c = np.ascontiguousarray(sp[lo:lo + chunk]), np.ascontiguousarray(pp[lo:lo + chunk])
        r_c = np.zeros_like(s_c)
        arg = (_P * max(n_arg, 3))(s_c.ctypes.data, p_c.ctypes.data, dt_arr.ctypes.data)
        res = (_P * max(n_res, 1))(r_c.ctypes.data)
        iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        w = np.zeros(max(n_w, 1))
        status.append(fn(arg, res, iw.ctypes.data, w.ctypes.data, 0))
        res_all[lo:lo + chunk] = r_c

    workers = [threading.Thread(target=run, args=(c,)) for c in range(threads)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    if any(status):
        raise RuntimeError(f"{name} returned {status}")
    out[:] = res_all[:n_traj]
    return out.T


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
    quantities = {lab: dict(max_abs=float(err[:, i].max()), max_rel=float(rel[:, i].max()),
                            n_beyond=int(beyond[:, i].sum()), max_scaled=float(scaled[:, i].max()),
                            n_beyond_scaled=int(beyond_scaled[:, i].sum())) for i, lab in enumerate(labels)}
    any_beyond = beyond.any(axis=1)
    same_settle = (res.settle_time == ref_settle) | (np.isnan(res.settle_time) & np.isnan(ref_settle))
    diff_settle = np.abs(res.settle_time - ref_settle)
    report = SimdVerifyReport(
        model=cl.name, n_traj=n_traj, t_final=t_final, dt=dt, switch=cl.controller.switch, rtol=rtol,
        quantities=quantities, n_beyond=int(any_beyond.sum()), n_beyond_scaled=int(beyond_scaled.any(axis=1).sum()),
        worst_abs=float(err.max()), beyond_rows=np.nonzero(any_beyond)[0].tolist(),
        settle_equal=int(same_settle.sum()),
        verdict_equal=int((np.isnan(res.settle_time) == np.isnan(ref_settle)).sum()),
        settle_max_diff=float(np.nanmax(diff_settle)) if np.any(~np.isnan(diff_settle)) else 0.0,
        all_finite=bool(res.finite.all()), kernel_build=res.info["build"], kernel_flags=res.info["flags"],
        kernel_wall_s=res.info["wall_s"], reference=reference, reference_wall_s=t_ref, tied=res.info["tied"],
    )
    report["ok"] = bool(report["all_finite"] and report["n_beyond_scaled"] == 0)
    return report


def simd_sections(ctx: VerifyContext) -> list:
    """Rows for two kernels: the model folder's (its own ``p_model``, as ``generated/`` ships it) and the
    one batches run when ``p_model = p_plant`` (tied); each final quantity relative to the trajectory's
    scale, and the settle times."""
    n_traj = int(ctx.options.get("simd_trajectories", 10000))
    if n_traj == 0:
        return []
    folder = getattr(ctx.model, "folder", None)
    committed = folder is not None and (folder / f"{ctx.model.name}_simd.c").is_file()
    dt = 1e-3
    t_final = ctx.options.get("t_final", ctx.cl.plant.horizon)
    cache: dict = {}
    rows = []
    kernels = [("general", SimdBatch(ctx.cl, source=folder if committed else None, tie=False))]
    if np.array_equal(ctx.cl.p_plant, ctx.cl.p_model):
        kernels.append(("tied", SimdBatch(ctx.cl, tie=True)))
    for label, kernel in kernels:
        rep = verify_simd(n_traj, cl=ctx.cl, t_final=t_final, dt=dt, rtol=1e-12, seed=ctx.seed,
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
        rows += [Comparison(SECTION, f"{ctx.model.name}_simd{sfx}: {q}", n_traj, r["max_abs"], r["max_scaled"],
                            r["n_beyond_scaled"] == 0, "rel 1e-12 of scale", note)
                 for q, r in rep["quantities"].items()]
        # settle times are grid times: any difference is a whole step, so they must be equal -- except for a
        # controller that amplifies rounding near the origin (TSM's |x1|^(q/p-1)): there two correct
        # implementations part once the state is within ~1e-8 of 0, and only the verdicts must agree
        ctrl = ctx.cl.controller
        if ctrl.rounding_sensitive:
            rows.append(Comparison(SECTION, f"{ctx.model.name}_simd{sfx}: settled", n_traj, rep["settle_max_diff"],
                                   rep["settle_max_diff"] / max(t_final, 1e-300),
                                   rep["verdict_equal"] == n_traj, "same verdicts",
                                   note + f"; {ctrl.rounding_note}: settle times equal for {rep['settle_equal']} of "
                                          f"{n_traj}, verdicts (settled or not) compared"))
        else:
            rows.append(Comparison(SECTION, f"{ctx.model.name}_simd{sfx}: settle_time", n_traj,
                                   rep["settle_max_diff"], rep["settle_max_diff"] / max(t_final, 1e-300),
                                   rep["settle_equal"] == n_traj and rep["all_finite"], "equal, all finite", note))
    rows += single_precision_rows(ctx.cl, n_traj, t_final=t_final, dt=dt, seed=ctx.seed, reference_cache=cache,
                                  name=ctx.model.name)
    return rows


def _scaled_max(got, want, x0) -> tuple:
    err = np.abs(got - want)
    scale = np.maximum(np.abs(want), np.linalg.norm(x0, axis=1)[:, None])
    return float(np.max(err)), float(np.max(err / scale))


def single_precision_rows(cl, n_traj: int, *, t_final: float, dt: float = 1e-3, seed: int = 0, box=None,
                          threads=None, kernel: SimdBatch | None = None, reference_cache: dict | None = None,
                          name: str | None = None, cache_dir=None) -> list:
    """Rows for the single-precision kernel against CasADi's double-precision code (the compiled batch).

    * ``1 step``, ``100 steps``: from initial states that are floats (so both
      start from the same numbers), the largest difference of any final
      quantity relative to the trajectory's scale ``max(|reference|, ||x0||)``
      must be at most ``n_steps`` float epsilons (``2**-23`` each): one
      rounding of the scale per step, accumulated.
    * ``settled``: over the whole horizon from the same initial states as the
      double-precision rows, the settled / not-settled verdict of every
      trajectory must equal the reference's, except where the reference's
      final ``||x||`` is within :data:`MARGINAL` of the tolerance (those
      changes are counted in the note); the note also gives how many settle
      times are equal, the largest difference, and the largest difference of
      the final controller state.
    """
    from ..casadi_c._wrapper import CompiledModel

    name = cl.name if name is None else name
    sb = kernel or SimdBatch(cl, precision="single", cache_dir=cache_dir)
    ref_model = CompiledModel.for_closed_loop(cl, cache_dir=cache_dir)
    rng = np.random.default_rng(seed)
    bx = np.asarray(cl.plant.box if box is None else (box if np.ndim(box) == 2 else [box] * cl.nx), dtype=float)
    x0 = rng.uniform(bx[:, 0], bx[:, 1], size=(n_traj, cl.nx))      # as verify_simd draws them
    x0f = x0.astype(np.float32).astype(np.float64)
    flags = f"{sb.kernel.build} ({' '.join(sb.flags)}), {sb.vector.width}-bit vectors"
    rows = []

    def finals(res):
        return np.hstack([res.x_final, *res.xc_final.values()])

    for steps in F32_STEPS:
        got = sb.batch(x0f, t_final=steps * dt, dt=dt, threads=threads, progress=False)
        ref = ref_model.batch(x0f, t_final=steps * dt, dt=dt, threads=threads, progress=False)
        worst_abs, worst = _scaled_max(finals(got), finals(ref), x0f)
        rows.append(Comparison(SECTION_F32, f"{name}_simd_f32: {steps} step{'s' if steps > 1 else ''}", n_traj,
                               worst_abs, worst, bool(got.finite.all() and worst <= steps * EPS_F32),
                               f"{steps} eps32 of scale",
                               f"{n_traj} trajectories from float initial states, {steps} RK4 step(s) of dt={dt:g}, "
                               f"kernel {flags}; every final quantity relative to max(|reference|, ||x0||); "
                               f"largest {worst / EPS_F32:.2f} float epsilons ({EPS_F32:.3g} each)"))
    key = (cl.name, n_traj, float(t_final), float(dt), seed, bx.tobytes(), "compiled-model")
    if reference_cache is not None and key in reference_cache:
        want, ref_settle, _ = reference_cache[key]
    else:
        ref = ref_model.batch(x0, t_final=t_final, dt=dt, threads=threads, progress=False)
        want, ref_settle = finals(ref), ref.settle_time
        if reference_cache is not None:
            reference_cache[key] = (want, ref_settle, 0.0)
    got = sb.batch(x0, t_final=t_final, dt=dt, threads=threads, progress=False)
    settled, settled_ref = ~np.isnan(got.settle_time), ~np.isnan(ref_settle)
    final_norm = np.linalg.norm(want[:, cl.layout.slice("x")], axis=1)
    marginal = (final_norm >= MARGINAL[0] * SETTLE_TOL) & (final_norm <= MARGINAL[1] * SETTLE_TOL)
    flipped = settled != settled_ref
    differ = int(np.sum(flipped & ~marginal))
    both = settled & settled_ref
    equal = int(np.sum(got.settle_time[both] == ref_settle[both]))
    d_settle = float(np.max(np.abs(got.settle_time[both] - ref_settle[both]))) if both.any() else 0.0
    rel = []
    for b in cl.controller.state_blocks():
        sl = cl.layout.slice(b.name)
        rel.append(f"{b.name} {_scaled_max(finals(got)[:, sl], want[:, sl], x0)[1]:.2g}")
    band = f"final ||x|| within {MARGINAL[0]:g}-{MARGINAL[1]:g} x {SETTLE_TOL:g}"
    if not flipped.any():
        changed = f"no verdict changed ({int(marginal.sum())} trajectories with a {band})"
    elif differ == 0:
        changed = (f"verdicts changed: {int(flipped.sum())}, all of them among the {int(marginal.sum())} still "
                   f"converging at the horizon ({band})")
    else:
        changed = f"verdicts changed: {int(flipped.sum())}, {differ} of them clear (not {band})"
    rows.append(Comparison(
        SECTION_F32, f"{name}_simd_f32: settled", n_traj, float(differ), differ / max(n_traj, 1),
        bool(differ == 0 and got.finite.all()), "same verdict, all finite",
        f"{n_traj} trajectories, {t_final:g} s, dt={dt:g}, the double rows' initial states; settled "
        f"{int(settled.sum())} (reference {int(settled_ref.sum())}); {changed}; settle times equal for {equal} of "
        f"{int(both.sum())}, differ by at most {d_settle:.3g} s; largest difference of the final controller state "
        f"relative to max(|reference|, ||x0||): {', '.join(rel) or '-'}; the max abs column counts clear verdicts "
        "that changed"))
    return rows
