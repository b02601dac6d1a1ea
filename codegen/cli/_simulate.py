"""``aftc simulate``: one closed-loop run of any model written to CSV or .npz, optionally plotted.

With ``--sampled TS`` the run is the sampled-data loop of a microcontroller
(:func:`aftc_sym.discrete_closed_loop`): the discrete controller at period
``TS`` against the continuous plant, with plant sub-steps, measurement noise
and a one-sample delay as options.

``--open-loop`` integrates the plant alone with ``U = 0`` and
``--no-disturbance`` takes the disturbance ``D`` out of the plant, with or
without the controller: a physics check of a new plant (an undisturbed,
frictionless mechanism conserves its energy) and a look at what the
controller is up against.
"""

from __future__ import annotations

import math

import numpy as np

from aftc_sym import EXIT_DIVERGED, ParameterError
from aftc_sym.core._catalog import METHODS
from aftc_sym.core._files import atomic_write, check_writable_dir
from aftc_sym.simulation._metrics import (REACH_TOL, SETTLE_TOL, check_dwell, describe_settle_tol, settle_tol_json,
                                          settle_verdicts)

from ._argtypes import finite_float, path_with, positive_float
from ._options import (add_model_options, add_sampled_options, add_settle_options, closed_loop_from_args,
                       sampled_from_args, settle_from_args, x0_from_args)

__all__ = ["register", "cmd_simulate", "SETTLE_TOL", "REACH_TOL"]

DEFAULT_DT = 1e-4



def _settle_summary(tr, tol, dwell) -> str:
    """The settle verdict of a run: settled at t_s, late (below at the end for less than the dwell) or not."""
    e = tr.e
    v = settle_verdicts(tr.t, e, tol, dwell=dwell)
    d = check_dwell(dwell, float(tr.t[-1] - tr.t[0]))
    what = describe_settle_tol(tol)
    if tr.ref is not None:
        what = what.replace("||x1||", "||E1||").replace("||x2||", "||E2||").replace("||x||", "||E||")
    if v["settled"]:
        out = f"{what} from t = {float(v['settle_time']):.4g} s (settled: below for at least the dwell, {d:g} s)"
    elif v["late"]:
        out = f"{what} only in the last {d:g} s: late, not settled"
    else:
        out = f"not {what} at the end"
    return out + ("; marginal (the verdict changes with half or twice the tolerance)" if v["marginal"] else "")


def _summary(tr, tol=(SETTLE_TOL,), dwell=None) -> list:
    if not tr.finite:
        bad = np.nonzero(~np.isfinite(tr.as_table()).all(axis=1))[0]
        u_bad = np.nonzero(~np.isfinite(tr.u).all(axis=1))[0]
        if u_bad.size and u_bad[0] == bad[0] and np.isfinite(tr.x[bad[0]]).all():
            # the law itself gave a non-finite control at a finite state: a singular law (TSM on x1 = 0)
            return [f"the control is non-finite (singular) from t = {tr.t[u_bad[0]]:.4g} s at x = "
                    f"{', '.join(f'{v:g}' for v in tr.x[u_bad[0]])}; the run diverged from there"]
        return [f"the run diverged: non-finite values from t = {tr.t[bad[0]]:.4g} s"]
    parts = []
    reach = tr.first_time_below(tr.s_norm, REACH_TOL)
    parts.append(_settle_summary(tr, tol, dwell))
    parts.append(f"|s| < {REACH_TOL:g} from t = {reach:.4g} s" if math.isfinite(reach) else
                 f"|s| not below {REACH_TOL:g} at the end")
    if tr.info.get("method") == "sampled-data":
        last = tr.t >= tr.t[-1] - 1.0
        chatter = float(np.abs(np.diff(tr.u, axis=0)).sum() / max(tr.t[-1] - tr.t[0], 1e-300))
        parts.append(f"max ||x|| over the last second {float(tr.x_norm[last].max()):.3g}")
        parts.append(f"chattering sum |du| / T = {chatter:.3g}")
    return parts


