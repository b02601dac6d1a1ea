#!/usr/bin/env python3
"""Wall time of the ``aftc batch`` command, start-up included, against the hand-written SIMD C's loop.

Runs ``aftc batch --n N --seed S --box LO HI --t-final T --dt DT --out FILE``
as a fresh process each time (as a user would), measures the wall time from
launch to exit, and prints best and median, with the command's own throughput
line. In the same rounds it times the hand-written SIMD C
(``peers/handwritten_simd.c``, the kernel's flags and thread count, the same
initial states and precision) in this process -- the loop alone, no start-up --
and gives the ratio of the two: what the command costs over the limit. Also
times ``aftc --help`` alone: the interpreter and import start-up.

The children run with Python's bytecode cache, as an installed package has
it (an inherited ``PYTHONDONTWRITEBYTECODE`` is dropped: without the cache
every run compiles the toolkit's modules again).

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/cli_wall.py
    python benchmarks/cli_wall.py --n 10000 --repeats 10 --threads 2
    python benchmarks/cli_wall.py --precision single
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from _machine import cores, format_machine, machine_info  # noqa: E402
from _problem import Problem  # noqa: E402
from peers import HandwrittenSimd, Unavailable  # noqa: E402


def aftc_command() -> list:
    """The ``aftc`` console script beside this interpreter, else on PATH, else ``python -m codegen``."""
    beside = Path(sys.executable).with_name("aftc")
    if beside.exists():
        return [str(beside)]
    found = shutil.which("aftc")
    if found:
        return [found]
    return [sys.executable, "-m", "codegen"]


def timed(cmd: list, env: dict) -> tuple:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    return time.perf_counter() - t0, proc


def _limit(args):
    """``(work, description)``: the hand-written SIMD C over the command's problem, or ``(None, why not)``."""
    try:
        from codegen import SimdBatch

        flags = tuple(SimdBatch(precision=args.precision).flags)
    except Exception as exc:  # noqa: BLE001 -- reported, not fatal
        return None, f"not run: the SIMD kernel's flags are unknown ({type(exc).__name__}: {exc})"
    steps = int(round(args.t_final / args.dt))
    problem = Problem(n_traj=args.n, n_steps=steps, dt=args.dt, box=tuple(args.box), seed=args.seed)
    # the command's own initial states: numpy's uniform over the box with its seed
    problem.x0 = __import__("numpy").random.default_rng(args.seed).uniform(args.box[0], args.box[1], (args.n, 2))
    threads = args.threads or cores()
    peer = HandwrittenSimd("handwritten-simd", "hand-written SIMD C", threads=threads, precision=args.precision,
                           cflags=flags)
    try:
        peer.setup(problem)
    except Unavailable as exc:
        return None, f"not run: {exc}"
    return peer.bind(problem, problem.x0, steps), (f"{args.precision} precision, {threads} thread(s), "
                                                   f"{' '.join(peer.flags.split())}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/cli_wall.py",
                                 description="wall time of `aftc batch`, start-up included",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="trajectories")
    ap.add_argument("--t-final", type=float, default=10.0, help="horizon")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--seed", type=int, default=1, help="seed of the initial states")
    ap.add_argument("--box", type=float, nargs=2, default=(-3.0, 3.0), metavar=("LO", "HI"), help="initial box")
    ap.add_argument("--threads", type=int, default=None, help="--threads for aftc batch (None: its default)")
    ap.add_argument("--repeats", type=int, default=5, help="runs (the first may build the library)")
    ap.add_argument("--progress", action="store_true", help="let aftc batch draw its progress bar "
                                                             "(default: --no-progress)")
    ap.add_argument("--precision", choices=("double", "single"), default="double",
                    help="--precision of aftc batch and of the hand-written SIMD C")
    ap.add_argument("--no-limit", action="store_true", help="do not time the hand-written SIMD C")
    ap.add_argument("--extra", default="", help="more arguments for aftc batch, as one string (--extra=\"...\")")
    ap.add_argument("--quick", action="store_true", help="smoke run: 1,000 trajectories x 1 s, 2 runs")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.t_final, args.repeats = 1000, 1.0, 2
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")

    base = aftc_command()
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", str(HERE.parent))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    probe = subprocess.run(base + ["batch", "--help"], capture_output=True, text=True, env=env, check=False)
    machine = machine_info()
    if probe.returncode != 0:
        print(f"`aftc batch` is not available here (exit {probe.returncode}): "
              f"{(probe.stderr or probe.stdout).strip().splitlines()[-1:]}")
        return 0

    with tempfile.TemporaryDirectory() as tmp:
        out_file = Path(tmp) / "batch.npz"
        cmd = base + ["batch", "--n", str(args.n), "--seed", str(args.seed), "--box", str(args.box[0]),
                      str(args.box[1]), "--t-final", repr(args.t_final), "--dt", repr(args.dt),
                      "--out", str(out_file)]
        if args.threads:
            cmd += ["--threads", str(args.threads)]
        if not args.progress:
            cmd.append("--no-progress")
        if args.precision != "double":
            cmd += ["--precision", args.precision]
        cmd += args.extra.split()
        # Warm the build cache first so that every timed run is a user's second and later runs.
        warm_s, proc = timed(cmd, env)
        if proc.returncode != 0:
            print(f"aftc batch failed (exit {proc.returncode}):\n{proc.stderr}")
            return 0
        limit, limit_note = None, ""
        if not args.no_limit:
            limit, limit_note = _limit(args)
        runs, loops, last = [], [], proc
        for _ in range(args.repeats):
            wall, last = timed(cmd, env)
            runs.append(wall)
            if limit is not None:
                t0 = time.perf_counter()
                limit()
                loops.append(time.perf_counter() - t0)
        help_runs = [timed(base + ["--help"], env)[0] for _ in range(args.repeats)]

    # Shown as a user types it: no machine paths.
    shown = " ".join(["aftc" if base[-1] != "codegen" else "python -m codegen"] +
                     ["OUT.npz" if c == str(out_file) else c for c in cmd[len(base):]])
    lines = [f"`{shown}`", "", format_machine(machine), "",
             f"first run (may build and cache the library): {warm_s:.3f} s",
             f"wall time of {args.repeats} further runs: best {min(runs):.3f} s, median {statistics.median(runs):.3f} s",
             f"start-up alone (`aftc --help`): best {min(help_runs):.3f} s, median {statistics.median(help_runs):.3f} s"]
    if loops:
        lines += [f"hand-written SIMD C, the loop alone ({limit_note}), in the same rounds: best {min(loops):.3f} s, "
                  f"median {statistics.median(loops):.3f} s",
                  f"aftc batch / hand-written loop: {min(runs) / min(loops):.2f}x (best over best), "
                  f"{statistics.median(runs) / statistics.median(loops):.2f}x (median over median)"]
    elif limit_note:
        lines.append(f"hand-written SIMD C: {limit_note}")
    lines += ["", "last run's own report:",
              *("  " + ln.replace(str(out_file), "OUT.npz") for ln in last.stdout.strip().splitlines())]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "command": shown, "first_s": warm_s, "runs_s": runs,
                                        "help_runs_s": help_runs, "limit_runs_s": loops, "limit": limit_note,
                                        "stdout": last.stdout, "table": text},
                                       indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
