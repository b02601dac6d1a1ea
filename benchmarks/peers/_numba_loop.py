"""numba: a ``prange`` loop over trajectories, RK4 inside, the scalar right-hand side inlined.

Compiled with numba's defaults (no ``fastmath``), so the arithmetic is the
hand-written C's; JIT compilation happens in ``setup`` and is not timed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import Peer, RunResult, Unavailable
from ._scalar_model import make_rhs

__all__ = ["NumbaPrange"]

_KERNELS = {}


def _build(gains: dict):
    import numba

    rhs = numba.njit(inline="always")(make_rhs(gains, "sign"))

    @numba.njit(parallel=True)
    def batch(x0, p, dt, n_steps, tol2, xa_out, settle):
        pt = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8])
        h2 = dt / 2
        h6 = dt / 6
        for j in numba.prange(x0.shape[0]):
            x1 = x0[j, 0]
            x2 = x0[j, 1]
            z = 0.0
            b0 = 0.0
            b1 = 0.0
            last_out = 0 if x1 * x1 + x2 * x2 >= tol2 else -1
            for k in range(n_steps):
                t = k * dt
                a1, a2, a3, a4, a5 = rhs(t, x1, x2, z, b0, b1, pt)
                c1, c2, c3, c4, c5 = rhs(t + h2, x1 + h2 * a1, x2 + h2 * a2, z + h2 * a3, b0 + h2 * a4,
                                         b1 + h2 * a5, pt)
                e1, e2, e3, e4, e5 = rhs(t + h2, x1 + h2 * c1, x2 + h2 * c2, z + h2 * c3, b0 + h2 * c4,
                                         b1 + h2 * c5, pt)
                g1, g2, g3, g4, g5 = rhs(t + dt, x1 + dt * e1, x2 + dt * e2, z + dt * e3, b0 + dt * e4,
                                         b1 + dt * e5, pt)
                x1 = x1 + h6 * (a1 + 2 * c1 + 2 * e1 + g1)
                x2 = x2 + h6 * (a2 + 2 * c2 + 2 * e2 + g2)
                z = z + h6 * (a3 + 2 * c3 + 2 * e3 + g3)
                b0 = b0 + h6 * (a4 + 2 * c4 + 2 * e4 + g4)
                b1 = b1 + h6 * (a5 + 2 * c5 + 2 * e5 + g5)
                if x1 * x1 + x2 * x2 >= tol2:
                    last_out = k + 1
            xa_out[j, 0] = x1
            xa_out[j, 1] = x2
            xa_out[j, 2] = z
            xa_out[j, 3] = b0
            xa_out[j, 4] = b1
            settle[j] = np.nan if last_out == n_steps else (last_out + 1) * dt

    return batch


@dataclass
class NumbaPrange(Peer):
    def setup(self, problem) -> None:
        try:
            import numba
        except ImportError:
            raise Unavailable("numba not installed") from None
        key = tuple(sorted(problem.gains.items()))
        if key not in _KERNELS:
            kernel = _build(problem.gains)
            x0 = np.zeros((2, 2))
            kernel(x0, problem.p, problem.dt, 1, 1e-6, np.empty((2, 5)), np.empty(2))  # JIT, untimed
            _KERNELS[key] = kernel
        self._kernel = _KERNELS[key]
        self._numba = numba
        self.flags = f"numba {numba.__version__} njit(parallel=True), no fastmath"

    def bind(self, problem, x0, n_steps):
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        n = x0.shape[0]
        tol2 = problem.settle_tol ** 2

        def work():
            self._numba.set_num_threads(self.threads)
            xa = np.empty((n, 5))
            settle = np.empty(n)
            self._kernel(x0, problem.p, problem.dt, n_steps, tol2, xa, settle)
            return RunResult(xa, settle)

        return work
