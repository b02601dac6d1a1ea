"""The result of a compiled batch simulation, shared by every batch back end."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["BatchResult", "SETTLE_TOL"]

#: ``||x||`` threshold of the settle time: the first time after which the state
#: norm stays below it until the end of the run (the same definition as the
#: ``settle_time`` of ``aftc reproduce``).
SETTLE_TOL = 1e-3


@dataclass(eq=False)
class BatchResult:
    """Final values of many closed-loop trajectories.

    Attributes
    ----------
    x0 : (N, 2n) array
        Initial plant states.
    x_final : (N, 2n) array
    b_hat_final : (N, nb) array
    settle_time : (N,) array
        First time after which ``||x|| < SETTLE_TOL`` holds to the end; NaN where
        it never settles within the horizon.
    finite : (N,) bool array
        False where the trajectory produced a non-finite value.
    info : dict
        Back end, t_final, dt, threads, flags, wall time and the rest.
    history : dict, optional
        Decimated histories for chosen trajectories, when asked for.
    """

    x0: np.ndarray
    x_final: np.ndarray
    b_hat_final: np.ndarray
    settle_time: np.ndarray
    finite: np.ndarray
    info: dict = field(default_factory=dict)
    history: dict = field(default_factory=dict)

    @property
    def n_traj(self) -> int:
        return self.x_final.shape[0]

    def ns_per_step(self) -> float:
        """Wall time per trajectory-step in nanoseconds (``info['wall_s']`` over N * steps)."""
        steps = int(round(self.info["t_final"] / self.info["dt"]))
        return 1e9 * self.info["wall_s"] / (self.n_traj * steps)

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        extra = {f"history_{k}": v for k, v in self.history.items()}
        np.savez(path, x0=self.x0, x_final=self.x_final, b_hat_final=self.b_hat_final,
                 settle_time=self.settle_time, finite=self.finite,
                 options=json.dumps(self.info, sort_keys=True, default=str), **extra)
        return path
