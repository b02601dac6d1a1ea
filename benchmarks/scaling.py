#!/usr/bin/env python3
"""How a batch back end scales with the batch size and with threads, in double and single precision.

Runs the paper's closed loop (exact sign law, RK4, dt = 1e-3) for each batch
size, thread count and precision and prints the time per trajectory-step,
best and median of the repeats. Large batches run fewer steps so that each
measurement stays near ``--max-work`` trajectory-steps (the time per
trajectory-step does not depend on the number of steps; it does depend on the
batch size through the memory the states occupy, which is what this
measures).

For the SIMD kernel every point is also run on the hand-written SIMD C of the
same precision (``peers/handwritten_simd.c``, built with the kernel's flags),
and the table gives the kernel's ratio to it, measured in the same rounds.

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/scaling.py
    python benchmarks/scaling.py --sizes 100,10000,1000000 --threads 1,2 --precisions double --repeats 5
    python benchmarks/scaling.py --backend compiled --quick
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _machine import cores, format_machine, machine_info  # noqa: E402
from _problem import Problem  # noqa: E402
from _harness import make_probe  # noqa: E402
from peers import CodegenBatch, HandwrittenC, HandwrittenSimd, Unavailable  # noqa: E402

#: back end -> (make the peer for (threads, precision), precisions it has)
BACKENDS = {
    "simd-native": (lambda th, pr: CodegenBatch(f"simd-native-{pr}-{th}", "SIMD kernel, native", threads=th,
                                                cls_name="SimdBatch", precision=pr), ("double", "single")),
    "simd-portable": (lambda th, pr: CodegenBatch(f"simd-portable-{pr}-{th}", "SIMD kernel, portable", threads=th,
                                                  cls_name="SimdBatch", options={"portable": True}, precision=pr),
                      ("double", "single")),
    "compiled": (lambda th, pr: CodegenBatch(f"compiled-{th}", "compiled batch (CasADi C)", threads=th,
                                             cls_name="CompiledModel"), ("double",)),
    # One thread only: it runs one trajectory after another.
    "handwritten": (lambda th, pr: HandwrittenC("handwritten", "hand-written C", threads=1,
                                                cflags=("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")),
                    ("double",)),
}


def _int_list(text: str) -> list:
    try:
        vals = [int(float(v)) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"expected integers >= 1, got {text!r}")
    return vals


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="benchmarks/scaling.py",
        description="ns per trajectory-step of a batch back end against batch size and threads "
                    "(the paper's closed loop, exact sign law, RK4).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--backend", choices=sorted(BACKENDS), default="simd-native", help="what to measure")
    ap.add_argument("--sizes", type=_int_list, default=[100, 1_000, 10_000, 100_000, 1_000_000],
                    help="batch sizes, comma-separated")
    ap.add_argument("--threads", type=_int_list, default=None, help="thread counts, comma-separated "
                                                                    "(None: 1 and all cores)")
    ap.add_argument("--precisions", default="double,single",
                    help="comma-separated precisions (the SIMD back ends; the others are double only)")
    ap.add_argument("--no-limit", action="store_true",
                    help="leave out the hand-written SIMD C rows (default: one beside every SIMD kernel point)")
    ap.add_argument("--steps", type=int, default=10_000, help="RK4 steps at most")
    ap.add_argument("--min-steps", type=int, default=500, help="RK4 steps at least")
    ap.add_argument("--max-work", type=float, default=3e8,
                    help="trajectory-steps per measurement; larger batches run fewer steps")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--seed", type=int, default=20240601, help="seed of the initial states (box [-3, 3]^2)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per point")
    ap.add_argument("--quick", action="store_true", help="smoke run: sizes 100,1000,10000, 200 steps, 1 repeat")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes, args.steps, args.min_steps, args.repeats = [100, 1_000, 10_000], 200, 200, 1
    if args.threads is None:
        args.threads = sorted({1, cores()})
    args.precisions = [p.strip() for p in args.precisions.split(",") if p.strip()]
    bad = [p for p in args.precisions if p not in ("double", "single")]
    if bad or not args.precisions:
        ap.error(f"--precisions takes double and/or single, got {','.join(bad) or 'nothing'}")
    for name in ("steps", "min_steps", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    machine = machine_info()
    problem = Problem(n_traj=max(args.sizes), n_steps=args.steps, dt=args.dt, seed=args.seed)
    rows = []
    t_start = time.perf_counter()
    make, have = BACKENDS[args.backend]
    precisions = [p for p in args.precisions if p in have] or ["double"]
    limit = args.backend.startswith("simd") and not args.no_limit
    seen = set()
    points = []  # (row, work)
    for pr in precisions:
        for th in args.threads:
            peers = [("kernel", make(th, pr))]
            if limit:
                peers.append(("limit", HandwrittenSimd(f"handwritten-simd-{pr}-{th}", "hand-written SIMD C",
                                                       threads=th, precision=pr)))
            if (pr, peers[0][1].threads) in seen:  # a back end without threads
                continue
            seen.add((pr, peers[0][1].threads))
            for role, peer in peers:
                try:
                    if role == "limit":
                        peer.cflags = tuple(peers[0][1].flags.split())   # the kernel's flags, vector width too
                    peer.setup(problem)
                except Unavailable as exc:
                    rows.append({"role": role, "precision": pr, "threads": th, "status": str(exc)})
                    print(f"{role} {pr} threads {th}: {exc}", file=sys.stderr)
                    continue
                for n in args.sizes:
                    steps = int(min(args.steps, max(args.min_steps, args.max_work // n)))
                    row = {"role": role, "n_traj": n, "n_steps": steps, "threads": peer.threads, "precision": pr,
                           "status": "ok", "runs_s": [], "probe_ns": [], "flags": peer.flags}
                    points.append((row, peer.bind(problem, problem.x0[:n], steps)))
                    rows.append(row)
    # In rounds, every point once a round, so that a slow spell of the shared
    # machine does not fall on all runs of one point.
    probe = make_probe(problem)
    for rnd in range(args.repeats):
        for row, work in points:
            if probe is not None:
                row["probe_ns"].append(probe())
            t0 = time.perf_counter()
            work()
            row["runs_s"].append(time.perf_counter() - t0)
            print(f"  round {rnd + 1}: {row['role']:6s} {row['precision']} n={row['n_traj']:>9,} "
                  f"threads={row['threads']} steps={row['n_steps']:>6,}: "
                  f"{1e9 * row['runs_s'][-1] / (row['n_traj'] * row['n_steps']):.2f} ns", file=sys.stderr, flush=True)
    for row, _ in points:
        scale = 1e9 / (row["n_traj"] * row["n_steps"])
        row["ns_best"] = min(row["runs_s"]) * scale
        row["ns_median"] = statistics.median(row["runs_s"]) * scale

    ok = [r for r in rows if r["status"] == "ok"]
    kernel = {(r["precision"], r["threads"], r["n_traj"]): r for r in ok if r["role"] == "kernel"}
    hand = {(r["precision"], r["threads"], r["n_traj"]): r for r in ok if r["role"] == "limit"}
    lines = [f"Scaling of {args.backend}: the paper's closed loop, exact sign law, RK4, dt = {args.dt:g}; "
             f"best and median of {args.repeats} runs" + ("; beside each point the hand-written SIMD C of the same "
                                                          "precision, threads and flags, in the same rounds" if limit
                                                          else "") + ".", "", format_machine(machine), "",
             "| trajectories | steps | precision | threads | best ns per traj-step | median ns "
             + ("| hand-written SIMD best ns | / hand-written " if limit else "")
             + "| speed-up over 1 thread | double / single | trajectories per second (10 s horizon) |",
             "|---|---|---|---|---|---|" + ("---|---|" if limit else "") + "---|---|---|"]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"| - | - | {r['precision']} | {r['threads']} | {r['role']}: {r['status']} | - |"
                         + (" - | - |" if limit else "") + " - | - | - |")
            continue
        if r["role"] != "kernel":
            continue
        key = (r["precision"], r["threads"], r["n_traj"])
        one = kernel.get((r["precision"], 1, r["n_traj"]))
        speed_txt = f"{one['ns_best'] / r['ns_best']:.2f}x" if one else "-"
        dbl = kernel.get(("double", r["threads"], r["n_traj"]))
        ds = f"{dbl['ns_best'] / r['ns_best']:.2f}x" if dbl and r["precision"] == "single" else "-"
        per_s = 1e9 / (r["ns_best"] * round(10.0 / args.dt))
        h = hand.get(key)
        hw = (f"| {h['ns_best']:.2f} | {r['ns_best'] / h['ns_best']:.2f}x " if h else "| - | - ") if limit else ""
        lines.append(f"| {r['n_traj']:,} | {r['n_steps']:,} | {r['precision']} | {r['threads']} | {r['ns_best']:.2f} | "
                     f"{r['ns_median']:.2f} {hw}| {speed_txt} | {ds} | {per_s:,.0f} |")
    probes = [v for r in rows for v in r.get("probe_ns", [])]
    if probes:
        lines += ["", f"Speed probe (hand-written C, 200 x 500 steps, 1 thread) before every run: {min(probes):.0f} to "
                      f"{max(probes):.0f} ns per trajectory-step ({max(probes) / min(probes):.2f}x)."]
    flags = sorted({r["flags"] for r in rows if r.get("flags")})
    if flags:
        lines += ["", "Flags: " + "; ".join(flags)]
    lines += ["", f"total wall time {time.perf_counter() - t_start:.1f} s"]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "options": {k: str(v) if isinstance(v, Path) else v
                                                                         for k, v in vars(args).items()},
                                        "rows": rows, "table": text}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
