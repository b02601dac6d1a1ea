"""Compiled versus symbolic: the comparisons behind ``aftc verify``, as data.

Every comparison evaluates the compiled library and an independent evaluation
of the symbolic model -- CasADi's virtual machine running the symbolic layer's
own Functions (``controller_step_function``, ``rk4_step_function``,
``output_function``, ``aftc_sym.simulate``) -- on the same inputs, and returns
:class:`Comparison` rows. Nothing here prints; the CLI does.

Error measures
--------------
Functions, at random and awkward points: an element passes when
``|a - b| <= rtol |b| + atol`` (``rtol = 1e-12``, ``atol = 1e-14`` in double;
the ``atol`` floor only matters for values near zero). ``max_rel`` is the
largest ``|a - b| / |b|`` over elements with ``b != 0``.

Trajectories: per signal, ``max_abs`` over the grid and ``max_rel`` =
``max_abs`` over the signal's largest magnitude (trajectories pass through
zero, so a pointwise ratio means nothing); passes at ``rtol``.

The boundary-layer run against CVODES compares two different integrators, so it
is a separate section with its own, looser tolerance.

Sections are pluggable: :data:`VERIFIERS` lists ``"module:function"`` strings;
each function takes a :class:`VerifyContext` and returns a list of
:class:`Comparison`.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

import aftc_sym
from aftc_sym import ClosedLoop

from ._functions import model_functions, reference_functions
from ._generate import MANIFEST_NAME, model_hash
from ._wrapper import CompiledModel

__all__ = ["Comparison", "VerifyContext", "VerifyReport", "VERIFIERS", "compare_arrays", "compare_signals",
           "function_points", "verify_functions", "verify_trajectory", "verify_batch", "verify_cvodes",
           "run_verify", "RTOL", "ATOL", "RTOL_F32", "RTOL_CVODES"]

#: Double precision: compiled versus symbolic.
RTOL, ATOL = 1e-12, 1e-14
#: Single precision controller versus the double symbolic one.
RTOL_F32, ATOL_F32 = 1e-4, 1e-4
#: Compiled fixed-step RK4 (boundary layer) versus CVODES, relative to each signal's scale.
#: This measures RK4's truncation error, not the code: where ``x1`` or ``x2``
#: cross zero the signed powers of Eq. (16) have unbounded derivatives and
#: RK4 loses its order. On the paper's example at ``dt = 1e-3`` the two differ
#: by 1.3e-6 of the scale in ``x`` and 9e-6 in ``u`` (``aftc verify``), while
#: CVODES agrees with compiled RK4 at ``dt = 1e-4`` to about 2e-7 absolute in ``x``.
RTOL_CVODES = 1e-4

VERIFIERS = [
    "codegen._verify:casadi_sections",
    "codegen._verify_simd:simd_sections",
]


@dataclass(frozen=True)
class Comparison:
    """One row of the verification table."""

    section: str
    name: str
    n: int
    max_abs: float
    max_rel: float
    passed: bool
    tolerance: str
    note: str = ""


@dataclass
class VerifyContext:
    """What a verification section is given."""

    cl: ClosedLoop
    model: CompiledModel
    points: int
    seed: int
    source: str
    options: dict = field(default_factory=dict)


@dataclass
class VerifyReport:
    rows: list
    source: str
    model: str
    flags: tuple

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)

    def failures(self) -> list:
        return [r for r in self.rows if not r.passed]


def compare_arrays(section: str, name: str, a, b, *, rtol: float = RTOL, atol: float = ATOL,
                   note: str = "") -> Comparison:
    """Elementwise ``|a - b| <= rtol |b| + atol``; NaN must meet NaN.

    Examples
    --------
    >>> compare_arrays("f", "y", [1.0, 0.0], [1.0 + 1e-15, 0.0]).passed
    True
    >>> compare_arrays("f", "y", [1.0], [1.001]).passed
    False
    """
    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"{section}/{name}: compared arrays differ in size, {a.size} != {b.size}")
    both_nan = np.isnan(a) & np.isnan(b)
    diff = np.where(both_nan, 0.0, np.abs(a - b))
    diff = np.where(np.isnan(diff), np.inf, diff)
    nz = (b != 0) & np.isfinite(b)
    max_abs = float(diff.max()) if diff.size else 0.0
    max_rel = float((diff[nz] / np.abs(b[nz])).max()) if nz.any() else 0.0
    ok = bool(np.all(diff <= rtol * np.where(np.isfinite(b), np.abs(b), 0) + atol))
    return Comparison(section, name, int(a.size), max_abs, max_rel, ok, f"{rtol:g}|b|+{atol:g}", note)


def compare_signals(section: str, name: str, a, b, *, rtol: float = RTOL, note: str = "") -> Comparison:
    """``max |a - b|`` relative to ``max |b|`` (the signal's scale).

    Examples
    --------
    >>> compare_signals("t", "x", [0.0, 2.0], [1e-14, 2.0]).max_rel
    5e-15
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"{section}/{name}: compared signals differ in shape, {a.shape} != {b.shape}")
    diff = np.abs(a - b)
    max_abs = float(np.nanmax(diff)) if not np.isnan(diff).all() else math.inf
    if np.isnan(diff).any():
        max_abs = math.inf
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    max_rel = max_abs / scale if scale > 0 else (0.0 if max_abs == 0 else math.inf)
    return Comparison(section, name, int(a.size), max_abs, max_rel, bool(max_rel <= rtol), f"{rtol:g} of max|b|",
                      note)


