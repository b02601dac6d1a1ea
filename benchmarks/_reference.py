"""The symbolic reference: CasADi's VM running the symbolic RK4 step, cached per law and horizon."""

from __future__ import annotations

import numpy as np

from peers import casadi_fold_map, initial_states

__all__ = ["SymbolicReference"]


class SymbolicReference:
    """Final states of the first ``n`` trajectories of ``problem.x0`` after ``steps`` steps.

    Every peer runs a prefix of the same initial states, so one run serves every
    smaller request; runs of the VM peer are offered to the cache and reused.
    """

    def __init__(self, problem, *, threads: int):
        self.problem = problem
        self.threads = threads
        self._cache = {}

    def offer(self, switch: str, steps: int, xa: np.ndarray) -> None:
        have = self._cache.get((switch, steps))
        if have is None or have.shape[0] < xa.shape[0]:
            self._cache[(switch, steps)] = np.asarray(xa)

    def get(self, switch: str, n: int, steps: int) -> np.ndarray:
        have = self._cache.get((switch, steps))
        if have is None or have.shape[0] < n:
            cl = self.problem.closed_loop(switch)
            fn = casadi_fold_map(cl, n, steps, self.threads)
            t_grid = (np.arange(steps) * self.problem.dt)[None, :]
            out = fn(initial_states(cl, self.problem.x0[:n]), t_grid, self.problem.p, self.problem.dt)
            self.offer(switch, steps, np.asarray(out).T.copy())
        return self._cache[(switch, steps)][:n]
