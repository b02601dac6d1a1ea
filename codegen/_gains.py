"""Per-trajectory controller gains of a batch: the ``gains`` argument of the compiled batches, checked in one pass.

``gains`` takes the forms of ``params``: None (the controller's own), a dict
``{name: number or (N,) array}``, one row over the controller's tunable gains
(:meth:`aftc_sym.Controller.tunable_names` order) for every trajectory, or an
``(N, n_gains)`` array, one row per trajectory. Every value is checked against
its gain's bound (finite, ``> 0`` or ``>= 0``), with an error naming the gain,
the bound and the value.
"""

from __future__ import annotations

import numpy as np

from aftc_sym import ParameterError

from ._batch_inputs import named_rows

__all__ = ["gain_rows", "split_gains"]


def gain_rows(ctrl, gains, n_traj: int):
    """``(G, names)``: ``G`` one row ``(m,)`` or ``(n_traj, m)`` over ``names`` (every tunable gain), or
    ``(None, names)`` for ``gains=None``.

    Examples
    --------
    >>> from aftc_sym import paper_law
    >>> G, names = gain_rows(paper_law(), {"k1": [4.0, 6.0]}, 2)
    >>> G.shape, names[:2], G[:, 0].tolist(), G[:, 1].tolist()
    ((2, 9), ('k1', 'k2'), [4.0, 6.0], [10.0, 10.0])
    """
    tun = ctrl.tunable_gains()
    names = tuple(g.name for g in tun)
    if gains is None:
        return None, names
    base = np.array([g.default for g in tun], dtype=float)
    if isinstance(gains, dict):
        G = named_rows(base, names, gains, n_traj, label="gains",
                       unknown=lambda bad: f"unknown gain(s) {bad} of controller {ctrl.kind!r}; tunable: "
                                           f"{list(names)}")
    else:
        try:
            G = np.array(gains, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"gains must be None, a dict, or an array over {list(names)}, got "
                                 f"{type(gains).__name__}") from None
        if G.shape != (len(names),) and G.shape != (n_traj, len(names)):
            raise ParameterError(f"gains must be None, a dict, one row of {len(names)} or have shape "
                                 f"({n_traj}, {len(names)}) (columns {', '.join(names)}), got shape {G.shape}")
    for i, g in enumerate(tun):
        g.check(G[..., i], where=" (gains column %d)" % i if G.ndim == 2 else "")
    return G, names


def split_gains(ctrl, G, names):
    """``(graph, state)``: the columns of ``G`` that enter the gain vector, and ``{(block, index): column}``
    for those that set the initial state (``b_hat0``); ``graph`` is ``(names, G[..., cols])``."""
    tun = {g.name: g for g in ctrl.tunable_gains()}
    cols = [i for i, n in enumerate(names) if tun[n].target == "gain"]
    state = {}
    sizes = {b.name: b.size for b in ctrl.state_blocks()}
    for i, n in enumerate(names):
        g = tun[n]
        if g.target == "state":
            for k in (range(sizes[g.layout]) if g.index is None else (g.index,)):
                state[(g.layout, k)] = i
    return (tuple(names[i] for i in cols), G[..., cols]), state
