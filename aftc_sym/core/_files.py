"""Writing result files so that a failed or interrupted write never destroys an earlier result.

Every file the toolkit writes goes through :func:`atomic_write`: the content is
written to a temporary file in the target's folder and renamed over the target
only once it is complete (``os.replace`` is atomic on one file system). A disk
that fills up, an exception, Ctrl-C or SIGTERM during the write leave the
earlier file of that name untouched and no half-written file behind.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ._errors import ParameterError

__all__ = ["atomic_write", "check_writable_dir"]


def check_writable_dir(path, *, what: str = "output") -> Path:
    """Create ``path``'s parent folder if needed and check it is writable, before any work is done.

    Raises :class:`ParameterError` naming the folder when it cannot be created
    or written, so that a long computation does not end in a failed save.
    """
    folder = Path(path).parent if Path(path).suffix else Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"{what} folder {str(folder)!r} cannot be created: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ParameterError(f"{what} folder {str(folder)!r} is not writable")
    return folder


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
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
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
        os.chmod(tmp, 0o666 & ~mask)        # mkstemp makes it private; give it the usual mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
