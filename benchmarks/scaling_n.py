#!/usr/bin/env python3
"""Cost of the SIMD kernel against the number of axes n: a family of plants at n = 1, 2, 4, 8 and the manipulator.

The family generalises the two-channel plant of ``tests/test_ndim.py`` to n axes:
``M(q) q'' = -c q' - g0 sin(q) + U + d`` with a configuration-dependent tridiagonal mass matrix
(``M_ii = m1 + 2 mc cos q_(i+1) (+ m2 inside the chain)``, ``M_(i,i+1) = m2 + mc cos q_(i+1)``, ``M_nn = m2``;
at n = 2 exactly the test's matrix, at n = 1 the constant ``m2``), ``F = M^-1 (-c q' - g0 sin q)`` by a CasADi
``solve``, ``G = inv(M)``, the disturbance of the test on every pair of axes; the AFTC law of Eqs. (44)-(49)
with the test's per-axis gains repeated, regressors ``(1, ||X1||, ||X2||)``, sign law. The last row is the
built-in ``arm2``. Every kernel is the one ``codegen.SimdBatch`` builds for a nominal batch (``p_model =
p_plant``, ``tied``).

Two measures:

* ``--measure time`` (default): ns per trajectory-step of ``SimdBatch.batch``, best and median of the repeats,
  on ``--n`` trajectories x ``--steps`` steps (a quiet machine is needed for the numbers to mean anything);
* ``--measure instructions``: instructions per trajectory-step counted by callgrind (``_instructions.py``:
  one thread, the AVX2 build since valgrind cannot run AVX-512), which load does not move.

Both print the ratio to n = 1 and, per axis, to n = 2. Benchmarks, not tests: nothing here asserts on time.

Examples
--------
    python benchmarks/scaling_n.py --measure instructions
    python benchmarks/scaling_n.py --n 4000 --steps 2000 --threads 2 --repeats 5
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
ROOT = HERE.parent
for path in (HERE, ROOT):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import casadi as ca  # noqa: E402

import aftc_sym  # noqa: E402
from aftc_sym import AFTCLaw, ClosedLoop, NTSMSurface, Plant  # noqa: E402

#: The test plant's parameters (tests/test_ndim.py).
PARAMS = {"m1": 3.0, "m2": 1.0, "mc": 0.5, "c": 0.2, "g0": 2.0, "d_0": 0.2, "d_1": 0.1, "d_2": 0.1}
#: The test's per-axis gains, repeated over the axes.
GAINS = dict(k1=[5.0, 4.0], k2=[10.0, 8.0], k3=[10.0, 6.0], k4=[5.0, 2.0], alpha1=[0.5, 0.6])
ETA, KAPPA = [15.0, 12.0], [1.0, 0.5, 0.5]


def mass_matrix(q, p, n: int):
    """The tridiagonal ``M(q)`` (n x n, SX) of the family; the test's 2 x 2 matrix at n = 2."""
    m = ca.SX.zeros(n, n)
    for i in range(n - 1):
        c = ca.cos(q[i + 1])
        m[i, i] = p["m1"] + 2 * p["mc"] * c + (p["m2"] if i > 0 else 0)
        m[i, i + 1] = m[i + 1, i] = p["m2"] + p["mc"] * c
    m[n - 1, n - 1] = p["m2"]
    return m


def chain_plant(n: int) -> Plant:
    """The family's plant with ``n`` axes."""

    def f(x1, x2, t, p):
        return ca.solve(mass_matrix(x1, p, n), -p["c"] * x2 - p["g0"] * ca.sin(x1))

    def g(x1, x2, t, p):
        return ca.inv(mass_matrix(x1, p, n))

    def d(x1, x2, t, p):
        rows = [p["d_0"] * ca.sin(2 * t) + p["d_2"] * x2[i] * ca.cos(3 * t) if i % 2 == 0 else
                p["d_0"] * ca.cos(t) + p["d_1"] * ca.sin(x1[i]) for i in range(n)]
        return ca.vertcat(*rows)

    return Plant(name=f"chain{n}", n=n, params=PARAMS, f=f, g=g, d=d, x0=tuple([0.5] * n + [0.0] * n),
                 d_bound=(np.sqrt(n) * PARAMS["d_0"], PARAMS["d_1"], PARAMS["d_2"]),
                 description=f"{n}-axis chain with a tridiagonal mass matrix", box=(-1.0, 1.0))


def chain_closed_loop(n: int) -> ClosedLoop:
    """The family's plant under the AFTC law with the test's gains repeated over ``n`` axes."""
    rep = {k: [v[i % 2] for i in range(n)] for k, v in GAINS.items()}
    surf = NTSMSurface(**rep, n=n)
    law = AFTCLaw(surf, eta=[ETA[i % 2] for i in range(n)], kappa=KAPPA, b_hat0=(0.0, 0.0, 0.0), switch="sign",
                  rho=0.01, regressors="split_norm")
    return ClosedLoop(chain_plant(n), law)


