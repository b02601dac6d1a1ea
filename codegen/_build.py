"""Compile C sources into a shared library, cached by a hash of everything that matters.

The cache key is the SHA-256 of the sources' bytes, the compiler's identity
(``cc --version``) and the flags, so a library is rebuilt only when the model,
the generator output or the flags change. Each build folder keeps
``build.json`` with the exact command, so the flags are recorded and shown.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from aftc_sym import AftcError

__all__ = ["BuildError", "CompilerNotFound", "Library", "compile_shared", "find_compiler", "cache_root",
           "DEFAULT_CFLAGS", "openmp_flags"]

#: Flags whose code must not be linked in with them (see compile_shared).
FAST_MATH_FLAGS = frozenset({"-ffast-math", "-Ofast", "-funsafe-math-optimizations"})

#: Flags for CasADi's generated code: strict C99, all warnings, optimised.
DEFAULT_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")


class BuildError(AftcError, RuntimeError):
    """The C compiler failed; the message carries its command and output."""


class CompilerNotFound(BuildError):
    """No C compiler on this machine."""


def find_compiler(cc: str | None = None) -> str:
    """The C compiler to use: ``cc``, else ``$CC``, else ``cc``/``gcc`` on PATH."""
    candidates = [cc] if cc else ([os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc"])
    for c in candidates:
        path = shutil.which(c)
        if path:
            return path
    raise CompilerNotFound(
        f"no C compiler found (looked for {', '.join(candidates)} on PATH); install one "
        "(Debian: apt-get install gcc) or set CC to its path"
    )


def _compiler_id(cc: str) -> str:
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    return out.stdout.splitlines()[0] if out.stdout else cc


def cache_root() -> Path:
    """``$AFTC_CACHE_DIR``, else ``$XDG_CACHE_HOME/aftc``, else ``~/.cache/aftc``."""
    if os.environ.get("AFTC_CACHE_DIR"):
        return Path(os.environ["AFTC_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "aftc"


@dataclass(frozen=True)
class Library:
    """A built shared library and how it was built."""

    path: Path
    command: tuple  # the shell commands that built it, in order
    compiler: str
    flags: tuple
    key: str
    cached: bool

    def describe(self) -> str:
        return f"{self.path.name}: {self.compiler}; flags {' '.join(self.flags)}"


def compile_shared(sources, *, name: str, flags=DEFAULT_CFLAGS, ldflags=("-lm",), cc: str | None = None,
                   include_dirs=(), cache_dir: Path | None = None, force: bool = False) -> Library:
    """Compile ``sources`` into ``lib<name>.so`` in a hash-named cache folder.

    Parameters
    ----------
    sources : sequence of path
        C files. Headers they include should be listed in ``include_dirs``;
        their bytes join the hash when they sit beside a source.
    name : str
        Library stem; also the folder prefix in the cache.
    flags : sequence of str
        Compiler flags; ``-fPIC -shared`` are added.
    force : bool
        Rebuild even if a cached library exists.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "one.c").write_text("double one(void) { return 1.0; }\\n")
    >>> lib = compile_shared([d / "one.c"], name="one", cache_dir=d / "cache")
    >>> lib.path.name, lib.cached
    ('libone.so', False)
    """
    cc_path = find_compiler(cc)
    sources = [Path(s).resolve() for s in sources]
    flags, ldflags = tuple(flags), tuple(ldflags)
    h = hashlib.sha256()
    h.update(_compiler_id(cc_path).encode())
    h.update("\0".join(flags + ldflags).encode())
    h.update(b"fast-math compiled, not linked")  # libraries built before that rule are stale
    seen = set()
    for src in sources:
        for f in [src, *sorted(src.parent.glob("*.h"))]:
            if f not in seen:
                seen.add(f)
                h.update(f.name.encode())
                h.update(f.read_bytes())
    for inc in include_dirs:
        for f in sorted(Path(inc).glob("*.h")):
            if f not in seen:
                seen.add(f)
                h.update(f.read_bytes())
    key = h.hexdigest()[:16]
    folder = (Path(cache_dir) if cache_dir is not None else cache_root()) / f"{name}-{key}"
    lib = folder / f"lib{name}.so"

    incs = [f"-I{Path(i).resolve()}" for i in include_dirs]
    # GCC links crtfastmath.o into any library linked with -ffast-math; its
    # constructor turns on flush-to-zero (FTZ/DAZ) for the whole process that
    # loads the library -- numpy included. So fast-math code is compiled to
    # objects with its flags and linked without them: fast-math stays inside.
    link_flags = tuple(f for f in flags if f not in FAST_MATH_FLAGS)
    two_step = link_flags != flags

    def commands(out: Path) -> list:
        if not two_step:
            return [[cc_path, *flags, "-fPIC", "-shared", *incs, *map(str, sources), "-o", str(out), *ldflags]]
        objs = [out.parent / f"{src.stem}.o" for src in sources]
        return [*([cc_path, *flags, "-fPIC", *incs, "-c", str(src), "-o", str(obj)]
                  for src, obj in zip(sources, objs)),
                [cc_path, *link_flags, "-fPIC", "-shared", *map(str, objs), "-o", str(out), *ldflags]]

    cmd = tuple(" ".join(c) for c in commands(lib))
    if lib.exists() and not force:
        return Library(lib, cmd, _compiler_id(cc_path), flags, key, cached=True)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = lib.with_suffix(f".so.tmp{os.getpid()}")
    warnings = ""
    for c in commands(tmp):
        proc = subprocess.run(c, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise BuildError(f"compilation failed ({' '.join(c)}):\n{proc.stderr}")
        warnings += proc.stderr
    os.replace(tmp, lib)  # atomic: a concurrent loader never sees half a library
    (folder / "build.json").write_text(json.dumps(
        {"commands": list(cmd), "compiler": _compiler_id(cc_path), "flags": list(flags), "warnings": warnings},
        indent=2) + "\n")
    return Library(lib, cmd, _compiler_id(cc_path), flags, key, cached=False)


_OPENMP_PROBE = """#include <omp.h>
int aftc_openmp_probe(void) { return omp_get_max_threads(); }
"""


@functools.lru_cache(maxsize=None)
def openmp_flags(cc: str | None = None) -> tuple:
    """``("-fopenmp",)`` if the compiler builds and links an OpenMP library, else ``()``.

    Examples
    --------
    >>> openmp_flags() in (("-fopenmp",), ())
    True
    """
    cc_path = find_compiler(cc)
    with tempfile.TemporaryDirectory(prefix="aftc-omp-") as tmp:
        src = Path(tmp) / "probe.c"
        src.write_text(_OPENMP_PROBE)
        proc = subprocess.run([cc_path, "-fopenmp", "-fPIC", "-shared", str(src), "-o", str(Path(tmp) / "probe.so")],
                              capture_output=True, text=True, check=False)
    return ("-fopenmp",) if proc.returncode == 0 else ()
