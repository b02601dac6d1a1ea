"""``aftc batch``: many closed-loop trajectories through the compiled batch entry.

Initial states come from a file (``--x0 FILE``: ``.npy``, or ``.csv`` with one
row per trajectory and columns ``x1, x2``, an optional header row) or are
drawn uniformly (``--n N --seed S --box LO HI``). Per-trajectory plant
parameters come from ``--params FILE`` (``.npy`` with one full row per
trajectory, or ``.csv`` whose header names the parameters it sets; the rest
stay nominal). The result is written with :meth:`codegen.BatchResult.save`;
the throughput is printed as nanoseconds per trajectory-step and trajectories
per second.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from aftc_sym._argtypes import finite_float as _float
from aftc_sym._argtypes import positive_float as _positive_float
from aftc_sym._argtypes import positive_int as _positive_int

__all__ = ["register", "cmd_batch", "load_rows", "BACKENDS", "DEFAULT_BACKEND", "make_backend"]

#: Batch back ends of ``--backend``: name -> ``"module:callable"``; the
#: callable takes the closed loop and returns an object whose
#: ``batch(x0, *, t_final, dt, params, threads, progress)`` returns a
#: :class:`codegen.BatchResult`. Entries whose module is missing are skipped.
BACKENDS = {
    "casadi": "codegen._wrapper:CompiledModel.for_closed_loop",
    "simd": "codegen._simd_kernel:SimdBatch",
}
DEFAULT_BACKEND = "simd"


def _npz_path(text: str) -> Path:
    p = Path(text)
    if p.suffix.lower() != ".npz":
        raise argparse.ArgumentTypeError(f"file name must end in .npz, got {text!r}")
    return p


def load_rows(path) -> tuple:
    """``(header or None, (N, k) array)`` from a ``.npy`` or ``.csv`` file.

    A ``.csv`` may start with a header row of names; ``#`` lines are comments.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "x0.csv"
    >>> _ = f.write_text("x1,x2\\n-2,1\\n0.5,0\\n")
    >>> names, rows = load_rows(f)
    >>> names, rows.shape
    (['x1', 'x2'], (2, 2))
    """
    path = Path(path)
    if path.suffix.lower() == ".npy":
        return None, np.atleast_2d(np.load(path))
    if path.suffix.lower() != ".csv":
        raise ValueError(f"{path.name}: expected a .npy or .csv file")
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: no rows")
    header = None
    first = [c.strip() for c in lines[0].split(",")]
    try:
        [float(c) for c in first]
    except ValueError:
        header, lines = first, lines[1:]
    try:
        rows = np.array([[float(c) for c in ln.split(",")] for ln in lines], dtype=float)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if rows.ndim != 2 or (header is not None and rows.shape[1] != len(header)):
        raise ValueError(f"{path}: every row must have {len(header) if header else 'the same number of'} columns")
    return header, rows


def _resolve(spec: str):
    import importlib

    mod_name, _, attr = spec.partition(":")
    try:
        obj = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name != mod_name:
            raise
        return None
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def available_backends() -> list:
    """Names of :data:`BACKENDS` whose module imports."""
    return [name for name, spec in BACKENDS.items() if _resolve(spec) is not None]


def make_backend(name: str, cl, **options):
    """The back end ``name`` built for the closed loop ``cl``, with back-end ``options``."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {name!r}")
    factory = _resolve(BACKENDS[name])
    if factory is None:
        raise ValueError(f"backend {name!r} is not installed ({BACKENDS[name]} cannot be imported)")
    return factory(cl, **options)


def _initial_states(args, nx: int) -> tuple:
    if args.x0 is not None:
        header, x0 = load_rows(args.x0)
        if x0.ndim != 2 or x0.shape[1] != nx:
            raise ValueError(f"{args.x0}: expected {nx} columns (x1, x2) per row, got shape {x0.shape}")
        return x0, {"x0_file": str(args.x0)}
    lo, hi = args.box
    if not lo < hi:
        raise ValueError(f"--box LO HI needs LO < HI, got {lo} {hi}")
    rng = np.random.default_rng(args.seed)
    return rng.uniform(lo, hi, (args.n, nx)), {"n": args.n, "seed": args.seed, "box": [lo, hi]}


