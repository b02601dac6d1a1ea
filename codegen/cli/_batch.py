"""``aftc batch``: many closed-loop trajectories of a model through a compiled batch back end.

Initial states come from a file (``--x0 FILE``: ``.npy`` with one row per
trajectory, or ``.csv`` with an optional header naming the state columns) or
are drawn uniformly (``--n N --seed S --box LO HI``). The simulated plant's
parameters per trajectory come from ``--params FILE`` and the controller's
from ``--model-params FILE`` (``.npy`` with full rows, or ``.csv`` whose
header names the parameters it sets; the rest keep the model's defaults). The
result is written with :meth:`codegen.BatchResult.save`; the throughput is
printed as nanoseconds per trajectory-step and trajectories per second.
"""

from __future__ import annotations

import warnings

import numpy as np

from aftc_sym import EXIT_DIVERGED, ParameterError, describe_settle_tol
from aftc_sym.core._files import check_writable_dir

from .._batch_inputs import initial_states, param_table
from .._batch_result import marginal_message
from ._argtypes import finite_float, path_with, positive_float, positive_int, seed_int, thread_count
from ._options import (add_model_options, add_sampled_options, add_settle_options, closed_loop_from_args,
                       model_option_values, sampled_from_args, settle_from_args)

__all__ = ["register", "cmd_batch", "BACKENDS", "DEFAULT_BACKEND", "make_backend", "model_dt"]

#: Batch back ends of ``--backend``: name -> ``"module:callable"``; the callable takes the closed
#: loop (and back-end options) and returns an object whose ``batch(x0, *, t_final, dt, params,
#: model_params, threads, progress)`` returns a :class:`codegen.BatchResult`.
BACKENDS = {
    "casadi": "codegen.casadi_c._wrapper:CompiledModel.for_closed_loop",
    "simd": "codegen.simd._batch:SimdBatch",
}
DEFAULT_BACKEND = "simd"
DEFAULT_DT = 1e-3


