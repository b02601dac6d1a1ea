"""``aftc tune``: a controller's gains chosen by a robust Monte Carlo objective, validated on held-out draws."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from aftc_sym import ParameterError
from aftc_sym.core._catalog import CONTROLLER_TITLES

from ._argtypes import SEED_MAX, finite_float, nonnegative_float, path_with, positive_float, positive_int, seed_int, \
    thread_count
from ._compare import split_gains
from ._montecarlo import parse_spread
from ._options import (add_model_options, add_sampled_options, add_settle_options, check_options_used,
                       noise_from_args, sampled_from_args, settle_from_args, spec_from_args)

__all__ = ["register", "cmd_tune"]


def _integer(text: str) -> int:
    """An integer; its range is checked with the others (one line naming the option, not argparse's usage)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def cmd_tune(args) -> int:
    from aftc_sym.core._files import check_result_folder

    from .._batch_inputs import state_box
    from .._tables import load_table
    from ..montecarlo import Study
    from ..tune import (FILES, format_summary, parse_constraints, parse_objective, parse_tune, require_cmaes, tune,
                        tuned_controller, write_results)
    from ._batch import model_dt

    require_cmaes()                      # before anything runs: one line saying how to install it
    name = "aftc" if args.controller is None else args.controller
    args.controller = None               # the model keeps its own controller; the study runs `name` (montecarlo's way)
    if (args.n is None) == (args.x0 is None):
        raise ParameterError("give one of --n (initial states drawn from --box) or --x0 FILE")
    items, args.gain = args.gain, None   # the model's own options only: --gain goes to the controller
    sampled = sampled_from_args(args)
    if sampled and args.dt is not None:
        raise ParameterError(f"--dt {args.dt:g}: the sampled-data loop steps the plant by --sampled TS / --substeps "
                             f"(here {sampled['ts']:g} s / {sampled['substeps']}); leave out --dt, or set --substeps")
    spec = spec_from_args(args)
    cl = spec.build()
    if cl.controller.switch == "implicit" and not sampled:
        raise ParameterError("--switch implicit needs a sample period (the backward-Euler projection of the sampled "
                             "controller step), and without one aftc tune runs in continuous time: give --sampled TS")
    mode = None
    if sampled:
        from ..montecarlo import SampledMode

        mode = SampledMode(sampled["ts"], substeps=sampled["substeps"], noise=noise_from_args(args, cl),
                           noise_seed=sampled["seed"], delay=sampled["delay"])
    gains = split_gains(items, [name], cl)
    check_options_used(args, cl)
    objective = parse_objective(args.objective)
    constraints = parse_constraints(args.constraint)
    x0, box, note = None, None, None
    if args.x0 is not None:
        if args.box is not None:
            raise ParameterError("--box applies to --n, not to --x0 FILE")
        _, x0 = load_table(args.x0, columns=list(cl.layout.labels("x")), what="initial-state")
        n = x0.shape[0]
        note = ("note: with --x0 FILE the held-out study runs the same initial states; only its plant parameter "
                "draws (--param-spread) differ" if args.param_spread else
                "note: with --x0 FILE and no --param-spread the held-out study draws nothing: it is the training "
                "study again")
    else:
        n = args.n
        box = tuple(map(tuple, state_box(cl, args.box).tolist()))
    heldout = args.heldout_seed
    if heldout is None:
        heldout = args.seed + 1 if args.seed < SEED_MAX else args.seed - 1
    t_final = cl.plant.horizon if args.t_final is None else args.t_final
    tol, dwell = settle_from_args(args, cl)
    study = Study(spec, (name,), n, box=box, x0=x0, seed=args.seed, disturbance_scales=(args.disturbance_scale,),
                  param_spread=args.param_spread or {}, t_final=t_final,
                  dt=model_dt(cl, args.dt) if mode is None else None, precision=args.precision, chunk=args.chunk,
                  gains=gains, settle_tol=tol, dwell=dwell, sampled=mode)
    ctrl = tuned_controller(study)
    space = parse_tune(args.tune, name, ctrl)
    fixed = set(gains.get(name, {}))
    clash = sorted(fixed & {g.option for g in space.gains})
    if clash:
        raise ParameterError(f"--gain {name}.{clash[0]}: a gain held fixed cannot also be tuned (--tune); give one "
                             "of them")
    check_result_folder(args.out, files=FILES, what="--out")      # before the search, not after it
    if note and not args.quiet:
        print(note, file=sys.stderr)
    t0 = time.perf_counter()
    doc, info = tune(study, space, objective, constraints, budget=args.budget, heldout_seed=heldout,
                     population=args.population, threads=args.threads, scheduler=args.scheduler,
                     progress=not args.no_progress)
    write_results(doc, args.out, figures=not args.no_figures)
    total = time.perf_counter() - t0
    if not args.quiet:
        print(format_summary(doc))
        step = study.dt if study.sampled is None else study.sampled.ts
        steps = f"{int(round(study.t_final / step)):,} " + ("RK4 steps" if study.sampled is None else
                                                            f"samples of {study.sampled.ts:g} s")
        print(f"\n{doc['evaluations']} evaluations of {n:,} trajectories x {steps} (and 2 held out) in "
              f"{info['search_s']:.1f} s ({info['kind']}); {total:.1f} s in all")
        print(f"replay the best on the held-out draws: aftc montecarlo <the same study options> --seed {heldout} "
              + " ".join(doc["best"]["cli"]))
        print(f"wrote {args.out}/tune.json" + ("" if args.no_figures else ", objective.png and tradeoff.png"))
    if info["stopped"] == "interrupted":
        print(f"aftc tune: interrupted after {doc['evaluations']} evaluations; wrote the best so far",
              file=sys.stderr)
        from . import EXIT_INTERRUPTED

        return EXIT_INTERRUPTED
    if not doc["best"]["feasible"]:
        # the files are written (what was closest is worth seeing), but a script must not take them for a result
        print(f"aftc tune: no candidate met {', '.join(doc['settings']['constraints'])}; tune.json holds the one "
              "closest to it (exit 1)", file=sys.stderr)
        return 1
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "tune",
        help="choose a controller's gains by a robust Monte Carlo objective (CMA-ES), validated on held-out draws",
        description="Search the gains of one controller (--controller, default aftc) with CMA-ES (the optional "
                    "group 'tune': pip install 'aftc[tune]') to minimise a statistic of a Monte Carlo study "
                    "(--objective, default settle_p95) subject to constraints on others (--constraint, default "
                    "success_rate>=0.99). Every candidate runs on the same initial states, plant parameter draws "
                    "and disturbance scale (drawn from --seed); the baseline (the model's own gains) first. The "
                    "baseline and the best are then run on held-out draws (--heldout-seed) the search never saw. "
                    "With --sampled TS every candidate runs in the generated firmware loop, one study each. "
                    "Writes DIR/tune.json (settings, baseline, best with the aftc montecarlo options that replay it, "
                    "every evaluation), DIR/objective.png and DIR/tradeoff.png. Ctrl-C stops the search and writes "
                    "the best so far.",
    )
    add_model_options(p, gain_help="an option of the tuned controller held fixed, repeatable: NAME=V[,V...] or "
                                   "CONTROLLER.NAME=V[,V...] (--gain aftc_fixed.bounds=0.1,0.2) (default: the "
                                   "controller's)")
    # the model options' --controller names the controller tuned here (the model keeps its own)
    p._option_string_actions["--controller"].help = (
        "the controller whose gains are tuned, one of " + ", ".join(CONTROLLER_TITLES) + " (default: aftc, the model's "
        "AFTC law); a baseline takes over the model's eta, switch, rho and actuator limits, as in aftc montecarlo")
    t = p.add_argument_group("tuning")
    t.add_argument("--tune", default=None, metavar="NAME=LO:HI[:log],...",
                   help="the gains searched and their ranges, e.g. k1=1:20:log,eta=5:40; a gain with one value per "
                        "axis sets every axis, one per regressor is named per element (kappa0, kappa1, b_hat0_0) "
                        "(default: every tunable gain of the controller -- aftc: k1 k2 k3 k4 eta kappa0 kappa1 "
                        "b_hat0_0 b_hat0_1 -- over its documented range: the model's value divided and multiplied "
                        "by 4 on a log scale, [0, 4 d] linear for a gain that may be 0, [0, 1] at 0)")
    t.add_argument("--objective", default=None, metavar="EXPR",
                   help="what is minimised: settle_p95, settle_median, energy_median, chatter_median, u_max_p95, or "
                        "a weighted sum such as settle_p95+0.01*energy_median (default: settle_p95)")
    t.add_argument("--constraint", action="append", default=None, metavar="METRIC>=V|METRIC<=V",
                   help="a bound a candidate must meet, repeatable, e.g. success_rate>=0.99, u_max_p95<=50, "
                        "b_hat_final_max<=1, or relative to the baseline's training value, u_max_p95<=1.2*baseline "
                        "(u_max_p95<=baseline: no more than the model's gains); 'none' for none; given ones "
                        "replace the default (default: success_rate>=0.99)")
    t.add_argument("--budget", type=_integer, default=60, metavar="N",
                   help="candidate evaluations on the training draws, the baseline's included (default: "
                        "%(default)s)")
    t.add_argument("--population", type=_integer, default=None, metavar="K",
                   help="candidates per CMA-ES generation, >= 4 (default: CMA-ES's, 4 + floor(3 ln d) for d gains)")
    t.add_argument("--seed", type=seed_int, default=0, metavar="S",
                   help="seed of the training draws and of CMA-ES (default: %(default)s)")
    t.add_argument("--heldout-seed", type=seed_int, default=None, metavar="H",
                   help="seed of the held-out draws, != S (default: S + 1)")
    src = p.add_argument_group("the Monte Carlo study (as aftc montecarlo; one of --n or --x0)")
    src.add_argument("--n", type=positive_int, default=None, metavar="N",
                     help="draw N initial states uniformly from --box (default: --x0)")
    src.add_argument("--box", type=finite_float, nargs="+", default=None, metavar="LO HI",
                     help="LO HI for every state, or one pair per state (default: the model's, hps -3 3)")
    src.add_argument("--x0", type=path_with(".npy", ".csv"), default=None, metavar="FILE",
                     help="initial states from a file instead (the held-out study runs them too) (default: --n)")
    src.add_argument("--disturbance-scale", type=nonnegative_float, default=1.0, metavar="D",
                     help="multiply the plant's disturbance by D (one value: the study tuned on) (default: 1)")
    src.add_argument("--param-spread", type=parse_spread, default=None, metavar="NAME=REL,...",
                     help="draw each named plant parameter per trajectory uniformly in nominal * (1 +- REL), the "
                          "controller keeping the nominal model, e.g. h=0.2,b=0.1 (default: none)")
    src.add_argument("--t-final", type=positive_float, default=None, metavar="T",
                     help="horizon in s (default: the model's, hps 10)")
    src.add_argument("--dt", type=positive_float, default=None, metavar="DT",
                     help="RK4 step; not with --sampled, whose plant steps are TS / --substeps (default: the model's, "
                          "else 1e-3)")
    src.add_argument("--precision", choices=("double", "single"), default="double",
                     help="precision of the SIMD kernel (default: %(default)s)")
    src.add_argument("--chunk", type=positive_int, default=4096, metavar="K",
                     help="trajectories per chunk, a multiple of 16; the draws depend on it (default: %(default)s)")
    add_sampled_options(p)
    add_settle_options(p)
    p.add_argument("--threads", type=thread_count, default=None, metavar="K",
                   help="OpenMP threads per chunk here, at most 1024 (default: all CPUs available)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="evaluate the candidates on a dask.distributed cluster, e.g. tcp://10.0.0.5:8786 "
                        "(default: here)")
    p.add_argument("--out", type=Path, default="out/tune", metavar="DIR",
                   help="output folder, created if missing, replaced as a whole (default: %(default)s)")
    p.add_argument("--no-figures", action="store_true", help="write tune.json only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quiet", action="store_true", help="no table on the terminal")
    p.set_defaults(func=cmd_tune)
