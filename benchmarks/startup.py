#!/usr/bin/env python3
"""Where ``aftc batch`` spends its start-up: interpreter, imports, model, kernel, the run, the file.

Every measurement is a fresh process, as a user starts the command, with
Python's bytecode cache (an inherited ``PYTHONDONTWRITEBYTECODE`` is dropped)
and with the kernel's library already built (a first run builds it and is not
counted). In rounds, each round runs once:

* ``python -c pass``, ``python -c "import numpy"``, ``... numpy, casadi``,
  ``... aftc_sym``: the floors under the command;
* ``aftc --help``: the command line itself;
* the command's own steps, replayed by this script in a child process with a
  timer around each (``--child``): the parser, the closed loop, ``SimdBatch``
  (the SX graph and the kernel's hash, finding and loading the library), the
  initial states, the kernel run, the ``.npz``; the child also reports how
  long after its launch its first line ran and the parent how long after the
  child's last line the process ended;
* the same child with the kernel's build records removed, i.e. finding the
  library the way it was found before build records (generating the C,
  probing the compiler and hashing the sources to find the cached library);
* ``aftc batch`` itself, start to exit.

One more child run under ``python -X importtime`` gives the imports by
package. ``--other-tree DIR`` times ``aftc batch`` and ``aftc --help`` of
another checkout (e.g. an older commit, ``git archive COMMIT | tar -x -C DIR``)
in the same rounds, with this interpreter and ``PYTHONPATH=DIR``.

Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/startup.py
    python benchmarks/startup.py --repeats 9 --other-tree /tmp/aftc-before
    python benchmarks/startup.py --quick
"""

from __future__ import annotations

# The child (--child) replays the command: it imports only what the command imports itself.
import json
import sys
import time

HERE = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."

PHASES = ("imports", "parser", "closed loop", "SimdBatch", "initial states", "kernel run", "save")


def _child(argv) -> int:
    """Replay ``aftc batch``'s steps with a timer around each; print them as JSON on stdout."""
    t_first = time.time()
    t = [time.perf_counter()]
    import numpy as np  # noqa: F401  (imported by the command too; counted under imports)
    from codegen.cli import build_parser
    from codegen._batch_inputs import initial_states
    from codegen.cli._batch import make_backend
    from codegen.cli._options import closed_loop_from_args
    t.append(time.perf_counter())
    args = build_parser().parse_args(argv)
    t.append(time.perf_counter())
    cl = closed_loop_from_args(args)
    t.append(time.perf_counter())
    model = make_backend("simd", cl, precision=args.precision)
    t.append(time.perf_counter())
    x0, _ = initial_states(cl, n=args.n, seed=args.seed, box=args.box)
    t.append(time.perf_counter())
    res = model.batch(x0, t_final=args.t_final, dt=args.dt, threads=args.threads, progress=False)
    t.append(time.perf_counter())
    res.save(args.out)
    t.append(time.perf_counter())
    out = {name: t[i + 1] - t[i] for i, name in enumerate(PHASES)}
    out.update(first_line_unix=t_first, last_line_unix=time.time(), from_record=bool(model.kernel.from_record),
               kernel_wall=res.info["wall_s"])
    print(json.dumps(out))
    return 0


def _run(cmd, env) -> tuple:
    import subprocess

    t0 = time.time()
    # from a neutral folder: ``python -c`` puts the working directory first on sys.path
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, cwd=env["AFTC_CACHE_DIR"])
    t1 = time.time()
    return t1 - t0, t0, t1, proc


def _import_breakdown(cmd, env) -> dict:
    """Self time of every import under ``-X importtime``, summed by top-level package."""
    import re
    import subprocess

    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, cwd=env["AFTC_CACHE_DIR"])
    totals = {}
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+\d+ \|\s*(\S+)", line)
        if m:
            top = m.group(2).split(".")[0]
            totals[top] = totals.get(top, 0.0) + int(m.group(1)) * 1e-6
    return totals


def _group(totals: dict) -> dict:
    named = ("numpy", "casadi", "aftc_sym", "codegen")
    out = {k: totals.get(k, 0.0) for k in named}
    out["other (stdlib, site)"] = sum(v for k, v in totals.items() if k not in named)
    return out


