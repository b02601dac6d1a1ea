"""The ``aftc`` command line: every command, the shared model option group, and the error contract.

Each command module (``_simulate``, ``_reproduce``, ``_codegen``, ``_batch``,
``_verify``, ``_embedded``) contributes ``register(subparsers)``; this module
assembles them and runs the chosen one. Every command's parser is built on
every call, so a command module imports at its top only what its parser
needs (argument types, the registries' names from
:mod:`aftc_sym.core._catalog`) and what its command runs inside the command:
``aftc --help`` and a warm ``aftc batch`` load neither CasADi nor the symbolic
model. The contract with the caller:

* exit 0: done; exit 1: a check ran and found a difference (``verify``,
  ``codegen --check``, ``embedded``);
* exit 2: the input or the set-up is wrong -- any of the toolkit's own errors
  (:class:`aftc_sym.AftcError`: a bad parameter, a model file that does not
  load, a stale generated folder, a compiler that fails) or an unreadable
  file: one line on stderr, no traceback;
* exit 3: a tool the command needs is not installed (``embedded``);
* exit 4: a run diverged (``simulate``; ``batch``, with a line saying how many
  trajectories did); the result is written;
* exit 130: interrupted (Ctrl-C or SIGTERM); nothing half-written is left.

Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import importlib
import signal
import sys

from aftc_sym import AftcError, __version__

from ._argtypes import Parser

__all__ = ["main", "build_parser", "COMMAND_MODULES", "COMMANDS", "EXIT_INTERRUPTED"]

COMMAND_MODULES = (
    "codegen.cli._simulate",
    "codegen.cli._reproduce",
    "codegen.cli._codegen",
    "codegen.cli._batch",
    "codegen.cli._verify",
    "codegen.cli._embedded",
    "codegen.cli._studies",
    "codegen.cli._compare",
    "codegen.cli._montecarlo",
    "codegen.cli._tune",
)
#: Command -> the module that registers it: ``aftc batch ...`` imports and registers that module alone
#: (a command missing here still runs, with every module registered).
COMMANDS = {
    "simulate": "codegen.cli._simulate",
    "reproduce": "codegen.cli._reproduce",
    "codegen": "codegen.cli._codegen",
    "batch": "codegen.cli._batch",
    "verify": "codegen.cli._verify",
    "embedded": "codegen.cli._embedded",
    "memcheck": "codegen.cli._embedded",
    "sampling": "codegen.cli._studies",
    "drift": "codegen.cli._studies",
    "compare": "codegen.cli._compare",
    "montecarlo": "codegen.cli._montecarlo",
    "tune": "codegen.cli._tune",
}
EXIT_INTERRUPTED = 130


def build_parser(command: str | None = None) -> Parser:
    """The ``aftc`` parser: every command, or with ``command`` (a key of :data:`COMMANDS`) that one alone.

    The one command's parser is the same as in the full one (its help, its errors); building the others
    costs a command's start-up milliseconds of imports and argument definitions it never uses.
    """
    parser = Parser(
        prog="aftc",
        description="Adaptive finite-time sliding-mode control: symbolic model (CasADi), reference simulation, "
                    "C code generation, compiled batch simulation and firmware, for the paper's example or any "
                    "model of the class of Eq. (14)/(43) (--model).",
    )
    parser.add_argument("--version", action="version", version=f"aftc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES:
        importlib.import_module(mod).register(sub)
    return parser


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # the first word names the command (options before it, --help, --version: every command)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _sigterm) if hasattr(signal, "SIGTERM") else None
    try:
        return int(args.func(args) or 0)
    except AftcError as exc:
        # Written for people: the message, not a traceback. Anything else is a bug.
        print(f"aftc {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except BrokenPipeError:
        # the reader of stdout went away (`aftc ... | head`): not an error of the command
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except OSError as exc:
        print(f"aftc {args.command}: error: {exc.strerror or exc}"
              + (f": {exc.filename}" if getattr(exc, "filename", None) else ""), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"aftc {args.command}: interrupted (no file is left half-written)", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
