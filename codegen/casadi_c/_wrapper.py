"""A thin ctypes wrapper around a compiled model folder.

:class:`CompiledModel` compiles the CasADi-generated C of a model folder (see
:func:`codegen.generate`) into one shared library with
:func:`codegen.compile_shared` (cached by the hash of sources and flags),
declares every entry point's ``argtypes``/``restype`` once at load time, and
reads each function's inputs, outputs, shapes and work sizes from the
library's own metadata functions (``<f>_n_in``, ``<f>_name_in``,
``<f>_sparsity_in``, ``<f>_work``, ...). Nothing about their order or size is
assumed; arrays passed in are checked against it.

The per-call methods reuse one set of buffers per function and are not
thread-safe; :meth:`CompiledModel.batch` runs its own threads inside C.
"""

from __future__ import annotations

import ctypes
import math
import time
from pathlib import Path

import numpy as np

from aftc_sym import ClosedLoop, ParameterError, Trajectory
from aftc_sym.simulation._metrics import check_dwell, check_settle_tol, settle_tol_json, settle_weights
from aftc_sym.simulation._simulate import step_count

from .._batch_result import SETTLE_TOL, BatchResult, settle_fields
from .._build import DEFAULT_CFLAGS, Library, compile_shared, openmp_flags
from .._generation import StaleGenerated, cached_folder, read_manifest
from .._progress import progress_bar
from .._threads import available_cpus, resolve_threads
from ._batch_c import batch_prototypes

__all__ = ["CompiledModel", "ShapeError", "CompiledFunction", "available_cpus"]

_C_INT = {4: ctypes.c_int32, 8: ctypes.c_int64}
_C_REAL = {4: (ctypes.c_float, np.float32), 8: (ctypes.c_double, np.float64)}
#: A batch shows its progress bar only above this many trajectory-steps
#: (about a second of work); smaller ones finish before a bar is useful.
PROGRESS_MIN_WORK = 10_000_000
#: Seconds of computing per call of ``<m>_batch``: the longest Ctrl-C waits for (one trajectory at least).
CALL_SECONDS = 0.1


class ShapeError(ParameterError):
    """An array does not have the shape the compiled function expects."""


def _sparsity(ptr):
    """``(nrow, ncol, None)`` for a dense pattern, else ``(nrow, ncol, (colind, rows))``."""
    nrow, ncol = int(ptr[0]), int(ptr[1])
    if int(ptr[2]) == 1:
        # CasADi's compact form {nrow, ncol, 1} marks a dense pattern (a
        # general one starts its column offsets with 0).
        return nrow, ncol, None
    colind = [int(ptr[2 + j]) for j in range(ncol + 1)]
    rows = [int(ptr[3 + ncol + k]) for k in range(colind[-1])]
    return nrow, ncol, (colind, rows)


