"""``aftc compare``: every controller (AFTC and the baselines) on one scenario, measured side by side."""

from __future__ import annotations

from aftc_sym import ParameterError
from aftc_sym.core._catalog import CONTROLLER_TITLES, METHODS

from ._argtypes import finite_float, positive_float
from ._options import (add_model_options, add_settle_options, closed_loop_from_args, settle_from_args,
                       x0_from_args)

__all__ = ["register", "cmd_compare", "split_gains"]


def split_gains(items, names, base) -> dict:
    """``--gain [CONTROLLER.]NAME=V`` -> ``{controller: {NAME: V}}``.

    A name with a controller prefix goes to that controller; without one, to
    every controller of ``names`` that has the option (an error when none has),
    as each is built for the compared closed loop ``base``.
    """
    out = {n: {} for n in names}
    probe = None
    for key, value in items or []:
        ctrl, dot, opt = key.rpartition(".")
        if dot:
            if ctrl not in names:
                raise ParameterError(f"--gain {key}: {ctrl!r} is not among the compared controllers "
                                     f"({', '.join(names)})")
            targets = [ctrl]
        else:
            if probe is None:           # option names of every controller, built once
                from aftc_sym.controllers._baselines import controller_option_names

                probe = {n: set(controller_option_names(n, base.controller, base.plant)) for n in names}
            targets = [n for n in names if opt in probe[n]]
            if not targets:
                raise ParameterError(f"--gain {key}: no compared controller has an option {opt!r}; prefix it with "
                                     f"a controller (e.g. --gain smc.c=3)")
        for t in targets:
            if opt in out[t]:
                raise ParameterError(f"--gain {key} given twice for {t}")
            out[t][opt] = value
    return {k: v for k, v in out.items() if v}


def cmd_compare(args) -> int:
    import sys

    from aftc_sym import compare
    from aftc_sym.controllers._baselines import default_controllers

    names = list(CONTROLLER_TITLES) if args.controllers is None else [n.strip() for n in args.controllers.split(",")]
    for n in names:
        if n not in CONTROLLER_TITLES:
            raise ParameterError(f"--controllers: unknown controller {n!r}; known: {', '.join(CONTROLLER_TITLES)}")
    if args.controller is not None:
        raise ParameterError("--controller picks one controller; aftc compare runs several: use --controllers")
    items, args.gain = args.gain, None   # the model's own options only: --gain goes to the controllers
    base = closed_loop_from_args(args)
    if args.sampled is not None and args.dt != 1e-4:
        raise ParameterError("--dt: with --sampled the controller runs at its sample period; leave --dt out")
    gains = split_gains(items, names, base)
    if args.controllers is None:
        # compare() picks the default set itself (and records and, unless quiet, prints its notes)
        names, notes = default_controllers(base.controller, base.plant, gains)
        if args.quiet:
            for note in notes:
                print(f"note: {note}", file=sys.stderr)
        gains = {k: v for k, v in gains.items() if k in names}
    t_final = base.plant.horizon if args.t_final is None else args.t_final
    tol, dwell = settle_from_args(args, base)
    data = compare(base, controllers=None if args.controllers is None else names, gains=gains,
                   x0=x0_from_args(args, base), t_final=t_final, dt=args.dt, method=args.method,
                   singular_x0=args.singular_x0, out_dir=args.out, verbose=not args.quiet, settle_tol=tol,
                   dwell=dwell, sampled=args.sampled)
    if not args.quiet:
        from aftc_sym.studies._compare import format_comparison

        print(format_comparison(data))
        print(f"\nwrote {args.out}/comparison.json, comparison.md, comparison_states.png, comparison_control.png "
              "and comparison_sliding.png")
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="every controller (AFTC and the baselines) on one scenario: metrics table and overlay figures",
        description="Run the AFTC law and the controllers the paper argues against -- "
                    + "; ".join(f"{k}: {v}" for k, v in CONTROLLER_TITLES.items())
                    + " -- on the same model, initial state and integrator, and write DIR/comparison.json, "
                      "DIR/comparison.md (the same as tables) and overlay figures of the states, the control and "
                      "the sliding variables. Every baseline knows the plant's F and G (from --model-param), has "
                      "the model's reaching gain eta, switch and actuator limits, and a fixed switching gain K. "
                      "A singularity entry starts every controller on x1 = 0 (--singular-x0) and records the "
                      "control at t = 0: TSM and FTSM are infinite there (Remark 1).",
    )
    add_model_options(p, gain_help="an option of the compared controllers, repeatable: CONTROLLER.NAME=V[,V...] for "
                                   "one (--gain smc.c=3, --gain aftc_fixed.bounds=0,0), NAME=V for every controller "
                                   "that has it (--gain k_sw=2) (default: each controller's)")
    p.add_argument("--controllers", default=None, metavar="NAME,...",
                   help=f"which controllers, comma-separated (default: all: {','.join(CONTROLLER_TITLES)})")
    p.add_argument("--x0", type=finite_float, nargs="+", default=None, metavar="X",
                   help="initial plant state X1(0) X2(0), 2n numbers (default: the model's, hps -2 1)")
    p.add_argument("--method", choices=METHODS, default="rk4",
                   help="integrator: 'rk4' (fixed step, the exact sign law) or 'cvodes' (with --switch boundary) "
                        "(default: %(default)s)")
    p.add_argument("--dt", type=positive_float, default=1e-4, metavar="SEC",
                   help="RK4 step, or CVODES output spacing, in s (default: %(default)s)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="SEC",
                   help="horizon in s (default: the plant's horizon, hps 10)")
    p.add_argument("--sampled", type=positive_float, default=None, metavar="TS",
                   help="run every controller as a microcontroller does: the discrete step at sample period TS s "
                        "against the continuous plant (zero-order hold); the mode of --switch implicit "
                        "(default: the continuous-time closed loop)")
    p.add_argument("--singular-x0", type=finite_float, nargs=2, default=(0.0, 1.0), metavar=("X1", "X2"),
                   help="start of the singularity entry, on the line x1 = 0, x2 != 0 (per axis for n > 1) "
                        "(default: 0 1)")
    p.add_argument("--out", default="out/compare", metavar="DIR",
                   help="output folder, created if missing (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress lines and no table on the terminal")
    add_settle_options(p)
    p.set_defaults(func=cmd_compare)
