#!/usr/bin/env python3
"""Speed of the paper's closed loop: the project's compiled batches against their peers.

Every implementation integrates the same problem -- the HPS of Eq. (50) with
its disturbance under the AFTC law of Eqs. (16), (29)-(31), exact sign law,
classical RK4 at dt = 1e-3 over t in [0, 10] (10,000 steps) -- from the same
random initial states, and the table gives wall time per trajectory-step,
measured in this run, best and median of the repeats, and its ratio to the
project's compiled batch and SIMD kernel and to the hand-written SIMD C of the
same precision and thread count (the limit: the same equations written by hand
in the kernel's layout, with its flags). Slow peers run on a subset (fewer
trajectories or fewer steps; the time per trajectory-step does not depend on
either) and the table says so. Each result is checked against the symbolic
model evaluated by CasADi on the same initial states and horizon.

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/run.py --quick
    python benchmarks/run.py --out results.json
    python benchmarks/run.py --peers compiled,simd,handwritten,numba --repeats 5
    python benchmarks/run.py --peers simd,simd-single,handwritten-simd --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _harness import check, log, make_probe, measure_all  # noqa: E402
from _machine import cores, format_machine, machine_info  # noqa: E402
from _problem import Problem  # noqa: E402
from _reference import SymbolicReference  # noqa: E402
from _table import format_table  # noqa: E402
from peers import (CasadiVM, CodegenBatch, ControlIOResponse, HandwrittenC, HandwrittenSimd,  # noqa: E402
                   NumbaPrange, NumpyBatch, ScipyIVP)

GROUPS = ("compiled", "simd", "simd-single", "handwritten-simd", "handwritten", "numba", "numpy", "casadi-vm",
          "scipy", "control", "casadi-vm-steps", "simd-256")
#: Groups left out unless named in --peers.
OPTIONAL = ("casadi-vm-steps", "simd-256")

#: Used for the hand-written C when the compiled batch does not report its flags.
FALLBACK_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")


def simd_flags() -> tuple:
    """The SIMD kernel's native flags on this machine (vector width included), for the hand-written SIMD C."""
    try:
        from codegen import SimdBatch

        return tuple(SimdBatch().flags)
    except Exception:  # noqa: BLE001 -- a benchmark row, not a crash: the plain native flags
        from codegen.simd import NATIVE_FLAGS

        return tuple(NATIVE_FLAGS)


def make_peers(args, n_cores: int) -> list:
    """Every row of the table, in the order printed; ``group`` selects them on the command line."""
    all_threads = [1] if n_cores == 1 else [1, n_cores]
    peers = []
    for th in all_threads:
        peers.append(("compiled", CodegenBatch(f"compiled-{th}", "compiled batch (CasADi C)", threads=th,
                                               cls_name="CompiledModel")))
    for th in all_threads:
        peers.append(("simd", CodegenBatch(f"simd-native-{th}", "SIMD kernel, native", threads=th,
                                           cls_name="SimdBatch")))
    # Not run by default: the native kernel at GCC's own preferred width on AVX-512 (256 bits), for comparison.
    for th in all_threads:
        peers.append(("simd-256", CodegenBatch(f"simd-256-{th}", "SIMD kernel, native, 256-bit vectors", threads=th,
                                               cls_name="SimdBatch", options={"vector_width": 256})))
    for th in all_threads:
        peers.append(("simd-single", CodegenBatch(f"simd-single-{th}", "SIMD kernel, native, single precision",
                                                  threads=th, cls_name="SimdBatch", precision="single")))
    for precision in ("double", "single"):
        for th in all_threads:
            label = "hand-written SIMD C" + (", single precision" if precision == "single" else "")
            peers.append(("handwritten-simd", HandwrittenSimd(f"handwritten-simd-{precision}-{th}", label,
                                                              threads=th, precision=precision)))
    for th in all_threads:
        peers.append(("simd", CodegenBatch(f"simd-portable-{th}", "SIMD kernel, portable", threads=th,
                                           cls_name="SimdBatch", options={"portable": True})))
    peers.append(("handwritten", HandwrittenC("handwritten", "hand-written C, pow(abs(x), 2/3)")))
    peers.append(("handwritten", HandwrittenC("handwritten-cbrt", "hand-written C, cbrt(x*x)",
                                              defines=("HANDWRITTEN_CBRT",))))
    for th in all_threads:
        peers.append(("numba", NumbaPrange(f"numba-{th}", "numba prange", threads=th)))
    peers.append(("numpy", NumpyBatch("numpy", "numpy, vectorised over the batch", max_steps=args.numpy_steps)))
    for th in all_threads:
        peers.append(("casadi-vm", CasadiVM(f"casadi-vm-{th}", "CasADi VM, fold + map", threads=th,
                                            max_traj=args.vm_traj)))
    # Not run by default: the slower way to drive the VM, for comparison (--peers casadi-vm-steps).
    peers.append(("casadi-vm-steps", CasadiVM("casadi-vm-steps", "CasADi VM, step.map(N) per step from Python",
                                              threads=1, max_traj=args.vm_traj, per_step=True)))
    peers.append(("scipy", ScipyIVP("scipy", "scipy solve_ivp RK45, boundary layer", switch="boundary",
                                    max_traj=args.ivp_traj, max_steps=args.ivp_steps)))
    peers.append(("control", ControlIOResponse("control", "python-control input_output_response, boundary layer",
                                               switch="boundary", max_traj=args.ivp_traj,
                                               max_steps=args.ivp_steps)))
    return peers


