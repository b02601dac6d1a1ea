"""scipy's ``solve_ivp`` per trajectory, on the boundary-layer law (Remark 2).

Adaptive solvers cannot integrate the exact sign law (the step size collapses
once sliding starts), so this peer integrates ``s / (|s| + rho)``; the check
compares with the fixed-step RK4 of the same boundary-layer model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import Peer, RunResult, Unavailable
from ._scalar_model import make_rhs

__all__ = ["ScipyIVP"]


@dataclass
class ScipyIVP(Peer):
    method: str = "RK45"
    rtol: float = 1e-8
    atol: float = 1e-10

    def setup(self, problem) -> None:
        try:
            from scipy.integrate import solve_ivp
        except ImportError:
            raise Unavailable("scipy not installed") from None
        import scipy

        self._solve_ivp = solve_ivp
        self.flags = f"scipy {scipy.__version__} {self.method} rtol={self.rtol:g} atol={self.atol:g}"

    def bind(self, problem, x0, n_steps):
        rhs = make_rhs(problem.gains, "boundary")
        p = tuple(float(v) for v in problem.p)
        t_final = problem.t_final(n_steps)

        def fun(t, y):
            return rhs(t, y[0], y[1], y[2], y[3], y[4], p)

        def work():
            xa = np.empty((len(x0), 5))
            nfev = 0
            for j, (a, b) in enumerate(x0):
                sol = self._solve_ivp(fun, (0.0, t_final), [a, b, 0.0, 0.0, 0.0], method=self.method,
                                      rtol=self.rtol, atol=self.atol)
                if sol.status != 0:
                    raise RuntimeError(f"solve_ivp failed on trajectory {j}: {sol.message}")
                xa[j] = sol.y[:, -1]
                nfev += sol.nfev
            self.info["rhs_evaluations_per_trajectory"] = nfev / len(x0)
            return RunResult(xa, None)

        return work
