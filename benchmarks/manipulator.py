#!/usr/bin/env python3
"""Speed on the manipulator of Remark 4: the SIMD batch kernel against numba and CasADi's generated map.

Every row integrates the same problem -- the built-in model ``arm2`` (the
two-link planar arm of Spong's convention, ``M(q)`` of both joints solved by
CasADi, the disturbance torque on) under the AFTC law of Eqs. (44)-(49),
exact sign law, regulation to ``q = 0``, classical RK4 at dt = 1e-3 over
t in [0, 5] (5,000 steps) -- from the same random initial states in the
model's box (``q`` in [-1.5, 1.5]^2, ``q'`` in [-1, 1]^2), the controller's
model equal to the plant. The table gives wall time per trajectory-step, best
and median of the repeats, every row measured in this run, and checks each
result against the symbolic model evaluated by CasADi's virtual machine on
the same initial states and steps.

Rows: the SIMD kernel (``codegen.SimdBatch``, generated from the SX graph of
the model's RK4 step), the hand-written SIMD C (``peers/handwritten_arm2_simd.c``:
Spong's equations in the kernel's layout, built with the kernel's flags; the
``/ hand-written`` column divides every row by it at the same thread count),
the compiled batch (``codegen.CompiledModel``,
CasADi's C with the project's passes), CasADi's generated map (the RK4 step
``fold``-ed over the time grid and ``map``-ped over trajectories, CasADi's own
C, one block of trajectories per Python thread), numba
(``prange`` over trajectories, the manipulator and the law written here from
the equations, ``M`` inverted by the 2 x 2 formula), and CasADi's VM (the
reference, on a subset).

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/manipulator.py --quick
    python benchmarks/manipulator.py --repeats 5 --out manipulator.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for path in (HERE, ROOT):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from _harness import log, make_probe, measure_all  # noqa: E402
from _machine import cores, format_machine, machine_info  # noqa: E402
from _problem import Problem as PaperProblem  # noqa: E402
from _table import format_table  # noqa: E402
from peers import CasadiVM, HandwrittenArmSimd, Peer, RunResult, Unavailable  # noqa: E402

import aftc_sym  # noqa: E402

#: final x absolute, estimates relative: the tolerance of run.py's sign-law rows
TOL = 1e-12
SETTLE_TOL = 1e-3


@dataclass
class ArmProblem:
    """``n_traj`` initial states uniform in the model's box, RK4 at ``dt``, p_model = p_plant (nominal)."""

    n_traj: int = 10_000
    n_steps: int = 5_000
    dt: float = 1e-3
    seed: int = 20240601
    settle_tol: float = SETTLE_TOL

    def __post_init__(self):
        self.cl = aftc_sym.build_model("arm2")
        box = np.asarray(self.cl.plant.box)
        rng = np.random.default_rng(self.seed)
        self.x0 = rng.uniform(box[:, 0], box[:, 1], size=(self.n_traj, self.cl.nx))
        self.p = self.cl.p_plant
        self.param_names = self.cl.param_names
        self.nxa = self.cl.nxa

    def closed_loop(self, switch: str):
        return self.cl

    def t_final(self, n_steps: int) -> float:
        return n_steps * self.dt


def _xa_of(cl, res) -> np.ndarray:
    """``(N, nxa)`` final augmented states of a :class:`codegen.BatchResult`."""
    return np.hstack([res.x_final, *[res.xc_final[b.name] for b in cl.controller.state_blocks()]])


@dataclass
class ProjectBatch(Peer):
    """``codegen.SimdBatch`` or ``codegen.CompiledModel``: the whole ``.batch`` call is timed."""

    cls_name: str = "SimdBatch"
    options: dict = field(default_factory=dict)

    def setup(self, problem) -> None:
        import codegen

        cls = getattr(codegen, self.cls_name)
        make = getattr(cls, "for_closed_loop", cls)
        try:
            self._model = make(problem.cl, **self.options)
            self._model.batch(problem.x0[:4], t_final=10 * problem.dt, dt=problem.dt, threads=self.threads,
                              progress=False)
        except Exception as exc:
            raise Unavailable(f"{self.cls_name} failed: {type(exc).__name__}: {exc}") from None
        flags = getattr(self._model, "flags", ())
        self.flags = flags if isinstance(flags, str) else " ".join(map(str, flags))

    def bind(self, problem, x0, n_steps):
        x0 = np.ascontiguousarray(x0, dtype=np.float64)

        def work():
            res = self._model.batch(x0, t_final=problem.t_final(n_steps), dt=problem.dt, threads=self.threads,
                                    progress=False)
            return RunResult(_xa_of(problem.cl, res), np.asarray(res.settle_time))

        return work