class CompiledFunction:
    """One CasADi-generated entry point with its metadata and buffers."""

    def __init__(self, lib: ctypes.CDLL, name: str, config_prefix: str):
        self.name = name
        int_size = getattr(lib, f"{config_prefix}_casadi_int_size")
        real_size = getattr(lib, f"{config_prefix}_casadi_real_size")
        int_size.restype = real_size.restype = ctypes.c_int
        int_size.argtypes = real_size.argtypes = []
        self.c_int = _C_INT[int_size()]
        self.c_real, self.dtype = _C_REAL[real_size()]
        p_int = ctypes.POINTER(self.c_int)
        p_real = ctypes.POINTER(self.c_real)

        def meta(suffix, restype, argtypes):
            f = getattr(lib, f"{name}_{suffix}")
            f.restype, f.argtypes = restype, argtypes
            return f

        n_in = meta("n_in", self.c_int, [])()
        n_out = meta("n_out", self.c_int, [])()
        name_in = meta("name_in", ctypes.c_char_p, [self.c_int])
        name_out = meta("name_out", ctypes.c_char_p, [self.c_int])
        sp_in = meta("sparsity_in", p_int, [self.c_int])
        sp_out = meta("sparsity_out", p_int, [self.c_int])
        sz = [self.c_int() for _ in range(4)]
        meta("work", ctypes.c_int, [p_int] * 4)(*[ctypes.byref(v) for v in sz])
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(v.value) for v in sz)
        self.name_in = [name_in(i).decode() for i in range(n_in)]
        self.name_out = [name_out(i).decode() for i in range(n_out)]
        self.sparsity_in = [_sparsity(sp_in(i)) for i in range(n_in)]
        self.sparsity_out = [_sparsity(sp_out(i)) for i in range(n_out)]

        self._fn = getattr(lib, name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [ctypes.POINTER(p_real), ctypes.POINTER(p_real), p_int, p_real, ctypes.c_int]
        self._in = [np.zeros(self._nnz(s), dtype=self.dtype) for s in self.sparsity_in]
        self._out = [np.zeros(self._nnz(s), dtype=self.dtype) for s in self.sparsity_out]
        self._iw = np.zeros(max(1, self.sz_iw), dtype=np.dtype(self.c_int))
        self._w = np.zeros(max(1, self.sz_w), dtype=self.dtype)
        self._arg = (p_real * max(1, self.sz_arg))()
        self._res = (p_real * max(1, self.sz_res))()
        for i, buf in enumerate(self._in):
            self._arg[i] = buf.ctypes.data_as(p_real)
        for i, buf in enumerate(self._out):
            self._res[i] = buf.ctypes.data_as(p_real)
        self._iw_p = self._iw.ctypes.data_as(p_int)
        self._w_p = self._w.ctypes.data_as(p_real)

    @staticmethod
    def _nnz(sp) -> int:
        nrow, ncol, pattern = sp
        return nrow * ncol if pattern is None else pattern[0][-1]

    def shape_in(self, name: str) -> tuple:
        nrow, ncol, _ = self.sparsity_in[self.name_in.index(name)]
        return nrow, ncol

    def shape_out(self, name: str) -> tuple:
        nrow, ncol, _ = self.sparsity_out[self.name_out.index(name)]
        return nrow, ncol

    def _load(self, i: int, value) -> None:
        nrow, ncol, pattern = self.sparsity_in[i]
        a = np.asarray(value, dtype=float)
        if a.shape == (nrow, ncol):
            dense = a
        elif a.size == nrow * ncol and (a.ndim <= 1 and (nrow == 1 or ncol == 1)):
            dense = a.reshape(nrow, ncol)
        else:
            want = f"({nrow}, {ncol})" + (f" or ({nrow * ncol},)" if nrow == 1 or ncol == 1 else "")
            raise ShapeError(f"{self.name}: input {self.name_in[i]!r} must have shape {want}, got {a.shape}")
        if pattern is None:
            self._in[i][:] = dense.reshape(-1, order="F")
        else:
            colind, rows = pattern
            self._in[i][:] = [dense[rows[k], j] for j in range(ncol) for k in range(colind[j], colind[j + 1])]

    def _unload(self, i: int) -> np.ndarray:
        nrow, ncol, pattern = self.sparsity_out[i]
        buf = self._out[i].astype(float)
        if pattern is None:
            out = buf.reshape((nrow, ncol), order="F")
        else:
            colind, rows = pattern
            out = np.zeros((nrow, ncol))
            for j in range(ncol):
                for k in range(colind[j], colind[j + 1]):
                    out[rows[k], j] = buf[k]
        return out

    def __call__(self, *args, **kwargs) -> dict:
        """Evaluate with inputs by position or name; returns ``{output name: (nrow, ncol) array}``."""
        if len(args) > len(self.name_in):
            raise TypeError(f"{self.name} takes {len(self.name_in)} inputs {self.name_in}, got {len(args)}")
        values = dict(zip(self.name_in, args))
        for k, v in kwargs.items():
            if k not in self.name_in:
                raise TypeError(f"{self.name} has no input {k!r}; inputs: {self.name_in}")
            if k in values:
                raise TypeError(f"{self.name}: input {k!r} given twice")
            values[k] = v
        missing = [n for n in self.name_in if n not in values]
        if missing:
            raise TypeError(f"{self.name}: missing input(s) {missing}; inputs: {self.name_in}")
        for i, n in enumerate(self.name_in):
            self._load(i, values[n])
        status = self._fn(self._arg, self._res, self._iw_p, self._w_p, 0)
        if status != 0:
            raise RuntimeError(f"{self.name} returned status {status}")
        return {n: self._unload(i) for i, n in enumerate(self.name_out)}


def _time_grid(t_final, dt) -> int:
    for nm, v in (("t_final", t_final), ("dt", dt)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise ParameterError(f"{nm} must be a finite real number, got {v!r}")
    return step_count(t_final, dt)


class CompiledModel:
    """A generated model folder, compiled and loaded.

    Parameters
    ----------
    folder : path
        A model folder written by :func:`codegen.generate` (it holds
        ``MANIFEST.json``), e.g. ``generated/hps_aftc``.
    flags : sequence of str, optional
        C compiler flags; default ``DEFAULT_CFLAGS`` plus ``-fopenmp`` where
        the compiler supports OpenMP.
    openmp : bool
        Add the OpenMP flag to the default flags (ignored with ``flags``).
    cc, cache_dir, force
        Passed to :func:`codegen.compile_shared`.

    Examples
    --------
    >>> import tempfile
    >>> from aftc_sym import paper_closed_loop
    >>> from codegen import generate
    >>> d = tempfile.mkdtemp()
    >>> _ = generate(paper_closed_loop(), d)
    >>> m = CompiledModel(f"{d}/hps_aftc")
    >>> u, s, xc = m.controller_step([-2, 1], 0.0, [0, 0, 0], 1e-3)
    >>> float(s[0])
    1.0
    """

    def __init__(self, folder, *, flags=None, openmp: bool = True, cc: str | None = None,
                 cache_dir=None, force: bool = False):
        self.folder = Path(folder)
        self.manifest = read_manifest(self.folder)
        self.name = self.manifest["model"]
        self.layout = self.manifest["layout"]
        funcs = {k: v for k, v in self.manifest.get("functions", {}).items() if v.get("generator") == "casadi"}
        need = [f"{self.name}_{k}" for k in ("step", "rk4", "out", "sim", "rk4_time", "rk4_core", "batch")]
        lacking = [f for f in need if f not in funcs]
        if lacking or "layout" not in self.manifest or "nxa" not in self.manifest["layout"]:
            raise StaleGenerated(f"{self.folder} is not a complete model folder (it lacks {', '.join(lacking) or 'its layout'}); "
                                 "regenerate it with `aftc codegen`")
        if f"{self.name}_batch" in funcs and \
                funcs[f"{self.name}_batch"].get("signature") != _batch_signature(self.name):
            raise StaleGenerated(f"{self.folder} was generated by another version of the toolkit (its batch entry "
                                 f"differs); regenerate it with `aftc codegen`")
        sources = sorted({self.folder / v["file"] for v in funcs.values()})
        if flags is None:
            flags = tuple(DEFAULT_CFLAGS) + (openmp_flags(cc) if openmp else ())
        flags = tuple(flags)
        ldflags = ("-fopenmp", "-lm") if "-fopenmp" in flags else ("-lm",)
        exports = [f for f, v in funcs.items() if v.get("kind") != "c"] + \
            [f"{self.name}_batch_dims", f"{self.name}_batch_openmp"]
        self.library: Library = compile_shared(sources, name=self.name, flags=flags, ldflags=ldflags, cc=cc,
                                               cache_dir=cache_dir, force=force, exports=exports)
        self._lib = ctypes.CDLL(str(self.library.path))
        self.functions = {}
        for fname, info in funcs.items():
            if info.get("kind") == "c":
                continue
            self.functions[fname] = CompiledFunction(self._lib, fname, info["file"][:-2])
        self._declare_batch()
        lay = self.layout
        self._n, self._nxa, self._nx, self._nxc = lay["n"], lay["nxa"], lay["nx"], lay["nxc"]
        self.blocks = [(b[0], int(b[1])) for b in lay["blocks"]]
        self.p_nominal = np.array(lay["p_nominal"])
        self.p_plant = np.array(lay["p_plant"])
        self.p_model = np.array(lay["p_model"])
        self.param_names = tuple(lay["param_names"])
        self.gain_vector = np.array(lay["gain_vector"])
        self.xc0 = np.array(lay["xc0"])
        self._gain_controller = None         # set by for_closed_loop(gains=True)
        rk4 = self.functions[f"{self.name}_rk4"]
        if rk4.shape_in("xa") != (self._nxa, 1) or rk4.shape_in("p_plant") != (len(self.p_nominal), 1):
            raise StaleGenerated(f"{self.folder}: manifest layout disagrees with the compiled {rk4.name}; "
                                 "regenerate the folder")

    # -- construction helpers ---------------------------------------------------
    @classmethod
    def for_closed_loop(cls, cl: ClosedLoop, *, name: str | None = None, flags=None, openmp: bool = True,
                        cc: str | None = None, cache_dir=None, force: bool = False,
                        gains: bool = False) -> "CompiledModel":
        """Generate ``cl`` into the cache (once per model hash) and compile it.

        The model folder goes to the build cache
        (:func:`codegen._generation.cached_folder`); the other options are
        those of the constructor. ``gains=True`` builds the loop with the
        controller's tunable gains read from ``p_model``
        (:meth:`aftc_sym.ClosedLoop.with_gain_parameters`, model ``<name>_g``),
        so that :meth:`batch` takes them per trajectory (``gains=``).

        Examples
        --------
        >>> from aftc_sym import paper_closed_loop
        >>> m = CompiledModel.for_closed_loop(paper_closed_loop(switch="boundary"))
        >>> m.layout["switch"]
        'boundary'
        """
        if name is not None:
            cl = cl.renamed(name)
        ctrl = cl.controller
        if gains:
            cl = cl.with_gain_parameters()
        folder = cached_folder(cl, generators=["codegen.casadi_c._generator:casadi_generator"], cache_dir=cache_dir)
        model = cls(folder, flags=flags, openmp=openmp, cc=cc, cache_dir=cache_dir, force=force)
        model._gain_controller = ctrl if gains else None
        return model

    def _declare_batch(self):
        lib, m = self._lib, self.name
        ci = self.functions[f"{m}_rk4_core"].c_int
        p_real = ctypes.POINTER(ctypes.c_double)
        self._batch = getattr(lib, f"{m}_batch")
        self._batch.restype = ctypes.c_int
        self._batch.argtypes = [ci, ci, ctypes.c_double, ctypes.c_double, p_real, p_real, ci, p_real, ci,
                                ctypes.c_int, p_real, ci, ctypes.c_int, p_real, p_real]
        dims = getattr(lib, f"{m}_batch_dims")
        dims.restype = ctypes.c_int
        dims.argtypes = [ctypes.POINTER(ci)] * 4
        vals = [ci() for _ in range(4)]
        dims(*[ctypes.byref(v) for v in vals])
        self._batch_dims = tuple(int(v.value) for v in vals)  # nxa, nx, np, ntt
        omp = getattr(lib, f"{m}_batch_openmp")
        omp.restype, omp.argtypes = ctypes.c_int, []
        self.openmp_version = int(omp())
        info = self.manifest["functions"][f"{m}_batch"]
        names = self.layout["param_names"]
        self._time_cols = {k: [names.index(n) for n in v] for k, v in info["time_params"].items()}

    # -- description ------------------------------------------------------------
    @property
    def flags(self) -> tuple:
        """The compiler flags the library was built with."""
        return self.library.flags

    @property
    def hash(self) -> str:
        return self.manifest["hash"]

    @property
    def openmp(self) -> bool:
        return self.openmp_version > 0

    def describe(self) -> str:
        """One line: model, hash, library, compiler and flags."""
        return (f"{self.name} [{self.hash[:12]}] {self.library.path.name}: {self.library.compiler}; "
                f"flags {' '.join(self.flags)}; OpenMP {'yes' if self.openmp else 'no'}")

    def __repr__(self) -> str:
        return f"CompiledModel({str(self.folder)!r}, flags={self.flags!r})"

    # -- argument helpers -------------------------------------------------------
    def _vector(self, fn: str, name: str, value, size: int) -> np.ndarray:
        a = np.asarray(value, dtype=float)
        if a.size != size or a.ndim > 2 or (a.ndim == 2 and 1 not in a.shape):
            raise ShapeError(f"{fn}: {name} must have shape ({size},), got {a.shape}")
        return a.reshape(size)

    def _params(self, what: str, base: np.ndarray, params) -> np.ndarray:
        if params is None:
            return base.copy()
        if isinstance(params, dict):
            p = base.copy()
            for k, v in params.items():
                if k not in self.param_names:
                    raise ParameterError(f"unknown {what} parameter {k!r} for model {self.name!r}; known: "
                                         f"{list(self.param_names)}")
                p[self.param_names.index(k)] = float(v)
            return p
        return self._vector(what, f"{what} parameters", params, len(base))

    def param_vector(self, params=None) -> np.ndarray:
        """``p_plant``: the model's default with overrides (a mapping name -> value), or a full vector."""
        return self._params("plant", self.p_plant, params)

    def model_vector(self, params=None) -> np.ndarray:
        """``p_model``: the model's default with overrides, or a full vector."""
        return self._params("model", self.p_model, params)

    # -- the three uses -----------------------------------------------------------
    def controller_step(self, x, t, xc, Ts, k=None, p_model=None, *, r=None, precision: str = "double"):
        """One sample of the generated controller: ``(u, s, xc_next)``.

        ``k`` defaults to the model's gain vector, ``p_model`` to the model's
        default controller parameters, ``r`` (tracking loops only) holds
        ``R, R', R''`` of the sample; ``precision="single"`` calls the float variant.
        """
        if precision not in ("double", "single"):
            raise ParameterError(f"precision must be 'double' or 'single', got {precision!r}")
        ts = float(Ts)
        if not (math.isfinite(ts) and ts > 0):
            raise ParameterError(f"Ts must be a finite number > 0, got {Ts!r}")
        fn = self.functions[f"{self.name}_step" + ("_f32" if precision == "single" else "")]
        args = dict(x=x, t=t, xc=xc, Ts=ts, k=self.gain_vector if k is None else k,
                    p_model=self.p_model if p_model is None else p_model)
        if "r" in fn.name_in:
            if r is None:
                raise ParameterError(f"{fn.name}: a tracking controller needs the reference values r (3n)")
            args["r"] = r
        elif r is not None:
            raise ParameterError(f"{fn.name}: r given, but this controller regulates to 0 (no reference input)")
        out = fn(**args)
        return tuple(out[n].reshape(-1) for n in fn.name_out)

    def rk4_step(self, t, xa, p_plant=None, dt=1e-3, p_model=None) -> np.ndarray:
        """One compiled closed-loop RK4 step: ``xa_next``."""
        fn = self.functions[f"{self.name}_rk4"]
        return fn(t=t, xa=xa, p_plant=self.p_plant if p_plant is None else p_plant,
                  p_model=self.p_model if p_model is None else p_model, dt=dt)["xa_next"].reshape(-1)

    def output(self, t, xa, p_plant=None, p_model=None):
        """``(u, s)`` of the compiled closed loop at ``(t, xa)``."""
        fn = self.functions[f"{self.name}_out"]
        out = fn(t=t, xa=xa, p_plant=self.p_plant if p_plant is None else p_plant,
                 p_model=self.p_model if p_model is None else p_model)
        return out["u"].reshape(-1), out["s"].reshape(-1)

    def initial_state(self, x0=None) -> np.ndarray:
        """``xa(0) = (x0, xc(0))``; ``x0`` defaults to the plant's."""
        x0 = self._vector("initial_state", "x0", self.layout["x0"] if x0 is None else x0, self._nx)
        return np.concatenate([x0, self.xc0])

    def _split_blocks(self, xa: np.ndarray) -> dict:
        out, i = {}, 0
        for name, size in self.blocks:
            out[name] = xa[..., i:i + size]
            i += size
        return out

    def simulate(self, x0=None, *, t_final: float, dt: float, params=None, model_params=None) -> Trajectory:
        """One trajectory with the time loop in C (``<m>_sim``, 100 steps a call).

        Returns the same :class:`aftc_sym.Trajectory` as ``aftc_sym.simulate``.
        """
        n_steps = _time_grid(t_final, dt)
        xa0 = self.initial_state(x0)
        pp, pm = self.param_vector(params), self.model_vector(model_params)
        t = np.arange(n_steps + 1) * dt
        n, nxa = self._n, self._nxa
        xa = np.empty((n_steps + 1, nxa))
        u = np.empty((n_steps + 1, n))
        s = np.empty((n_steps + 1, n))
        xa[0] = xa0
        sim = self.functions[f"{self.name}_sim"]
        chunk = sim.shape_in("t")[1]
        k = 0
        while k + chunk <= n_steps:
            out = sim(xa0=xa[k], t=t[k : k + chunk], p_plant=pp, p_model=pm, dt=dt)
            xa[k + 1 : k + chunk + 1] = out["xa"].T
            u[k : k + chunk] = out["u"].T
            s[k : k + chunk] = out["s"].T
            k += chunk
        for j in range(k, n_steps):
            xa[j + 1] = self.rk4_step(t[j], xa[j], pp, dt, pm)
            u[j], s[j] = self.output(t[j], xa[j], pp, pm)
        u[n_steps], s[n_steps] = self.output(t[n_steps], xa[n_steps], pp, pm)
        info = dict(model=self.name, controller=self.layout["controller"], method="rk4",
                    integrator=f"compiled rk4 ({sim.name}, {chunk} steps a call)",
                    switch=self.layout["switch"], rho=self.layout["rho"], dt=dt, t_final=t_final,
                    x0=xa0[: self._nx].tolist(), params=dict(zip(self.param_names, pp.tolist())),
                    model_params=dict(zip(self.param_names, pm.tolist())), units=self.layout["units"],
                    flags=list(self.flags), hash=self.hash)
        parts = self._split_blocks(xa)
        xc = {name: parts[name] for name, _ in self.blocks if name not in ("x1", "x2")}
        return Trajectory(t=t, x=xa[:, : self._nx], u=u, s=s, xc=xc, info=info)

    def _batch_params(self, what: str, base: np.ndarray, params, n_traj: int):
        if params is None:
            return base.copy()[None, :], 0, "default"
        if isinstance(params, dict):
            P = np.tile(base, (n_traj, 1))
            for k, v in params.items():
                if k not in self.param_names:
                    raise ParameterError(f"unknown {what} parameter {k!r} for model {self.name!r}; known: "
                                         f"{list(self.param_names)}")
                a = np.asarray(v, dtype=float)
                if a.ndim == 0 or a.shape == (n_traj,):
                    P[:, self.param_names.index(k)] = a
                else:
                    raise ShapeError(f"batch: {what} params[{k!r}] must be a scalar or have shape ({n_traj},), "
                                     f"got {a.shape}")
            return P, P.shape[1], "per-trajectory"
        P = np.asarray(params, dtype=float)
        if P.shape == (len(base),):
            return P.copy()[None, :], 0, "one row"
        if P.shape != (n_traj, len(base)):
            raise ShapeError(f"batch: {what} params must have shape ({n_traj}, {len(base)}) "
                             f"(one row per trajectory, columns {list(self.param_names)}), got {P.shape}")
        return P, P.shape[1], "per-trajectory"

    def batch(self, x0, *, t_final: float, dt: float, params=None, model_params=None, threads: int | None = None,
              progress: bool = True, block: int | None = None, settle_tol=None,
              dwell: float | None = None, gains=None) -> BatchResult:
        """Many trajectories in parallel in C (``<m>_batch``); final values and settle times.

        Parameters
        ----------
        x0 : (N, 2n) array
            One initial plant state per row; the controller starts from ``xc(0)``.
        t_final, dt : float
            Horizon (a whole multiple of ``dt``) and RK4 step.
        params : None, (n_params,), (N, n_params) array, or dict
            The simulated plant's parameters (``p_plant``): the model's default
            for all; one row for all; one row per trajectory; or a mapping from
            parameter name to a scalar or an (N,) array (others default).
        model_params : same forms
            The controller's ``p_model``, the same way (default: the model's).
        threads : int, optional
            OpenMP threads; default all CPUs available to this process.
        progress : bool
            Show a progress bar for long batches.
        block : int, optional
            Trajectories per block (default up to 64); a thread runs the
            whole time loop over one block at a time.
        settle_tol : float or (float, float), optional
            The settle tolerance on ``||x||``, or on ``||x1||`` and ``||x2||``
            (default :data:`aftc_sym.SETTLE_TOL` on ``||x||``).
        dwell : float, optional
            Minimum time below it of a settled trajectory (default
            :func:`aftc_sym.default_dwell` of ``t_final``).
        gains : None, dict, (n_gains,) or (N, n_gains) array
            The controller's tunable gains per trajectory, as
            :meth:`codegen.SimdBatch.batch` takes them (a model built with
            ``for_closed_loop(cl, gains=True)``; they set its ``gain_*``
            columns of ``p_model``, and ``b_hat0`` the initial estimates).

        Returns
        -------
        BatchResult
            ``settle_time``, ``late`` and ``marginal`` by the settle tolerance;
            ``info`` holds it and the back end, threads, flags and wall time of
            the C calls.
        """
        tol = check_settle_tol(SETTLE_TOL if settle_tol is None else settle_tol)
        dwell = check_dwell(dwell, float(t_final))
        weights = np.array(settle_weights(tol), dtype=np.float64)
        n_steps = _time_grid(t_final, dt)
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 2 or x0.shape[1] != self._nx or x0.shape[0] < 1:
            raise ShapeError(f"batch: x0 must have shape (N, {self._nx}) with N >= 1 (one initial state per row), "
                             f"got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ParameterError("batch: x0 must be finite; rows " +
                                 str(np.nonzero(~np.isfinite(x0).all(axis=1))[0][:10].tolist()) + " are not")
        n_traj = x0.shape[0]
        PP, pp_stride, pp_kind = self._batch_params("plant", self.p_plant, params, n_traj)
        PM, pm_stride, pm_kind = self._batch_params("model", self.p_model, model_params, n_traj)
        for what, P in (("plant", PP), ("model", PM)):
            if not np.all(np.isfinite(P)):
                raise ParameterError(f"batch: {what} params must be finite")
        xa0 = np.ascontiguousarray(np.hstack([x0, np.tile(self.xc0, (n_traj, 1))]))
        if gains is not None:
            PM, pm_stride, pm_kind = self._gain_columns(PM, pm_stride, gains, n_traj, xa0)
        PP, PM = np.ascontiguousarray(PP), np.ascontiguousarray(PM)
        shared_time = all(bool(np.all(P[:, cols] == P[0, cols]))
                          for P, cols in ((PP, self._time_cols.get("p_plant", [])),
                                          (PM, self._time_cols.get("p_model", []))))
        threads = resolve_threads(threads)          # checked even where there is no OpenMP to use it
        threads = threads if self.openmp else 1
        if block is None:
            block = max(1, min(64, -(-n_traj // threads)))
        if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
            raise ParameterError(f"block must be an integer >= 1, got {block!r}")
        xa = np.empty_like(xa0)
        settle = np.empty((n_traj, 3))           # entry times at tol/2, tol, 2 tol
        work = n_traj * n_steps
        show = bool(progress) and work >= PROGRESS_MIN_WORK
        # Ctrl-C is seen between calls (the main thread is inside the C call): each call is sized from the
        # measured speed of the previous ones to last about CALL_SECONDS on this machine under its present
        # load, starting from one block per thread; the results do not depend on the split.
        per_call = block * threads
        p_real = ctypes.POINTER(ctypes.c_double)

        def ptr(a, offset=0):
            return ctypes.cast(a.ctypes.data + offset * a.itemsize, p_real)

        bar = progress_bar(n_traj, enabled=show, desc=f"{self.name} batch")
        wall = 0.0
        try:
            lo = 0
            while lo < n_traj:
                hi = min(n_traj, lo + per_call)
                t0 = time.perf_counter()
                status = self._batch(hi - lo, n_steps, 0.0, float(dt), ptr(xa0, lo * self._nxa),
                                     ptr(PP, lo * pp_stride), pp_stride, ptr(PM, lo * pm_stride), pm_stride,
                                     int(shared_time), ptr(weights), block, threads,
                                     ptr(xa, lo * self._nxa), ptr(settle, 3 * lo))
                took = time.perf_counter() - t0
                wall += took
                if status != 0:
                    raise RuntimeError(f"{self.name}_batch returned status {status}")
                bar.update(hi - lo)
                rate = (hi - lo) / max(took, 1e-6)            # trajectories per second, just measured
                per_call = int(max(block * threads, min(4 * (hi - lo), rate * CALL_SECONDS)))
                lo = hi
        finally:
            bar.close()
        finite = np.isfinite(xa).all(axis=1)
        verdicts = settle_fields(settle, float(t_final), dwell, finite)
        info = dict(backend="casadi", model=self.name, controller=self.layout["controller"], hash=self.hash,
                    library=str(self.library.path), compiler=self.library.compiler, flags=list(self.flags),
                    openmp=self.openmp, threads=threads, block=int(block), t_final=float(t_final), dt=float(dt),
                    n_steps=n_steps, n_traj=n_traj, params=pp_kind, model_params=pm_kind, time_shared=shared_time,
                    settle_tol=settle_tol_json(tol), settle_dwell=dwell, switch=self.layout["switch"],
                    rho=self.layout["rho"], wall_s=wall)
        parts = self._split_blocks(xa)
        xc = {name: parts[name].copy() for name, _ in self.blocks if name not in ("x1", "x2")}
        return BatchResult(x0=x0.copy(), x_final=xa[:, : self._nx].copy(), xc_final=xc, finite=finite, info=info,
                           **verdicts)


    def _gain_columns(self, PM, pm_stride, gains, n_traj, xa0):
        """``p_model`` rows with the gains of ``gains`` in their ``gain_*`` columns; ``b_hat0`` into ``xa0``."""
        from .._gains import gain_rows, split_gains

        ctrl = self._gain_controller
        if ctrl is None:
            raise ParameterError(f"gains: model {self.name!r} has its gains compiled in; build it with "
                                 "CompiledModel.for_closed_loop(cl, gains=True) to give them per trajectory")
        G, names = gain_rows(ctrl, gains, n_traj)
        (graph, cols), state = split_gains(ctrl, G, names)
        P = np.array(np.broadcast_to(PM, (n_traj, PM.shape[1])) if pm_stride == 0 else PM, dtype=float)
        for i, nm in enumerate(graph):
            P[:, self.param_names.index(f"gain_{nm}")] = cols[..., i]
        offsets = {b: sum(size for _, size in self.blocks[:k]) for k, (b, _) in enumerate(self.blocks)}
        for (block, k), col in state.items():
            xa0[:, offsets[block] + k] = G[..., col]
        return P, P.shape[1], "per-trajectory"


def _batch_signature(name: str) -> str:
    import re

    return re.sub(r"\s+", " ", " ".join(batch_prototypes(name).split("\n")[2:7])).strip()
