"""The embedded C example: the generated controller behind a static-work wrapper, on a host and a Cortex-M4F.

``python -m codegen.embedded`` (``make embedded``) builds the host program and
the Cortex-M4F image (run under QEMU) in double and single precision, and
checks them against the CasADi sampled-data loop; see README.md beside this
file for the firmware author's view.
"""

from ._check import (DOUBLE_RTOL, F32_BOUNDS, HEAP_SYMBOLS, M4_DOUBLE_RTOL, EmbeddedReport, check_embedded,
                     f32_violations)
from ._compare import ColumnError, parse_output, sign_disagreements, trajectory_errors
from ._config import config_header, config_path, write_config
from ._toolchain import (HOST_CFLAGS, M4_CFLAGS, QEMU_ARGS, Build, ToolNotFound, build_host, build_m4,
                         default_generated_dir, object_sizes, run_host, run_qemu, stack_usage, undefined_symbols)

__all__ = [
    "Build",
    "ColumnError",
    "DOUBLE_RTOL",
    "EmbeddedReport",
    "F32_BOUNDS",
    "HEAP_SYMBOLS",
    "HOST_CFLAGS",
    "M4_CFLAGS",
    "M4_DOUBLE_RTOL",
    "QEMU_ARGS",
    "ToolNotFound",
    "build_host",
    "build_m4",
    "check_embedded",
    "config_header",
    "config_path",
    "default_generated_dir",
    "f32_violations",
    "object_sizes",
    "parse_output",
    "run_host",
    "run_qemu",
    "sign_disagreements",
    "stack_usage",
    "trajectory_errors",
    "undefined_symbols",
    "write_config",
]
