"""A progress bar for long batches: tqdm when installed, else one stderr line."""

from __future__ import annotations

import sys
import time

__all__ = ["progress_bar"]


class _Line:
    """Minimal stand-in for tqdm: rewrites one stderr line at most twice a second.

    Where the stream is not a terminal (a log file, a pipe), rewriting a line
    with carriage returns only clutters it: the bar then writes one line when
    it closes.
    """

    def __init__(self, total: int, desc: str, stream):
        self.total, self.desc, self.stream = total, desc, stream
        self.n = 0
        self._t0 = self._shown = time.perf_counter()
        isatty = getattr(stream, "isatty", None)
        self._live = bool(isatty()) if callable(isatty) else False
        if self._live:
            self._draw()

    def _draw(self):
        elapsed = time.perf_counter() - self._t0
        pct = 100.0 * self.n / self.total if self.total else 100.0
        self.stream.write(f"\r{self.desc}: {self.n}/{self.total} ({pct:3.0f}%) {elapsed:6.1f} s")
        self.stream.flush()

    def update(self, n: int) -> None:
        self.n += n
        now = time.perf_counter()
        if self._live and (now - self._shown >= 0.5 or self.n >= self.total):
            self._shown = now
            self._draw()

    def close(self) -> None:
        self._draw()
        self.stream.write("\n")
        self.stream.flush()


class _Off:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, *, enabled: bool = True, desc: str = "batch", unit: str = "traj", stream=None):
    """An object with ``update(n)`` and ``close()``; a no-op when ``enabled`` is False.

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> bar = progress_bar(4, desc="demo", stream=buf)
    >>> bar.update(4); bar.close()
    >>> buf.getvalue().split()[:3]
    ['demo:', '4/4', '(100%)']
    """
    if not enabled:
        return _Off()
    if stream is None:
        try:
            from tqdm import tqdm
        except ImportError:
            pass
        else:
            return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)
    return _Line(total, desc, stream if stream is not None else sys.stderr)
