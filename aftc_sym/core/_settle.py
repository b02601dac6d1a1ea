"""The settle tolerance: one number on ``||x||``, or two on ``||x1||`` and ``||x2||``; checked, recorded, described.

Here, below the plants, because a :class:`~aftc_sym.Plant` may declare its own
default tolerance; what "settled" means (the dwell, late and marginal runs)
is :mod:`aftc_sym.simulation._metrics`.
"""

from __future__ import annotations

import numpy as np

from ._errors import ParameterError

__all__ = ["SETTLE_TOL", "check_settle_tol", "describe_settle_tol", "settle_tol_json"]

#: ``||x||`` threshold of the settle time.
SETTLE_TOL = 1e-3


def check_settle_tol(tol, *, name: str = "settle_tol") -> tuple:
    """The settle tolerance as a tuple: ``(TOL,)`` on ``||x||`` or ``(TOL1, TOL2)`` on ``||x1||``, ``||x2||``.

    Accepts a number or a sequence of one or two numbers, each finite and > 0.

    Examples
    --------
    >>> check_settle_tol(1e-3), check_settle_tol([1e-3, 5e-3])
    ((0.001,), (0.001, 0.005))
    """
    vals = tol if isinstance(tol, (tuple, list, np.ndarray)) else (tol,)
    vals = tuple(np.ravel(np.asarray(vals, dtype=object)))
    if len(vals) not in (1, 2):
        raise ParameterError(f"{name} must be one value (on ||x||) or two (on ||x1|| and ||x2||), got "
                             f"{len(vals)} values {list(vals)!r}")
    out = []
    for v in vals:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not np.isfinite(v) or v <= 0:
            raise ParameterError(f"{name} must be finite numbers > 0, got {v!r}")
        out.append(float(v))
    return tuple(out)


def settle_tol_json(tol):
    """The tolerance as outputs record it: a number on ``||x||``, or ``[TOL1, TOL2]``."""
    tol = check_settle_tol(tol)
    return tol[0] if len(tol) == 1 else list(tol)


def describe_settle_tol(tol) -> str:
    """``"||x|| < 0.001"`` or ``"||x1|| < 0.001 and ||x2|| < 0.005"``, for messages and tables."""
    tol = check_settle_tol(tol)
    if len(tol) == 1:
        return f"||x|| < {tol[0]:g}"
    return f"||x1|| < {tol[0]:g} and ||x2|| < {tol[1]:g}"
