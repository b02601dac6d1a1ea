"""``aftc codegen``: write the generated C of the paper's example, or check a folder against it.

``aftc codegen --out DIR`` writes ``DIR/<model>/`` (default ``generated/``);
``aftc codegen --check DIR`` regenerates into a temporary folder and exits 1
with a summary of every difference (``make check-generated``). The model is
the paper's closed loop; ``--switch``, ``--rho``, ``--u-min`` and ``--u-max``
choose a variant. With actuator limits the model is named ``<model>_sat``
(folder and symbol prefix), so it never overwrites the unlimited one.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from aftc_sym._argtypes import finite_float as _float

__all__ = ["register", "cmd_codegen", "add_model_arguments", "closed_loop_from_args"]


def add_model_arguments(p: argparse.ArgumentParser, *, default_switch: str = "sign") -> None:
    """The options that choose the closed loop: the paper's example and its variants."""
    from aftc_sym import SWITCHES

    g = p.add_argument_group("model (the paper's example unless told otherwise)")
    g.add_argument("--switch", choices=SWITCHES, default=default_switch,
                   help=f"switching function: the paper's exact sign, or Remark 2's boundary layer "
                        f"s/(|s|+rho) (default {default_switch})")
    g.add_argument("--rho", type=_float, default=0.01, help="boundary-layer width (default 0.01)")
    g.add_argument("--u-min", type=_float, default=None, metavar="U",
                   help="lower actuator limit (default: none, as in the paper)")
    g.add_argument("--u-max", type=_float, default=None, metavar="U",
                   help="upper actuator limit (default: none, as in the paper)")


def closed_loop_from_args(args):
    from aftc_sym import paper_closed_loop

    return paper_closed_loop(switch=args.switch, rho=args.rho, u_min=args.u_min, u_max=args.u_max)


def cmd_codegen(args) -> int:
    """Generate (``--out``) or check (``--check``); return the exit code."""
    from ._functions import default_model_name
    from ._generate import MANIFEST_NAME, check_generated, generate

    cl = closed_loop_from_args(args)
    name = args.name or default_model_name(cl)
    if args.check is not None:
        diffs = check_generated(cl, args.check, name=name, cube_roots=args.cube_roots)
        if not diffs:
            print(f"{Path(args.check) / name}: identical to a fresh generation")
            return 0
        print(f"{Path(args.check) / name}: {len(diffs)} file(s) differ from a fresh generation "
              f"(run `aftc codegen --out {args.check}` to update):")
        for d in diffs:
            print(d)
        return 1
    manifest = generate(cl, args.out, name=name, cube_roots=args.cube_roots)
    folder = Path(args.out) / name
    print(f"wrote {folder}/ ({len(manifest['files'])} files + {MANIFEST_NAME}), model hash {manifest['hash'][:16]}")
    for fname in manifest["files"]:
        print(f"  {fname}")
    stale = sorted(p.name for p in folder.iterdir()
                   if p.is_file() and p.name not in manifest["files"] and p.name != MANIFEST_NAME)
    if stale:
        print(f"note: {folder} also holds files no generator produced: {', '.join(stale)}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "codegen", help="generate the C code of the closed loop (or check a folder against it)",
        description="Generate C with CasADi from the symbolic model: the embeddable controller step "
                    "(double and float), the closed-loop RK4 simulator and the batch entry point, "
                    "one folder per model with MANIFEST.json.")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--out", default="generated", metavar="DIR",
                      help="parent folder of the model folder (default: generated)")
    mode.add_argument("--check", default=None, metavar="DIR",
                      help="regenerate into a temporary folder and exit 1 on any difference with DIR/<model>")
    p.add_argument("--name", default=None,
                   help="model name and C symbol prefix (default: hps_aftc, hps_aftc_sat with limits)")
    p.add_argument("--cube-roots", action="store_true",
                   help="write |x|^(m/3) with cbrt instead of pow (pays only where the C library's pow is slow)")
    add_model_arguments(p)
    p.set_defaults(func=cmd_codegen)
