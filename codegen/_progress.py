"""The progress bar of long batches: tqdm's, on stderr."""

from __future__ import annotations

import sys

__all__ = ["progress_bar"]


def progress_bar(total: int, *, enabled: bool = True, desc: str = "batch", unit: str = "traj", stream=None):
    """A ``tqdm`` bar of ``total`` steps on ``stream`` (default stderr); disabled (it prints nothing) when
    ``enabled`` is False.

    The bar is erased when it closes (``leave=False``): the command's own
    summary line follows it.

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> bar = progress_bar(4, desc="demo", stream=buf)
    >>> bar.update(4); bar.close()
    >>> "demo:" in buf.getvalue()
    True
    >>> off = io.StringIO()
    >>> bar = progress_bar(4, enabled=False, stream=off)
    >>> bar.update(4); bar.close()
    >>> off.getvalue()
    ''
    """
    from tqdm import tqdm           # here, not at import: the command line's start-up does without it

    return tqdm(total=total, desc=desc, unit=unit, file=stream if stream is not None else sys.stderr, leave=False,
                disable=not enabled)
