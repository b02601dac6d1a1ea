"""``python -m codegen.embedded``: build and run the C example on the host and the Cortex-M4F, check, report.

Exit status: 0 all checks passed, 1 a check failed, 2 a build or run failed,
3 a tool (cross compiler, QEMU) is missing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from aftc_sym import paper_closed_loop

from .._build import BuildError
from ._check import check_embedded
from ._config import write_config
from ._toolchain import ToolNotFound, default_generated_dir


def main(argv=None) -> int:
    cl = paper_closed_loop()
    ap = argparse.ArgumentParser(prog="python -m codegen.embedded", description=__doc__.splitlines()[0])
    ap.add_argument("--generated", type=Path, default=None,
                    help=f"folder with {cl.name}_step.c/.h and {cl.name}_step_f32.c/.h "
                         f"(default: the committed generated/{cl.name})")
    ap.add_argument("--build-dir", type=Path, default=None, help="keep the builds here (default: a temporary folder)")
    ap.add_argument("--host-only", action="store_true", help="skip the Cortex-M4F build and QEMU")
    ap.add_argument("--print-every", type=int, default=1, metavar="N",
                    help="the M4F prints every N-th sample (default 1: all)")
    ap.add_argument("--qemu-timeout", type=float, default=120.0, metavar="S")
    ap.add_argument("--write-config", action="store_true",
                    help=f"rewrite {cl.name}_config.h from the model and exit")
    args = ap.parse_args(argv)
    if args.write_config:
        print(f"wrote {write_config(cl)}")
        return 0
    gen = args.generated or default_generated_dir(cl)
    try:
        with tempfile.TemporaryDirectory(prefix="aftc-embedded-") as tmp:
            report = check_embedded(cl, gen, args.build_dir or Path(tmp), m4=not args.host_only,
                                    print_every=args.print_every, qemu_timeout=args.qemu_timeout)
    except ToolNotFound as exc:
        print(f"embedded: cannot build or run the Cortex-M4F part: {exc}; install the tools, or pass "
              "--host-only to check the host part alone", file=sys.stderr)
        return 3
    except (BuildError, OSError, ValueError) as exc:
        print(f"embedded: error: {exc}", file=sys.stderr)
        return 2
    print(f"embedded: {cl.name}, generated code from {gen}")
    print(report.format())
    return 1 if report.failures else 0


if __name__ == "__main__":
    sys.exit(main())
