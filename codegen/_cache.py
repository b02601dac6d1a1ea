"""The build cache: where it is, who may write it, one builder per entry, and what a good library is.

Every compiled artefact (kernel libraries, probes, build records, generated
model folders) lives under :func:`cache_root`. Several processes (parallel
``aftc`` runs, Dask workers) may fill the same cache at once, and a process
may die half-way; the rules that keep the cache correct are here:

* the cache folder is created with mode 0700, and a library is loaded only
  from a folder owned by the user and writable by nobody else
  (:func:`trusted_root`, :func:`check_trusted`): a cache in a shared or
  planted folder would run someone else's code;
* one builder per cache entry: :func:`entry_lock` takes an ``fcntl`` lock on
  a file beside the entry, so concurrent builders wait for one build and then
  use it;
* a library is checked before it is trusted (:func:`library_problem`): a
  shared object with the exported symbols its user needs. A broken entry is
  treated as absent and rebuilt, and :func:`say_once` says so one time.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import stat
import struct
import sys
from pathlib import Path

from aftc_sym import AftcError

__all__ = ["UntrustedCache", "cache_root", "trusted_root", "check_trusted", "subfolder", "entry_lock",
           "exported_symbols", "library_problem", "say_once", "write_if_changed"]


class UntrustedCache(AftcError):
    """The cache folder (or one inside it) is owned by someone else or writable by others."""


def cache_root() -> Path:
    """``$AFTC_CACHE_DIR``, else ``$XDG_CACHE_HOME/aftc``, else ``~/.cache/aftc``.

    An empty variable counts as unset, and so does a relative ``XDG_CACHE_HOME``
    (the XDG base-directory rule): neither may put the cache in the working
    folder, where anyone who can write a file could plant a library.

    Examples
    --------
    >>> import os
    >>> old = dict(os.environ)
    >>> _ = os.environ.pop("AFTC_CACHE_DIR", None)
    >>> os.environ["XDG_CACHE_HOME"] = ""
    >>> cache_root() == Path.home() / ".cache" / "aftc"
    True
    >>> os.environ.clear(); os.environ.update(old)
    """
    if os.environ.get("AFTC_CACHE_DIR"):
        return Path(os.environ["AFTC_CACHE_DIR"])
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "aftc"


def _problem(path: Path) -> str | None:
    st = os.stat(path)
    if st.st_uid != os.getuid():
        return f"is owned by user id {st.st_uid}, not by you ({os.getuid()})"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is writable by others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def check_trusted(path, root) -> None:
    """Raise :class:`UntrustedCache` unless ``path`` and every folder from it up to ``root`` is safe to load from.

    Safe: owned by the user and not writable by group or others.
    """
    root = Path(root).resolve()
    p = Path(path).resolve()
    chain = [p]
    while p != root and p.parent != p:
        p = p.parent
        chain.append(p)
    if p != root:
        raise UntrustedCache(f"{path} is not inside the cache folder {root}; it is not loaded")
    for q in chain:
        why = _problem(q)
        if why is not None:
            raise UntrustedCache(f"the build cache {q} {why}; no library is loaded from it (chmod go-w it, or "
                                 f"set AFTC_CACHE_DIR to a folder of your own)")


def trusted_root(cache_dir=None) -> Path:
    """The cache folder (``cache_dir`` or :func:`cache_root`), created with mode 0700 and checked."""
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    root.mkdir(mode=0o700, parents=True, exist_ok=True)
    why = _problem(root)
    if why is not None:
        raise UntrustedCache(f"the build cache {root} {why}; no library is loaded from it (chmod go-w it, or set "
                             f"AFTC_CACHE_DIR to a folder of your own)")
    return root


def subfolder(root, *parts) -> Path:
    """``root/parts...``, each level created with mode 0700 (a group-writable umask must not open the cache)."""
    p = Path(root)
    for part in parts:
        p = p / part
        p.mkdir(mode=0o700, exist_ok=True)
    return p


@contextlib.contextmanager
def entry_lock(root, entry: str):
    """Hold an exclusive ``fcntl`` lock on ``root/.locks/<entry>.lock``: one builder of ``entry`` at a time.

    ``flock`` locks belong to the open file, so two threads of one process
    exclude each other as two processes do; the lock goes with the process if
    it dies.
    """
    folder = subfolder(root, ".locks")
    fd = os.open(folder / f"{entry[:200]}.lock", os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)          # closing releases the lock


def exported_symbols(path) -> set:
    """Names of the symbols an ELF shared library defines in its dynamic symbol table.

    Read from the file, not by loading it: a library is not run to find out
    whether it is the one wanted. Raises ``ValueError`` for a file that is not
    a whole ELF file.
    """
    data = Path(path).read_bytes()
    if len(data) < 64 or data[:4] != b"\x7fELF":
        raise ValueError("is not an ELF file")
    is64, end = data[4] == 2, "<" if data[5] == 1 else ">"
    try:
        if is64:
            shoff, = struct.unpack_from(end + "Q", data, 0x28)
            shentsize, shnum = struct.unpack_from(end + "HH", data, 0x3A)
            sh_fmt, sym_fmt = end + "IIQQQQIIQQ", end + "IBBHQQ"
        else:
            shoff, = struct.unpack_from(end + "I", data, 0x20)
            shentsize, shnum = struct.unpack_from(end + "HH", data, 0x2E)
            sh_fmt, sym_fmt = end + "IIIIIIIIII", end + "IIIBBH"
        sections = [struct.unpack_from(sh_fmt, data, shoff + i * shentsize) for i in range(shnum)]
        names = set()
        for sec in sections:
            if sec[1] != 11:                      # SHT_DYNSYM
                continue
            off, size, link, entsize = sec[4], sec[5], sec[6], sec[9]
            str_off = sections[link][4]
            for k in range(1, size // entsize):
                sym = struct.unpack_from(sym_fmt, data, off + k * entsize)
                name_off, shndx = sym[0], (sym[3] if is64 else sym[5])
                if shndx == 0:                    # undefined: imported, not exported
                    continue
                stop = data.index(b"\0", str_off + name_off)
                names.add(data[str_off + name_off:stop].decode())
    except (struct.error, IndexError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"is a truncated or damaged ELF file ({exc})") from None
    return names


def library_problem(path, exports=()) -> str | None:
    """None if ``path`` is a shared library that defines every name of ``exports`` (at least one symbol if
    none is named); else what is wrong with it, for a message. ``"absent"`` if there is no such file."""
    path = Path(path)
    if not path.is_file():
        return "absent"
    if path.stat().st_size == 0:
        return "is empty (0 bytes)"
    try:
        have = exported_symbols(path)
    except (OSError, ValueError) as exc:
        return str(exc)
    if not have:
        return "exports no symbol"
    missing = sorted(set(exports) - have)
    if missing:
        return f"does not export {', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}"
    return None


def write_if_changed(path, text: str) -> Path:
    """Write ``text`` to ``path`` (atomically) unless the file already holds exactly it."""
    from aftc_sym.core._files import atomic_write

    path = Path(path)
    try:
        if path.read_text() == text:
            return path
    except (OSError, UnicodeDecodeError):
        pass                    # absent or damaged: written again
    return atomic_write(path, text.encode())


_SAID: set = set()


def say_once(message: str) -> None:
    """Print ``aftc: <message>`` on stderr, once per process."""
    if message not in _SAID:
        _SAID.add(message)
        print(f"aftc: {message}", file=sys.stderr)