def select(peers, spec: str | None, skip: str | None) -> list:
    def matches(group, peer, names):
        return any(n in (group, peer.key) for n in names)

    names = [s.strip() for s in spec.split(",") if s.strip()] if spec else None
    skips = [s.strip() for s in skip.split(",") if s.strip()] if skip else []
    known = set(GROUPS) | {p.key for _, p in peers}
    for n in (names or []) + skips:
        if n not in known:
            raise SystemExit(f"unknown peer {n!r}; known: {', '.join(sorted(known))}")
    return [p for g, p in peers if (matches(g, p, names) if names else g not in OPTIONAL)
            and not matches(g, p, skips)]


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="benchmarks/run.py",
        description="ns per trajectory-step of the paper's closed loop (exact sign law, RK4, dt = 1e-3): "
                    "the compiled batch and the SIMD kernel against hand-written C, numba, numpy, CasADi's "
                    "VM, scipy and python-control, all measured in the same run.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="trajectories (random initial states)")
    ap.add_argument("--steps", type=int, default=10_000, help="RK4 steps (t_final = steps * dt)")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--box", type=float, nargs=2, default=(-3.0, 3.0), metavar=("LO", "HI"),
                    help="x1(0), x2(0) uniform in [LO, HI]")
    ap.add_argument("--seed", type=int, default=20240601, help="seed of the initial states")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per peer (best and median reported)")
    ap.add_argument("--peers", help=f"comma-separated groups or keys to run (groups: {', '.join(GROUPS)}; "
                                    f"None: all but {', '.join(OPTIONAL)})")
    ap.add_argument("--skip", help="comma-separated groups or keys to leave out")
    ap.add_argument("--vm-traj", type=int, default=100, help="trajectories for CasADi's VM (subset)")
    ap.add_argument("--numpy-steps", type=int, default=500, help="steps for the numpy loop (subset)")
    ap.add_argument("--ivp-traj", type=int, default=10, help="trajectories for scipy and python-control")
    ap.add_argument("--ivp-steps", type=int, default=None, help="steps for scipy and python-control "
                                                                "(None: all)")
    ap.add_argument("--check-traj", type=int, default=None,
                    help="trajectories compared with the symbolic reference (None: --vm-traj)")
    ap.add_argument("--rho", type=float, default=0.01, help="boundary-layer width of the scipy/control peers")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run in seconds: 500 trajectories x 500 steps, small subsets, 2 repeats")
    ap.add_argument("--out", type=Path, help="write every measurement as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        given = {a.split("=")[0] for a in (argv if argv is not None else sys.argv[1:]) if a.startswith("--")}
        quick = {"n": 500, "steps": 500, "repeats": 2, "vm_traj": 10, "numpy_steps": 100, "ivp_traj": 2}
        for k, v in quick.items():
            if "--" + k.replace("_", "-") not in given:
                setattr(args, k, v)
    for name in ("n", "steps", "repeats", "vm_traj", "numpy_steps", "ivp_traj"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not args.dt > 0:
        ap.error(f"--dt must be > 0, got {args.dt}")
    if not args.box[0] < args.box[1]:
        ap.error(f"--box LO must be < HI, got {args.box[0]} {args.box[1]}")
    args.check_traj = args.check_traj or args.vm_traj
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    n_cores = cores()
    t_start = time.perf_counter()
    machine = machine_info()
    problem = Problem(n_traj=args.n, n_steps=args.steps, dt=args.dt, box=tuple(args.box), seed=args.seed,
                      rho=args.rho)
    peers = select(make_peers(args, n_cores), args.peers, args.skip)
    log(f"{len(peers)} peers, {args.n:,} trajectories x {args.steps:,} steps, {args.repeats} repeats")

    reference = SymbolicReference(problem, threads=n_cores)

    def same_flags(peer, rows):
        # The hand-written C gets the compiled batch's flags, the hand-written SIMD C the SIMD kernel's (vector
        # width included): the comparison is of the code, not the compiler.
        if isinstance(peer, HandwrittenC):
            comp = next((r for r in rows if r["key"].startswith("compiled") and r["status"] == "ok"), None)
            peer.cflags = tuple(comp["flags"].split()) if comp and comp["flags"] else FALLBACK_CFLAGS
        elif isinstance(peer, HandwrittenSimd):
            simd = next((r for r in rows if r["key"].startswith("simd-native") and r["status"] == "ok"), None)
            peer.cflags = tuple(simd["flags"].split()) if simd and simd["flags"] else simd_flags()

    probe = make_probe(problem)
    rows = measure_all(peers, problem, args.repeats, before_setup=same_flags, probe=probe)
    for r in rows:
        if r["status"] == "ok" and r["key"].startswith("casadi-vm"):
            reference.offer("sign", r["n_steps"], r["_result"].xa_final)
    log("checking agreement ...")
    check(rows, problem, reference, args.check_traj)

    by_key = {r["key"]: r for r in rows}
    baselines = {}
    for key, title in ((f"compiled-{n_cores}", f"compiled ({n_cores} thr)"),
                       (f"simd-native-{n_cores}", f"SIMD native ({n_cores} thr)")):
        r = by_key.get(key)
        if r is not None and r["status"] == "ok":
            baselines[title] = r["ns_best"]
    if not baselines and by_key.get("handwritten", {}).get("status") == "ok":
        baselines["hand-written C"] = by_key["handwritten"]["ns_best"]

    def limit(row):
        # the hand-written SIMD row of the row's precision and thread count (one-thread peers: one thread)
        r = by_key.get(f"handwritten-simd-{row.get('precision', 'double')}-{row['threads']}")
        return r["ns_best"] if r is not None and r["status"] == "ok" else None

    per_row = ("hand-written SIMD (same precision, threads)", limit) if any(
        r["key"].startswith("handwritten-simd") and r["status"] == "ok" for r in rows) else None

    try:
        machine["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        pass
    out = []
    out.append(f"Paper's closed loop (HPS Eq. 50 + disturbance, AFTC Eqs. 16, 29-31, exact sign law), RK4, "
               f"dt = {args.dt:g}, {args.steps:,} steps (t in [0, {problem.t_final(args.steps):g}]), "
               f"{args.n:,} initial states uniform in [{args.box[0]:g}, {args.box[1]:g}]^2 (seed {args.seed}); "
               f"time per trajectory-step, best and median of {args.repeats} runs.")
    out.append("")
    out.append(format_machine(machine) + f"; {machine.get('load_average_end', ['?'])[0]} at end")
    out.append("")
    out.append(format_table(rows, baselines, per_row))
    out.append("")
    out.append("Ratios: the row's best time over the named row's best time (> 1: slower); the hand-written SIMD "
               "column divides by the hand-written SIMD C row of the same precision and thread count.")
    out.append(f"Agreement: final x and b_hat of the first min(N, {args.check_traj}) trajectories against the "
               "symbolic RK4 step evaluated by CasADi's VM on the same initial states and steps (sign law: "
               "dx absolute, db/b relative, tolerance 1e-12; single precision: the same at 1e-3, the settle "
               "tolerance, as float and double chatter differently at the origin; boundary layer: both absolute, "
               "1e-5); 'settled' "
               f"counts ||x_final|| < {problem.settle_tol:g}. Full-size rows are also compared with the "
               "compiled batch over all trajectories.")
    out.append(f"CasADi VM: the SX RK4 step folded over the time grid (one call, final state only) and mapped "
               f"over the trajectories ('thread' map for > 1 thread). scipy / python-control integrate the "
               f"boundary layer s/(|s|+rho), rho = {args.rho:g} (adaptive solvers cannot follow the sign law); "
               "their time per trajectory-step is the run's time over trajectories x the fixed grid's steps.")
    flagged = [r for r in rows if r.get("flags")]
    if flagged:
        out.append("")
        out.append("Flags / build of each entry:")
        for r in flagged:
            out.append(f"  {r['key']}: {r['flags']}")
    notes = [f"  {r['key']}: {r['note']}" for r in rows if r.get("note")]
    notes += [f"  {r['key']}: {r['info']['rhs_evaluations_per_trajectory']:.0f} right-hand-side evaluations per "
              "trajectory" for r in rows
              if r["status"] == "ok" and r.get("info", {}).get("rhs_evaluations_per_trajectory")]
    probes = [v for r in rows for v in r.get("probe_ns", [])]
    if probes:
        notes.append(f"  speed probe (hand-written C, 200 x 500 steps, 1 thread, timed before every run): "
                     f"{min(probes):.0f} to {max(probes):.0f} ns per trajectory-step, so the machine's speed "
                     f"varied by {max(probes) / min(probes):.2f}x during the run (per-run values in --out)")
    if notes:
        out += ["", "Notes:", *notes]
    out.append("")
    out.append(f"total benchmark wall time {time.perf_counter() - t_start:.1f} s")
    text = "\n".join(out)
    print(text)

    if args.out:
        payload = {"machine": machine, "options": {k: (list(v) if isinstance(v, tuple) else v)
                                                   for k, v in vars(args).items() if k != "out"},
                   "baselines_ns": baselines,
                   "rows": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows],
                   "table": text}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(payload, indent=2, default=str) + "\n")
        log(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
