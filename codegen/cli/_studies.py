"""``aftc sampling`` and ``aftc drift``: the controller as firmware runs it, studied.

Both run the generated firmware controller in the compiled sampled-data loop
and write a JSON file, a Markdown table and a figure into ``--out``; see
:mod:`codegen.embedded._studies`.
"""

from __future__ import annotations

from aftc_sym.core._files import check_result_folder

from ._argtypes import finite_float, nonnegative_float, positive_float, seed_int, thread_count
from ._options import (add_model_options, add_settle_options, closed_loop_from_args, noise_from_args, settle_from_args,
                       x0_from_args)

__all__ = ["register", "cmd_sampling", "cmd_drift"]


def cmd_sampling(args) -> int:
    from ..embedded._studies import SAMPLING_FILES, sampling_study, sampling_table

    check_result_folder(args.out, files=SAMPLING_FILES, what="--out")     # before the study, not after it
    cl = closed_loop_from_args(args)
    tol, dwell = settle_from_args(args, cl)
    data = sampling_study(cl, args.out, ts_values=args.ts, noise=noise_from_args(args, cl), t_final=args.t_final,
                          x0=x0_from_args(args, cl), seed=args.noise_seed, threads=args.threads,
                          verbose=not args.quiet, settle_tol=tol, dwell=dwell)
    if not args.quiet:
        print(sampling_table(data))
    print(f"wrote {args.out}/sampling.json, sampling.md and sampling.png ({data['wall_s']:.1f} s)")
    return 0


def cmd_drift(args) -> int:
    from ..embedded._studies import DRIFT_FILES, drift_study, drift_table

    check_result_folder(args.out, files=DRIFT_FILES, what="--out")
    cl = closed_loop_from_args(args)
    data = drift_study(cl, args.out, hours=args.hours, ts=args.ts, noise=noise_from_args(args, cl),
                       dead_zone=args.epsilon, leakage=args.sigma, record=args.record, x0=x0_from_args(args, cl), seed=args.noise_seed, threads=args.threads,
                       verbose=not args.quiet)
    if not args.quiet:
        print(drift_table(data))
    print(f"wrote {args.out}/drift.json, drift.md and drift.png ({data['wall_s']:.1f} s)")
    return 0


def _common(p, noise_help):
    p.add_argument("--noise", type=nonnegative_float, nargs="+", default=None, metavar="STD",
                   help=noise_help + " (default: 1e-4 on every x1 and 1e-3 on every x2, for the paper's example "
                                     "an encoder of about 1e-4 rad and a rate differentiated from it)")
    p.add_argument("--noise-seed", type=seed_int, default=0, metavar="S",
                   help="seed of the noise (default: %(default)s)")
    p.add_argument("--x0", type=finite_float, nargs="+", default=None, metavar="X",
                   help="initial plant state (default: the model's)")
    p.add_argument("--threads", type=thread_count, default=None, metavar="K",
                   help="threads, at most 1024 (MAX_THREADS) (default: all CPUs available)")
    p.add_argument("--quiet", action="store_true", help="print only the files written (default: progress and table)")


def register(sub) -> None:
    p = sub.add_parser(
        "sampling", help="the firmware controller against the sample period, with and without noise and delay",
        description="Run the generated firmware controller in the sampled-data loop (zero-order hold, the "
                    "continuous plant between samples) at each sample period, without noise, with measurement "
                    "noise, and with noise and a one-sample delay; write the settle time, the largest ||x|| over "
                    "the last second, the chattering and the final estimates as sampling.json, sampling.md and "
                    "sampling.png.")
    add_model_options(p)
    p.add_argument("--ts", type=positive_float, nargs="+", default=[1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2],
                   metavar="TS", help="sample periods in s (default: 1e-4 2e-4 5e-4 1e-3 2e-3 5e-3 1e-2)")
    p.add_argument("--t-final", type=positive_float, default=10.0, metavar="T",
                   help="horizon in s, a whole multiple of every --ts (default: %(default)s)")
    p.add_argument("--out", default="out/sampling", metavar="DIR", help="output folder (default: %(default)s)")
    _common(p, "standard deviation of the measurement noise, one value for every state or one per state")
    add_settle_options(p)
    p.set_defaults(func=cmd_sampling)

    p = sub.add_parser(
        "drift", help="the adaptive estimates over hours of operation with noise, and the remedies",
        description="Run the generated firmware controller in the sampled-data loop with measurement noise for "
                    "--hours, as given and with the remedies against estimate drift (a dead zone, leakage, both); "
                    "record the estimates and the largest ||x||; write drift.json, drift.md and drift.png.")
    add_model_options(p)
    p.add_argument("--hours", type=positive_float, default=24.0, metavar="H",
                   help="simulated time in hours (default: %(default)s; about 20 s of computing per variant)")
    p.add_argument("--ts", type=positive_float, default=1e-3, metavar="TS", help="sample period in s (default: %(default)s)")
    p.add_argument("--epsilon", type=positive_float, default=5e-3, metavar="EPS",
                   help="dead zone of the remedy: adaptation stops while ||s|| < EPS (default: %(default)s)")
    p.add_argument("--sigma", type=positive_float, default=1e-2, metavar="SIGMA",
                   help="leakage of the remedy: b_hat' = ... - SIGMA b_hat (default: %(default)s)")
    p.add_argument("--record", type=positive_float, default=60.0, metavar="SEC",
                   help="record the estimates every SEC seconds (default: %(default)s)")
    p.add_argument("--out", default="out/drift", metavar="DIR", help="output folder (default: %(default)s)")
    _common(p, "standard deviation of the measurement noise, one value for every state or one per state")
    p.set_defaults(func=cmd_drift)