@dataclass
class CasadiGeneratedMap(Peer):
    """CasADi's own C of the RK4 step ``fold``-ed over the steps and ``map``-ped (serially) over a block of
    trajectories, one block per thread, each called through ctypes (which releases the GIL).

    The function is :func:`peers.casadi_fold_map` (the VM row's), generated by ``casadi.CodeGenerator`` with
    none of the project's passes; generating and compiling happen in ``bind``, untimed.
    """

    def setup(self, problem) -> None:
        from codegen._build import DEFAULT_CFLAGS

        self.flags = " ".join(DEFAULT_CFLAGS)

    def bind(self, problem, x0, n_steps):
        import ctypes
        import hashlib
        import threading

        import casadi as ca
        from codegen._build import DEFAULT_CFLAGS, cache_root, compile_shared
        from peers import casadi_fold_map, initial_states

        cl = problem.cl
        n = x0.shape[0]
        chunk = -(-n // self.threads)
        fm = casadi_fold_map(cl, chunk, n_steps, 1)
        name = f"{cl.name}_map_{chunk}_{n_steps}"
        ins = fm.mx_in()
        fm = ca.Function(name, ins, fm.call(ins), fm.name_in(), fm.name_out())
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int",
                                            "casadi_real": "double"})
        cg.add(fm)
        text = cg.dump()
        folder = cache_root() / "bench-map" / hashlib.sha256(text.encode()).hexdigest()[:16]
        folder.mkdir(parents=True, exist_ok=True)
        src = folder / f"{name}.c"
        if not src.exists():
            src.write_text(text)
        lib = ctypes.CDLL(str(compile_shared([src], name=name, flags=DEFAULT_CFLAGS).path))
        fn, work_fn = getattr(lib, name), getattr(lib, f"{name}_work")
        LL, P = ctypes.c_longlong, ctypes.c_void_p
        sz = [LL() for _ in range(4)]
        work_fn.argtypes = [ctypes.POINTER(LL)] * 4
        work_fn(*[ctypes.byref(v) for v in sz])
        n_arg, n_res, n_iw, n_w = (max(1, v.value) for v in sz)
        fn.argtypes = [P, P, P, P, ctypes.c_int]
        fn.restype = ctypes.c_int
        xa0 = initial_states(cl, x0).T                       # (N, nxa): each row a column of CasADi's nxa x N
        xa0 = np.vstack([xa0, np.repeat(xa0[:1], chunk * self.threads - n, axis=0)])
        t_grid = np.ascontiguousarray(np.arange(n_steps) * problem.dt)
        # fold gives every input but the state one column per step: p and dt repeated, column-major
        p = np.ascontiguousarray(np.tile(problem.p, n_steps))
        dt = np.full(n_steps, problem.dt)
        blocks = [np.ascontiguousarray(xa0[c * chunk:(c + 1) * chunk]) for c in range(self.threads)]
        works = [(np.zeros(n_iw, dtype=np.int64), np.zeros(n_w)) for _ in range(self.threads)]

        def work():
            out = [np.zeros_like(b) for b in blocks]
            status = [0] * self.threads

            def run(c):
                arg = (P * n_arg)(blocks[c].ctypes.data, t_grid.ctypes.data, p.ctypes.data, dt.ctypes.data)
                res = (P * n_res)(out[c].ctypes.data)
                iw, w = works[c]
                status[c] = fn(arg, res, iw.ctypes.data, w.ctypes.data, 0)

            threads = [threading.Thread(target=run, args=(c,)) for c in range(self.threads)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            if any(status):
                raise RuntimeError(f"{name} returned {status}")
            return RunResult(np.vstack(out)[:n], None)

        return work


# -- numba: the manipulator and the law of Remark 4, written from the equations ----------------------------

_NUMBA_KERNELS = {}


def _numba_kernel(gains: tuple):
    import numba

    k1, k2, k3, k4, a1, a2, eta, kap0, kap1, kap2 = gains

    @numba.njit(inline="always")
    def sp(x, a):
        return (1.0 if x > 0 else (-1.0 if x < 0 else 0.0)) * abs(x) ** a

    @numba.njit(inline="always")
    def sgn(x):
        return 1.0 if x > 0 else (-1.0 if x < 0 else x)

    @numba.njit(inline="always")
    def rhs(t, y, p):
        m1, m2, l1, _l2, lc1, lc2, i1, i2, g, fv1, fv2, d0, dw, dq, dv = p
        q1, q2, w1, w2, z1, z2, b0, b1, b2 = y
        c2, s2 = math.cos(q2), math.sin(q2)
        m22 = m2 * lc2 * lc2 + i2
        m12 = m22 + m2 * l1 * lc2 * c2
        m11 = m1 * lc1 * lc1 + i1 + m2 * (l1 * l1 + lc2 * lc2 + 2 * l1 * lc2 * c2) + i2
        det = m11 * m22 - m12 * m12
        h = -m2 * l1 * lc2 * s2
        cq1 = h * w2 * w1 + h * (w1 + w2) * w2                     # C(q, q') q'
        cq2 = -h * w1 * w1
        g12 = m2 * lc2 * g * math.cos(q1 + q2)
        g1 = (m1 * lc1 + m2 * l1) * g * math.cos(q1) + g12
        n1, n2 = cq1 + g1 + fv1 * w1, cq2 + g12 + fv2 * w2
        f1, f2 = -(m22 * n1 - m12 * n2) / det, -(m11 * n2 - m12 * n1) / det   # F = -M^-1 (C q' + G + fv q')
        # the law, Eq. (46) with G^-1 = M, regulation (E = X)
        e1 = k1 * sp(q1, a1) + k2 * sp(w1, a2) + k3 * q1 + k4 * q1 * q1 * q1
        e2 = k1 * sp(q2, a1) + k2 * sp(w2, a2) + k3 * q2 + k4 * q2 * q2 * q2
        s1, s2_ = w1 + z1, w2 + z2
        nq, nw = math.sqrt(q1 * q1 + q2 * q2), math.sqrt(w1 * w1 + w2 * w2)
        bound = b0 + b1 * nq + b2 * nw
        r1 = f1 + e1 + eta * s1 + bound * sgn(s1)
        r2 = f2 + e2 + eta * s2_ + bound * sgn(s2_)
        u1, u2 = -(m11 * r1 + m12 * r2), -(m12 * r1 + m22 * r2)
        # the plant with its disturbance torque: M q'' = u + tau_d - C q' - G - fv q'
        st, ct = math.sin(dw * t), math.cos(dw * t)
        t1 = u1 + d0 * st + dq * ct * q1 + dv * st * w1 - n1
        t2 = u2 + d0 * ct + dq * ct * q2 + dv * st * w2 - n2
        a1_, a2_ = (m22 * t1 - m12 * t2) / det, (m11 * t2 - m12 * t1) / det
        ns = math.sqrt(s1 * s1 + s2_ * s2_)
        return (w1, w2, a1_, a2_, e1, e2, kap0 * ns, kap1 * ns * nq, kap2 * ns * nw)

    @numba.njit(parallel=True)
    def batch(xa0, p, dt, n_steps, tol2, xa_out, settle):
        pt = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13], p[14])
        h2, h6 = dt / 2, dt / 6
        for j in numba.prange(xa0.shape[0]):
            y = np.empty(9)
            yt = np.empty(9)
            for i in range(9):
                y[i] = xa0[j, i]
            last = 0 if y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3] >= tol2 else -1
            for k in range(n_steps):
                t = k * dt
                s1 = rhs(t, (y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8]), pt)
                for i in range(9):
                    yt[i] = y[i] + h2 * s1[i]
                s2 = rhs(t + h2, (yt[0], yt[1], yt[2], yt[3], yt[4], yt[5], yt[6], yt[7], yt[8]), pt)
                for i in range(9):
                    yt[i] = y[i] + h2 * s2[i]
                s3 = rhs(t + h2, (yt[0], yt[1], yt[2], yt[3], yt[4], yt[5], yt[6], yt[7], yt[8]), pt)
                for i in range(9):
                    yt[i] = y[i] + dt * s3[i]
                s4 = rhs(t + dt, (yt[0], yt[1], yt[2], yt[3], yt[4], yt[5], yt[6], yt[7], yt[8]), pt)
                for i in range(9):
                    y[i] = y[i] + h6 * (s1[i] + 2 * s2[i] + 2 * s3[i] + s4[i])
                if y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3] >= tol2:
                    last = k + 1
            for i in range(9):
                xa_out[j, i] = y[i]
            settle[j] = np.nan if last == n_steps else (last + 1) * dt

    return batch


