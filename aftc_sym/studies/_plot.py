"""The public plot of one trajectory; matplotlib is imported only when a figure is drawn."""

from __future__ import annotations

__all__ = ["plot_trajectory"]


def plot_trajectory(tr, path, *, title: str = "closed loop", units=None):
    """Four panels of one closed-loop run (states, control, ``|s|``, controller state) to ``path``.

    See :func:`aftc_sym.studies._figures.plot_trajectory`; ``units`` are those of
    ``X1``, ``X2`` and ``U`` (default: what the simulation recorded).

    Examples
    --------
    >>> import tempfile, os
    >>> from aftc_sym import paper_closed_loop, simulate
    >>> tr = simulate(paper_closed_loop(), t_final=0.05, dt=1e-3)
    >>> plot_trajectory(tr, os.path.join(tempfile.mkdtemp(), "run.svg")).suffix
    '.svg'
    """
    from ._figures import plot_trajectory as _plot

    return _plot(tr, path, title=title, units=units)
