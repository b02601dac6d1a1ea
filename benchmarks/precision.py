#!/usr/bin/env python3
"""Single against double precision of the SIMD kernel: the speed-up, and what the statistics lose.

Both kernels (``codegen.SimdBatch(precision="double")`` and ``"single"``) run
the paper's closed loop (exact sign law, RK4) from the same initial states,
uniform in the box with a fixed seed; the timings are taken in rounds (every
kernel and thread count once a round), the whole ``.batch`` call each. Then
the statistics of the two runs are compared trajectory by trajectory: the
settled / not-settled verdict (``||x|| < 1e-3`` from some time to the end),
the settle times, the final estimates ``b_hat`` and the final ``||x||``.

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/precision.py
    python benchmarks/precision.py --t-final 3        # a horizon many trajectories are still settling at
    python benchmarks/precision.py --quick
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _harness import make_probe  # noqa: E402
from _machine import cores, format_machine, machine_info  # noqa: E402
from _problem import Problem  # noqa: E402


def _int_list(text: str) -> list:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"expected integers >= 1, got {text!r}")
    return vals


def _q(v, q):
    return float(np.quantile(v, q)) if v.size else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/precision.py",
                                 description="the SIMD kernel in single against double precision: speed and statistics",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="trajectories")
    ap.add_argument("--t-final", type=float, default=10.0, help="horizon")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--box", type=float, nargs=2, default=(-3.0, 3.0), metavar=("LO", "HI"), help="initial box")
    ap.add_argument("--seed", type=int, default=20240601, help="seed of the initial states")
    ap.add_argument("--threads", type=_int_list, default=None, help="thread counts (None: 1 and all cores)")
    ap.add_argument("--repeats", type=int, default=3, help="timed rounds")
    ap.add_argument("--quick", action="store_true", help="smoke run: 1,000 trajectories x 1 s, 1 round")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.t_final, args.repeats = 1000, 1.0, 1
    if args.threads is None:
        args.threads = sorted({1, cores()})
    for name in ("n", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    from codegen import SimdBatch

    machine = machine_info()
    steps = int(round(args.t_final / args.dt))
    problem = Problem(n_traj=args.n, n_steps=steps, dt=args.dt, box=tuple(args.box), seed=args.seed)
    x0 = problem.x0
    kernels = {p: SimdBatch(problem.cl, precision=p) for p in ("double", "single")}
    probe = make_probe(problem)
    times = {(p, th): [] for p in kernels for th in args.threads}
    probes = []
    results = {}
    t_start = time.perf_counter()
    for rnd in range(args.repeats):
        for (p, th), runs in times.items():
            if probe is not None:
                probes.append(probe())
            t0 = time.perf_counter()
            results[p] = kernels[p].batch(x0, t_final=args.t_final, dt=args.dt, threads=th, progress=False)
            runs.append(time.perf_counter() - t0)
            print(f"  round {rnd + 1}: {p} {th} thread(s): {1e9 * runs[-1] / (args.n * steps):.2f} ns",
                  file=sys.stderr, flush=True)
    d, s = results["double"], results["single"]

    lines = [f"The SIMD kernel in single against double precision: the paper's closed loop (exact sign law), RK4, "
             f"dt = {args.dt:g}, {steps:,} steps, {args.n:,} initial states uniform in [{args.box[0]:g}, "
             f"{args.box[1]:g}]^2 (seed {args.seed}); the whole .batch call, best and median of {args.repeats} "
             "rounds.", "", format_machine(machine), "",
             "| precision | threads | best ns per traj-step | median ns | double / single (best) |", "|---|---|---|---|---|"]
    speed = {}
    for (p, th), runs in times.items():
        ns = [1e9 * r / (args.n * steps) for r in runs]
        speed[(p, th)] = min(ns)
    for (p, th), runs in times.items():
        ns = [1e9 * r / (args.n * steps) for r in runs]
        ratio = f"{speed[('double', th)] / speed[(p, th)]:.2f}x" if p == "single" else "-"
        lines.append(f"| {p} | {th} | {min(ns):.2f} | {statistics.median(ns):.2f} | {ratio} |")
    if probes:
        lines += ["", f"Speed probe (hand-written C, 200 x 500 steps, 1 thread) before every run: {min(probes):.0f} "
                      f"to {max(probes):.0f} ns per trajectory-step ({max(probes) / min(probes):.2f}x)."]
    lines.append("Flags: " + " ".join(kernels["double"].flags) + f"; {kernels['double'].vector.describe()}")

    ok_d, ok_s = d.settled, s.settled
    both = ok_d & ok_s
    dts = s.settle_time[both] - d.settle_time[both]
    adts = np.abs(dts)
    b_rel = np.abs(s.b_hat_final - d.b_hat_final) / np.abs(d.b_hat_final)
    nd, ns_ = np.linalg.norm(d.x_final, axis=1), np.linalg.norm(s.x_final, axis=1)
    flipped = np.nonzero(ok_d != ok_s)[0]
    lines += ["", "Statistics, trajectory by trajectory (single against double, the same initial states):", "",
              "| quantity | double | single | difference |", "|---|---|---|---|",
              f"| settled (of {args.n:,}) | {int(ok_d.sum()):,} | {int(ok_s.sum()):,} | verdict changed for "
              f"{flipped.size:,} |",
              f"| settle time: mean / median / max (s) | {np.mean(d.settle_time[ok_d]):.4f} / "
              f"{np.median(d.settle_time[ok_d]):.3f} / {np.max(d.settle_time[ok_d], initial=0):.3f} | "
              f"{np.mean(s.settle_time[ok_s]):.4f} / {np.median(s.settle_time[ok_s]):.3f} / "
              f"{np.max(s.settle_time[ok_s], initial=0):.3f} | equal for {int(np.sum(dts == 0)):,} of "
              f"{int(both.sum()):,}; |diff| 99th percentile {_q(adts, 0.99):.3f} s, max {np.max(adts, initial=0):.3f} s |",
              f"| b0_hat(T): mean | {np.mean(d.b_hat_final[:, 0]):.6f} | {np.mean(s.b_hat_final[:, 0]):.6f} | "
              f"relative: median {np.median(b_rel[:, 0]):.1e}, max {np.max(b_rel[:, 0]):.1e} |",
              f"| b1_hat(T): mean | {np.mean(d.b_hat_final[:, 1]):.6f} | {np.mean(s.b_hat_final[:, 1]):.6f} | "
              f"relative: median {np.median(b_rel[:, 1]):.1e}, max {np.max(b_rel[:, 1]):.1e} |",
              f"| ||x(T)||: median / max | {np.median(nd):.2e} / {np.max(nd):.2e} | {np.median(ns_):.2e} / "
              f"{np.max(ns_):.2e} | max |x_single(T) - x_double(T)| {np.max(np.abs(s.x_final - d.x_final)):.1e} |"]
    if flipped.size:
        lines.append("")
        lines.append(f"Changed verdicts: final ||x|| of the double run between {nd[flipped].min():.3e} and "
                     f"{nd[flipped].max():.3e} (tolerance {problem.settle_tol:g}); "
                     f"{int(np.sum((nd > 0.5e-3) & (nd < 2e-3))):,} trajectories end within a factor 2 of it.")
    lines += ["", f"total wall time {time.perf_counter() - t_start:.1f} s"]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "options": {k: str(v) for k, v in vars(args).items()},
                                        "runs_s": {f"{p}-{th}": v for (p, th), v in times.items()},
                                        "probe_ns": probes, "table": text}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