@dataclass
class NumbaArm(Peer):
    def setup(self, problem) -> None:
        try:
            import numba
        except ImportError:
            raise Unavailable("numba not installed (pip install numba)") from None
        law = problem.cl.controller
        g = law.gains()
        gains = (*(float(g[k][0]) for k in ("k1", "k2", "k3", "k4")), float(law.surface.alpha1[0]),
                 float(law.surface.alpha2[0]), float(g["eta"][0]), *(float(v) for v in g["kappa"]))
        if law.switch != "sign" or law.regressors != "split_norm" or \
                any(np.ptp(np.asarray(g[k])) for k in ("k1", "k2", "k3", "k4", "eta")):
            raise Unavailable("the numba kernel is written for equal per-joint gains, the sign law and split_norm")
        if gains not in _NUMBA_KERNELS:
            kernel = _numba_kernel(gains)
            xa = np.stack([problem.cl.initial_state(x) for x in problem.x0[:2]])
            kernel(xa, problem.p, problem.dt, 1, 1e-6, np.empty((2, 9)), np.empty(2))      # JIT, untimed
            _NUMBA_KERNELS[gains] = kernel
        self._kernel = _NUMBA_KERNELS[gains]
        self._numba = numba
        self.flags = f"numba {numba.__version__} njit(parallel=True), no fastmath"

    def bind(self, problem, x0, n_steps):
        xa0 = np.ascontiguousarray(np.stack([problem.cl.initial_state(x) for x in x0]))
        tol2 = problem.settle_tol ** 2

        def work():
            self._numba.set_num_threads(self.threads)
            xa = np.empty((xa0.shape[0], 9))
            settle = np.empty(xa0.shape[0])
            self._kernel(xa0, problem.p, problem.dt, n_steps, tol2, xa, settle)
            return RunResult(xa, settle)

        return work


