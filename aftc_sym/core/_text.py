"""Text that fits a figure: titles wrapped to the figure's width (the studies' and the tools' figures share it)."""

from __future__ import annotations

__all__ = ["fit_title"]


def fit_title(text: str, width_in: float, *, fontsize: float = 12.0) -> str:
    """``text`` wrapped to lines that fit a figure ``width_in`` inches wide at ``fontsize`` points.

    Examples
    --------
    >>> lines = fit_title("word " * 40, 4.0).splitlines()
    >>> len(lines) > 1, max(len(ln) for ln in lines) <= 4.0 * 72 / (0.55 * 12)
    (True, True)
    """
    import textwrap

    # an average character of DejaVu Sans is about 0.55 em wide
    chars = max(20, int(width_in * 72.0 / (0.55 * fontsize)))
    return "\n".join(textwrap.fill(part, chars) for part in str(text).split("\n"))
