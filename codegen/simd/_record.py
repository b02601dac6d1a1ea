"""Build records: which library a SIMD kernel was built into, found again without rebuilding anything.

Building a kernel the first time generates its C from the SX graph, asks the
compiler for its vector extensions, compiles a probe and the kernel, and
hashes the sources and the compiler's identity to find the library in the
cache. A later process with the same kernel needs none of that: a record,
stored under a key of everything that decides the build, names the library
and its build facts (flags, vector width, notes, vector-math symbols).

The key is made of cheap but complete facts:

* the kernel's hash (:func:`codegen.simd._generate.plan_simd`: the SX graph of
  the step and the options), its precision and symbol stem;
* the bytes of the generator and of the build code (a change to either,
  version bumped or not, makes every record stale);
* the build request (native, portable or explicit flags, vector width) and,
  for a committed kernel, the bytes of its ``.c`` file;
* the compiler: its resolved path, size and modification time (instead of
  running ``cc --version``);
* the CPU: model name and feature flags (``-march=native`` builds for this
  CPU, and a cache folder may be shared between machines).

The library itself still proves what it is when loaded: its ``_dims`` and
``_digest`` must match the kernel's, or the record is ignored and the kernel
built the ordinary way.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
from pathlib import Path

__all__ = ["cpu_identity", "read", "record_key", "write"]

_FOLDER = "simd-records"
_FORMAT = 1


@functools.lru_cache(maxsize=None)
def _file_digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.lru_cache(maxsize=1)
def cpu_identity() -> str:
    """The CPU's model name and feature flags (from ``/proc/cpuinfo`` where there is one)."""
    wanted = ("model name", "flags", "features", "cpu model", "isa", "vendor_id", "cpu family", "model\t")
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            lines = []
            for line in fh:
                if not line.strip():
                    break                       # the first processor is enough
                if line.lower().startswith(wanted):
                    lines.append(" ".join(line.split()))
        if lines:
            return "\n".join(lines)
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}"


def record_key(plan, cc_path: str, request: dict, source_file) -> str:
    """The key of a kernel's build record (64 hex digits)."""
    here = Path(__file__).resolve().parent
    st = os.stat(cc_path)
    facts = {
        "format": _FORMAT,
        "digest": plan.digest, "precision": plan.precision, "stem": plan.stem, "dims": list(plan.dims),
        "code": [_file_digest(str(here / n)) for n in ("_generate.py", "_kernel.py", "_record.py")],
        "build_code": _file_digest(str(here.parent / "_build.py")),
        "request": request,
        "source_file": None if source_file is None else _file_digest(str(Path(source_file).resolve())),
        "cc": [os.path.realpath(cc_path), st.st_size, st.st_mtime_ns],
        "cpu": cpu_identity(),
    }
    return hashlib.sha256(json.dumps(facts, sort_keys=True).encode()).hexdigest()


def _path(root: Path, key: str) -> Path:
    return Path(root) / _FOLDER / f"{key[:32]}.json"


def read(root, key: str) -> dict | None:
    """The record stored under ``key``, or None (none, unreadable, or of another key: treated as absent)."""
    try:
        rec = json.loads(_path(root, key).read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("key") == key else None


def write(root, key: str, record: dict) -> None:
    """Store ``record`` under ``key`` (atomically; a cache that cannot be written is not an error)."""
    from aftc_sym.core._files import atomic_write

    from .._cache import subfolder

    try:
        subfolder(root, _FOLDER)
        atomic_write(_path(root, key), json.dumps({**record, "key": key}, indent=1).encode())
    except OSError:
        pass