def models(ns) -> list:
    out = [(f"chain, n = {n}", n, chain_closed_loop(n)) for n in ns]
    out.append(("arm2 (n = 2)", 2, aftc_sym.build_model("arm2")))
    return out


def initial_states(cl, n_traj: int, seed: int) -> np.ndarray:
    box = np.asarray(cl.plant.box)
    return np.random.default_rng(seed).uniform(box[:, 0], box[:, 1], size=(n_traj, cl.nx))


def measure_time(cl, x0, steps: int, threads: int, repeats: int) -> dict:
    import codegen

    model = codegen.SimdBatch(cl)
    model.batch(x0[:16], t_final=10e-3, dt=1e-3, threads=threads, progress=False)       # build, untimed
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.batch(x0, t_final=steps * 1e-3, dt=1e-3, threads=threads, progress=False)
        ts.append((time.perf_counter() - t0) / (len(x0) * steps) * 1e9)
    return {"best": min(ts), "median": statistics.median(ts), "all": ts, "flags": " ".join(model.flags)}


def measure_instructions(cl, x0, steps: int) -> dict:
    from _instructions import count_generated

    r = count_generated(cl, x0, steps)
    r.pop("source")
    return {"best": r["per_traj_step"], "median": r["per_traj_step"], **r}


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="benchmarks/scaling_n.py", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--measure", choices=("time", "instructions"), default="time")
    ap.add_argument("--axes", default="1,2,4,8", help="n of the family, comma-separated")
    ap.add_argument("--n", type=int, default=None,
                    help="trajectories (default 4000 for time, 64 for instructions; a multiple of 16)")
    ap.add_argument("--steps", type=int, default=None, help="RK4 steps (default 2000 for time, 20 for instructions)")
    ap.add_argument("--threads", type=int, default=2, help="threads (time only; instructions: one thread)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per row (time only)")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--out", type=Path, help="write the measurements as JSON here")
    args = ap.parse_args(argv)
    instr = args.measure == "instructions"
    args.n = args.n if args.n is not None else (64 if instr else 4000)
    args.steps = args.steps if args.steps is not None else (20 if instr else 2000)
    try:
        args.axes = [int(v) for v in args.axes.split(",")]
    except ValueError:
        ap.error(f"--axes must be comma-separated integers >= 1, got {args.axes!r}")
    for name, v in (("n", args.n), ("steps", args.steps), ("threads", args.threads), ("repeats", args.repeats),
                    *(("axes", a) for a in args.axes)):
        if v < 1:
            ap.error(f"--{name} must be >= 1, got {v}")
    if args.n % 16:
        ap.error(f"--n must be a multiple of 16 (the kernel's padding), got {args.n}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    unit = "instructions" if args.measure == "instructions" else "ns"
    rows = []
    for label, n, cl in models(args.axes):
        x0 = initial_states(cl, args.n, args.seed)
        print(f"[scaling_n] {label} ...", file=sys.stderr, flush=True)
        r = (measure_instructions(cl, x0, args.steps) if args.measure == "instructions"
             else measure_time(cl, x0, args.steps, args.threads, args.repeats))
        rows.append({"label": label, "n": n, "nxa": cl.nxa, **r})
    base = next((r["best"] for r in rows if r["n"] == 1), None)
    base2 = next((r["best"] for r in rows if r["n"] == 2 and r["label"].startswith("chain")), None)
    how = (f"callgrind, 1 thread, {args.n} x {args.steps} steps (difference to 2 x {args.steps}), flags "
           f"{rows[0].get('flags', '')}" if unit == "instructions" else
           f"wall time, {args.threads} threads, {args.n:,} x {args.steps:,} steps, best and median of {args.repeats}")
    cols = [unit] if unit == "instructions" else [f"best {unit}", f"median {unit}"]
    out = [f"SIMD kernel, {unit} per trajectory-step against the number of axes n ({how}).", "",
           f"| model | n | states | {' | '.join(cols)} | / n = 1 | per axis / n = 2 |",
           "|" + "---|" * (5 + len(cols))]
    for r in rows:
        ratio = f"{r['best'] / base:.2f}x" if base else "-"
        per_axis = f"{(r['best'] / r['n']) / (base2 / 2):.2f}x" if base2 else "-"
        vals = [r["best"]] if unit == "instructions" else [r["best"], r["median"]]
        out.append(f"| {r['label']} | {r['n']} | {r['nxa']} | {' | '.join(f'{v:,.1f}' for v in vals)} | {ratio} | "
                   f"{per_axis} |")
    text = "\n".join(out)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"options": {k: str(v) for k, v in vars(args).items()}, "rows": rows,
                                        "table": text}, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
