#!/usr/bin/env python3
"""Where CasADi's generated code loses time: the RK4 step one improvement at a time.

All rows run the paper's closed loop (exact sign law, RK4, dt = 1e-3) over the
same initial states, on the same number of threads, compiled with the same
flags, and are checked against the symbolic model:

1. CasADi's C of the symbolic RK4 step as generated, called once per
   trajectory and step by a plain C loop (``peers/casadi_driver.c``);
2. + its helpers (``casadi_sq``, ``casadi_sign``, ...) made ``static``: in a
   ``-fPIC`` library they are otherwise called through the PLT, not inlined;
3. + ``casadi.cse`` on the graph: the symbolic layer builds the surface term
   of Eq. (16) twice (for the control and for ``z'``), and ``sin(x1)`` twice;
4. + ``pow(|x|, 2/3)`` rewritten as a cube root;
5. the project's compiled batch: all of the above plus the state-free part of
   the step (``h cos(w t)``, the disturbance's time functions) computed once
   per step for a block of trajectories instead of per trajectory;
6. the hand-written C loop of the same equations, with ``pow`` and with ``cbrt``.

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/ablation.py
    python benchmarks/ablation.py --n 2000 --repeats 5 --threads 2
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _harness import check, make_probe, measure_all  # noqa: E402
from _machine import format_machine, machine_info  # noqa: E402
from _problem import Problem  # noqa: E402
from _reference import SymbolicReference  # noqa: E402
from _table import format_table  # noqa: E402
from peers import CasadiC, CodegenBatch, HandwrittenC  # noqa: E402

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-fopenmp")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/ablation.py",
                                 description="CasADi's generated RK4 step one improvement at a time, against the "
                                             "compiled batch and hand-written C (same flags, same threads)",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--n", type=int, default=2_000, help="trajectories")
    ap.add_argument("--steps", type=int, default=10_000, help="RK4 steps")
    ap.add_argument("--threads", type=int, default=1, help="threads for every row but the hand-written C")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per row")
    ap.add_argument("--flags", default=" ".join(CFLAGS), help="C flags of every compiled row (one string)")
    ap.add_argument("--check-traj", type=int, default=50, help="trajectories checked against the symbolic model")
    ap.add_argument("--quick", action="store_true", help="smoke run: 200 trajectories x 500 steps, 1 repeat")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.steps, args.repeats, args.check_traj = 200, 500, 1, 20
    for name in ("n", "steps", "threads", "repeats", "check_traj"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    flags = tuple(args.flags.split())
    machine = machine_info()
    problem = Problem(n_traj=args.n, n_steps=args.steps)
    th = args.threads
    peers = [
        CasadiC("casadi-c", "1. CasADi C as generated", threads=th, cflags=flags),
        CasadiC("casadi-c-static", "2. + static helpers", threads=th, passes=("static",), cflags=flags),
        CasadiC("casadi-c-cse", "3. + casadi.cse", threads=th, passes=("static", "cse"), cflags=flags),
        CasadiC("casadi-c-cbrt", "4. + cbrt for x^(2/3)", threads=th, passes=("static", "cse", "cbrt"),
                cflags=flags),
        CodegenBatch(f"compiled-{th}", "5. compiled batch (+ state-free part once per step)", threads=th,
                     cls_name="CompiledModel", options={"flags": flags}),
        HandwrittenC("handwritten", "hand-written C, pow", cflags=flags),
        HandwrittenC("handwritten-cbrt", "hand-written C, cbrt", cflags=flags, defines=("HANDWRITTEN_CBRT",)),
    ]
    t_start = time.perf_counter()
    probe = make_probe(problem)
    rows = measure_all(peers, problem, args.repeats, probe=probe)
    probes = [v for r in rows for v in r.get("probe_ns", [])]
    check(rows, problem, SymbolicReference(problem, threads=th), args.check_traj)
    base = {"1. as generated": rows[0]["ns_best"]} if rows[0]["status"] == "ok" else {}
    text = "\n".join([
        f"CasADi's generated RK4 step, one improvement at a time: {args.n:,} trajectories x {args.steps:,} steps, "
        f"exact sign law, dt = {problem.dt:g}; best and median of {args.repeats} runs.", "",
        format_machine(machine), "", format_table(rows, base), "",
        f"Flags of every row: {' '.join(flags)}; threads {th} (hand-written C: 1).",
        (f"Speed probe (hand-written C, 200 x 500 steps, 1 thread) before every run: {min(probes):.0f} to "
         f"{max(probes):.0f} ns per trajectory-step ({max(probes) / min(probes):.2f}x)." if probes else ""),
        f"total wall time {time.perf_counter() - t_start:.1f} s"])
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "options": {k: str(v) for k, v in vars(args).items()},
                                        "rows": [{k: v for k, v in r.items() if not k.startswith("_")}
                                                 for r in rows], "table": text}, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