def _resolve(spec: str):
    import importlib

    mod_name, _, attr = spec.partition(":")
    obj = importlib.import_module(mod_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def make_backend(name: str, cl, **options):
    """The back end ``name`` built for the closed loop ``cl``, with back-end ``options``."""
    if name not in BACKENDS:
        raise ParameterError(f"backend must be one of {sorted(BACKENDS)}, got {name!r}")
    return _resolve(BACKENDS[name])(cl, **options)


def model_dt(cl, dt=None) -> float:
    """``dt`` if given, else the plant's declared ``dt``, else :data:`DEFAULT_DT`."""
    if dt is not None:
        return float(dt)
    return float(cl.plant.dt) if getattr(cl.plant, "dt", None) is not None else DEFAULT_DT


def _median(values: np.ndarray) -> float:
    # np.median imports numpy.ma (about 10 ms of the command's start-up) to look for masked arrays
    v = np.sort(values)
    n = v.size
    return float(v[n // 2]) if n % 2 else float(0.5 * (v[n // 2 - 1] + v[n // 2]))


def _warm_key(args) -> str | None:
    """The warm-start key of a batch the SIMD kernel runs with the model's own parameters, else None."""
    if args.backend not in (None, "simd") or args.sampled is not None or args.params is not None \
            or args.model_params is not None:
        return None
    import os

    from ..simd import _record, _warm

    # the build request too: a record is written with its build record, so one without the other is stale
    return _warm.loop_key(model_option_values(args), precision=args.precision,
                          build={"portable": bool(args.portable), "cc": os.environ.get("CC"),
                                 "cpu": _record.cpu_identity()})


def _warm_start(key: str, args):
    """``(closed loop facts, SimdBatch)`` from the warm-start record of ``key``; ``(None, None)`` without one.

    A record that is there but cannot be used is said in one line on stderr; the caller builds the kernel from
    the model (and records it again).
    """
    import sys

    from .._cache import trusted_root
    from ..simd import _warm
    from ..simd._batch import SimdBatch

    try:
        cl = _warm.read(trusted_root(None), key)
        if cl is None:
            return None, None
        return cl, SimdBatch(cl, precision=args.precision, portable=bool(args.portable))
    except _warm.StaleRecord as exc:
        print(f"aftc batch: the kernel's warm-start record is not usable ({exc}); building it from the model",
              file=sys.stderr)
        return None, None


def cmd_batch(args) -> int:
    check_writable_dir(args.out, what="--out")
    # A model the SIMD kernel ran before is found again from its options (no CasADi, no SX graph).
    key = _warm_key(args)
    cl, model = _warm_start(key, args) if key is not None else (None, None)
    warm = model is not None
    if cl is None:
        cl = closed_loop_from_args(args)
    sampled = sampled_from_args(args)
    backend = args.backend or ("firmware" if sampled else DEFAULT_BACKEND)
    if sampled and backend != "firmware":
        raise ParameterError(f"--sampled runs the generated firmware loop; --backend {backend} does not apply")
    if sampled and args.dt is not None:
        raise ParameterError(f"--dt {args.dt:g}: the sampled-data loop steps the plant by --sampled TS / --substeps "
                             f"(here {sampled['ts']:g} s / {sampled['substeps']}); leave out --dt, or set --substeps")
    dt = model_dt(cl, args.dt)
    if not sampled and backend == "firmware":
        raise ParameterError("--backend firmware is the sampled-data loop: give --sampled TS")
    if args.portable and backend != "simd":
        raise ParameterError(f"--portable applies to --backend simd only, got --backend {backend}")
    if args.precision != "double" and backend not in ("simd", "firmware"):
        raise ParameterError(f"--precision {args.precision} applies to --backend simd and to the firmware loop "
                             f"(--sampled TS); the {backend} back end is double precision")
    if (args.x0 is None) == (args.n is None):
        raise ParameterError("give the initial states either as a file (--x0 FILE) or as a count (--n N)")
    x0, source = initial_states(cl, x0_file=args.x0, n=args.n, seed=args.seed, box=args.box)
    params = param_table(cl, args.params, x0.shape[0], "plant")
    model_params = param_table(cl, args.model_params, x0.shape[0], "model")
    t_final = cl.plant.horizon if args.t_final is None else args.t_final
    tol, dwell = settle_from_args(args, cl)
    with warnings.catch_warnings():
        # the back ends warn about non-finite trajectories for API callers; here the summary says it, once
        warnings.filterwarnings("ignore", message=r".*non-finite state", category=RuntimeWarning)
        if sampled:
            from ..embedded._sampled import SampledLoop

            loop = SampledLoop(cl, precision=args.precision)
            res = loop.run(x0, t_final=t_final, params=params, model_params=model_params, threads=args.threads,
                           progress=not args.no_progress, settle_tol=tol, dwell=dwell, **sampled)
        else:
            options = {"portable": True} if args.portable else {}
            if backend == "simd":
                options["precision"] = args.precision
            if model is None:
                model = make_backend(backend, cl, **options)
            res = model.batch(x0, t_final=t_final, dt=dt, params=params, model_params=model_params,
                              threads=args.threads, progress=not args.no_progress, settle_tol=tol,
                              dwell=dwell)
    res.info.update(source, t_final=t_final, spec=cl.spec.to_json() if cl.spec else None,
                    params_file=None if args.params is None else str(args.params),
                    model_params_file=None if args.model_params is None else str(args.model_params))
    if not sampled:
        res.info["dt"] = dt
    if key is not None and not warm:
        from .._cache import trusted_root
        from ..simd import _warm

        _warm.write(trusted_root(None), key, cl, model.kernel.src)
    res.save(args.out)
    n, steps, wall = res.n_traj, res.info["n_steps"], res.info["wall_s"]
    settled = res.settled
    what = "samples" if sampled else "RK4 steps"
    print(f"{cl.name} ({res.info.get('backend', backend)} back end): {n} trajectories x {steps} {what} "
          f"({cl.controller.describe()}) in {wall:.3f} s on {res.info.get('threads', '?')} thread(s): "
          f"{res.ns_per_step():.1f} ns per trajectory-step, {n / wall:.1f} trajectories per second")
    print(f"  flags {' '.join(res.info.get('flags', []))}")
    if "precision" in res.info:
        width = res.info.get("vector_width")
        print(f"  {res.info['precision']} precision; {f'{width}-bit' if width else 'vector width unknown:'} "
              f"vectors ({res.info.get('vector_isa')}; {res.info.get('vector_source')})")
    for note in res.info.get("notes", []):
        print(f"  note: {note}")
    msg = (f"  settled ({describe_settle_tol(res.info['settle_tol'])} to the end, for at least "
           f"{res.info['settle_dwell']:g} s): {int(settled.sum())} of {n}")
    if settled.any():
        msg += f", median settle time {_median(res.settle_time[settled]):.3f} s"
    print(msg + f"; late {int(res.late.sum())}, marginal {int(res.marginal.sum())}")
    note = marginal_message(res.marginal, res.settled, res.x_final, res.finite, res.info["settle_tol"], res.info["dt"],
                            None if sampled else t_final, step="sampled" if sampled else "dt")
    if note:
        print("  " + note)
    if sampled:
        m = res.metrics
        print(f"  max ||x|| over the last second: median {float(np.median(m['band'])):.3g}, largest "
              f"{float(np.max(m['band'])):.3g}; chattering sum |du| / T: median {float(np.median(m['chatter'])):.3g}; "
              f"samples refused: {int(m['refused'].sum())}")
    print(f"wrote {args.out}")
    if not res.finite.all():
        # exit 4 as `aftc simulate` does for a run that diverged: the result is written, but it is not a success
        print(f"{int((~res.finite).sum())} of {n} trajectories diverged (a non-finite state); the result is "
              f"written to {args.out} all the same")
        return EXIT_DIVERGED
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch", help="many closed-loop trajectories of a model in compiled C, in parallel",
        description="Run a model's closed loop from every initial state, with RK4 in compiled C over all cores; "
                    "write final states, controller states and settle times to an .npz file. Exit status 4 when "
                    "trajectories diverged (the file is written; one line says how many).")
    add_model_options(p)
    src = p.add_argument_group("initial states (one of --x0 or --n)")
    src.add_argument("--x0", type=path_with(".npy", ".csv"), default=None, metavar="FILE",
                     help="initial states: .npy or .csv, one row per trajectory, columns x1, x2 (a .csv header "
                          "may name them in any order) (default: --n)")
    src.add_argument("--n", type=positive_int, default=None, metavar="N",
                     help="draw N initial states uniformly from the box instead (default: --x0)")
    src.add_argument("--seed", type=seed_int, default=0, help="random seed for --n (default 0)")
    src.add_argument("--box", type=finite_float, nargs="+", default=None, metavar="LO HI",
                     help="box of --n: LO HI for every state, or one LO HI pair per state (default: the model's, "
                          "hps -3 3)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="T",
                   help="horizon in seconds, a whole multiple of --dt (default: the model's, hps 10)")
    p.add_argument("--dt", type=positive_float, default=None, metavar="DT",
                   help=f"RK4 step; not with --sampled, whose plant steps are TS / --substeps (default: the "
                        f"model's, else {DEFAULT_DT:g}; see the README for why not simulate's 1e-4)")
    p.add_argument("--out", type=path_with(".npz"), required=True, metavar="OUT.npz", help="result file")
    p.add_argument("--params", type=path_with(".npy", ".csv"), default=None, metavar="FILE",
                   help="per-trajectory parameters of the simulated plant: .npy with full rows, or .csv whose "
                        "header names the parameters it sets (default: the model's)")
    p.add_argument("--model-params", type=path_with(".npy", ".csv"), default=None, metavar="FILE",
                   help="per-trajectory parameters the controller believes (p_model), the same way (default: the "
                        "model's)")
    p.add_argument("--threads", type=thread_count, default=None, metavar="K",
                   help="threads, at most 1024 (MAX_THREADS) (default: all CPUs available)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (default: a bar on runs longer than half a second)")
    p.add_argument("--backend", choices=sorted(BACKENDS) + ["firmware"], default=None,
                   help=f"compiled batch back end; 'firmware' is the generated firmware controller in the "
                        f"sampled-data loop, which --sampled selects (default: {DEFAULT_BACKEND}, or firmware "
                        f"with --sampled)")
    p.add_argument("--precision", choices=("double", "single"), default="double",
                   help="simd back end: state and estimates in double or single precision (float: twice the "
                        "trajectories per vector; on the paper's box every settled / not-settled verdict unchanged, "
                        "settle times within tens of ms, final estimates within 2e-4 relative; see the README); with "
                        "--sampled, the precision of the firmware controller (default: %(default)s)")
    p.add_argument("--portable", action="store_true",
                   help="simd back end: build for any CPU of this architecture without fast-math "
                        "(default: -march=native -ffast-math, falling back to portable where the "
                        "compiler has no vector math)")
    add_sampled_options(p)
    add_settle_options(p)
    p.set_defaults(func=cmd_batch)
