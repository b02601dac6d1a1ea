"""The manipulator's hand-written SIMD C (``handwritten_arm2_simd.c``), built with the SIMD kernel's flags.

The limit beside the generated kernel on ``arm2`` (``benchmarks/manipulator.py``): Spong's equations written
by hand in the generated kernel's layout (structure of arrays, time-only terms once per step, blocks of
trajectories under OpenMP, the 2 x 2 inverse by formula). The time measured is the whole call as a user would
make it: the initial augmented states copied into the component-major arrays, the C run, the final states
copied out.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._base import Peer, RunResult, Unavailable
from ._handwritten_simd import LANES, MAX_BLOCK, _aligned

__all__ = ["HandwrittenArmSimd", "SOURCE_ARM2_SIMD", "ARM2_GAINS"]

SOURCE_ARM2_SIMD = Path(__file__).with_name("handwritten_arm2_simd.c")
#: The gains the C hard-codes (arm2_law): per joint k1..k4, alpha1, eta; kappa0..kappa2.
ARM2_GAINS = {"k1": 4.0, "k2": 8.0, "k3": 8.0, "k4": 2.0, "alpha1": 0.5, "eta": 10.0, "kappa": (50.0, 5.0, 5.0)}
_PARAMS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "i1", "i2", "g", "fv1", "fv2", "d_0", "d_w", "d_q", "d_v")


def _gains_of(law) -> dict:
    """The law's gains in the form of :data:`ARM2_GAINS`; raises Unavailable where joints differ."""
    g = law.gains()
    out = {}
    for k in ("k1", "k2", "k3", "k4", "eta"):
        v = np.atleast_1d(np.asarray(g[k], dtype=float))
        if np.ptp(v):
            raise Unavailable(f"the hand-written C has equal gains on both joints, {k} = {v.tolist()}")
        out[k] = float(v[0])
    a1 = np.atleast_1d(np.asarray(law.surface.alpha1, dtype=float))
    out["alpha1"] = float(a1[0]) if not np.ptp(a1) else None
    out["kappa"] = tuple(float(v) for v in np.atleast_1d(g["kappa"]))
    return out


@dataclass
class HandwrittenArmSimd(Peer):
    """``cflags``: the flags to build with (the generated kernel's native flags); double precision only."""

    cflags: tuple = ()

    def setup(self, problem) -> None:
        cl = problem.cl
        if self.precision != "double":
            raise Unavailable(f"the hand-written arm2 C is double precision only, got {self.precision!r}")
        if tuple(cl.plant.param_names) != _PARAMS or cl.plant.name != "arm2":
            raise Unavailable(f"the hand-written C knows arm2's parameters only, got {cl.plant.param_names}")
        law = cl.controller
        if law.switch != "sign" or law.regressors != "split_norm" or getattr(cl, "tracking", False):
            raise Unavailable("the hand-written C is the sign law with regressors (1, ||X1||, ||X2||), regulation")
        if _gains_of(law) != ARM2_GAINS:
            raise Unavailable(f"the hand-written C hard-codes arm2_law's gains {ARM2_GAINS}, got {_gains_of(law)}")
        if not np.array_equal(np.asarray(cl.p_plant, float), np.asarray(cl.p_model, float)):
            raise Unavailable("the hand-written C shares M(q) between plant and controller: p_model must be p_plant")
        self._lib = self.build_c([SOURCE_ARM2_SIMD], "bench_handwritten_arm2_simd", self.cflags)
        fn = self._lib.hwarm2_batch
        fn.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p,
                       ctypes.c_double, ctypes.c_void_p, ctypes.c_int, ctypes.c_long]
        fn.restype = None
        self._fn = fn

    def bind(self, problem, x0, n_steps):
        cl = problem.cl
        xa0 = np.ascontiguousarray(np.stack([cl.initial_state(x) for x in x0]), dtype=np.float64)
        p = np.ascontiguousarray(cl.p_plant, dtype=np.float64)
        n, nxa = xa0.shape
        n_pad = -(-n // LANES) * LANES
        per_thread = -(-n_pad // self.threads)
        block = min(MAX_BLOCK, -(-per_thread // LANES) * LANES)

        def work():
            xa = _aligned((nxa, n_pad), np.float64)
            xa[:, :n] = xa0.T
            xa[:, n:] = xa0[0][:, None]          # padding lanes repeat trajectory 0
            settle = _aligned((n_pad,), np.float64)
            self._fn(n_pad, n_steps, problem.dt, xa.ctypes.data, p.ctypes.data, problem.settle_tol,
                     settle.ctypes.data, self.threads, block)
            idx = settle[:n]
            return RunResult(xa[:, :n].T.copy(), np.where(idx <= n_steps, idx * problem.dt, np.nan))

        return work