# -- agreement -----------------------------------------------------------------------------------------------

def compare(cl, xa, ref, *, settle_tol: float) -> dict:
    """Final ``x`` (absolute) and ``b_hat`` (relative) against the reference, per trajectory."""
    lay = cl.layout
    x, xr = xa[:, lay.slice("x")], ref[:, lay.slice("x")]
    b, br = xa[:, lay.slice("b_hat")], ref[:, lay.slice("b_hat")]
    dx = np.abs(x - xr).max(axis=1)
    db = (np.abs(b - br) / np.maximum(np.abs(br), np.finfo(float).tiny)).max(axis=1)
    bad = ~((dx <= TOL) & (db <= TOL))
    identical = np.all(x == xr, axis=1) & np.all(b == br, axis=1)
    settled = int(np.sum(np.linalg.norm(x, axis=1) < settle_tol))
    settled_ref = int(np.sum(np.linalg.norm(xr, axis=1) < settle_tol))
    return {"n": len(xa), "max_dx": float(dx.max(initial=0)), "max_db": float(db.max(initial=0)),
            "n_identical": int(identical.sum()), "n_beyond": int(bad.sum()), "settled": settled,
            "settled_ref": settled_ref, "ok": bool(not bad.any() and settled == settled_ref)}


def _text(a: dict, reference: str) -> str:
    if a["n_identical"] == a["n"]:
        core = f"bit-identical {a['n']}/{a['n']}"
    else:
        core = f"max dx {a['max_dx']:.0e}, max db/b {a['max_db']:.0e}"
        if a["n_beyond"]:
            core += f", {a['n_beyond']}/{a['n']} beyond {TOL:g}"
    return f"{'ok' if a['ok'] else 'DIFFERS'}: {core}; settled {a['settled']}/{a['settled_ref']} (vs {reference})"


