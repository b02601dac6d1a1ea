"""The ``aftc`` command line.

Each subcommand lives beside the code it drives and contributes a
``register(subparsers)`` function; this module only assembles them.
``aftc_sym.cli`` adds the symbolic commands (``reproduce``, ``simulate``);
``codegen`` adds ``codegen``, ``batch`` and ``verify``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from aftc_sym import __version__

from ._build import BuildError

# Modules that define register(subparsers); imported lazily so that a missing
# optional piece cannot break the commands that do not need it.
COMMAND_MODULES = (
    "aftc_sym.cli",
    "codegen._cli_codegen",
    "codegen._cli_batch",
    "codegen._cli_verify",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aftc",
        description="Adaptive finite-time sliding-mode control: symbolic model (CasADi), "
                    "reference simulation, C code generation and compiled batch simulation.",
    )
    parser.add_argument("--version", action="version", version=f"aftc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in COMMAND_MODULES:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:
                raise
            continue
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, BuildError, OSError) as exc:
        # Validation, build and file errors are written for people: show the
        # message, not a traceback. Anything else is a bug and keeps its traceback.
        print(f"aftc {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
