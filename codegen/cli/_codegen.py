"""``aftc codegen``: write the generated C of a model, or check folders against their models.

``aftc codegen --model M --out DIR`` writes ``DIR/<name>/`` (default
``generated/``); ``--check DIR`` regenerates into a temporary folder and exits
1 with a summary of every difference. ``--all`` takes every model folder under
the directory instead of one model, each rebuilt from the spec its manifest
records (``make codegen``, ``make check-generated``); a manifest that names a
model file (``PATH.py:FUNCTION``, Python code that runs on import) is refused
unless the file is named again (``--model-file PATH.py``) or
``--trust-model-files`` is given. With actuator limits the
model is named ``<model>_sat`` (folder and symbol prefix), so it never
overwrites the unlimited one.
"""

from __future__ import annotations

from pathlib import Path

from aftc_sym import EXIT_FAILED, AftcError, ParameterError

from ._options import add_model_options, closed_loop_from_args, reject_model_options

__all__ = ["register", "cmd_codegen", "UntrustedModelFile"]


class UntrustedModelFile(AftcError):
    """A manifest names a model file the user did not name: it is not imported."""


def _targets(args, root: Path) -> list:
    from .._generation import model_file_of_folder, model_folders, spec_of_folder

    if not args.all:
        return [closed_loop_from_args(args)]
    folders = model_folders(root)
    if not folders:
        raise ParameterError(f"--all: {root} holds no model folders (folders with MANIFEST.json)")
    # A manifest is data anyone can write; the model file it names is code that runs on import. Every folder is
    # checked before the first import, so that one untrusted file stops the run before anything ran.
    named = {str(Path(p).expanduser().resolve()) for p in args.model_file or ()}
    for f in folders:
        model_file = model_file_of_folder(f)
        if model_file is not None and not args.trust_model_files and model_file.rpartition(":")[0] not in named:
            raise UntrustedModelFile(
                f"{f}: its manifest names the model file {model_file}; --all would import and run it. Name the "
                f"file again to run it (--model-file {model_file.rpartition(':')[0]}), or pass --trust-model-files")
    return [spec_of_folder(f).build() for f in folders]


def cmd_codegen(args) -> int:
    """Generate (``--out``) or check (``--check``); return the exit code."""
    from .._generation import MANIFEST_NAME, check_generated, generate

    if (args.model_file or args.trust_model_files) and not args.all:
        raise ParameterError("--model-file and --trust-model-files apply to --all (the model files manifests name); "
                             "without --all give the model with --model")
    if args.all:
        if args.model != "hps":
            raise ParameterError("--all takes each model from its folder's manifest; give no --model with it")
        reject_model_options(args, "--all takes each model from its folder's manifest; give no model options "
                                   "with it")
    if args.check is not None:
        root = Path(args.check)
        failed = 0
        for cl in _targets(args, root):
            diffs = check_generated(cl, root, cube_roots=args.cube_roots)
            if not diffs:
                print(f"{root / cl.name}: identical to a fresh generation")
                continue
            failed += 1
            print(f"{root / cl.name}: {len(diffs)} file(s) differ from a fresh generation "
                  f"(run `aftc codegen --out {args.check}{' --all' if args.all else ''}` to update):")
            for d in diffs:
                print(d)
        return EXIT_FAILED if failed else 0
    root = Path(args.out)
    for cl in _targets(args, root):
        manifest = generate(cl, root, cube_roots=args.cube_roots)
        folder = root / cl.name
        print(f"wrote {folder}/ ({len(manifest['files'])} files + {MANIFEST_NAME}), model hash {manifest['hash'][:16]}")
        if not args.quiet:
            for fname in manifest["files"]:
                print(f"  {fname}")
        stale = sorted(p.name for p in folder.iterdir()
                       if p.is_file() and p.name not in manifest["files"] and p.name != MANIFEST_NAME)
        if stale:
            print(f"note: {folder} also holds files no generator produced: {', '.join(stale)}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "codegen", help="generate the C code of a model (or check folders against their models)",
        description="Generate C from the symbolic model: the embeddable controller step (double and float), "
                    "the firmware wrapper with its configuration, the closed-loop RK4 simulator and batch entry, "
                    "the SIMD batch kernel, and the C plant and loop for host and Cortex-M4F tests; one folder "
                    "per model, named after it, with MANIFEST.json.")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--out", default="generated", metavar="DIR",
                      help="parent folder of the model folder (default: generated)")
    mode.add_argument("--check", default=None, metavar="DIR",
                      help="regenerate into a temporary folder and exit 1 on any difference with DIR/<model> "
                           "(default: write with --out)")
    p.add_argument("--all", action="store_true",
                   help="every model folder under --out or --check, each from the spec in its manifest "
                        "(default: the one model of the options)")
    p.add_argument("--cube-roots", action="store_true",
                   help="write |x|^(m/3) with cbrt instead of pow in CasADi's C (pays only where the C library's "
                        "pow is slow) (default: pow)")
    p.add_argument("--model-file", action="append", default=None, metavar="PATH.py",
                   help="with --all: a model file a manifest names that may be imported (it runs as Python code), "
                        "repeatable (default: none; a folder whose manifest names a model file is refused)")
    p.add_argument("--trust-model-files", action="store_true",
                   help="with --all: import every model file the manifests name (default: only those given with "
                        "--model-file)")
    p.add_argument("--quiet", action="store_true", help="one line per model (default: also the files)")
    add_model_options(p)
    p.set_defaults(func=cmd_codegen)
