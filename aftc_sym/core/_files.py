"""Writing results so that a failed or interrupted write never destroys an earlier result.

Every file the toolkit writes goes through :func:`atomic_write`: the content is
written to a temporary file in the target's folder and renamed over the target
only once it is complete (``os.replace`` is atomic on one file system). A disk
that fills up, an exception, Ctrl-C or SIGTERM during the write leave the
earlier file of that name untouched and no half-written file behind.

A result of several files (a model folder, a study's JSON and figures) is one
folder, written whole beside the target by :func:`result_folder` and swapped in
at the end with renames: the old folder stays whole until the swap, and a
failed or interrupted run leaves no new folder behind.

Temporary names are short and of fixed length (``.aftc-<8 hex of the target's
name>-<pid>-<6 random>``), so a target whose name is as long as the file system
allows still gets one. A process killed with SIGKILL cannot remove its
temporary; the next write of the same target removes those of processes that
are gone and older than the writing process.
"""

from __future__ import annotations

import contextlib
import ctypes
import fnmatch
import hashlib
import os
import secrets
import shutil
import time
from pathlib import Path

from ._errors import ParameterError

__all__ = ["atomic_write", "check_writable_dir", "check_output_file", "check_result_folder", "result_folder",
           "sweep_stale"]


#: When this process began writing anything (this module is imported first): a temporary last written before
#: then, by a process that is gone, is stale.
_START = time.time()


def _tag(name: str) -> str:
    return ".aftc-" + hashlib.sha256(name.encode()).hexdigest()[:8] + "-"


def _temp_name(name: str) -> str:
    return f"{_tag(name)}{os.getpid():08x}-{secrets.token_hex(3)}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True             # someone else's process: alive
    return True


def sweep_stale(folder, name: str) -> list:
    """Remove the temporaries of target ``name`` in ``folder`` left by processes killed while writing.

    A temporary is stale when the process of its name is gone and it was last
    written before this process started; returns the names removed.
    """
    tag, removed = _tag(name), []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        if not e.name.startswith(tag) or len(e.name) != len(tag) + 15:
            continue
        try:
            pid = int(e.name[len(tag):len(tag) + 8], 16)
            if pid == os.getpid() or _alive(pid) or e.stat(follow_symlinks=False).st_mtime >= _START:
                continue
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            removed.append(e.name)
        except (ValueError, OSError):
            continue
    return removed


def _nearest_existing(folder: Path) -> Path:
    p = folder
    while not p.exists() and p.parent != p:
        p = p.parent
    return p


def _check_creatable(folder: Path, what: str) -> None:
    if folder.exists() and not folder.is_dir():
        raise ParameterError(f"{what} folder {str(folder)!r} is an existing file, not a folder")
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise ParameterError(f"{what} folder {str(folder)!r} cannot be created: {str(base)!r} is a file")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ParameterError(f"{what} folder {str(folder)!r} " + ("is not writable" if base == folder else
                                                                  f"cannot be created: {str(base)!r} is not writable"))


def check_writable_dir(path, *, what: str = "output") -> Path:
    """Check, before any work is done, that ``path`` (a file if it has a suffix, else a folder) can be written.

    Raises :class:`ParameterError` naming the path when its folder cannot be
    created or written, or when a file is expected and ``path`` is an existing
    folder, so that a long computation does not end in a failed save. Nothing
    is created: a refused run leaves no empty folder behind.
    """
    path = Path(path)
    if path.suffix:
        check_output_file(path, what=what)
        return path.parent
    _check_creatable(path, what)
    return path


def check_output_file(path, *, what: str = "output") -> Path:
    """Check that the file ``path`` can be written (not an existing folder; its folder writable or creatable).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> (d / "run.npz").mkdir()
    >>> try:
    ...     check_output_file(d / "run.npz", what="--out")
    ... except ParameterError as exc:
    ...     print(str(exc).split("' ")[1])
    is an existing folder; a file name is expected
    """
    path = Path(path)
    if path.is_dir():
        raise ParameterError(f"{what} {str(path)!r} is an existing folder; a file name is expected")
    _check_creatable(path.parent, what)
    return path


