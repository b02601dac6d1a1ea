"""What every peer provides: a name, how it runs, and what it returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Peer", "RunResult", "Unavailable"]


class Unavailable(Exception):
    """The peer cannot run here (a library is missing, a build failed); the message says why."""


@dataclass
class RunResult:
    """Final augmented states ``(x1, x2, z, b0_hat, b1_hat)`` (n x 5) and settle times (n, or None)."""

    xa_final: np.ndarray
    settle: np.ndarray | None = None


@dataclass
class Peer:
    """One row of the table.

    ``max_traj``/``max_steps`` cap the work for slow peers (None: the full
    problem); the time per trajectory-step is then measured on the subset and
    the table says so. ``switch`` is the law the peer integrates: the exact
    ``"sign"`` law, or the ``"boundary"`` layer for adaptive solvers;
    ``precision`` is ``"double"`` or ``"single"`` (the agreement check then
    allows for float arithmetic).
    """

    key: str
    label: str
    threads: int = 1
    switch: str = "sign"
    precision: str = "double"
    max_traj: int | None = None
    max_steps: int | None = None
    flags: str = ""
    note: str = ""
    info: dict = field(default_factory=dict)

    def setup(self, problem) -> None:
        """Build, compile or import what the peer needs (not timed); raise Unavailable."""

    def bind(self, problem, x0: np.ndarray, n_steps: int):
        """Prepare a run over ``x0`` for ``n_steps`` steps (not timed); return a callable
        that does the timed work and returns a :class:`RunResult`."""
        raise NotImplementedError
