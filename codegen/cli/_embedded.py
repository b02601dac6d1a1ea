"""``aftc embedded``: build and run the generated firmware loop on the host and a Cortex-M4F, check, report.

Without ``--model``, every model folder under ``--generated`` is taken, each
rebuilt from the spec its manifest records (``make embedded``). Writes
``report.json`` with instructions per controller step, flash and static RAM
per model and precision. Exit status: 0 all checks passed, 1 a check failed,
2 a build or run failed, 3 a tool (cross compiler, QEMU) is missing.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from aftc_sym import EXIT_FAILED, EXIT_TOOL

from ._argtypes import path_with, positive_float, positive_int
from ._options import add_model_options, closed_loop_from_args, reject_model_options

__all__ = ["register", "cmd_embedded", "cmd_memcheck"]


def _models(args) -> list:
    """``[(closed loop, its folder)]``: the one model of the options, or every folder under --generated.

    A folder whose manifest names a model file (``PATH.py:FUNCTION``) is refused without importing it: a
    manifest is data, the file is code, and the C under test needs neither; the user who means that model
    names it with ``--model``.
    """
    from .._generation import model_file_of_folder, model_folders, spec_of_folder

    root = Path(args.generated)
    if args.model is not None:
        cl = closed_loop_from_args(args)
        return [(cl, root / cl.name)]
    reject_model_options(args, "without --model every model folder is checked as its manifest says; give "
                               "--model with them")
    folders = model_folders(root)
    if not folders:
        from aftc_sym import ParameterError
        raise ParameterError(f"{root} holds no model folders; run `aftc codegen` first or give --generated")
    for f in folders:                    # all of them before the first build
        model_file = model_file_of_folder(f)
        if model_file is not None:
            from ._codegen import UntrustedModelFile

            raise UntrustedModelFile(f"{f}: its manifest names the model file {model_file}, which aftc {args.command} "
                                     f"does not import; to check that folder against it, name it: --model "
                                     f"{model_file} --generated {root}")
    return [(spec_of_folder(f).build(), f) for f in folders]


def cmd_embedded(args) -> int:
    import sys

    from aftc_sym.core._files import check_output_file

    from ..embedded import ToolNotFound, check_embedded, write_report

    check_output_file(args.report, what="--report")      # before the builds, not after them
    models = _models(args)
    build_root = Path(args.build_dir)
    reports = []
    try:
        for cl, folder in models:
            with tempfile.TemporaryDirectory(prefix="aftc-embedded-") as tmp:
                build = build_root / cl.name if args.keep_builds else Path(tmp)
                rep = check_embedded(cl, folder, build, m4=not args.host_only, print_every=args.print_every,
                                     qemu_timeout=args.qemu_timeout, t_final=args.t_final)
            print(f"embedded: {cl.name}, generated code from {folder}")
            print(rep.format())
            print()
            reports.append(rep)
    except ToolNotFound as exc:
        print(f"aftc embedded: cannot build or run the Cortex-M4F part: {exc}; install the tools, or pass "
              "--host-only to check the host part alone", file=sys.stderr)
        return EXIT_TOOL
    path = write_report(reports, args.report)
    print(f"wrote {path}")
    failed = [r.model for r in reports if r.failures]
    if failed:
        print(f"FAILED: {', '.join(failed)}")
        return EXIT_FAILED
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "embedded", help="the generated firmware of every model on the host and a Cortex-M4F (QEMU), checked",
        description="Build each model folder's controller wrapper, generated step, plant and loop for the host "
                    "and for a Cortex-M4F (arm-none-eabi-gcc, run under qemu-system-arm -M mps2-an386 -icount "
                    "shift=0), compare every run with the symbolic sampled-data loop, and report instructions per "
                    "controller step, flash and static RAM (report.json).")
    add_model_options(p, default_model=None)
    p.add_argument("--generated", default="generated", metavar="DIR",
                   help="parent of the model folders (default: generated)")
    p.add_argument("--report", type=path_with(".json"), default=Path("build/embedded/report.json"), metavar="FILE",
                   help="where to write the report (default: %(default)s)")
    p.add_argument("--build-dir", default="build/embedded", metavar="DIR",
                   help="with --keep-builds, the builds go to DIR/<model> (default: %(default)s)")
    p.add_argument("--keep-builds", action="store_true", help="keep the builds (default: a temporary folder)")
    p.add_argument("--host-only", action="store_true", help="skip the Cortex-M4F build and QEMU (default: both targets)")
    p.add_argument("--print-every", type=positive_int, default=10, metavar="N",
                   help="the M4F prints every N-th sample (default 10)")
    p.add_argument("--qemu-timeout", type=positive_float, default=300.0, metavar="S",
                   help="seconds a QEMU run may take (default: %(default)s)")
    p.add_argument("--t-final", type=positive_float, default=None, metavar="T",
                   help="horizon of the loops in s (default: the model's, hps 10)")
    p.set_defaults(func=cmd_embedded)
    register_memcheck(subparsers)


def cmd_memcheck(args) -> int:
    import json
    import sys

    from aftc_sym.core._files import atomic_write, check_output_file

    from ..embedded._memcheck import memcheck

    check_output_file(args.report, what="--report")      # before the checks, not after them
    models = _models(args)
    reports = []
    for cl, folder in models:
        with tempfile.TemporaryDirectory(prefix="aftc-memcheck-") as tmp:
            rep = memcheck(cl, folder, Path(args.build_dir) / cl.name if args.keep_builds else Path(tmp),
                           fuzz_seconds=args.fuzz_seconds, valgrind=not args.no_valgrind, fuzz=args.fuzz_seconds > 0,
                           cppcheck=not args.no_cppcheck, sanitizers=not args.no_sanitizers)
        print(rep.format())
        print()
        reports.append(rep)
    Path(args.report).parent.mkdir(parents=True, exist_ok=True)
    atomic_write(Path(args.report), (json.dumps({r.model: r.summary() for r in reports}, indent=2) + "\n").encode())
    print(f"wrote {args.report}")
    skipped = [f"{r.model}: {k}" for r in reports for k, v in r.results.items() if v["status"] == "skipped"]
    if skipped:
        print("skipped (tool not installed): " + "; ".join(skipped), file=sys.stderr)
    return EXIT_FAILED if any(r.failures for r in reports) else 0


def register_memcheck(subparsers) -> None:
    p = subparsers.add_parser(
        "memcheck", help="sanitizers, valgrind, cppcheck and a fuzzer over the generated C of every model",
        description="Build each model folder's batch entries, SIMD kernel and firmware loop with AddressSanitizer "
                    "and UndefinedBehaviorSanitizer and run them over the model's example and edge inputs; run the "
                    "same programs under valgrind; run cppcheck on the hand-written C and the instantiated "
                    "templates; fuzz the firmware wrapper and step with libFuzzer (clang). Writes a JSON report.")
    add_model_options(p, default_model=None)
    p.add_argument("--generated", default="generated", metavar="DIR",
                   help="parent of the model folders (default: generated)")
    p.add_argument("--fuzz-seconds", type=float, default=20.0, metavar="S",
                   help="libFuzzer time budget per precision, 0 to skip fuzzing (default: %(default)s)")
    p.add_argument("--no-valgrind", action="store_true", help="skip valgrind (default: run it)")
    p.add_argument("--no-cppcheck", action="store_true", help="skip cppcheck (default: run it)")
    p.add_argument("--no-sanitizers", action="store_true", help="skip the sanitizer builds (default: run them)")
    p.add_argument("--report", default="build/memcheck/report.json", metavar="FILE",
                   help="where to write the report (default: %(default)s)")
    p.add_argument("--build-dir", default="build/memcheck", metavar="DIR",
                   help="with --keep-builds, the builds go to DIR/<model> (default: %(default)s)")
    p.add_argument("--keep-builds", action="store_true", help="keep the builds (default: a temporary folder)")
    p.set_defaults(func=cmd_memcheck)