def check(rows, problem, n_check: int) -> None:
    vm = next((r for r in rows if r["key"].startswith("casadi-vm") and r["status"] == "ok"), None)
    if vm is not None:
        ref_all, ref_n = vm["_result"].xa_final, vm["n_traj"]
    else:                           # no VM row: run the reference here
        ref_n = n_check
        vm_peer = CasadiVM("reference", "CasADi VM", threads=cores())
        ref_all = vm_peer.bind(problem, problem.x0[:ref_n], problem.n_steps)().xa_final
    for r in rows:
        if r["status"] != "ok":
            continue
        if r["key"].startswith("casadi-vm"):
            r["check"] = "is the symbolic reference"
            continue
        if r["n_steps"] != problem.n_steps:
            r["check"] = "not compared (fewer steps than the reference)"
            continue
        m = min(r["n_traj"], ref_n, n_check)
        a = compare(problem.cl, r["_result"].xa_final[:m], ref_all[:m], settle_tol=problem.settle_tol)
        r["agreement"] = a
        r["check"] = _text(a, "CasADi VM")


def simd_flags() -> tuple:
    """The SIMD kernel's native flags on this machine (vector width included), for the hand-written SIMD C."""
    try:
        from codegen import SimdBatch

        return tuple(SimdBatch().flags)
    except Exception:  # noqa: BLE001 -- a benchmark row, not a crash: the plain native flags
        from codegen.simd import NATIVE_FLAGS

        return tuple(NATIVE_FLAGS)