def main(argv=None) -> int:
    if (sys.argv[1:] if argv is None else argv)[:1] == ["--child"]:
        return _child((sys.argv[1:] if argv is None else argv)[1:])
    import argparse
    import os
    import re
    import shutil
    import statistics
    import tempfile
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="benchmarks/startup.py", description="where aftc batch spends its start-up",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="trajectories")
    ap.add_argument("--t-final", type=float, default=10.0, help="horizon")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--seed", type=int, default=1, help="seed of the initial states")
    ap.add_argument("--precision", choices=("double", "single"), default="double")
    ap.add_argument("--repeats", type=int, default=7, help="rounds")
    ap.add_argument("--other-tree", type=Path, default=None,
                    help="another checkout whose aftc batch / aftc --help are timed in the same rounds")
    ap.add_argument("--quick", action="store_true", help="smoke run: 1,000 trajectories x 1 s, 2 rounds")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.t_final, args.repeats = 1000, 1.0, 2
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    sys.path.insert(0, str(Path(HERE).resolve()))
    from _machine import format_machine, machine_info

    py = sys.executable
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    tmp = Path(tempfile.mkdtemp(prefix="aftc-startup-"))
    env["AFTC_CACHE_DIR"] = str(tmp / "cache")        # its own cache: the records can be removed safely
    (tmp / "cache").mkdir()
    out_file = tmp / "run.npz"
    batch_args = ["batch", "--n", str(args.n), "--seed", str(args.seed), "--t-final", repr(args.t_final), "--dt",
                  repr(args.dt), "--out", str(out_file), "--no-progress", "--precision", args.precision]
    aftc = [py, "-c", "import sys; from codegen.cli import main; sys.exit(main())"]
    child = [py, str(Path(__file__).resolve()), "--child", *batch_args]
    other_env = None
    if args.other_tree is not None:
        other_env = dict(env, PYTHONPATH=str(args.other_tree.resolve()))
        other_env["AFTC_CACHE_DIR"] = str(tmp / "cache-other")
        (tmp / "cache-other").mkdir()
    machine = machine_info()
    t_start = time.perf_counter()
    try:
        warm = _run(aftc + batch_args, env)          # builds the library and writes the record
        if warm[3].returncode != 0:
            print(f"aftc batch failed (exit {warm[3].returncode}):\n{warm[3].stderr}")
            return 0
        if other_env is not None:
            other_batch = [a for a in batch_args if a not in ("--precision", args.precision)]
            if _run(aftc + other_batch, other_env)[3].returncode != 0:
                other_env = None
        floors = {"python -c pass": "pass", "import numpy": "import numpy",
                  "import numpy, casadi": "import numpy, casadi", "import aftc_sym": "import aftc_sym"}
        runs = {k: [] for k in (*floors, "aftc --help", "aftc batch", "aftc batch less its kernel", "child",
                                "child (no build records)", "other: aftc --help", "other: aftc batch",
                                "other: aftc batch less its kernel")}

        def batch_run(label, cmd, e):
            wall, _, _, proc = _run(cmd, e)
            runs[label].append(wall)
            m = re.search(r" in ([0-9.]+) s on ", proc.stdout)       # the command's own report of the kernel
            if m:
                runs[f"{label} less its kernel"].append(wall - float(m.group(1)))
        phases, phases_norec = [], []
        for rnd in range(args.repeats):
            for name, code in floors.items():
                runs[name].append(_run([py, "-c", code], env)[0])
            runs["aftc --help"].append(_run(aftc + ["--help"], env)[0])
            for label, sink in (("child", phases), ("child (no build records)", phases_norec)):
                if sink is phases_norec:
                    shutil.rmtree(tmp / "cache" / "simd-records", ignore_errors=True)
                wall, t0, t1, proc = _run(child, env)
                if proc.returncode != 0:
                    print(f"child failed:\n{proc.stderr}")
                    return 0
                rec = json.loads(proc.stdout.strip().splitlines()[-1])
                rec["launch to first line"] = rec["first_line_unix"] - t0
                rec["last line to exit"] = t1 - rec["last_line_unix"]
                rec["wall"] = wall
                sink.append(rec)
                runs[label].append(wall)
            batch_run("aftc batch", aftc + batch_args, env)
            if other_env is not None:
                runs["other: aftc --help"].append(_run(aftc + ["--help"], other_env)[0])
                batch_run("other: aftc batch", aftc + other_batch, other_env)
            print(f"round {rnd + 1}: aftc batch {runs['aftc batch'][-1]:.3f} s", file=sys.stderr, flush=True)
        imports = _group(_import_breakdown([py, "-X", "importtime", *child[1:]], env))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def ms(v):
        return f"{1e3 * v:.1f}"

    def best_med(vals):
        return f"{ms(min(vals))} | {ms(statistics.median(vals))}"

    cmd_shown = " ".join(["aftc", *("OUT.npz" if a == str(out_file) else a for a in batch_args)])
    lines = [f"Start-up of `{cmd_shown}`: fresh processes, bytecode cache on, library built; best and median of "
             f"{args.repeats} rounds.", "", format_machine(machine), "",
             "| process | best ms | median ms |", "|---|---|---|"]
    for name, vals in runs.items():
        if vals:
            lines.append(f"| {name} | {best_med(vals)} |")
    kernel = [r["kernel_wall"] for r in phases]
    lines += ["", "The command's steps (the child replays `aftc batch` with a timer around each):", "",
              "| step | best ms | median ms | without build records: best ms | median ms |", "|---|---|---|---|---|"]
    for name in ("launch to first line", *PHASES, "last line to exit", "wall"):
        a = [r[name] for r in phases]
        b = [r[name] for r in phases_norec]
        lines.append(f"| {name} | {best_med(a)} | {best_med(b)} |")
    start = [r["wall"] - r["kernel run"] for r in phases]
    start_nr = [r["wall"] - r["kernel run"] for r in phases_norec]
    lines += ["", f"everything but the kernel run (wall - kernel run): best {ms(min(start))} ms, median "
              f"{ms(statistics.median(start))} ms; without build records: best {ms(min(start_nr))} ms, median "
              f"{ms(statistics.median(start_nr))} ms",
              f"kernel (its own timer): best {ms(min(kernel))} ms, median {ms(statistics.median(kernel))} ms; "
              f"loaded from a build record: {all(r['from_record'] for r in phases)} (with records), "
              f"{any(r['from_record'] for r in phases_norec)} (without)",
              "", "Imports of the child by package (`python -X importtime`, self times summed, one run):", "",
              "| package | ms |", "|---|---|"]
    lines += [f"| {k} | {ms(v)} |" for k, v in imports.items()]
    lines += [f"| total | {ms(sum(imports.values()))} |", "",
              f"total wall time {time.perf_counter() - t_start:.1f} s"]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "options": {k: str(v) for k, v in vars(args).items()},
                                        "runs_s": runs, "phases": phases, "phases_without_records": phases_norec,
                                        "imports_s": imports, "table": text}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
