"""Symbolic subcommands of ``aftc``: ``reproduce`` and ``simulate``.

``register(subparsers)`` adds both to the ``aftc`` parser; each command
function takes the parsed arguments and returns an exit code. Parameter errors
raised by the model (``ParameterError``) are turned into a message and exit
code 2 by the ``aftc`` entry point.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._closed_loop import ClosedLoop
from ._law import AFTCLaw, REGRESSORS, SWITCHES
from ._plants import PLANTS
from ._simulate import METHODS, simulate
from ._surface import NTSMSurface
from ._argtypes import finite_float as _float, positive_float as _positive_float

__all__ = ["register", "cmd_reproduce", "cmd_simulate"]

_TRAJ_SUFFIXES = (".csv", ".npz")
_PLOT_SUFFIXES = (".png", ".pdf", ".svg")


# -- argument types: each names what it expected and what it got ---------------


def _param(text: str):
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), _float(value)


def _path_with(suffixes):
    def check(text: str) -> Path:
        p = Path(text)
        if p.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"file name must end in {' or '.join(suffixes)}, got {text!r}")
        return p
    return check


def _scalar_or_list(values):
    return values[0] if len(values) == 1 else list(values)


# -- reproduce ------------------------------------------------------------------

def cmd_reproduce(args) -> int:
    """Run :func:`aftc_sym.reproduce` with the command-line options; return 0."""
    from ._reproduce import reproduce

    reproduce(args.out, switch=args.switch, rho=args.rho, method=args.method, dt=args.dt,
              t_final=args.t_final, lyapunov=not args.no_lyapunov, lyapunov_t_final=args.lyapunov_t_final,
              lyapunov_dt=args.lyapunov_dt, open_loop_t_final=args.open_loop_t_final,
              open_loop_periods=args.open_loop_periods, verbose=not args.quiet)
    if not args.quiet:
        print(f"wrote {args.out}/fig1..fig5 (*.png) and {args.out}/summary.json")
    return 0


def _add_law_options(p, *, what: str):
    p.add_argument("--switch", choices=SWITCHES, default="sign",
                   help="switching term: 'sign' = the paper's exact sign(s), 'boundary' = s/(|s|+rho) of "
                        "Remark 2 (default: %(default)s)")
    p.add_argument("--rho", type=_positive_float, default=0.01,
                   help="boundary-layer width rho in rad/s (units of s), used with --switch boundary "
                        "(default: %(default)s)")
    p.add_argument("--method", choices=METHODS, default="rk4",
                   help=f"{what} integrator: 'rk4' = fixed-step RK4 inside CasADi (handles the sign law), "
                        "'cvodes' = SUNDIALS CVODES, only with --switch boundary (default: %(default)s)")
    p.add_argument("--dt", type=_positive_float, default=1e-4, metavar="SEC",
                   help="RK4 step, or CVODES output spacing, in s (default: %(default)s)")
    p.add_argument("--t-final", type=_positive_float, default=10.0, metavar="SEC",
                   help="horizon in s, a whole multiple of --dt (default: %(default)s)")


def _register_reproduce(sub):
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's example: Figs. 1-5 and summary.json",
        description="Reproduce the paper's worked example (the chaotic horizontal platform system, Eq. 50, "
                    "under the AFTC law with the paper's gains, x(0) = (-2, 1)): writes "
                    "fig1_open_loop_phase.png ... fig5_estimates.png and summary.json into --out, and prints "
                    "a summary table.",
    )
    p.add_argument("--out", default="out/paper", metavar="DIR",
                   help="output folder, created if missing (default: %(default)s)")
    _add_law_options(p, what="closed-loop")
    p.add_argument("--no-lyapunov", action="store_true",
                   help="skip the open-loop Lyapunov exponent (summary value null; saves about 2 s) "
                        "(default: computed)")
    p.add_argument("--lyapunov-t-final", type=_positive_float, default=2000.0, metavar="SEC",
                   help="horizon of the Lyapunov estimate in s, whole seconds (default: %(default)s)")
    p.add_argument("--lyapunov-dt", type=_positive_float, default=2e-3, metavar="SEC",
                   help="RK4 step of the Lyapunov estimate in s, dividing 1 s (default: %(default)s)")
    p.add_argument("--open-loop-t-final", type=_positive_float, default=200.0, metavar="SEC",
                   help="length of the uncontrolled run drawn in Figs. 1a and 2, in s (default: %(default)s)")
    p.add_argument("--open-loop-periods", type=int, default=1000, metavar="N",
                   help="forcing periods 2 pi / w sampled for the Poincare section of Fig. 1b "
                        "(default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="print nothing (default: progress and a summary table)")
    p.set_defaults(func=cmd_reproduce)


# -- simulate -------------------------------------------------------------------

def _closed_loop_from(args) -> ClosedLoop:
    plant = PLANTS[args.plant]()
    surface = NTSMSurface(k1=_scalar_or_list(args.k1), k2=_scalar_or_list(args.k2),
                          k3=_scalar_or_list(args.k3), k4=_scalar_or_list(args.k4),
                          alpha1=_scalar_or_list(args.alpha1),
                          alpha2=None if args.alpha2 is None else _scalar_or_list(args.alpha2), n=plant.n)
    law = AFTCLaw(surface, eta=_scalar_or_list(args.eta), kappa=list(args.kappa),
                  b_hat0=None if args.b_hat0 is None else list(args.b_hat0), switch=args.switch, rho=args.rho,
                  regressors=args.regressors)
    return ClosedLoop(plant, law)


def cmd_simulate(args) -> int:
    """One closed-loop simulation written to ``--out`` (and plotted to ``--plot``); return 0."""
    cl = _closed_loop_from(args)
    params = dict(args.param or [])
    tr = simulate(cl, x0=args.x0, t_final=args.t_final, dt=args.dt, method=args.method, params=params)
    path = tr.save(args.out)
    if args.plot is not None:
        from ._figures import plot_trajectory

        law = "sign law" if args.switch == "sign" else f"boundary layer rho = {args.rho:g}"
        plot_trajectory(tr, args.plot, title=f"{cl.name}: {law}, {args.method} dt = {args.dt:g} s")
    settle = tr.first_time_below(tr.x_norm, 1e-3)
    reach = tr.first_time_below(tr.s_norm, 1e-2)
    print(f"wrote {path} ({tr.t.size} samples, {tr.info['integrator']}); "
          f"||x|| < 1e-3 from t = {settle:.4g} s, |s| < 1e-2 from t = {reach:.4g} s"
          + (f"; plot {args.plot}" if args.plot is not None else ""))
    return 0


def _register_simulate(sub):
    plants = ", ".join(f"{k}: {v().description}" for k, v in PLANTS.items())
    p = sub.add_parser(
        "simulate",
        help="one closed-loop simulation written to CSV or .npz",
        description="Simulate one closed loop (plant under the AFTC law of Eqs. (29)-(31)) and write the "
                    "trajectory t, x1, x2, z, s, u, b_hat to a CSV or .npz file. Gains default to the "
                    f"paper's example. Plants: {plants}.",
    )
    p.add_argument("--plant", choices=sorted(PLANTS), default="hps", help="plant model (default: %(default)s)")
    for name, default in (("k1", 5.0), ("k2", 10.0), ("k3", 10.0), ("k4", 5.0)):
        p.add_argument(f"--{name}", type=_float, nargs="+", default=[default], metavar="K",
                       help=f"surface gain {name} of Eq. (16), > 0, one value or one per axis "
                            f"(default: {default:g})")
    p.add_argument("--alpha1", type=_float, nargs="+", default=[0.5], metavar="A",
                   help="surface exponent alpha1 of Eq. (16), in (0, 1), dimensionless (default: 0.5)")
    p.add_argument("--alpha2", type=_float, nargs="+", default=None, metavar="A",
                   help="surface exponent alpha2; must equal 2 alpha1/(1+alpha1) "
                        "(default: derived from --alpha1)")
    p.add_argument("--eta", type=_float, nargs="+", default=[15.0], metavar="ETA",
                   help="reaching gain eta of Eq. (29) in 1/s, > 0 (default: 15)")
    p.add_argument("--kappa", type=_float, nargs="+", default=[1.0, 0.05], metavar="KAPPA",
                   help="adaptation gains kappa_i of Eqs. (30)-(31), > 0, one per regressor "
                        "(default: 1 0.05, the paper's kappa0 kappa1)")
    p.add_argument("--regressors", choices=sorted(REGRESSORS), default="state_norm",
                   help="disturbance-bound regressors: state_norm = (1, ||x||) as in the paper, "
                        "split_norm = (1, ||X1||, ||X2||) as in Remark 4 (default: %(default)s)")
    p.add_argument("--b-hat0", type=_float, nargs="+", default=None, metavar="B",
                   help="initial estimates b_hat_i(0), >= 0, one per regressor (default: all 0)")
    _add_law_options(p, what="closed-loop")
    p.add_argument("--x0", type=_float, nargs="+", default=None, metavar="X",
                   help="initial plant state X1(0) (rad) X2(0) (rad/s), 2n numbers "
                        "(default: the plant's, hps -2 1, pendulum 1 0)")
    p.add_argument("--param", type=_param, action="append", metavar="NAME=VALUE",
                   help="override a plant parameter, repeatable, e.g. --param h=11 (units of the plant's "
                        "equations; default: nominal values)")
    p.add_argument("--out", type=_path_with(_TRAJ_SUFFIXES), required=True, metavar="FILE",
                   help="trajectory file, .csv (header row, options as a JSON comment) or .npz (required)")
    p.add_argument("--plot", type=_path_with(_PLOT_SUFFIXES), default=None, metavar="FILE",
                   help="also plot states, u, |s| and the estimates to FILE.png/.pdf/.svg (default: no plot)")
    p.set_defaults(func=cmd_simulate)


def register(subparsers) -> None:
    """Add the ``reproduce`` and ``simulate`` subcommands to an argparse subparsers object.

    Examples
    --------
    >>> import argparse
    >>> parser = argparse.ArgumentParser(prog="aftc")
    >>> register(parser.add_subparsers(dest="command"))
    >>> args = parser.parse_args(["simulate", "--out", "run.csv", "--t-final", "1"])
    >>> args.plant, args.t_final, args.func.__name__
    ('hps', 1.0, 'cmd_simulate')
    """
    _register_reproduce(subparsers)
    _register_simulate(subparsers)
