#!/usr/bin/env python3
"""Where ``aftc batch`` spends its start-up: interpreter, imports, record lookup, kernel, the run, the file.

Every measurement is a fresh process, as a user starts the command, with
Python's bytecode cache (an inherited ``PYTHONDONTWRITEBYTECODE`` is dropped).
In rounds, each round runs once:

* ``python -c pass``, ``python -c "import numpy"``, ``... numpy, casadi``:
  the floors under the command;
* ``aftc --help`` and ``aftc batch --help``: the command line itself;
* ``aftc batch`` warm (its kernel's warm-start record and build record in the
  cache: no CasADi, no SX graph), without its warm-start record (the symbolic
  path: the closed loop, the SX graph and its hash, the library found from its
  build record) and cold-ish (the first call in a new cache folder: generated,
  compiled, recorded);
* the command's own steps, replayed by this script in a child process with a
  timer around each (``--child``), warm and without the warm-start record: the
  imports, the parser, the record lookup, loading the kernel (warm) or the
  closed loop and ``SimdBatch`` from it (symbolic), the initial states, the
  kernel run, the ``.npz``; the child also reports how long after its launch
  its first line ran and the parent how long after the child's last line the
  process ended.

One more child run of each under ``python -X importtime`` gives the imports by
package. ``--other-tree DIR`` times ``aftc batch`` and ``aftc --help`` of
another checkout (e.g. an older commit, ``git archive COMMIT | tar -x -C DIR``)
in the same rounds, with this interpreter and ``PYTHONPATH=DIR``.

Benchmarks, not tests: nothing here asserts on time. Numbers taken while the
machine runs other work say how the time divides, not what it is on a quiet
machine; the header's load average says which.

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

PHASES = ("imports", "parser", "record lookup", "kernel load", "closed loop", "SimdBatch from the closed loop",
          "initial states", "kernel run", "save")


def _child(argv) -> int:
    """Replay ``aftc batch``'s steps with a timer around each; print them as JSON on stdout."""
    t_first = time.time()
    out = {}
    t0 = [time.perf_counter()]

    def mark(name):
        now = time.perf_counter()
        out[name] = now - t0[0]
        t0[0] = now

    import numpy as np  # noqa: F401  (imported by the command too; counted under imports)
    from codegen._batch_inputs import initial_states
    from codegen.cli import build_parser
    from codegen.cli._batch import _warm_key, make_backend
    mark("imports")
    args = build_parser(argv[0]).parse_args(argv)     # as main() does: the command's parser alone
    mark("parser")
    from codegen._cache import trusted_root
    from codegen.simd import _warm

    key = _warm_key(args)
    found = _warm.read(trusted_root(None), key) if key is not None else None
    mark("record lookup")
    if found is not None:
        from codegen.simd._batch import SimdBatch

        cl = found
        model = SimdBatch(cl, precision=args.precision)
        mark("kernel load")
    else:
        from codegen.cli._options import closed_loop_from_args

        cl = closed_loop_from_args(args)
        mark("closed loop")
        model = make_backend("simd", cl, precision=args.precision)
        mark("SimdBatch from the closed loop")
    x0, _ = initial_states(cl, n=args.n, seed=args.seed, box=args.box)
    mark("initial states")
    res = model.batch(x0, t_final=args.t_final, dt=args.dt, threads=args.threads, progress=False)
    mark("kernel run")
    res.save(args.out)
    mark("save")
    out.update(first_line_unix=t_first, last_line_unix=time.time(), warm=found is not None,
               from_record=bool(model.kernel.from_record), kernel_wall=res.info["wall_s"],
               casadi="casadi" in sys.modules)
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
    ap.add_argument("--n", type=int, default=10, help="trajectories")
    ap.add_argument("--t-final", type=float, default=0.01, help="horizon")
    ap.add_argument("--dt", type=float, default=1e-3, help="RK4 step")
    ap.add_argument("--seed", type=int, default=1, help="seed of the initial states")
    ap.add_argument("--precision", choices=("double", "single"), default="double")
    ap.add_argument("--repeats", type=int, default=5, help="rounds")
    ap.add_argument("--other-tree", type=Path, default=None,
                    help="another checkout whose aftc batch / aftc --help are timed in the same rounds")
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 rounds")
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeats = 2
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    sys.path.insert(0, str(Path(HERE).resolve()))
    from _machine import format_machine, machine_info

    py = sys.executable
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    tmp = Path(tempfile.mkdtemp(prefix="aftc-startup-"))
    cache = tmp / "cache"
    env["AFTC_CACHE_DIR"] = str(cache)        # its own cache: its records can be removed safely
    cache.mkdir()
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

    def forget_warm_start():
        for f in (cache / "simd-records").glob("loop-*.json"):
            f.unlink()

    machine = machine_info()
    t_start = time.perf_counter()
    try:
        first = _run(aftc + batch_args, env)         # builds the library and writes both records
        if first[3].returncode != 0:
            print(f"aftc batch failed (exit {first[3].returncode}):\n{first[3].stderr}")
            return 0
        other_batch = [a for a in batch_args if a not in ("--precision", args.precision)]
        if other_env is not None and _run(aftc + other_batch, other_env)[3].returncode != 0:
            other_env = None
        floors = {"python -c pass": "pass", "python -c \"import numpy\"": "import numpy",
                  "python -c \"import numpy, casadi\"": "import numpy, casadi"}
        labels = (*floors, "aftc --help", "aftc batch --help", "aftc batch, warm",
                  "aftc batch, no warm-start record", "aftc batch, cold-ish (a new cache folder)",
                  "other: aftc --help", "other: aftc batch")
        runs = {k: [] for k in labels}
        phases, phases_sym = [], []
        for rnd in range(args.repeats):
            for name, code in floors.items():
                runs[name].append(_run([py, "-c", code], env)[0])
            runs["aftc --help"].append(_run(aftc + ["--help"], env)[0])
            runs["aftc batch --help"].append(_run(aftc + ["batch", "--help"], env)[0])
            runs["aftc batch, warm"].append(_run(aftc + batch_args, env)[0])
            forget_warm_start()
            runs["aftc batch, no warm-start record"].append(_run(aftc + batch_args, env)[0])   # writes it again
            cold = dict(env, AFTC_CACHE_DIR=str(tmp / f"cold-{rnd}"))
            (tmp / f"cold-{rnd}").mkdir()
            runs["aftc batch, cold-ish (a new cache folder)"].append(_run(aftc + batch_args, cold)[0])
            shutil.rmtree(tmp / f"cold-{rnd}", ignore_errors=True)
            for sink in (phases, phases_sym):
                if sink is phases_sym:
                    forget_warm_start()
                wall, t0, t1, proc = _run(child, env)
                if proc.returncode != 0:
                    print(f"child failed:\n{proc.stderr}")
                    return 0
                rec = json.loads(proc.stdout.strip().splitlines()[-1])
                rec["launch to first line"] = rec["first_line_unix"] - t0
                rec["last line to exit"] = t1 - rec["last_line_unix"]
                rec["wall"] = wall
                sink.append(rec)
            _run(aftc + batch_args, env)                # the warm-start record again, for the next round
            if other_env is not None:
                runs["other: aftc --help"].append(_run(aftc + ["--help"], other_env)[0])
                runs["other: aftc batch"].append(_run(aftc + other_batch, other_env)[0])
            print(f"round {rnd + 1}: aftc batch warm {runs['aftc batch, warm'][-1]:.3f} s", file=sys.stderr,
                  flush=True)
        imports = _group(_import_breakdown([py, "-X", "importtime", *child[1:]], env))
        forget_warm_start()
        imports_sym = _group(_import_breakdown([py, "-X", "importtime", *child[1:]], env))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def ms(v):
        return f"{1e3 * v:.1f}"

    def best_med(vals):
        return f"{ms(min(vals))} | {ms(statistics.median(vals))}" if vals else "- | -"

    numpy_floor = runs["python -c \"import numpy\""]
    cmd_shown = " ".join(["aftc", *("OUT.npz" if a == str(out_file) else a for a in batch_args)])
    lines = [f"Start-up of `{cmd_shown}`: fresh processes, bytecode cache on; best and median of {args.repeats} "
             "rounds.", "", format_machine(machine), "",
             "| process | best ms | median ms | best / best of import numpy |", "|---|---|---|---|"]
    for name, vals in runs.items():
        if vals:
            lines.append(f"| {name} | {best_med(vals)} | {min(vals) / min(numpy_floor):.2f} |")
    lines += ["", "The command's steps (the child replays `aftc batch` with a timer around each):", "",
              "| step | warm: best ms | median ms | no warm-start record: best ms | median ms |",
              "|---|---|---|---|---|"]
    for name in ("launch to first line", *PHASES, "last line to exit", "wall"):
        a = [r[name] for r in phases if name in r]
        b = [r[name] for r in phases_sym if name in r]
        lines.append(f"| {name} | {best_med(a)} | {best_med(b)} |")
    start = [r["wall"] - r["kernel run"] for r in phases]
    start_s = [r["wall"] - r["kernel run"] for r in phases_sym]
    lines += ["", f"everything but the kernel run (wall - kernel run): warm best {ms(min(start))} ms, median "
              f"{ms(statistics.median(start))} ms; no warm-start record best {ms(min(start_s))} ms, median "
              f"{ms(statistics.median(start_s))} ms",
              f"warm runs loaded the kernel from the record: {all(r['warm'] for r in phases)}, imported CasADi: "
              f"{any(r['casadi'] for r in phases)}; runs without it imported CasADi: "
              f"{all(r['casadi'] for r in phases_sym)}, found the library from its build record: "
              f"{all(r['from_record'] for r in phases_sym)}",
              "", "Imports of the child by package (`python -X importtime`, self times summed, one run each):", "",
              "| package | warm ms | no warm-start record ms |", "|---|---|---|"]
    lines += [f"| {k} | {ms(v)} | {ms(imports_sym[k])} |" for k, v in imports.items()]
    lines += [f"| total | {ms(sum(imports.values()))} | {ms(sum(imports_sym.values()))} |", "",
              f"total wall time {time.perf_counter() - t_start:.1f} s"]
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"machine": machine, "options": {k: str(v) for k, v in vars(args).items()},
                                        "runs_s": runs, "phases": phases, "phases_without_warm_record": phases_sym,
                                        "imports_s": imports, "imports_without_warm_record_s": imports_sym,
                                        "table": text}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