def cmd_simulate(args) -> int:
    """One closed-loop simulation written to ``--out`` (and plotted to ``--plot``); return the exit code."""
    from aftc_sym import discrete_closed_loop, simulate, simulate_open_loop

    check_writable_dir(args.out, what="--out")          # before the run, not after it
    if args.plot is not None:
        check_writable_dir(args.plot, what="--plot")
    cl = closed_loop_from_args(args)
    args.x0 = x0_from_args(args, cl)
    if args.t_final is None:
        args.t_final = cl.plant.horizon
    if args.no_disturbance:
        cl = cl.without_disturbance()
    sampled = sampled_from_args(args)
    tol, dwell = settle_from_args(args, cl)
    if args.open_loop and (args.settle_tol is not None or args.settle_dwell is not None):
        raise ParameterError("--settle-tol / --settle-dwell: an open-loop run reports no settling; leave them out")
    if sampled and args.open_loop:
        raise ParameterError("--open-loop has no controller to sample; leave out --sampled or --open-loop")
    if sampled and args.dt is not None:
        raise ParameterError(f"--dt {args.dt:g}: the sampled-data loop steps the plant by --sampled TS / --substeps "
                             f"(here {sampled['ts']:g} s / {sampled['substeps']}); leave out --dt, or set --substeps")
    dt = DEFAULT_DT if args.dt is None else args.dt
    if args.open_loop:
        tr = simulate_open_loop(cl, x0=args.x0, t_final=args.t_final, dt=dt, method=args.method,
                                disturbance=not args.no_disturbance)
        how = f"{args.method} dt = {dt:g} s"
    elif sampled:
        if args.method != "rk4":
            raise ParameterError("--sampled runs the discrete controller with an RK4 plant; --method does not "
                                 "apply (give --method rk4 or leave it out)")
        tr = discrete_closed_loop(cl, x0=args.x0, t_final=args.t_final, **sampled)
        how = f"sampled Ts = {sampled['ts']:g} s" + (", noise" if sampled["noise"] is not None else "") + \
            (", delay" if sampled["delay"] else "")
    else:
        tr = simulate(cl, x0=args.x0, t_final=args.t_final, dt=dt, method=args.method)
        how = f"{args.method} dt = {dt:g} s"
    what = (f"{cl.plant.name}: {cl.plant.description}; open loop, U = 0" if args.open_loop else cl.describe()) \
        + ("; no disturbance" if args.no_disturbance else "")
    plot = None
    if args.plot is not None:
        from aftc_sym.studies._figures import render_trajectory

        # rendered before anything is written: a failing plot leaves no trajectory file behind
        plot = render_trajectory(tr, args.plot.suffix[1:], title=f"{what}; {how}")
    if not args.open_loop:
        tr.info["settle_tol"] = settle_tol_json(tol)
        tr.info["settle_dwell"] = check_dwell(dwell, float(tr.t[-1] - tr.t[0]))
    path = tr.save(args.out)
    if plot is not None:
        atomic_write(args.plot, plot)
    parts = [f"wrote {path} ({tr.t.size} samples, {tr.info['integrator']}"
             + (", open loop U = 0" if args.open_loop else "") + (", no disturbance" if args.no_disturbance else "")
             + ")"]
    if args.open_loop:
        finite = np.isfinite(tr.x).all(axis=1)
        if not finite.all():
            parts.append(f"the run diverged: non-finite values from t = {tr.t[np.argmin(finite)]:.4g} s")
        else:
            parts.append(f"||x|| from {tr.x_norm[0]:.4g} to {tr.x_norm[-1]:.4g}, largest {tr.x_norm.max():.4g}")
    else:
        parts += _summary(tr, tol, dwell)
    if args.plot is not None:
        parts.append(f"plot {args.plot}")
    print("; ".join(parts))
    finite = bool(np.isfinite(tr.x).all()) if args.open_loop else tr.finite
    return 0 if finite else EXIT_DIVERGED


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="one closed-loop simulation of a model written to CSV or .npz",
        description="Simulate one closed loop (any model: a built-in one or PATH.py:FUNCTION) and write the "
                    "trajectory (t, x, s, u and the controller's state) to a CSV or .npz file. Gains default to "
                    "the model's (for hps, the paper's example). Exit status 4 when the run diverged (the file is "
                    "written).",
    )
    add_model_options(p)
    p.add_argument("--method", choices=METHODS, default="rk4",
                   help="integrator: 'rk4' = fixed-step RK4 inside CasADi (handles the sign law), 'cvodes' = "
                        "SUNDIALS CVODES, only with a continuous law such as --switch boundary (default: %(default)s)")
    p.add_argument("--dt", type=positive_float, default=None, metavar="SEC",
                   help=f"RK4 step, or CVODES output spacing, in s; not with --sampled, whose plant steps are "
                        f"TS / --substeps (default: {DEFAULT_DT:g})")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="SEC",
                   help="horizon in s, a whole multiple of --dt (or of --sampled) (default: the plant's horizon, "
                        "hps 10)")
    p.add_argument("--x0", type=finite_float, nargs="+", default=None, metavar="X",
                   help="initial plant state X1(0) X2(0), 2n numbers (default: the model's, hps -2 1)")
    p.add_argument("--out", type=path_with(".csv", ".npz"), required=True, metavar="FILE",
                   help="trajectory file, .csv (the header row, then the metadata in # lines) or .npz (keys in "
                        "the README's \"Result files\") (required)")
    p.add_argument("--plot", type=path_with(".png", ".pdf", ".svg"), default=None, metavar="FILE",
                   help="also plot states, u, |s| and the controller state to FILE.png/.pdf/.svg (default: no plot)")
    add_sampled_options(p)
    p.add_argument("--open-loop", action="store_true",
                   help="integrate the plant alone with U = 0 (no controller; s is written as NaN) (default: the "
                        "closed loop)")
    p.add_argument("--no-disturbance", action="store_true",
                   help="take the disturbance D out of the plant, open or closed loop (default: the plant's "
                        "disturbance)")
    add_settle_options(p)
    p.set_defaults(func=cmd_simulate)
