"""``aftc verify``: a model's compiled code against its symbolic model, as a table; exit 1 above tolerance.

The comparisons are :func:`codegen.verify.run_verify`; this module only prints them, and for every
row that fails its worst point and a command that reproduces it.
"""

from __future__ import annotations

import shlex

from aftc_sym import EXIT_FAILED

from ._argtypes import finite_float, nonnegative_int, positive_float, seed_int
from ._options import CONTROLLER_OPTIONS, add_model_options, closed_loop_from_args

__all__ = ["register", "cmd_verify", "format_table", "format_failure", "reproduce_command"]


def format_table(rows) -> str:
    """The verification rows as a fixed-width text table, one block per section and note."""
    width = max([len(r.name) for r in rows] + [20])
    head = f"  {'check':{width}s} {'n':>7s} {'max abs':>10s} {'max rel':>10s}  {'tolerance':20s} result"
    out = []
    group = None
    for r in rows:
        if (r.section, r.note) != group:
            group = (r.section, r.note)
            out += ["", f"[{r.section}]" + (f" {r.note}" if r.note else ""), head]
        result = "ok" if r.passed else "FAIL"
        if r.tolerance == "not applicable":
            result += " (not applicable: see the note)"
        out.append(f"  {r.name:{width}s} {r.n:7d} {r.max_abs:10.2e} {r.max_rel:10.2e}  {r.tolerance:20s} {result}")
    return "\n".join(out).lstrip("\n")


def _values(v) -> str:
    return " ".join(str(x) for x in v) if isinstance(v, (list, tuple)) else str(v)


def reproduce_command(args, repro: str) -> str:
    """The ``aftc verify`` command line that reruns one row: the model options given, then the row's own."""
    words = ["aftc", "verify", "--model", args.model]
    if args.name is not None:
        words += ["--name", args.name]
    if args.controller is not None:
        words += ["--controller", args.controller]
    for key in CONTROLLER_OPTIONS:
        v = getattr(args, f"ctl_{key}", None)
        if v is not None:
            words += [f"--{key.replace('_', '-')}", *_values(v).split()]
    for opt, items in (("--gain", args.gain), ("--ref-param", args.ref_param)):
        for k, v in items or []:
            words += [opt, f"{k}={','.join(str(x) for x in (v if isinstance(v, (list, tuple)) else [v]))}"]
    for opt, items in (("--param", args.param), ("--model-param", args.model_param)):
        for k, v in items or []:
            words += [opt, f"{k}={v!r}"]
    if args.reference is not None:
        words += ["--reference", args.reference]
    if args.generated != "generated":
        words += ["--generated", args.generated]
    words += ["--seed", str(args.seed), "--points", str(args.points)]
    if args.box is not None:
        words += ["--box", *[repr(v) for v in args.box]]
    if args.t_final is not None:
        words += ["--t-final", repr(args.t_final)]
    words += ["--simd-trajectories", str(args.simd_trajectories)]
    if args.portable:
        words.append("--portable")
    if args.vector_width is not None:
        words += ["--vector-width", str(args.vector_width)]
    if args.no_cvodes:
        words.append("--no-cvodes")
    return shlex.join(words) + (" " + repro if repro else "")


def format_failure(row, args) -> str:
    """Two or three lines for a failing row: its worst point (state, t, output, value, reference) and the
    command that reproduces it."""
    w = row.worst or {}
    where = []
    for key in ("label", "where"):
        if key in w:
            where.append(str(w[key]))
    state = ", ".join(f"{k} = {w[k]}" for k in ("x", "xc") if k in w)
    t = f"t = {w['t']:.17g}" if "t" in w else ""
    head = f"FAIL {row.section} / {row.name}"
    lines = [head]
    if w:
        lines.append("  worst: " + "; ".join(p for p in (", ".join(where), state, t) if p)
                     + f"; output {w.get('output', '?')}: value {w['value']:.17g}, reference {w['reference']:.17g}"
                     + (f", tolerance {w['tolerance']:.3g}" if "tolerance" in w else ""))
    lines.append("  reproduce: " + reproduce_command(args, row.repro))
    return "\n".join(lines)