def check_result_folder(path, *, files=None, what: str = "--out") -> Path:
    """Check that ``path`` may become a result folder: absent, or a folder that holds only ``files``.

    ``files`` are the names (or glob patterns) a result of this kind may
    hold; the folder is replaced as a whole, so one that holds anything else
    -- the working folder, a folder of the user's own -- is refused. None:
    any content (it is kept, see :func:`result_folder`).
    """
    path = Path(path)
    _check_creatable(path, what)
    if path.is_dir() and files is not None:
        if path.resolve() == Path.cwd().resolve() or path.resolve() == Path(path.anchor or "/").resolve():
            raise ParameterError(f"{what} {str(path)!r} is the working folder; a result folder is replaced as a "
                                 "whole: name a folder of its own")
        tag = ".aftc-"
        other = sorted(e.name for e in os.scandir(path) if not e.name.startswith(tag) and
                       (e.is_dir(follow_symlinks=False) or not any(fnmatch.fnmatchcase(e.name, f) for f in files)))
        if other:
            raise ParameterError(f"{what} {str(path)!r} holds {', '.join(other[:3])}{' ...' if len(other) > 3 else ''}"
                                 f", which this command does not write; a result folder is replaced as a whole: "
                                 "name a new or empty folder, or remove them")
    return path


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where that is not available."""
    import ctypes.util          # here, not at the top: it costs every command a few ms (it imports shutil and re)

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0


@contextlib.contextmanager
def result_folder(path, *, files=None, what: str = "--out"):
    """Write a result folder whole: yields a fresh folder beside ``path``, swapped in when the block ends.

    On success the new folder takes the place of ``path`` with renames (one
    atomic exchange where the system has it); the old folder stays whole until
    then and is removed after. On an exception, Ctrl-C included, the new
    folder is removed and ``path`` is as it was. With ``files`` (the names or
    patterns a result of this kind holds) a folder holding anything else is
    refused; without, files of the old folder that the block did not write are
    carried over.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "res"
    >>> with result_folder(d, files=["*.json"]) as tmp:
    ...     _ = (tmp / "a.json").write_text("1")
    >>> try:
    ...     with result_folder(d, files=["*.json"]) as tmp:
    ...         _ = (tmp / "b.json").write_text("2")
    ...         raise KeyboardInterrupt
    ... except KeyboardInterrupt:
    ...     pass
    >>> sorted(p.name for p in d.parent.iterdir()), sorted(p.name for p in d.iterdir())
    (['res'], ['a.json'])
    """
    path = Path(path)
    if path.is_symlink():
        path = path.resolve()           # the folder it names is replaced, not the link
    check_result_folder(path, files=files, what=what)
    parent = path.parent
    parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(parent, path.name)
    tmp = parent / _temp_name(path.name)
    tmp.mkdir()
    try:
        yield tmp
        if path.is_dir():
            if files is None:
                for e in os.scandir(path):
                    if not (tmp / e.name).exists():
                        (shutil.copytree if e.is_dir(follow_symlinks=False) else shutil.copy2)(e.path, tmp / e.name)
            if not _exchange(tmp, path):
                aside = parent / _temp_name(path.name)
                os.replace(path, aside)
                os.replace(tmp, path)
                tmp = aside
        else:
            os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)     # the new folder after a failure, the old one after a swap


def atomic_write(path, data) -> Path:
    """Write ``data`` (bytes, or a callable taking a binary file object) to ``path`` atomically.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> _ = atomic_write(p, b"one")
    >>> def fail(fh):
    ...     fh.write(b"half")
    ...     raise OSError("disk full")
    >>> try:
    ...     atomic_write(p, fail)
    ... except OSError:
    ...     pass
    >>> p.read_bytes(), sorted(q.name for q in p.parent.iterdir())
    (b'one', ['a.txt'])
    """
    path = Path(path)
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True)
    sweep_stale(folder, path.name)
    tmp = folder / _temp_name(path.name)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)        # private while written; then the usual mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
