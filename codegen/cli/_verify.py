"""``aftc verify``: a model's compiled code against its symbolic model, as a table; exit 1 above tolerance.

The comparisons are :func:`codegen.verify.run_verify`; this module only prints them.
"""

from __future__ import annotations

from aftc_sym import EXIT_FAILED

from ._argtypes import nonnegative_int, positive_float, positive_int, seed_int
from ._options import add_model_options, closed_loop_from_args

__all__ = ["register", "cmd_verify", "format_table"]


def format_table(rows) -> str:
    """The verification rows as a fixed-width text table, one block per section and note."""
    width = max([len(r.name) for r in rows] + [20])
    head = f"  {'check':{width}s} {'n':>7s} {'max abs':>10s} {'max rel':>10s}  {'tolerance':18s} result"
    out = []
    group = None
    for r in rows:
        if (r.section, r.note) != group:
            group = (r.section, r.note)
            out += ["", f"[{r.section}]" + (f" {r.note}" if r.note else ""), head]
        out.append(f"  {r.name:{width}s} {r.n:7d} {r.max_abs:10.2e} {r.max_rel:10.2e}  {r.tolerance:18s} "
                   f"{'ok' if r.passed else 'FAIL'}")
    return "\n".join(out).lstrip("\n")


def cmd_verify(args) -> int:
    from ..verify import run_verify

    cl = closed_loop_from_args(args)
    rep = run_verify(cl, points=args.points, seed=args.seed, generated=args.generated,
                     cvodes=not args.no_cvodes, simd_trajectories=args.simd_trajectories, t_final=args.t_final)
    print(f"verify {rep.model}: compiled code from {rep.source}; flags {' '.join(rep.flags)}")
    print(format_table(rep.rows))
    bad = rep.failures()
    if bad:
        print(f"\nFAILED: {len(bad)} of {len(rep.rows)} checks above tolerance")
        return EXIT_FAILED
    print(f"\nall {len(rep.rows)} checks within tolerance")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "verify", help="compare a model's compiled code with its symbolic model (table; exit 1 above tolerance)",
        description="Each generated function compiled versus CasADi's evaluation of the symbolic one at "
                    "random and awkward points (with the plant's and the controller's parameters drawn apart); "
                    "one whole trajectory versus aftc_sym's RK4; the batch entry versus separate symbolic runs; "
                    "the boundary-layer run versus CVODES; the SIMD batch kernel versus CasADi's generated code "
                    "over many trajectories. The model folder verified is DIR/<name> when it exists.")
    add_model_options(p)
    p.add_argument("--points", type=positive_int, default=100,
                   help="random points per function, besides the awkward ones (default 100)")
    p.add_argument("--seed", type=seed_int, default=0, help="random seed (default 0)")
    p.add_argument("--generated", default="generated", metavar="DIR",
                   help="verify DIR/<model> when present (default: generated); otherwise a fresh generation")
    p.add_argument("--no-cvodes", action="store_true", help="skip the comparison with CVODES (default: compare)")
    p.add_argument("--simd-trajectories", type=nonnegative_int, default=10000, metavar="N",
                   help="trajectories of the SIMD kernel versus CasADi's code at dt = 1e-3 (default 10000; 0 "
                        "skips it)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="T",
                   help="horizon of the trajectory comparisons in s (default: the model's, hps 10)")
    p.set_defaults(func=cmd_verify)