def cmd_verify(args) -> int:
    from ..verify import run_verify

    cl = closed_loop_from_args(args)
    only = None if args.only is None else [s for part in args.only for s in part.split(",") if s]
    rep = run_verify(cl, points=args.points, seed=args.seed, generated=args.generated,
                     cvodes=not args.no_cvodes, simd_trajectories=args.simd_trajectories, t_final=args.t_final,
                     box=args.box, only=only, point_index=args.point_index, portable=args.portable,
                     vector_width=args.vector_width)
    print(f"verify {rep.model}: compiled code from {rep.source}; flags {' '.join(rep.flags)}")
    print(format_table(rep.rows))
    bad = rep.failures()
    if bad:
        print()
        for r in bad:
            print(format_failure(r, args))
        print(f"\nFAILED: {len(bad)} of {len(rep.rows)} checks above tolerance")
        return EXIT_FAILED
    print(f"\nall {len(rep.rows)} checks within tolerance")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "verify", help="compare a model's compiled code with its symbolic model (table; exit 1 above tolerance)",
        description="Each generated function compiled versus CasADi's evaluation of the symbolic one at points "
                    "of the plant's box (random, corners and faces, x = 0, x1 = 0, x2 = 0, s = 0, and large "
                    "states only where the plant declares them valid), with the plant's and the controller's "
                    "parameters drawn apart and tolerances from the reference's own rounding sensitivity; "
                    "one whole trajectory versus aftc_sym's RK4; the batch entry versus separate symbolic runs; "
                    "the boundary-layer run versus CVODES; the SIMD batch kernel versus CasADi's generated code "
                    "over many trajectories, and the single-precision kernel step by step. The model folder "
                    "verified is DIR/<name> when it exists. A failing row prints its worst point and a command "
                    "that reproduces it. See docs/verify.md.")
    add_model_options(p)
    p.add_argument("--points", type=nonnegative_int, default=100,
                   help="random points per function, besides the box's corners and faces and the special points "
                        "(default 100)")
    p.add_argument("--box", type=finite_float, nargs="+", default=None, metavar="LO HI",
                   help="the box of (X1, X2) the points and initial states come from: LO HI for every state, or "
                        "one LO HI pair per state (default: the model's box)")
    p.add_argument("--seed", type=seed_int, default=0, help="random seed (default 0)")
    p.add_argument("--generated", default="generated", metavar="DIR",
                   help="verify DIR/<model> when present (default: generated); otherwise a fresh generation")
    p.add_argument("--no-cvodes", action="store_true", help="skip the comparison with CVODES (default: compare)")
    p.add_argument("--simd-trajectories", type=nonnegative_int, default=10000, metavar="N",
                   help="trajectories of the SIMD kernel versus CasADi's code at dt = 1e-3 (default 10000; 0 "
                        "skips it)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="T",
                   help="horizon of the trajectory comparisons in s (default: the model's, hps 10)")
    p.add_argument("--only", action="append", default=None, metavar="SECTION[,SECTION]",
                   help="run only these sections: functions, trajectory, batch, cvodes, simd, f32 (repeatable; "
                        "default: all)")
    p.add_argument("--point-index", type=nonnegative_int, default=None, metavar="I",
                   help="evaluate the functions at point I of the point list alone, as a failing row prints it "
                        "(default: every point)")
    p.add_argument("--portable", action="store_true",
                   help="build the SIMD kernels for any CPU of this architecture, without fast-math (default: "
                        "-march=native -ffast-math)")
    p.add_argument("--vector-width", type=int, choices=(128, 256, 512), default=None, metavar="BITS",
                   help="vector width the native SIMD build prefers: 128, 256 or 512 (default: the widest the "
                        "CPU has)")
    p.set_defaults(func=cmd_verify)
