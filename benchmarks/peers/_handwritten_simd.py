"""The hand-written SIMD C kernel (``handwritten_simd.c``), built with the SIMD kernel's flags, loaded with ctypes.

It is what the generated kernel is measured against: the same equations, the
same layout (structure of arrays, time-only terms hoisted, blocks of
trajectories under OpenMP) and the same compiler flags, in double or single
precision. The time measured is the whole call as a user would make it:
the initial states copied into the component-major arrays, the C run, and the
final states copied out.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._base import Peer, RunResult, Unavailable

__all__ = ["HandwrittenSimd", "SOURCE_SIMD", "LANES", "MAX_BLOCK"]

SOURCE_SIMD = Path(__file__).with_name("handwritten_simd.c")
#: Padding and block rule of the generated kernel (codegen.simd), so both run the same blocks.
LANES, MAX_BLOCK = 16, 256
_PRECISIONS = {"double": (np.float64, np.float64, "hwsimd_f64_batch", ()),
               "single": (np.float32, np.int32, "hwsimd_f32_batch", ("-DHW_SINGLE",))}


def _aligned(shape, dtype) -> np.ndarray:
    """A C-contiguous array of ``dtype`` whose data starts on a 64-byte boundary."""
    item = np.dtype(dtype).itemsize
    n = int(np.prod(shape))
    raw = np.zeros(n + 64 // item, dtype=dtype)
    off = (-raw.ctypes.data % 64) // item
    return raw[off:off + n].reshape(shape)


@dataclass
class HandwrittenSimd(Peer):
    """``cflags``: the flags to build with (run.py gives it the generated kernel's); ``precision``: double/single."""

    cflags: tuple = ()

    def setup(self, problem) -> None:
        if self.precision not in _PRECISIONS:
            raise Unavailable(f"precision must be 'double' or 'single', got {self.precision!r}")
        if list(problem.param_names) != ["a", "b", "q", "h", "w", "d_x2", "d_w1", "d_0", "d_w0"]:
            raise Unavailable(f"the hand-written C knows the HPS parameters only, got {problem.param_names}")
        g = problem.gains
        want = dict(k1=5.0, k2=10.0, k3=10.0, k4=5.0, alpha1=0.5, eta=15.0, kappa0=1.0, kappa1=0.05)
        if any(abs(g[k] - v) > 0 for k, v in want.items()):
            raise Unavailable(f"the hand-written C hard-codes the paper's gains {want}, the model has {g}")
        real, mark, symbol, defines = _PRECISIONS[self.precision]
        self._lib = self.build_c([SOURCE_SIMD], "bench_handwritten_simd", tuple(self.cflags) + defines)
        fn = getattr(self._lib, symbol)
        fn.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p,
                       ctypes.c_double, ctypes.c_void_p, ctypes.c_int, ctypes.c_long]
        fn.restype = None
        self._fn, self._real, self._mark = fn, real, mark

    def bind(self, problem, x0, n_steps):
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        p = np.ascontiguousarray(problem.p, dtype=np.float64)
        n = x0.shape[0]
        n_pad = -(-n // LANES) * LANES
        per_thread = -(-n_pad // self.threads)
        block = min(MAX_BLOCK, -(-per_thread // LANES) * LANES)

        def work():
            xa = _aligned((5, n_pad), self._real)
            xa[:2, :n] = x0.T
            xa[:2, n:] = x0[0][:, None]          # padding lanes repeat trajectory 0
            settle = _aligned((n_pad,), self._mark)
            self._fn(n_pad, n_steps, problem.dt, xa.ctypes.data, p.ctypes.data, problem.settle_tol,
                     settle.ctypes.data, self.threads, block)
            idx = settle[:n].astype(np.float64)
            settle_t = np.where(idx <= n_steps, idx * problem.dt, np.nan)
            return RunResult(xa[:, :n].T.astype(np.float64), settle_t)

        return work
