"""The hand-written C loop (``handwritten.c``), compiled with given flags, loaded with ctypes."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._base import Peer, RunResult, Unavailable

__all__ = ["HandwrittenC", "SOURCE"]

SOURCE = Path(__file__).with_name("handwritten.c")
_DBL = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


@dataclass
class HandwrittenC(Peer):
    """``defines`` are extra ``-D`` flags (e.g. ``HANDWRITTEN_CBRT``) on top of ``cflags``."""

    cflags: tuple = ()
    defines: tuple = ()

    def setup(self, problem) -> None:
        if list(problem.param_names) != ["a", "b", "q", "h", "w", "d_x2", "d_w1", "d_0", "d_w0"]:
            raise Unavailable(f"the hand-written C knows the HPS parameters only, got {problem.param_names}")
        g = problem.gains
        want = dict(k1=5.0, k2=10.0, k3=10.0, k4=5.0, alpha1=0.5, eta=15.0, kappa0=1.0, kappa1=0.05)
        if any(abs(g[k] - v) > 0 for k, v in want.items()):
            raise Unavailable(f"the hand-written C hard-codes the paper's gains {want}, the model has {g}")
        flags = tuple(self.cflags) + tuple(f"-D{d}" for d in self.defines)
        self._lib = self.build_c([SOURCE], "bench_handwritten", flags, ldflags=("-lm",))     # one thread: no OpenMP
        fn = self._lib.handwritten_batch
        fn.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_double, _DBL, _DBL, ctypes.c_long,
                       ctypes.c_double, _DBL, _DBL]
        fn.restype = None
        self._fn = fn

    def bind(self, problem, x0, n_steps):
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        p = np.ascontiguousarray(problem.p, dtype=np.float64)
        n = x0.shape[0]

        def work():
            xa = np.empty((n, 5))
            settle = np.empty(n)
            self._fn(n, n_steps, problem.dt, x0, p, 0, problem.settle_tol, xa, settle)
            return RunResult(xa, settle)

        return work
