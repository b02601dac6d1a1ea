#!/usr/bin/env python3
"""Instructions per trajectory-step of the SIMD kernel against the hand-written SIMD C, counted by callgrind.

For the paper's example (``hps``, ``peers/handwritten_simd.c``) and the manipulator (``arm2``,
``peers/handwritten_arm2_simd.c``): both built with the kernel's native flags less AVX-512 (valgrind cannot run
it), one thread, ``--n`` trajectories from the model's box, the count of ``2 steps`` minus that of ``steps``
over ``n * steps`` (see ``_instructions.py``). The kernel is the one ``codegen.SimdBatch`` builds for a nominal
batch (``p_model = p_plant``). Counts do not move with the machine's load; they are not times (a division or a
cache miss costs more than an addition), so this table says where the instructions go, ``run.py`` and
``manipulator.py`` say how long they take.

Examples
--------
    python benchmarks/instructions.py
    python benchmarks/instructions.py --n 64 --steps 20 --models arm2 --mix
    python benchmarks/instructions.py --gains
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
for path in (HERE, HERE.parent):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import aftc_sym  # noqa: E402
from _instructions import HANDWRITTEN, VALGRIND_FLAGS, count_generated, count_handwritten, have_valgrind  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/instructions.py", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--models", default="hps,arm2", help=f"built-in models, comma-separated (of {sorted(HANDWRITTEN)})")
    ap.add_argument("--n", type=int, default=64, help="trajectories (a multiple of 16)")
    ap.add_argument("--steps", type=int, default=20, help="RK4 steps of the shorter run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mix", action="store_true", help="also split the kernels' own instructions into classes")
    ap.add_argument("--gains", action="store_true",
                    help="also count the kernel that reads the controller's tunable gains at run time, shared by the "
                         "batch and per trajectory (aftc tune's candidates)")
    args = ap.parse_args(argv)
    if args.n < 16 or args.n % 16:
        ap.error(f"--n must be a positive multiple of 16, got {args.n}")
    if args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    models = args.models.split(",")
    bad = [m for m in models if m not in HANDWRITTEN]
    if bad:
        ap.error(f"--models must name models with a hand-written SIMD C ({', '.join(sorted(HANDWRITTEN))}), got {bad}")
    if not have_valgrind():
        ap.error("valgrind is not installed (apt-get install valgrind)")
    lines = [f"Instructions per trajectory-step (callgrind, 1 thread, {args.n} trajectories, {2 * args.steps} minus "
             f"{args.steps} steps; {' '.join(VALGRIND_FLAGS)}).", "",
             "| model | SIMD kernel | hand-written SIMD C | kernel / hand-written |", "|---|---|---|---|"]
    mixes, gain_rows = [], []
    for name in models:
        cl = aftc_sym.build_model(name)
        box = np.asarray(cl.plant.box)
        x0 = np.random.default_rng(args.seed).uniform(box[:, 0], box[:, 1], size=(args.n, cl.nx))
        gr = count_generated(cl, x0, args.steps, mix=args.mix)
        hr = count_handwritten(cl, x0, args.steps, mix=args.mix)
        g, h = gr["per_traj_step"], hr["per_traj_step"]
        lines.append(f"| {cl.name} | {g:,.1f} | {h:,.1f} | {g / h:.2f}x |")
        if args.gains:
            for mode in ("shared", "traj"):
                k = count_generated(cl, x0, args.steps, gains=mode)["per_traj_step"]
                gain_rows.append(f"| {cl.name} | {g:,.1f} | {mode.replace('traj', 'per trajectory')} | {k:,.1f} | "
                                 f"{k / g - 1:+.1%} |")
        if args.mix:
            mixes.append((cl.name, gr["mix"], hr["mix"]))
    if gain_rows:
        lines += ["", "The kernel with the controller's tunable gains read at run time (the gain vector's; "
                      "b_hat0 is the initial state), against the kernel with them compiled in:", "",
                  "| model | gains compiled in | gains as inputs | instructions | difference |", "|---|---|---|---|---|"]
        lines += gain_rows
    for name, gm, hm in mixes:
        lines += ["", f"{name}: the kernels' own code (vector-math library excluded), instructions per "
                      "trajectory-step by class", "", "| class | SIMD kernel | hand-written | difference |",
                  "|---|---|---|---|"]
        lines += [f"| {k} | {gm[k]:.1f} | {hm[k]:.1f} | {gm[k] - hm[k]:+.1f} |" for k in gm]
        lines.append(f"| total | {sum(gm.values()):.1f} | {sum(hm.values()):.1f} | "
                     f"{sum(gm.values()) - sum(hm.values()):+.1f} |")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
