"""Build a model folder's C loop for the host and for the Cortex-M4F, and run it (natively or under QEMU).

Every build compiles the generated controller step (``<m>_step.c``, or
``<m>_step_f32.c`` for single precision) and the generated static-work wrapper
(``<m>_controller.c``) to their own objects first, so that their symbols
(``nm -u``) and sizes (``arm-none-eabi-size``) can be inspected, then links
them with the generated plant and loop (``<m>_plant.c``, ``<m>_loop.c``) and
a model-independent ``main`` of this folder.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from aftc_sym import ParameterError
from aftc_sym.core._validate import check_int

from .._build import BuildError, CompilerNotFound, find_compiler
from .._generation import StaleGenerated

__all__ = ["Build", "HOST_CFLAGS", "M4_ARCH_FLAGS", "M4_CFLAGS", "PRECISIONS", "QEMU_ARGS", "ToolNotFound",
           "build_host", "build_m4", "default_generated_dir", "find_tool", "model_defines", "object_sizes",
           "run_host", "run_qemu", "stack_usage", "undefined_symbols"]

HERE = Path(__file__).resolve().parent

#: Strict C99 for everything in the example, generated code included.
HOST_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
#: Cortex-M4 with its single-precision FPU, hard-float calling convention.
M4_ARCH_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
#: newlib with semihosting (rdimon); one section per function so the linker drops what is unused.
M4_CFLAGS = M4_ARCH_FLAGS + ("--specs=rdimon.specs",) + HOST_CFLAGS + ("-ffunction-sections", "-fdata-sections")
#: QEMU's MPS2 board with a Cortex-M4F (AN386); semihosting output goes to QEMU's stdout. With
#: -icount shift=0 each guest instruction advances virtual time by 1 ns (instruction counts, see main_m4.c).
QEMU_ARGS = ("-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
             "-icount", "shift=0")

#: precision -> suffix of the generated step's file name
PRECISIONS = {"double": "", "float": "_f32"}

_INSTALL_HINT = "Debian/Ubuntu: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"


class ToolNotFound(CompilerNotFound):
    """A cross compiler, binutils program or QEMU is not installed."""


def default_generated_dir(cl) -> Path:
    """The committed generated code of ``cl``: ``generated/<model>`` at the top of the source tree."""
    return HERE.parents[1] / "generated" / cl.name


def model_defines(model: str, precision: str) -> tuple:
    """The ``-D`` flags that select a model folder (and its precision) for the model-independent mains."""
    return (f"-DAFTC_MODEL={model}", f'-DAFTC_LOOP_HEADER="{model}_loop.h"') + \
        ((f"-D{model.upper()}_F32",) if precision == "float" else ())


def find_tool(name: str) -> str:
    """Absolute path of ``name`` on PATH, else :class:`ToolNotFound` with the install command."""
    path = shutil.which(name)
    if path is None:
        raise ToolNotFound(f"{name} not found on PATH ({_INSTALL_HINT})")
    return path


@dataclass(frozen=True)
class Build:
    """An executable (host program or M4F ELF) and the controller objects inside it."""

    program: Path
    controller_objects: dict          # "step" / "wrapper" -> object path
    commands: list = field(default_factory=list)
    precision: str = "double"
    target: str = "host"


def _run_checked(cmd: list) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise BuildError(f"command failed ({' '.join(map(str, cmd))}):\n{proc.stdout}{proc.stderr}")


def _generated(gen_dir: Path, model: str, precision: str) -> dict:
    if precision not in PRECISIONS:
        raise ParameterError(f"precision must be one of {tuple(PRECISIONS)}, got {precision!r}")
    files = {"step": Path(gen_dir) / f"{model}_step{PRECISIONS[precision]}.c",
             "wrapper": Path(gen_dir) / f"{model}_controller.c",
             "plant": Path(gen_dir) / f"{model}_plant.c",
             "loop": Path(gen_dir) / f"{model}_loop.c"}
    for src in files.values():
        if not src.is_file():
            raise StaleGenerated(f"generated file {src} not found; run `aftc codegen --out {Path(gen_dir).parent}` "
                                 "for this model first")
    return files


def _build(cc: str, flags: tuple, link: tuple, gen_dir: Path, build_dir: Path, *, model: str, precision: str,
           main: str, extra_sources: tuple, obj_flags: tuple = (), stem: str, target: str, suffix: str = "") -> Build:
    gen_dir = Path(gen_dir).resolve()
    src = _generated(gen_dir, model, precision)
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    flags = tuple(flags) + model_defines(model, precision)
    inc = (f"-I{gen_dir}", f"-I{HERE}")
    stem = f"{model}_{stem}"
    step_o = build_dir / f"{stem}_step.o"
    wrap_o = build_dir / f"{stem}_controller.o"
    commands = [
        [cc, *flags, *obj_flags, *inc, "-c", str(src["step"]), "-o", str(step_o)],
        [cc, *flags, *obj_flags, *inc, "-c", str(src["wrapper"]), "-o", str(wrap_o)],
    ]
    program = build_dir / f"{stem}{suffix}"
    commands.append([cc, *flags, *inc, *[str(HERE / s) for s in (main, *extra_sources)], str(src["loop"]),
                     str(src["plant"]), str(wrap_o), str(step_o), *link, "-o", str(program)])
    for cmd in commands:
        _run_checked(cmd)
    return Build(program, {"step": step_o, "wrapper": wrap_o}, commands, precision, target)


def build_host(gen_dir, build_dir, *, model: str = "hps_aftc", precision: str = "double",
               cc: str | None = None, extra_flags=()) -> Build:
    """Compile ``main_host`` with :data:`HOST_CFLAGS` (``-Werror``: any warning fails the build).

    Examples
    --------
    >>> build_host("no-such-folder", "build")   # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    codegen._generation.StaleGenerated: generated file .../no-such-folder/hps_aftc_step.c not found; ...
    """
    return _build(find_compiler(cc), HOST_CFLAGS + tuple(extra_flags), ("-lm",), gen_dir, build_dir, model=model,
                  precision=precision, main="main_host.c", extra_sources=(), stem=f"host_{precision}",
                  target="host")


def build_m4(gen_dir, build_dir, *, model: str = "hps_aftc", precision: str = "double",
             print_every: int = 1, t_final: float = 10.0, ts: float = 1e-3, count_from: int = 1000,
             count_n: int = 1000) -> Build:
    """Cross-compile ``main_m4`` for the Cortex-M4F (``m4.ld``, own start-up, newlib semihosting).

    The controller objects are also compiled with ``-fstack-usage`` (``.su``
    files beside them, see :func:`stack_usage`).
    """
    print_every = check_int("print_every", print_every, low=1)
    cc = find_tool("arm-none-eabi-gcc")
    flags = M4_CFLAGS + (f"-DAFTC_M4_PRINT_EVERY={print_every}", f"-DAFTC_M4_T_FINAL={float(t_final)!r}",
                         f"-DAFTC_M4_TS={float(ts)!r}", f"-DAFTC_M4_COUNT_FROM={int(count_from)}",
                         f"-DAFTC_M4_COUNT_N={int(count_n)}")
    link = ("-nostartfiles", "-T", str(HERE / "m4.ld"), "-Wl,--gc-sections", "-lm")
    return _build(cc, flags, link, gen_dir, build_dir, model=model, precision=precision, main="main_m4.c",
                  extra_sources=("startup_m4.c",), obj_flags=("-fstack-usage",), stem=f"m4_{precision}",
                  target="cortex-m4f", suffix=".elf")


def undefined_symbols(obj, *, nm: str = "nm") -> set:
    """Symbols an object file uses but does not define (``nm -u``)."""
    proc = subprocess.run([find_tool(nm), "-u", str(obj)], capture_output=True, text=True, check=True)
    return {line.split()[-1] for line in proc.stdout.splitlines() if line.strip()}


def object_sizes(objects, *, size: str = "arm-none-eabi-size") -> dict:
    """``{path name: {"text", "data", "bss"}}`` from ``size`` (Berkeley format)."""
    proc = subprocess.run([find_tool(size), *map(str, objects)], capture_output=True, text=True, check=True)
    out = {}
    for line in proc.stdout.splitlines()[1:]:
        text, data, bss, _dec, _hex, name = line.split(None, 5)
        out[Path(name).name] = {"text": int(text), "data": int(data), "bss": int(bss)}
    return out


def stack_usage(obj) -> dict:
    """``{function: bytes}`` from the ``.su`` file GCC wrote beside ``obj`` (``-fstack-usage``)."""
    su = Path(obj).with_suffix(".su")
    out = {}
    for line in su.read_text().splitlines():
        where, nbytes, _kind = line.rsplit("\t", 2)
        out[where.rsplit(":", 1)[-1]] = int(nbytes)
    return out


def run_host(build: Build, args=(), *, stdin: str | None = None, timeout: float = 60.0) -> str:
    """Run the host program and return its standard output (non-zero exit: :class:`BuildError`)."""
    proc = subprocess.run([str(build.program), *map(str, args)], input=stdin, capture_output=True, text=True,
                          timeout=timeout, check=False)
    if proc.returncode != 0:
        raise BuildError(f"{build.program.name} exited with {proc.returncode}:\n{proc.stderr}{proc.stdout[-2000:]}")
    return proc.stdout


def run_qemu(build: Build, *, timeout: float = 120.0) -> tuple:
    """Run the ELF under ``qemu-system-arm``; ``(stdout, wall seconds)``.

    The program ends itself through semihosting ``SYS_EXIT``; ``timeout``
    guards against a hang (for example a fault before semihosting is up).
    """
    qemu = find_tool("qemu-system-arm")
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([qemu, *QEMU_ARGS, "-kernel", str(build.program)], capture_output=True, text=True,
                              timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        raise BuildError(f"qemu-system-arm did not finish {build.program.name} within {timeout} s") from None
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise BuildError(f"qemu-system-arm ran {build.program.name} and exited with {proc.returncode}:\n"
                         f"{proc.stderr}{proc.stdout[-2000:]}")
    return proc.stdout, seconds
