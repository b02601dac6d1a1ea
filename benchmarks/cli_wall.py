#!/usr/bin/env python3
"""Wall time of the ``aftc batch`` command, start-up included, over several runs.

Runs ``aftc batch --n N --seed S --box LO HI --t-final T --dt DT --out FILE``
as a fresh process each time (as a user would), measures the wall time from
launch to exit, and prints best and median, with the command's own throughput
line. Also times ``aftc --help`` alone: the interpreter and import start-up.

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/cli_wall.py
    python benchmarks/cli_wall.py --n 10000 --repeats 10 --threads 2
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

from _machine import format_machine, machine_info  # noqa: E402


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
    ap.add_argument("--extra", default="", help="more arguments for aftc batch, as one string (--extra=\"...\")")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")

    base = aftc_command()
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", str(HERE.parent))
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
        cmd += args.extra.split()
        # Warm the build cache first so that every timed run is a user's second and later runs.
        warm_s, proc = timed(cmd, env)
        if proc.returncode != 0:
            print(f"aftc batch failed (exit {proc.returncode}):\n{proc.stderr}")
            return 0
        runs, last = [], proc
        for _ in range(args.repeats):
            wall, last = timed(cmd, env)
            runs.append(wall)
        help_runs = [timed(base + ["--help"], env)[0] for _ in range(args.repeats)]

    # Shown as a user types it: no machine paths.
    shown = " ".join(["aftc" if base[-1] != "codegen" else "python -m codegen"] +
                     ["OUT.npz" if c == str(out_file) else c for c in cmd[len(base):]])
    lines = [f"`{shown}`", "", format_machine(machine), "",
             f"first run (may build and cache the library): {warm_s:.3f} s",
             f"wall time of {args.repeats} further runs: best {min(runs):.3f} s, median {statistics.median(runs):.3f} s",
             f"start-up alone (`aftc --help`): best {min(help_runs):.3f} s, median {statistics.median(help_runs):.3f} s",
             "", "last run's own report:", *("  " + ln.replace(str(out_file), "OUT.npz") for ln in last.stdout.strip().splitlines())]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "command": shown, "first_s": warm_s, "runs_s": runs,
                                        "help_runs_s": help_runs, "stdout": last.stdout, "table": text},
                                       indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
