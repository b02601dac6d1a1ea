"""``aftc montecarlo``: every controller over a box of initial states, disturbance scales and plant mismatch."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from aftc_sym import ParameterError
from aftc_sym.core._catalog import CONTROLLER_TITLES

from ._argtypes import finite_float, nonnegative_float, path_with, positive_float, positive_int, seed_int, thread_count
from ._compare import split_gains
from ._options import (add_model_options, add_sampled_options, add_settle_options, check_options_used,
                       noise_from_args, sampled_from_args, settle_from_args, spec_from_args)

__all__ = ["register", "cmd_montecarlo", "parse_spread"]


def parse_spread(text: str) -> dict:
    """``NAME=REL,NAME=REL`` -> ``{NAME: REL}`` with ``0 <= REL < 1``."""
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise argparse.ArgumentTypeError(f"expected NAME=REL[,NAME=REL...], got {text!r}")
        try:
            rel = finite_float(value)
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{name}: {exc}") from None
        if not 0 <= rel < 1:
            raise argparse.ArgumentTypeError(f"{name}: the relative spread must be in [0, 1), got {value!r}")
        if name in out:
            raise argparse.ArgumentTypeError(f"{name} given twice in {text!r}")
        out[name] = rel
    return out


def cmd_montecarlo(args) -> int:
    from aftc_sym.core._files import check_result_folder

    from .._batch_inputs import state_box
    from .._batch_result import marginal_message
    from .._tables import load_table
    from ..montecarlo import FILES, Study, format_statistics, run_study, write_results
    from ._batch import model_dt

    names = (list(CONTROLLER_TITLES) if args.controllers is None
             else [n.strip() for n in args.controllers.split(",")])
    if args.controller is not None:
        raise ParameterError("--controller picks one controller; aftc montecarlo runs several: use --controllers")
    if (args.n is None) == (args.x0 is None):
        raise ParameterError("give one of --n (initial states drawn from --box) or --x0 FILE")
    for n_ in names:
        if n_ not in CONTROLLER_TITLES:
            raise ParameterError(f"--controllers: unknown controller {n_!r}; known: "
                                 f"{', '.join(CONTROLLER_TITLES)}")
    items, args.gain = args.gain, None   # the model's own options only: --gain goes to the controllers
    sampled = sampled_from_args(args)
    if sampled and args.dt is not None:
        raise ParameterError(f"--dt {args.dt:g}: the sampled-data loop steps the plant by --sampled TS / --substeps "
                             f"(here {sampled['ts']:g} s / {sampled['substeps']}); leave out --dt, or set --substeps")
    spec = spec_from_args(args)
    cl = spec.build()
    if cl.controller.switch == "implicit" and not sampled:
        raise ParameterError("--switch implicit needs a sample period (the backward-Euler projection of the sampled "
                             "controller step), and without one aftc montecarlo runs in continuous time: give "
                             "--sampled TS")
    mode = None
    if sampled:
        from ..montecarlo import SampledMode

        mode = SampledMode(sampled["ts"], substeps=sampled["substeps"], noise=noise_from_args(args, cl),
                           noise_seed=sampled["seed"], delay=sampled["delay"])
    gains = split_gains(items, names, cl)
    if args.controllers is None:
        import sys

        from aftc_sym.controllers._baselines import default_controllers

        names, notes = default_controllers(cl.controller, cl.plant, gains)
        for note in notes:
            print(f"note: {note}", file=sys.stderr)
        gains = {k: v for k, v in gains.items() if k in names}
    check_options_used(args, cl)
    x0 = None
    box = None
    if args.x0 is not None:
        if args.box is not None:
            raise ParameterError("--box applies to --n, not to --x0 FILE")
        _, x0 = load_table(args.x0, columns=list(cl.layout.labels("x")), what="initial-state")
        n = x0.shape[0]
    else:
        n = args.n
        box = tuple(map(tuple, state_box(cl, args.box).tolist()))
    t_final = cl.plant.horizon if args.t_final is None else args.t_final
    tol, dwell = settle_from_args(args, cl)
    study = Study(spec, tuple(names), n, box=box, x0=x0, seed=args.seed,
                  disturbance_scales=tuple(args.disturbance_scale), param_spread=args.param_spread or {},
                  t_final=t_final, dt=model_dt(cl, args.dt) if mode is None else None,
                  precision=args.precision, chunk=args.chunk, gains=gains, settle_tol=tol, dwell=dwell, sampled=mode)
    study.check()
    from ..montecarlo._report import check_map_axes

    map_axes = check_map_axes(args.map_axes, cl.nx, name="--map-axes")
    check_result_folder(args.out, files=FILES, what="--out")       # before the study, not after it
    t0 = time.perf_counter()
    levels = {}
    if args.scheduler is not None:
        import logging

        import distributed  # noqa: F401  (its loggers exist, with their configured levels, once it is imported)

        # a lost scheduler is one line (ClusterLost); the client's reconnect attempts would log a traceback each
        for name in ["distributed", *(n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]:
            levels[name] = logging.getLogger(name).level
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    try:
        data, x0_all, spread, info = run_study(study, threads=args.threads, scheduler=args.scheduler,
                                               progress=not args.no_progress)
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)
    doc = write_results(study, data, x0_all, spread, info, args.out, figures=not args.no_figures,
                        map_axes=map_axes)
    total = time.perf_counter() - t0
    if not args.quiet:
        print(format_statistics(doc))
        n_traj = info["trajectories"]
        period = study.dt if mode is None else mode.ts
        steps = int(round(study.t_final / period))
        what = "RK4 steps" if mode is None else f"samples of the firmware loop (Ts = {mode.ts:g} s)"
        print(f"\n{n_traj:,} trajectories ({len(names)} controllers x {len(study.disturbance_scales)} disturbance "
              f"scales x {n:,}) x {steps:,} {what} in {info['wall_s']:.2f} s ({info['runner']}, "
              f"{study.precision} precision; kernels {info['kernel_s']:.2f} s, "
              f"{1e9 * info['kernel_s'] / (n_traj * steps):.1f} ns per trajectory-step); {total:.2f} s with the files")
        note = _marginal_note(study, doc, data, marginal_message)
        if note:
            print(note)
        print(f"wrote {args.out}/montecarlo.json, trajectories.npz"
              + ("" if args.no_figures else ", settle_map.png, histograms.png and success_vs_scale.png"))
    return 0


def _marginal_note(study, doc, data, marginal_message) -> str | None:
    """One line for the entries with more than 1 % marginal trajectories (their band pooled), or None."""
    over = [(i, j) for i, c in enumerate(study.controllers) for j, sc in enumerate(study.disturbance_scales)
            if doc["results"][c][f"{sc:g}"]["marginal_rate"] > 0.01]
    if not over:
        return None
    marg = np.concatenate([data["marginal"][i, j] for i, j in over])
    x_final = np.concatenate([data["x_final"][i, j] for i, j in over])
    finite = np.concatenate([data["finite"][i, j] for i, j in over])
    settled = np.concatenate([np.isfinite(data["settle_time"][i, j]) for i, j in over])
    step = study.dt if study.sampled is None else study.sampled.ts     # the grid the settle times are on
    line = marginal_message(marg, settled, x_final, finite, doc["settings"]["settle_tol"], step, study.t_final,
                            step="dt" if study.sampled is None else "sampled",
                            of=f"the trajectories of the {len(over)} entries listed at the end")
    where = ", ".join(f"{study.controllers[i]} at scale {study.disturbance_scales[j]:g}" for i, j in over)
    return None if line is None else f"{line} ({where})"


def register(sub) -> None:
    p = sub.add_parser(
        "montecarlo",
        help="robustness study: every controller over a box of initial states, disturbance scales and plant "
             "mismatch, on the compiled SIMD batch (optionally on a Dask cluster)",
        description="Run every controller of the comparison (AFTC and the baselines) from N initial states, at "
                    "each disturbance scale (the plant's D times the factor), with plant parameters drawn per "
                    "trajectory around the nominal ones while the controllers keep the nominal model; in the "
                    "SIMD kernel with per-trajectory metrics computed on the way. Writes DIR/montecarlo.json "
                    "(success rate, settle-time quantiles, energy, chattering, max |u|, estimates, singular "
                    "count per controller and scale), DIR/trajectories.npz (every trajectory's initial state, "
                    "parameters, metrics and final state) and three figures. Success: a finite trajectory that "
                    "stays below the settle tolerance (--settle-tol) from some time to the end, for at least the "
                    "dwell (--settle-dwell); a marginal trajectory's verdict changes when the tolerance is halved "
                    "or doubled. With --sampled TS every trajectory runs in the generated firmware loop instead "
                    "(the controller at sample period TS, its output held while the plant advances; optionally "
                    "noise and a one-sample delay), measured on the way as well, with the chattering index and the "
                    "refused samples besides; the mode of --switch implicit.",
    )
    add_model_options(p, gain_help="an option or tunable gain of the controllers, repeatable: "
                                   "CONTROLLER.NAME=V[,V...] for one (--gain aftc_fixed.bounds=0.1,0.2, --gain smc.c=3, "
                                   "--gain aftc.kappa0=2, --gain aftc.b_hat0_1=0.1, --gain lqr.kp=40), NAME=V for every "
                                   "controller that has it (default: each controller's)")
    p.add_argument("--controllers", default=None, metavar="NAME,...",
                   help=f"which controllers, comma-separated (default: all: {','.join(CONTROLLER_TITLES)}; aftc_fixed "
                        "only where the plant declares d_bound)")
    src = p.add_argument_group("initial states (one of --n or --x0)")
    src.add_argument("--n", type=positive_int, default=None, metavar="N",
                     help="draw N initial states uniformly from --box (default: --x0)")
    src.add_argument("--box", type=finite_float, nargs="+", default=None, metavar="LO HI",
                     help="LO HI for every state, or one pair per state (default: the model's, hps -3 3)")
    src.add_argument("--x0", type=path_with(".npy", ".csv"), default=None, metavar="FILE",
                     help="initial states from a file instead, one row per trajectory (default: --n)")
    src.add_argument("--seed", type=seed_int, default=0, metavar="S",
                     help="seed of every draw; chunk c draws from (S, c) (default: %(default)s)")
    p.add_argument("--disturbance-scale", type=nonnegative_float, nargs="+", default=[1.0], metavar="D",
                   help="multiply the plant's disturbance by each factor, one study each (default: 1)")
    p.add_argument("--param-spread", type=parse_spread, default=None, metavar="NAME=REL,...",
                   help="draw each named plant parameter per trajectory uniformly in nominal * (1 +- REL), the "
                        "controllers keeping the nominal model, e.g. h=0.2,b=0.1 (default: none)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="T",
                   help="horizon in s (default: the model's, hps 10)")
    p.add_argument("--dt", type=positive_float, default=None, metavar="DT",
                   help="RK4 step; not with --sampled, whose plant steps are TS / --substeps (default: the model's, "
                        "else 1e-3; see the README for why not simulate's 1e-4)")
    p.add_argument("--precision", choices=("double", "single"), default="double",
                   help="precision of the SIMD kernel; single runs twice the lanes per vector; with --sampled, the "
                        "firmware controller's (default: %(default)s)")
    p.add_argument("--threads", type=thread_count, default=None, metavar="K",
                   help="OpenMP threads per chunk here, at most 1024 (MAX_THREADS) (default: all CPUs available)")
    p.add_argument("--chunk", type=positive_int, default=4096, metavar="K",
                   help="trajectories per chunk, a multiple of 16; the result depends on it (through the draws) "
                        "but not on threads or workers (default: %(default)s)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the chunks on a dask.distributed cluster, e.g. tcp://10.0.0.5:8786 (default: here)")
    p.add_argument("--out", type=Path, default="out/montecarlo", metavar="DIR",
                   help="output folder, created if missing (default: %(default)s)")
    p.add_argument("--no-figures", action="store_true", help="write the JSON and the npz only")
    p.add_argument("--map-axes", type=int, nargs=2, default=None, metavar=("I", "J"),
                   help="the settle map's horizontal and vertical axes: initial states I and J, counted from 0 over "
                        "x1 then x2 (n = 3: 0-2 are x1_0..x1_2, 3-5 x2_0..x2_2) (default: x1 and x2 of the first "
                        "axis, 0 n)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", action="store_true", help="no table on the terminal")
    add_settle_options(p)
    add_sampled_options(p)
    p.set_defaults(func=cmd_montecarlo)
