"""The points ``aftc verify`` evaluates the generated functions at: the plant's own domain, nothing beyond it.

The domain is the plant's ``box`` of ``(X1, X2)`` (or the ``box`` given) and
the ranges the controller declares for its own state
(:meth:`aftc_sym.Controller.state_ranges`). Points come in four groups:

* ``random``: uniform over the domain, ``t`` uniform over the plant's horizon;
* ``box``: every corner of the plant's box (at most 256, else 256 of them
  drawn), and for every state element one point on each face (the element
  at its bound, the others random), controller state elements included;
* ``special``: ``x = 0``, ``x1 = 0``, ``x2 = 0`` (where the box holds 0),
  ``s = 0`` exactly (``z`` set from the reference so that ``S = E2 + Z = 0``),
  ``t = 0`` with the controller's initial state, and the origin with it;
* ``magnitude``: ``|x| = m`` for every ``m`` of the plant's
  ``magnitudes`` (all sign combinations of ``X1`` and ``X2``), only where the
  plant declares the model valid there (off by default).

A model valid only inside its box (Euler angles with ``|pitch| < pi/2``) is
therefore never evaluated where it is singular.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from aftc_sym import ClosedLoop, ParameterError

__all__ = ["Point", "GROUPS", "state_box", "controller_box", "function_points", "MAX_CORNERS"]

#: The groups of points, in the order the table lists them.
GROUPS = ("random", "box", "special", "magnitude")
#: At most this many corners of the plant's box (a 2n-dimensional box has 2^(2n)).
MAX_CORNERS = 256


@dataclass(frozen=True)
class Point:
    """One input point: the plant state ``x``, the time ``t``, the controller state ``xc``."""

    label: str
    group: str
    x: np.ndarray
    t: float
    xc: np.ndarray

    def __iter__(self):
        # (label, x, t, xc), as the points were once plain tuples
        return iter((self.label, self.x, self.t, self.xc))


def state_box(cl: ClosedLoop, box=None) -> np.ndarray:
    """``(2n, 2)``: the plant's ``box``, or ``box`` given as one ``(lo, hi)`` pair or one per state.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> state_box(paper_closed_loop(), (-1, 2)).tolist()
    [[-1.0, 2.0], [-1.0, 2.0]]
    """
    bx = np.asarray(cl.plant.box if box is None else box, dtype=float)
    if bx.ndim == 1 and bx.size == 2:
        bx = np.tile(bx, (cl.nx, 1))
    elif bx.ndim == 1 and bx.size == 2 * cl.nx:
        bx = bx.reshape(cl.nx, 2)
    if bx.shape != (cl.nx, 2) or not np.all(np.isfinite(bx)) or not np.all(bx[:, 0] < bx[:, 1]):
        raise ParameterError(f"box must be LO HI for every state or one LO HI pair per state ({cl.nx} pairs, "
                             f"LO < HI, finite), got {np.asarray(box).ravel().tolist()}")
    return bx


def controller_box(cl: ClosedLoop, box=None) -> np.ndarray:
    """``(n_state, 2)``: the controller state's declared ranges for the plant box ``box``."""
    cx = np.asarray(cl.controller.state_ranges(state_box(cl, box)), dtype=float).reshape(-1, 2)
    if cx.shape[0] != cl.nxc:
        raise ParameterError(f"controller {cl.controller.kind!r}: state_ranges gives {cx.shape[0]} ranges for "
                             f"{cl.nxc} states")
    return cx


def _zero_s(cl: ClosedLoop, x: np.ndarray, t: float, xc: np.ndarray) -> np.ndarray | None:
    """``xc`` with ``z`` chosen so that the controller's ``S`` is exactly 0, or None if that is not possible."""
    clay = cl.controller.state_layout
    if "z" not in clay:
        return None
    out = cl.output_function()
    xc = xc.copy()
    xc[clay.slice("z")] = 0.0
    p = ca.DM(cl.p_model)
    s0 = np.asarray(out(t, np.concatenate([x, xc]), cl.p_plant, p)[1]).ravel()   # S at Z = 0 is E2
    xc[clay.slice("z")] = -s0
    s = np.asarray(out(t, np.concatenate([x, xc]), cl.p_plant, p)[1]).ravel()
    return xc if np.all(s == 0) else None


def function_points(cl: ClosedLoop, points: int, seed: int = 0, *, box=None) -> list:
    """The :class:`Point` list of ``aftc verify``: ``points`` random ones, then box, special and magnitude points.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> pts = function_points(paper_closed_loop(), 3)
    >>> [p.group for p in pts][:5], pts[0].xc.shape
    (['random', 'random', 'random', 'box', 'box'], (3,))
    >>> [p.label for p in pts if p.group == "special"][:3]
    ['x = 0', 'x = 0, xc(0), t = 0', 'x1 = 0']
    """
    rng = np.random.default_rng(seed)
    bx, cx = state_box(cl, box), controller_box(cl, box)
    n, nx, horizon = cl.n, cl.nx, float(cl.plant.horizon)

    def rx():
        return rng.uniform(bx[:, 0], bx[:, 1])

    def rxc():
        return rng.uniform(cx[:, 0], cx[:, 1])

    def rt():
        return float(rng.uniform(0, horizon))

    out = [Point("random", "random", rx(), rt(), rxc()) for _ in range(points)]
    # the box: corners (each state at a bound), then one point on each face of plant and controller states
    corners = list(itertools.product((0, 1), repeat=nx)) if nx <= 8 else \
        [tuple(rng.integers(0, 2, nx)) for _ in range(MAX_CORNERS)]
    for c in corners:
        out.append(Point("corner", "box", bx[np.arange(nx), list(c)].copy(), rt(), rxc()))
    names = cl.state_names
    for i in range(nx):
        for side, word in ((0, "lo"), (1, "hi")):
            x = rx()
            x[i] = bx[i, side]
            out.append(Point(f"{names[i]} = {word}", "box", x, rt(), rxc()))
    for i in range(cl.nxc):
        for side, word in ((0, "lo"), (1, "hi")):
            xc = rxc()
            xc[i] = cx[i, side]
            out.append(Point(f"{names[nx + i]} = {word}", "box", rx(), rt(), xc))
    # special points, inside the box only
    inside = (bx[:, 0] <= 0) & (bx[:, 1] >= 0)
    x1s, x2s = cl.layout.slice("x1"), cl.layout.slice("x2")
    xc0 = cl.controller.initial_state()
    if inside.all():
        out.append(Point("x = 0", "special", np.zeros(nx), rt(), rxc()))
        out.append(Point("x = 0, xc(0), t = 0", "special", np.zeros(nx), 0.0, xc0.copy()))
    for sl, lab in ((x1s, "x1 = 0"), (x2s, "x2 = 0")):
        if inside[sl].all():
            x = rx()
            x[sl] = 0.0
            out.append(Point(lab, "special", x, rt(), rxc()))
    x, t = rx(), rt()
    xc = _zero_s(cl, x, t, rxc())
    if xc is not None:
        out.append(Point("s = 0", "special", x, t, xc))
    out.append(Point("t = 0, xc(0)", "special", rx(), 0.0, xc0.copy()))
    for mag in cl.plant.magnitudes:
        for s1 in (1, -1):
            for s2 in (1, -1):
                xl = np.concatenate([np.full(n, s1 * mag), np.full(n, s2 * mag)])
                out.append(Point(f"|x| = {mag:g}", "magnitude", xl, rt(), rxc()))
    return out
