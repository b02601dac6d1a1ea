"""Evaluate a CasADi Function over many columns in CasADi's own generated C: the references of ``aftc verify``.

CasADi's ``map`` with OpenMP needs a CasADi built with it; instead the
generated serial ``map`` of a fixed number of columns is compiled once and
called through ctypes from several Python threads (ctypes releases the GIL).
"""

from __future__ import annotations

import ctypes
import hashlib
import threading

import casadi as ca
import numpy as np

from .._build import DEFAULT_CFLAGS, compile_shared
from .._cache import subfolder, trusted_root, write_if_changed

__all__ = ["run_generated"]

_P = ctypes.c_void_p


def run_generated(f: ca.Function, s0: np.ndarray, p: np.ndarray, dt: float, threads: int, cache_dir,
                   chunk: int = 64) -> np.ndarray:
    """Evaluate ``f`` over the columns of ``s0``/``p`` in CasADi's generated C, in blocks of ``chunk`` columns.

    CasADi's ``map`` with OpenMP needs a CasADi built with it; instead the
    generated serial ``map`` of ``chunk`` columns is called through ctypes
    from ``threads`` Python threads (ctypes releases the GIL), each with its
    own work arrays and every ``threads``-th block. The chunk is fixed, so
    the library is built once per Function whatever the number of columns.
    """
    n_traj = s0.shape[0]
    name = f"{f.name()}_map{chunk}"
    fm = f.map(name, "serial", chunk, [2], [])      # dt shared by every column
    folder = subfolder(trusted_root(cache_dir), "simd-ref")
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int",
                                        "casadi_real": "double"})
    cg.add(fm)
    text = cg.dump()
    c_path = folder / f"{name}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.c"
    write_if_changed(c_path, text)
    lib = ctypes.CDLL(str(compile_shared([c_path], name=c_path.stem.replace("-", "_"), flags=DEFAULT_CFLAGS,
                                         cache_dir=cache_dir, exports=[name, f"{name}_work"]).path))
    fn, work = getattr(lib, name), getattr(lib, f"{name}_work")
    LL = ctypes.c_longlong
    sz = [LL() for _ in range(4)]
    work.argtypes = [ctypes.POINTER(LL)] * 4
    work(*[ctypes.byref(v) for v in sz])
    n_arg, n_res, n_iw, n_w = (v.value for v in sz)
    fn.argtypes = [_P, _P, _P, _P, ctypes.c_int]
    fn.restype = ctypes.c_int
    nxs = s0.shape[1]
    out = np.zeros((n_traj, nxs))
    blocks = -(-n_traj // chunk)
    pad = blocks * chunk - n_traj
    sp = np.vstack([s0, np.repeat(s0[:1], pad, axis=0)])
    pp = np.vstack([p, np.repeat(p[:1], pad, axis=0)])
    res_all = np.zeros((blocks * chunk, nxs))
    dt_arr = np.array([dt])
    status = []
    threads = max(1, min(int(threads), blocks))

    def run(c):
        iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        w = np.zeros(max(n_w, 1))
        for b in range(c, blocks, threads):
            lo = b * chunk
            s_c, p_c = np.ascontiguousarray(sp[lo:lo + chunk]), np.ascontiguousarray(pp[lo:lo + chunk])
            r_c = np.zeros_like(s_c)
            arg = (_P * max(n_arg, 3))(s_c.ctypes.data, p_c.ctypes.data, dt_arr.ctypes.data)
            res = (_P * max(n_res, 1))(r_c.ctypes.data)
            status.append(fn(arg, res, iw.ctypes.data, w.ctypes.data, 0))
            res_all[lo:lo + chunk] = r_c

    workers = [threading.Thread(target=run, args=(c,)) for c in range(threads)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    if any(status):
        raise RuntimeError(f"{name} returned {status}")
    out[:] = res_all[:n_traj]
    return out.T


