"""Compile C sources into a shared library, cached by a hash of everything that matters.

The cache key is the SHA-256 of the sources' bytes, the compiler's identity
(``cc --version``) and the flags, so a library is rebuilt only when the model,
the generator output or the flags change. Each build folder keeps
``build.json`` with the exact command, so the flags are recorded and shown.
Where the cache is and the rules that keep it whole under concurrent builders
are in :mod:`codegen._cache`.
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

from ._cache import cache_root, check_trusted, entry_lock, library_problem, say_once, trusted_root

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
                   include_dirs=(), cache_dir: Path | None = None, force: bool = False, exports=()) -> Library:
    """Compile ``sources`` into ``lib<name>.so`` in a hash-named cache folder.

    The library is built in a private temporary folder of the cache, checked
    (a whole shared object that defines ``exports``) and only then renamed
    into place, under a lock of that cache entry: concurrent builders of one
    entry wait for a single build and use it, and an interrupted or failed
    build leaves nothing in the entry. A cached library that is not whole or
    lacks a symbol is treated as absent and rebuilt (said once on stderr).
    Libraries are returned only from a cache folder owned by the user and
    writable by nobody else (:mod:`codegen._cache`).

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
    exports : sequence of str
        Symbols the library must define (a cached one without them is
        rebuilt); with none named, it must define at least one symbol.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "one.c").write_text("double one(void) { return 1.0; }\\n")
    >>> lib = compile_shared([d / "one.c"], name="one", cache_dir=d / "cache", exports=["one"])
    >>> lib.path.name, lib.cached
    ('libone.so', False)
    """
    cc_path = find_compiler(cc)
    sources = [Path(s).resolve() for s in sources]
    flags, ldflags = tuple(flags), tuple(ldflags)
    exports = tuple(exports)
    compiler = _compiler_id(cc_path)
    h = hashlib.sha256()
    h.update(compiler.encode())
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
    root = trusted_root(cache_dir)
    folder = root / f"{name}-{key}"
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

    def found() -> Library | None:
        if force:
            return None
        problem = library_problem(lib, exports)
        if problem is None:
            check_trusted(lib, root)
            return Library(lib, cmd, compiler, flags, key, cached=True)
        if problem != "absent":
            say_once(f"the cached library {lib} {problem}; rebuilding it")
        return None

    hit = found()                                  # the common case: no lock, no compiler
    if hit is not None:
        return hit
    with entry_lock(root, folder.name):
        hit = found()                              # a concurrent builder may have finished meanwhile
        if hit is not None:
            return hit
        # Each build has a folder of its own (objects included), so no builder reads another's
        # half-written object; the entry appears whole, with one rename, or not at all.
        tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
        try:
            out = tmp / lib.name
            warnings = ""
            for c in commands(out):
                proc = subprocess.run(c, capture_output=True, text=True, check=False)
                if proc.returncode != 0:
                    raise BuildError(f"compilation failed ({' '.join(c)}):\n{proc.stderr}")
                warnings += proc.stderr
            problem = library_problem(out, exports)
            if problem is not None:
                raise BuildError(f"the compiler made a library that {problem} ({'; '.join(cmd)}):\n{warnings}")
            for obj in tmp.glob("*.o"):
                obj.unlink()
            (tmp / "build.json").write_text(json.dumps(
                {"commands": list(cmd), "compiler": compiler, "flags": list(flags), "warnings": warnings},
                indent=2) + "\n")
            if folder.exists():                    # a broken entry (or force): moved aside, then removed
                old = Path(tempfile.mkdtemp(prefix=".old-", dir=root))
                os.replace(folder, old / "entry")
                shutil.rmtree(old, ignore_errors=True)
            os.replace(tmp, folder)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    check_trusted(lib, root)
    return Library(lib, cmd, compiler, flags, key, cached=False)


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
