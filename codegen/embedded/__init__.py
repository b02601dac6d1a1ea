"""The firmware: the controller wrapper, its configuration and the C plant generated per model, and their proof.

The firmware generator (:mod:`._generator`, registered with every model
folder) writes ``<m>_controller.c/.h``, ``<m>_config.h``, ``<m>_plant.c/.h``
and ``<m>_loop.c/.h`` from the symbolic model; :func:`check_embedded` builds
them for the host and a Cortex-M4F (run under QEMU), compares the runs with
the symbolic sampled-data loop, and measures instructions per step, flash and
RAM (``aftc embedded``, ``make embedded``). See README.md beside this file for
the firmware author's view.
"""

from ._check import (DOUBLE_RTOL, F32_BOUNDS, HEAP_SYMBOLS, M4_DOUBLE_RTOL, EmbeddedReport, check_embedded,
                     f32_violations, instructions_per_step)
from ._compare import ColumnError, parse_output, sign_disagreements, trajectory_errors
from ._generator import FIRMWARE_FILES, config_header, firmware_generator
from ._run import write_report
from ._toolchain import (HOST_CFLAGS, M4_CFLAGS, QEMU_ARGS, Build, ToolNotFound, build_host, build_m4,
                         default_generated_dir, model_defines, object_sizes, run_host, run_qemu, stack_usage,
                         undefined_symbols)

__all__ = [
    "Build",
    "ColumnError",
    "DOUBLE_RTOL",
    "EmbeddedReport",
    "F32_BOUNDS",
    "FIRMWARE_FILES",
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
    "default_generated_dir",
    "f32_violations",
    "firmware_generator",
    "instructions_per_step",
    "model_defines",
    "object_sizes",
    "parse_output",
    "run_host",
    "run_qemu",
    "sign_disagreements",
    "stack_usage",
    "trajectory_errors",
    "undefined_symbols",
    "write_report",
]
