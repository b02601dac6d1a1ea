"""``aftc reproduce``: a worked example end to end (the paper's: Figs. 1-5 and summary.json; arm2: Remark 4)."""

from __future__ import annotations

import argparse

from aftc_sym.core._catalog import METHODS
from aftc_sym.core._files import check_result_folder

from ._argtypes import positive_float, positive_int
from ._options import add_model_options, add_settle_options, closed_loop_from_args

__all__ = ["register", "cmd_reproduce", "EXAMPLES"]

def _tol(args):
    """``--settle-tol`` as given (one or two numbers), or None for the example's own measure."""
    from aftc_sym import ParameterError

    tol = args.settle_tol
    if tol is not None and len(tol) not in (1, 2):
        raise ParameterError(f"--settle-tol takes one value (on ||x||) or two (on ||x1|| and ||x2||), got "
                             f"{len(tol)} values {list(tol)}")
    return tol


def _run_hps(args, cl) -> str:
    from aftc_sym import reproduce

    reproduce(args.out, cl=cl, method=args.method, dt=args.dt,
              t_final=10.0 if args.t_final is None else args.t_final,
              lyapunov=not args.no_lyapunov, lyapunov_t_final=args.lyapunov_t_final, lyapunov_dt=args.lyapunov_dt,
              open_loop_t_final=args.open_loop_t_final, open_loop_periods=args.open_loop_periods,
              verbose=not args.quiet, settle_tol=_tol(args), dwell=args.settle_dwell)
    return f"{args.out}/fig1..fig5 (*.png) and {args.out}/summary.json"


def _run_arm2(args, cl) -> str:
    from aftc_sym.studies._reproduce_arm2 import reproduce_arm2

    s = reproduce_arm2(args.out, cl=cl, method=args.method, dt=args.dt, t_final=args.t_final,
                       verbose=not args.quiet, settle_tol=_tol(args), dwell=args.settle_dwell)
    return ", ".join(f"{args.out}/{f}" for f in s["figures"]) + f" and {args.out}/summary.json"


#: worked examples: model name -> (what ``reproduce`` writes, the function that runs it)
EXAMPLES = {
    "hps": ("the paper's Section 4: the chaotic HPS of Eq. (50), Figs. 1-5 and summary.json", _run_hps),
    "arm2": ("Remark 4: the two-link manipulator, a regulation and a tracking scenario with the plant's links "
             "heavier than the controller's model, one figure each and summary.json", _run_arm2),
}


def cmd_reproduce(args) -> int:
    """Run the example with the command-line options; return 0."""
    from aftc_sym import ParameterError

    if args.model not in EXAMPLES:
        raise ParameterError(f"--example must be one of {sorted(EXAMPLES)} (the worked examples), got "
                             f"{args.model!r}; for other models use `aftc simulate`")
    from aftc_sym.studies._reproduce import RESULT_FILES as HPS_FILES
    from aftc_sym.studies._reproduce_arm2 import RESULT_FILES as ARM2_FILES

    # before the run, not after it; the folder is replaced as a whole at the end
    check_result_folder(args.out, files={"hps": HPS_FILES, "arm2": ARM2_FILES}[args.model], what="--out")
    cl = closed_loop_from_args(args)
    wrote = EXAMPLES[args.model][1](args, cl)
    if not args.quiet:
        print(f"wrote {wrote}")
    return 0


def register(sub) -> None:
    examples = "; ".join(f"{k}: {v[0]}" for k, v in EXAMPLES.items())
    p = sub.add_parser(
        "reproduce",
        help="reproduce a worked example (default: the paper's, Figs. 1-5 and summary.json)",
        description="Reproduce a worked example and print a summary table. Examples: " + examples + ". The "
                    "paper's: the chaotic horizontal platform system (Eq. 50) under the AFTC law with the "
                    "paper's gains from x(0) = (-2, 1); writes fig1_open_loop_phase.png ... fig5_estimates.png "
                    "and summary.json into --out. Controller options (--switch, --eta, ...) change the example. "
                    "The Lyapunov and open-loop options are the paper's example's alone.",
    )
    add_model_options(p, params=False)
    p.add_argument("--example", dest="model", metavar="NAME", default=argparse.SUPPRESS,
                   help=f"the same as --model: which worked example, {' or '.join(EXAMPLES)} (default: hps)")
    p.add_argument("--out", default="out/paper", metavar="DIR",
                   help="output folder, created if missing (default: %(default)s)")
    p.add_argument("--method", choices=METHODS, default="rk4",
                   help="closed-loop integrator: 'rk4' = fixed-step RK4 inside CasADi (handles the sign law), "
                        "'cvodes' = SUNDIALS CVODES, only with --switch boundary (default: %(default)s)")
    p.add_argument("--dt", type=positive_float, default=1e-4, metavar="SEC",
                   help="RK4 step, or CVODES output spacing, in s (default: %(default)s)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="SEC",
                   help="horizon in s, a whole multiple of --dt (default: 10 for hps; 6 and 10 for the two "
                        "scenarios of arm2)")
    p.add_argument("--no-lyapunov", action="store_true",
                   help="skip the open-loop Lyapunov exponent (summary value null; saves about 2 s) "
                        "(default: computed)")
    p.add_argument("--lyapunov-t-final", type=positive_float, default=2000.0, metavar="SEC",
                   help="horizon of the Lyapunov estimate in s, whole seconds (default: %(default)s)")
    p.add_argument("--lyapunov-dt", type=positive_float, default=2e-3, metavar="SEC",
                   help="RK4 step of the Lyapunov estimate in s, dividing 1 s (default: %(default)s)")
    p.add_argument("--open-loop-t-final", type=positive_float, default=200.0, metavar="SEC",
                   help="length of the uncontrolled run drawn in Figs. 1a and 2, in s (default: %(default)s)")
    p.add_argument("--open-loop-periods", type=positive_int, default=1000, metavar="N",
                   help="forcing periods 2 pi / w sampled for the Poincare section of Fig. 1b "
                        "(default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="print nothing (default: progress and a summary table)")
    add_settle_options(p)
    p.set_defaults(func=cmd_reproduce)