# -- input points -------------------------------------------------------------------

def _augmented(cl: ClosedLoop, x, z, bh) -> np.ndarray:
    return np.concatenate([x, z, bh])


def function_points(cl: ClosedLoop, points: int, seed: int = 0) -> list:
    """``(label, x, t, z, b_hat)`` tuples: ``points`` random ones and the awkward ones.

    Awkward: ``x = 0``; ``x1 = 0``; ``x2 = 0``; ``s = 0`` (``z = -x2``, so the
    switch sees exactly zero); ``t = 0`` with ``b_hat = 0``; large states
    (``|x| = 1e3`` and ``1e6``, all sign combinations).

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> pts = function_points(paper_closed_loop(), 3)
    >>> [p[0] for p in pts][:4]
    ['random', 'random', 'random', 'x = 0']
    """
    rng = np.random.default_rng(seed)
    n, nb = cl.n, cl.nb
    out = []
    for _ in range(points):
        out.append(("random", rng.uniform(-3, 3, 2 * n), float(rng.uniform(0, 10)), rng.uniform(-5, 5, n),
                    rng.uniform(0, 2, nb)))

    def rand_z():
        return rng.uniform(-5, 5, n)

    def rand_b():
        return rng.uniform(0, 2, nb)

    x = rng.uniform(-3, 3, 2 * n)
    out.append(("x = 0", np.zeros(2 * n), float(rng.uniform(0, 10)), rand_z(), rand_b()))
    out.append(("x = 0, z = 0", np.zeros(2 * n), 0.0, np.zeros(n), rand_b()))
    out.append(("x1 = 0", np.concatenate([np.zeros(n), x[n:]]), float(rng.uniform(0, 10)), rand_z(), rand_b()))
    out.append(("x2 = 0", np.concatenate([x[:n], np.zeros(n)]), float(rng.uniform(0, 10)), rand_z(), rand_b()))
    out.append(("s = 0", x.copy(), float(rng.uniform(0, 10)), -x[n:].copy(), rand_b()))
    out.append(("t = 0, b_hat = 0", x.copy(), 0.0, rand_z(), np.zeros(nb)))
    for mag in (1e3, 1e6):
        for s1 in (1, -1):
            for s2 in (1, -1):
                xl = np.concatenate([np.full(n, s1 * mag), np.full(n, s2 * mag)])
                out.append((f"|x| = {mag:g}", xl, float(rng.uniform(0, 10)), rand_z(), rand_b()))
    return out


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
    for label, x, t, z, bh in pts:
        note = "awkward" if label != "random" else "random"
        xa = _augmented(cl, x, z, bh)
        p = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        k = k_nom * rng.uniform(0.5, 2.0, k_nom.size)
        ts = float(rng.uniform(1e-4, 1e-2))
        dt = float(rng.uniform(1e-4, 1e-2))
        xc = np.concatenate([z, bh])
        r = _vm(ref["step"], x=x, t=t, xc=xc, Ts=ts, k=k, p=p)
        for prec, fname in (("double", f"{m}_step"), ("single", f"{m}_step_f32")):
            c = model.functions[fname](x=x, t=t, xc=xc, Ts=ts, k=k, p=p)
            for o in ref["step"].name_out():
                add(fname, o, c[o], r[o], note)
        r = _vm(ref["rk4"], t=t, xa=xa, p=p, dt=dt)
        c = model.functions[f"{m}_rk4"](t=t, xa=xa, p=p, dt=dt)
        add(f"{m}_rk4", "xa_next", c["xa_next"], r["xa_next"], note)
        tt_sym = _vm(mf.rk4_time, t=t, p=p, dt=dt)["tt"]
        tt_c = model.functions[f"{m}_rk4_time"](t=t, p=p, dt=dt)["tt"]
        add(f"{m}_rk4_time", "tt", tt_c, tt_sym, note)
        c = model.functions[f"{m}_rk4_core"](t=t, xa=xa, p=p, dt=dt, tt=tt_c)
        add(f"{m}_rk4_core", "xa_next (tt from rk4_time)", c["xa_next"], r["xa_next"], note)
        r = _vm(ref["out"], t=t, xa=xa, p=p)
        c = model.functions[f"{m}_out"](t=t, xa=xa, p=p)
        for o in ("u", "s"):
            add(f"{m}_out", o, c[o], r[o], note)

    # <m>_sim: a chunk of steps against the symbolic RK4 step and outputs applied in turn.
    sim = model.functions[f"{m}_sim"]
    chunk = sim.shape_in("t")[1]
    for label, x, t, z, bh in pts[:: max(1, len(pts) // 8)]:
        if np.max(np.abs(x)) > 100:
            continue  # large states leave the model's domain within a few steps
        xa = _augmented(cl, x, z, bh)
        p = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        dt = float(rng.uniform(1e-4, 2e-3))
        ts = t + np.arange(chunk) * dt
        c = sim(xa0=xa, t=ts, p=p, dt=dt)
        xs, us, ss = np.empty((cl.nxa, chunk)), np.empty((cl.n, chunk)), np.empty((cl.n, chunk))
        cur = xa
        for j in range(chunk):
            o = _vm(ref["out"], t=ts[j], xa=cur, p=p)
            us[:, j], ss[:, j] = o["u"].ravel(), o["s"].ravel()
            cur = _vm(ref["rk4"], t=ts[j], xa=cur, p=p, dt=dt)["xa_next"].ravel()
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
    note = f"{cl.law.switch} law, dt={dt:g}, t in [0, {t_final:g}]"
    return [compare_signals("trajectory", f"{model.name}_sim: {k}", getattr(got, k), getattr(ref, k), note=note)
            for k in ("x", "z", "s", "u", "b_hat")]


def verify_batch(cl: ClosedLoop, model: CompiledModel, *, n: int = 4, t_final: float = 1.0, dt: float = 1e-3,
                 seed: int = 0, threads: int = 2) -> list:
    """The batch entry, with per-trajectory states and parameters, against ``aftc_sym.simulate``."""
    rng = np.random.default_rng(seed + 2)
    x0 = rng.uniform(-3, 3, (n, 2 * cl.n))
    names = cl.plant.param_names
    P = cl.plant.p_nominal * rng.uniform(0.8, 1.2, (n, len(names)))
    res = model.batch(x0, t_final=t_final, dt=dt, params=P, threads=threads, progress=False)
    xf, bf = [], []
    for i in range(n):
        tr = aftc_sym.simulate(cl, x0=x0[i], t_final=t_final, dt=dt, params=dict(zip(names, P[i])))
        xf.append(tr.x[-1])
        bf.append(tr.b_hat[-1])
    note = f"{n} trajectories, own x0 and parameters, t in [0, {t_final:g}]"
    return [compare_arrays("batch", f"{model.name}_batch: x_final", res.x_final, np.array(xf), note=note),
            compare_arrays("batch", f"{model.name}_batch: b_hat_final", res.b_hat_final, np.array(bf), note=note)]


def verify_cvodes(cl_boundary: ClosedLoop, *, t_final: float = 10.0, dt: float = 1e-3, cache_dir=None) -> list:
    """The compiled fixed-step boundary-layer run against the CVODES reference."""
    if cl_boundary.law.switch != "boundary":
        raise ValueError("verify_cvodes needs the boundary-layer law (switch='boundary')")
    model = CompiledModel.for_closed_loop(cl_boundary, cache_dir=cache_dir)
    ref = aftc_sym.simulate(cl_boundary, t_final=t_final, dt=dt, method="cvodes")
    got = model.simulate(t_final=t_final, dt=dt)
    note = f"boundary layer rho={cl_boundary.law.rho:g}: compiled RK4 dt={dt:g} vs {ref.info['integrator']}"
    return [compare_signals("rk4 vs cvodes", f"{model.name}_sim: {k}", getattr(got, k), getattr(ref, k),
                            rtol=RTOL_CVODES, note=note) for k in ("x", "z", "s", "u", "b_hat")]


def casadi_sections(ctx: VerifyContext) -> list:
    """The sections of the CasADi-generated code: functions, trajectory, batch, CVODES."""
    rows = verify_functions(ctx.cl, ctx.model, points=ctx.points, seed=ctx.seed)
    rows += verify_trajectory(ctx.cl, ctx.model)
    rows += verify_batch(ctx.cl, ctx.model, seed=ctx.seed)
    if ctx.options.get("cvodes", True):
        from aftc_sym import paper_closed_loop
        law = ctx.cl.law
        bl = paper_closed_loop(switch="boundary", rho=law.rho, u_min=law.u_min, u_max=law.u_max)
        rows += verify_cvodes(bl)
    return rows


def _load(spec):
    if callable(spec):
        return spec
    mod_name, _, fn_name = spec.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name != mod_name:
            raise
        return None
    return getattr(mod, fn_name)


def run_verify(cl: ClosedLoop | None = None, *, points: int = 100, seed: int = 0, generated="generated",
               sections=None, cvodes: bool = True, simd_trajectories: int = 10000) -> VerifyReport:
    """Compile the model (the committed folder when it matches, else a fresh generation) and verify it.

    Parameters
    ----------
    cl : ClosedLoop, optional
        Default: the paper's example.
    points : int
        Random points per function (the awkward points come on top).
    generated : path or None
        Parent of the committed model folders. Its ``<model>/`` is verified if
        present; a folder whose hash disagrees with the model is an error
        (regenerate it). None, or no folder: generate into the cache.
    sections : sequence, optional
        Override :data:`VERIFIERS`.
    cvodes : bool
        Compare the boundary-layer run with CVODES.
    simd_trajectories : int
        Trajectories of the SIMD kernel's comparison (0 skips it).
    """
    from ._functions import default_model_name

    cl = aftc_sym.paper_closed_loop() if cl is None else cl
    name = default_model_name(cl)
    folder = Path(generated) / name if generated is not None else None
    if folder is not None and (folder / MANIFEST_NAME).is_file():
        model = CompiledModel(folder)
        want = model_hash(cl, name=name)
        if model.hash != want:
            raise RuntimeError(f"{folder} was generated from a different model or generator (hash "
                               f"{model.hash[:16]}, expected {want[:16]}); run `aftc codegen --out {generated}`")
        source = str(folder)
    else:
        model = CompiledModel.for_closed_loop(cl)
        source = f"fresh generation in {model.folder}"
    ctx = VerifyContext(cl=cl, model=model, points=points, seed=seed, source=source, options={"cvodes": cvodes,
                                                                                         "simd_trajectories": simd_trajectories})
    rows = []
    for spec in VERIFIERS if sections is None else sections:
        fn = _load(spec)
        if fn is not None:
            rows += fn(ctx)
    return VerifyReport(rows=rows, source=source, model=model.name, flags=model.flags)