def _params(args, param_names, n_traj: int):
    if args.params is None:
        return None
    header, rows = load_rows(args.params)
    if rows.shape[0] != n_traj:
        raise ValueError(f"{args.params}: expected {n_traj} rows (one per trajectory), got {rows.shape[0]}")
    if header is None:
        return rows
    unknown = [h for h in header if h not in param_names]
    if unknown:
        raise ValueError(f"{args.params}: unknown parameter column(s) {unknown}; known: {list(param_names)}")
    return {h: rows[:, j] for j, h in enumerate(header)}


def cmd_batch(args) -> int:
    from ._cli_codegen import closed_loop_from_args

    cl = closed_loop_from_args(args)
    if args.portable and args.backend != "simd":
        raise ValueError(f"--portable applies to --backend simd only, got --backend {args.backend}")
    model = make_backend(args.backend, cl, **({"portable": True} if args.portable else {}))
    x0, source = _initial_states(args, 2 * cl.n)
    params = _params(args, cl.plant.param_names, x0.shape[0])
    res = model.batch(x0, t_final=args.t_final, dt=args.dt, params=params, threads=args.threads,
                      progress=not args.no_progress)
    res.info.update(source, t_final=args.t_final, dt=args.dt,
                    params_file=None if args.params is None else str(args.params))
    res.save(args.out)
    n, steps, wall = res.n_traj, res.info["n_steps"], res.info["wall_s"]
    settled = np.isfinite(res.settle_time)
    print(f"{cl.name} ({res.info.get('backend', args.backend)} back end): {n} trajectories x {steps} RK4 steps "
          f"({cl.law.switch} law) in {wall:.3f} s on {res.info.get('threads', '?')} thread(s): "
          f"{res.ns_per_step():.1f} ns per trajectory-step, {n / wall:.1f} trajectories per second")
    print(f"  flags {' '.join(res.info.get('flags', []))}")
    msg = f"  settled (||x|| < {res.info['settle_tol']:g} to the end): {int(settled.sum())} of {n}"
    if settled.any():
        msg += f", median settle time {float(np.median(res.settle_time[settled])):.3f} s"
    print(msg)
    if not res.finite.all():
        print(f"  non-finite: {int((~res.finite).sum())} trajectories")
    print(f"wrote {args.out}")
    return 0


def register(subparsers) -> None:
    from ._cli_codegen import add_model_arguments

    p = subparsers.add_parser(
        "batch", help="many closed-loop trajectories in compiled C, in parallel",
        description="Run the paper's closed loop (exact sign law unless told otherwise) from every initial "
                    "state, with RK4 in compiled C over all cores; write final states, estimates and settle "
                    "times to an .npz file.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--x0", type=Path, default=None, metavar="FILE",
                     help="initial states: .npy or .csv, one row per trajectory, columns x1, x2")
    src.add_argument("--n", type=_positive_int, default=None, metavar="N",
                     help="draw N initial states uniformly from the box instead")
    p.add_argument("--seed", type=int, default=0, help="random seed for --n (default 0)")
    p.add_argument("--box", type=_float, nargs=2, default=(-3.0, 3.0), metavar=("LO", "HI"),
                   help="box of --n: x1, x2 uniform in [LO, HI] (default -3 3)")
    p.add_argument("--t-final", type=_positive_float, required=True, metavar="T", help="horizon in seconds")
    p.add_argument("--dt", type=_positive_float, required=True, metavar="DT", help="RK4 step")
    p.add_argument("--out", type=_npz_path, required=True, metavar="OUT.npz", help="result file")
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="per-trajectory plant parameters: .npy with full rows, or .csv whose header names "
                        "the parameters it sets")
    p.add_argument("--threads", type=_positive_int, default=None, metavar="K",
                   help="threads (default: all CPUs available)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--backend", choices=sorted(BACKENDS), default=DEFAULT_BACKEND,
                   help=f"compiled batch back end (default {DEFAULT_BACKEND})")
    p.add_argument("--portable", action="store_true",
                   help="simd back end: build for any CPU of this architecture without fast-math "
                        "(default: -march=native -ffast-math, falling back to portable where the "
                        "compiler has no vector math)")
    add_model_arguments(p)
    p.set_defaults(func=cmd_batch)