def make_peers(args, n_cores: int) -> list:
    ths = [1] if n_cores == 1 else [1, n_cores]
    peers = []
    for th in ths:
        peers.append(ProjectBatch(f"simd-native-{th}", "SIMD kernel, native", threads=th, cls_name="SimdBatch"))
    flags = simd_flags()
    for th in ths:
        peers.append(HandwrittenArmSimd(f"handwritten-simd-{th}", "hand-written SIMD C (Spong's equations)",
                                        threads=th, cflags=flags))
    peers.append(ProjectBatch(f"simd-portable-{ths[-1]}", "SIMD kernel, portable", threads=ths[-1],
                              cls_name="SimdBatch", options={"portable": True}))
    for th in ths:
        peers.append(ProjectBatch(f"compiled-{th}", "compiled batch (CasADi C + passes)", threads=th,
                                  cls_name="CompiledModel", max_traj=args.slow_traj))
    for th in ths:
        peers.append(CasadiGeneratedMap(f"casadi-map-{th}", "CasADi's generated map (fold + map, its own C)",
                                        threads=th, max_traj=args.slow_traj))
    for th in ths:
        peers.append(NumbaArm(f"numba-{th}", "numba prange", threads=th, max_traj=args.slow_traj))
    peers.append(CasadiVM(f"casadi-vm-{ths[-1]}", "CasADi VM, fold + map", threads=ths[-1], max_traj=args.vm_traj))
    return peers


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="benchmarks/manipulator.py",
        description="ns per trajectory-step of the manipulator's closed loop (arm2, exact sign law, RK4, "
                    "dt = 1e-3): the SIMD kernel against the hand-written SIMD C, numba, CasADi's generated map, the compiled batch and "
                    "CasADi's VM, all measured in the same run.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="trajectories (random initial states)")
    ap.add_argument("--steps", type=int, default=5_000, help="RK4 steps (t_final = steps * dt)")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--seed", type=int, default=20240601, help="seed of the initial states")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per row (best and median reported)")
    ap.add_argument("--slow-traj", type=int, default=2_000,
                    help="trajectories for the scalar rows (compiled batch, CasADi's map, numba)")
    ap.add_argument("--vm-traj", type=int, default=50, help="trajectories for CasADi's VM (the reference)")
    ap.add_argument("--quick", action="store_true", help="smoke run: 500 trajectories x 300 steps, 1 repeat")
    ap.add_argument("--out", type=Path, help="write every measurement as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.steps, args.repeats, args.slow_traj, args.vm_traj = 500, 300, 1, 200, 20
    for name in ("n", "steps", "repeats", "slow_traj", "vm_traj"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not args.dt > 0:
        ap.error(f"--dt must be > 0, got {args.dt}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    n_cores = cores()
    t_start = time.perf_counter()
    machine = machine_info()
    problem = ArmProblem(n_traj=args.n, n_steps=args.steps, dt=args.dt, seed=args.seed)
    peers = make_peers(args, n_cores)
    log(f"{len(peers)} rows, {args.n:,} trajectories x {args.steps:,} steps, {args.repeats} repeats")
    probe = make_probe(PaperProblem(n_traj=200, n_steps=500))
    rows = measure_all(peers, problem, args.repeats, probe=probe)
    log("checking agreement ...")
    check(rows, problem, args.vm_traj)
    by_key = {r["key"]: r for r in rows}
    baselines = {}
    for key, title in ((f"simd-native-{n_cores}", f"SIMD native ({n_cores} thr)"),
                       (f"numba-{n_cores}", f"numba ({n_cores} thr)")):
        r = by_key.get(key)
        if r is not None and r["status"] == "ok":
            baselines[title] = r["ns_best"]
    def limit(row):
        # the hand-written SIMD row of the row's thread count (one-thread peers: one thread)
        r = by_key.get(f"handwritten-simd-{row['threads']}")
        return r["ns_best"] if r is not None and r["status"] == "ok" else None

    per_row = ("hand-written", limit) if any(
        r["key"].startswith("handwritten-simd") and r["status"] == "ok" for r in rows) else None
    try:
        machine["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    cl = problem.cl
    box = np.asarray(cl.plant.box)
    out = [f"Manipulator of Remark 4 ({cl.name}: two-link arm, M(q) solved by CasADi, disturbance torque on; AFTC "
           f"Eqs. 44-49, exact sign law, regressors (1, ||X1||, ||X2||)), regulation to q = 0, RK4, "
           f"dt = {args.dt:g}, {args.steps:,} steps (t in [0, {problem.t_final(args.steps):g}]), {args.n:,} "
           f"initial states uniform in q [{box[0, 0]:g}, {box[0, 1]:g}]^2, q' [{box[2, 0]:g}, {box[2, 1]:g}]^2 "
           f"(seed {args.seed}); time per trajectory-step, best and median of {args.repeats} runs.", "",
           format_machine(machine) + f"; {machine.get('load_average_end', ['?'])[0]} at end", "",
           format_table(rows, baselines, per_row), "",
           "Ratios: the row's best time over the named row's best time (> 1: slower); the hand-written column "
           "divides by the hand-written SIMD C row of the same thread count.",
           f"Agreement: final x and b_hat of the first min(N, {args.vm_traj}) trajectories against the symbolic RK4 "
           f"step evaluated by CasADi's VM on the same initial states and steps (x absolute, b_hat relative, "
           f"tolerance {TOL:g}); 'settled' counts ||x_final|| < {SETTLE_TOL:g}.",
           "numba: the plant and the law written by hand from the equations (M^-1 by the 2 x 2 formula, U = -M "
           "[...]), so it rounds differently from the CasADi graph, and the sign law switches on the last bit of S.",
           "hand-written SIMD C: the same equations in the SIMD kernel's layout (structure of arrays, sin/cos of "
           "d_w t once per step, blocks under OpenMP, the 2 x 2 inverse by formula, one M(q) per stage for plant "
           "and controller), built with the kernel's flags; it rounds like numba, not like the CasADi graph."]
    flagged = [r for r in rows if r.get("flags")]
    if flagged:
        out += ["", "Flags / build of each entry:"] + [f"  {r['key']}: {r['flags']}" for r in flagged]
    probes = [v for r in rows for v in r.get("probe_ns", [])]
    if probes:
        out += ["", f"Speed probe (hand-written C of the paper's example, 200 x 500 steps, 1 thread) before every "
                    f"run: {min(probes):.0f} to {max(probes):.0f} ns per trajectory-step "
                    f"({max(probes) / min(probes):.2f}x)."]
    out += ["", f"total benchmark wall time {time.perf_counter() - t_start:.1f} s"]
    text = "\n".join(out)
    print(text)
    if args.out:
        payload = {"machine": machine, "options": {k: (str(v) if isinstance(v, Path) else v)
                                                   for k, v in vars(args).items()},
                   "baselines_ns": baselines,
                   "rows": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows], "table": text}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(payload, indent=2, default=str) + "\n")
        log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
