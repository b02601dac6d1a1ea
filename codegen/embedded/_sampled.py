"""The controller as firmware runs it, run fast: the generated C loop over many trajectories or a whole day.

:class:`SampledLoop` compiles a model folder's firmware controller (the
generated ``<m>_controller.c`` and ``<m>_step.c``, or the ``_f32`` step for
single precision) with its generated plant and loop (``<m>_plant.c``,
``<m>_loop.c``) into one host library and calls ``<m>_loop_sampled``: the
controller reads the plant state (plus measurement noise) once per sample
period, its output is held (and, with ``delay``, applied one sample late)
while the plant advances, bad samples are refused as the firmware refuses them,
and every trajectory's settle time, residual band and chattering are measured
on the way, without storing the trajectory. OpenMP runs trajectories in
parallel; each has its own noise stream, so results do not depend on the
thread count.

This is the same code a microcontroller runs, so 24 hours at 1 kHz (86.4
million samples) take seconds; the symbolic sampled-data loop
(:func:`aftc_sym.discrete_closed_loop`) is its reference, fed the noise the C
loop draws (:meth:`SampledLoop.noise`).
"""

from __future__ import annotations

import ctypes
import threading
import time
from pathlib import Path

import numpy as np

from aftc_sym import ClosedLoop, ParameterError
from aftc_sym.simulation._metrics import settle_tol_json, settle_weights
from aftc_sym.simulation._simulate import step_count
from aftc_sym.core._validate import as_vector, check_finite_scalar, check_int

from .._batch_result import BatchResult, settle_fields, settle_options
from .._build import compile_shared, openmp_flags
from .._generation import StaleGenerated, cached_folder, model_hash, read_manifest
from .._progress import progress_bar
from ._toolchain import model_defines

__all__ = ["SampledLoop", "SAMPLED_CFLAGS", "PRECISIONS"]

#: Host build of the firmware loop: strict C99, optimised, IEEE arithmetic (the wrapper's
#: finiteness checks need it).
SAMPLED_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")
PRECISIONS = ("double", "single")
_GENERATORS = ["codegen.casadi_c._generator:casadi_generator", "codegen.embedded._generator:firmware_generator"]
_P = ctypes.c_void_p


class SampledLoop:
    """A model's generated firmware controller in the sampled-data loop, compiled for the host.

    Parameters
    ----------
    cl : aftc_sym.ClosedLoop, optional
        The model (default the paper's example).
    precision : {"double", "single"}
        The firmware controller's precision (``<m>_step.c`` or ``<m>_step_f32.c``);
        the plant is always double.
    folder : path, optional
        A generated model folder of ``cl`` (its hash must match); default: the
        model generated into the build cache.
    cc, cache_dir, flags
        Compiler, build cache and C flags (default :data:`SAMPLED_CFLAGS` and
        OpenMP where the compiler has it).

    Examples
    --------
    >>> import numpy as np
    >>> loop = SampledLoop()
    >>> res = loop.run(np.array([[-2.0, 1.0]]), t_final=0.01, ts=1e-3, progress=False)
    >>> res.x_final.shape, int(res.metrics["refused"][0])
    ((1, 2), 0)
    """

    def __init__(self, cl: ClosedLoop | None = None, *, precision: str = "double", folder=None, cc=None,
                 cache_dir=None, flags=None):
        from aftc_sym import paper_closed_loop

        self.cl = paper_closed_loop() if cl is None else cl
        if precision not in PRECISIONS:
            raise ParameterError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.precision = precision
        m = self.cl.name
        if folder is None:
            folder = cached_folder(self.cl, generators=_GENERATORS, cache_dir=cache_dir)
        folder = Path(folder)
        man = read_manifest(folder)
        if man["hash"] != model_hash(self.cl):
            raise StaleGenerated(f"{folder} was generated from another model (hash {man['hash'][:16]}); "
                                 "regenerate it with `aftc codegen`")
        self.folder = folder
        step = f"{m}_step_f32.c" if precision == "single" else f"{m}_step.c"
        sources = [folder / f for f in (f"{m}_loop.c", f"{m}_plant.c", f"{m}_controller.c", step)]
        for src in sources:
            if not src.is_file():
                raise StaleGenerated(f"{src} not found; regenerate the model folder with `aftc codegen`")
        if flags is None:
            flags = tuple(SAMPLED_CFLAGS) + openmp_flags(cc)
        flags = tuple(flags) + tuple(d for d in model_defines(m, "float" if precision == "single" else "double")
                                     if d.startswith(f"-D{m.upper()}_F32"))
        ld = ("-fopenmp", "-lm") if "-fopenmp" in flags else ("-lm",)
        self.library = compile_shared(sources, name=f"{m}_loop_{precision}", flags=flags, ldflags=ld, cc=cc,
                                      include_dirs=[folder], cache_dir=cache_dir,
                                      exports=[f"{m}_loop_sampled", f"{m}_loop_noise"])
        self.openmp = "-fopenmp" in flags
        lib = ctypes.CDLL(str(self.library.path))
        self._run = getattr(lib, f"{m}_loop_sampled")
        L, D, I = ctypes.c_long, ctypes.c_double, ctypes.c_int
        self._run.argtypes = [L, L, D, I, I, _P, _P, L, _P, L, _P, _P, ctypes.c_ulonglong, _P, L, L, _P,
                              _P, _P, _P, _P, _P, _P, _P, _P, _P, L, _P, I, _P, _P]
        self._run.restype = I
        self._noise = getattr(lib, f"{m}_loop_noise")
        self._noise.argtypes = [ctypes.c_ulonglong, L, L, _P, _P]
        self._noise.restype = None
        self._nx, self._nxc, self._nu = self.cl.nx, self.cl.nxc, self.cl.n

    def describe(self) -> str:
        return (f"{self.cl.name} firmware loop ({self.precision} controller): {self.library.compiler}; "
                f"flags {' '.join(self.library.flags)}")

    def noise(self, seed: int, traj: int, n: int, std) -> np.ndarray:
        """The measurement errors the C loop draws for trajectory ``traj``: ``(n, 2n)``."""
        std = np.ascontiguousarray(as_vector("noise", std, self._nx))
        out = np.empty((int(n), self._nx))
        self._noise(int(seed), int(traj), int(n), std.ctypes.data, out.ctypes.data)
        return out

    def _rows(self, what, base, params, n_traj):
        names = self.cl.param_names
        if params is None:
            return None, 0
        if isinstance(params, dict):
            P = np.tile(base, (n_traj, 1))
            for k, v in params.items():
                if k not in names:
                    raise ParameterError(f"unknown {what} parameter {k!r} for model {self.cl.name!r}; known: "
                                         f"{list(names)}")
                P[:, names.index(k)] = np.asarray(v, dtype=float)
        else:
            P = np.asarray(params, dtype=float)
            if P.shape == (len(names),):
                P = P[None, :]
            if P.ndim != 2 or P.shape[1] != len(names) or P.shape[0] not in (1, n_traj):
                raise ParameterError(f"{what} params must have shape ({n_traj}, {len(names)}) or ({len(names)},), "
                                     f"got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise ParameterError(f"{what} params must be finite")
        P = np.ascontiguousarray(P)
        return P, (len(names) if P.shape[0] == n_traj and n_traj > 1 else 0)

    def run(self, x0, *, t_final: float, ts: float, substeps: int = 1, noise=None, seed: int = 0,
            delay: bool = False, params=None, model_params=None, gains=None, record_every: int | None = None,
            band_window: float = 1.0, threads: int | None = None, progress: bool = True, settle_tol=None,
            dwell: float | None = None, measures: bool = False) -> BatchResult:
        """Run the loop from every row of ``x0`` over ``[0, t_final]`` with sample period ``ts``.

        Parameters
        ----------
        x0 : (N, 2n) array
        t_final, ts : float
            Horizon (a whole multiple of ``ts``) and sample period.
        substeps : int
            RK4 steps of the plant per sample.
        noise : float or sequence of float, optional
            Standard deviation of the measurement noise per state.
        seed : int
            Seed of the noise streams (one per trajectory).
        delay : bool
            One-sample computation delay.
        params, model_params : dict, (n_params,) or (N, n_params), optional
            The plant's truth and the controller's parameters (default the model's).
        gains : sequence of float, optional
            The controller's gain vector (default the model's).
        record_every : int, optional
            Keep every k-th sample (``t, x, u, xc``) of every trajectory, in
            ``history`` (``t`` (R,), ``x`` (N, R, 2n), ``u`` (N, R, n), ``xc`` (N, R, nxc));
            samples after a trajectory stopped (its state no longer finite) are NaN.
        band_window : float
            ``band`` is the largest ``||x||`` over the last ``band_window`` seconds.
        threads : int, optional
            OpenMP threads over trajectories (default: the CPUs available).
        progress : bool
            A progress bar on runs longer than half a second.
        settle_tol : float or (float, float), optional
            The settle tolerance on ``||x||`` or on ``||x1||`` and ``||x2||``
            at the samples (default: the plant's, else 1e-3 on ``||x||``).
        dwell : float, optional
            Minimum time below it of a settled trajectory (default
            :func:`aftc_sym.default_dwell` of ``t_final``).
        measures : bool
            Also measure, on the way in the loop (no history kept), what
            :func:`aftc_sym.trajectory_metrics` and
            :func:`aftc_sym.simulation._chattering.chattering_index` measure on a
            sampled trajectory's ``u_k``: ``energy`` (trapezoid of ``||u_k||^2``),
            ``u_max``, ``chatter_index`` and ``nonfinite_at`` (time of the first
            non-finite ``u_k``, NaN if none); energy and index are NaN for a
            trajectory whose state stopped being finite, the index also where the
            run is shorter than its moving average's window.

        Returns
        -------
        BatchResult
            With ``metrics``: ``band``, ``chatter`` (sum of ``|u_k - u_{k-1}|``
            over the time), ``refused`` (samples the controller refused),
            ``u_final`` (and with ``measures`` those above).
        """
        from .._threads import resolve_threads

        cl = self.cl
        t_wall0 = time.perf_counter()
        x0 = np.ascontiguousarray(np.asarray(x0, dtype=float))
        if x0.ndim != 2 or x0.shape[1] != self._nx or x0.shape[0] < 1:
            raise ParameterError(f"x0 must have shape (N, {self._nx}) with N >= 1, got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ParameterError("x0 must be finite")
        n_traj = x0.shape[0]
        n_samples = step_count(float(t_final), float(ts), dt_name="ts")
        ts = float(ts)
        substeps = check_int("substeps", substeps, low=1)
        if not isinstance(delay, bool):
            raise ParameterError(f"delay must be True or False, got {delay!r}")
        std = None
        if noise is not None:
            std = np.ascontiguousarray(as_vector("noise", noise, self._nx))
            if not np.all(std >= 0):
                raise ParameterError(f"noise standard deviations must be >= 0, got {std.tolist()}")
        pp, pp_stride = self._rows("plant", cl.p_plant, params, n_traj)
        if pp is None:
            pp, pp_stride = np.ascontiguousarray(cl.p_plant[None, :]), 0
        pm, pm_stride = self._rows("model", cl.p_model, model_params, n_traj)
        if pm is None:
            pm, pm_stride = np.ascontiguousarray(cl.p_model[None, :]), 0
        k = None
        if gains is not None:
            k = np.ascontiguousarray(as_vector("gains", gains, cl.controller.n_gains))
        band_window = check_finite_scalar("band_window", band_window, low=0)
        band_from = max(0, n_samples - int(round(band_window / ts)))
        rec = 0 if record_every is None else check_int("record_every", record_every, low=1)
        n_rec = n_samples // rec + 1 if rec else 0
        cols = 1 + self._nx + self._nu + self._nxc
        record = np.zeros((n_traj, n_rec, cols)) if rec else None
        threads = resolve_threads(threads)
        threads = threads if self.openmp else 1
        x_final = np.empty((n_traj, self._nx))
        xc_final = np.empty((n_traj, max(self._nxc, 1)))
        u_final = np.empty((n_traj, self._nu))
        settle = np.empty((n_traj, 3))            # entry times at tol/2, tol, 2 tol
        tol, dwell = settle_options(cl, settle_tol, dwell, n_samples * ts)
        weights = np.array(settle_weights(tol), dtype=np.float64)
        band = np.empty(n_traj)
        chatter = np.empty(n_traj)
        refused = np.zeros(n_traj, dtype=np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32)
        finite = np.zeros(n_traj, dtype=np.intc)
        if not isinstance(measures, bool):
            raise ParameterError(f"measures must be True or False, got {measures!r}")
        meas = work = None
        chatter_h = 0
        if measures:
            from aftc_sym.simulation._chattering import window_half_width

            chatter_h = window_half_width(ts)
            meas = np.empty((n_traj, 4))
            # one ring of the moving mean per thread: the C loop indexes it by the OpenMP thread number
            work = np.empty((threads, 2 * chatter_h + 1, self._nu))
        counter = ctypes.c_longlong(0)
        cancel = ctypes.c_int(0)
        status = []

        def ptr(a):
            return None if a is None else a.ctypes.data

        def call():
            status.append(self._run(n_traj, n_samples, ts, substeps, int(delay), ptr(x0), ptr(pp), pp_stride,
                                    ptr(pm), pm_stride, ptr(k), ptr(std), int(seed) & (2**64 - 1), ptr(weights),
                                    band_from, rec, ptr(record), ptr(x_final), ptr(xc_final), ptr(u_final),
                                    ptr(settle), ptr(band), ptr(chatter), ptr(refused), ptr(finite), ptr(meas),
                                    chatter_h, ptr(work), threads, ctypes.addressof(counter),
                                    ctypes.addressof(cancel)))

        total = n_traj * (n_samples + 1)
        t0 = time.perf_counter()
        worker = threading.Thread(target=call, name=f"{cl.name}_loop_sampled", daemon=True)
        worker.start()
        bar, shown = None, 0
        try:
            while worker.is_alive():
                worker.join(0.1)
                if progress and bar is None and time.perf_counter() - t0 > 0.5:
                    bar = progress_bar(total, desc=f"{cl.name} sampled loop", unit="sample")
                if bar is not None and counter.value > shown:
                    bar.update(min(counter.value, total) - shown)
                    shown = min(counter.value, total)
        except BaseException:
            cancel.value = 1             # Ctrl-C / SIGTERM: every trajectory stops before its next sample
            worker.join()
            raise
        finally:
            if bar is not None:
                bar.close()
        wall = time.perf_counter() - t0
        if status != [0]:
            raise RuntimeError(f"{cl.name}_loop_sampled returned {status}")
        blocks = cl.controller.state_blocks()
        clay = cl.controller.state_layout
        xc = {b.name: xc_final[:, clay.slice(b.name)].copy() for b in blocks}
        info = dict(backend="firmware loop", model=cl.name, controller=cl.controller.kind, precision=self.precision,
                    switch=cl.controller.switch, ts=ts, dt=ts, t_final=float(t_final), n_steps=n_samples,
                    n_traj=n_traj, substeps=substeps, delay=delay, noise=None if std is None else std.tolist(),
                    seed=int(seed), threads=threads, flags=list(self.library.flags), compiler=self.library.compiler,
                    library=str(self.library.path), settle_tol=settle_tol_json(tol), settle_dwell=dwell,
                    band_window=band_window, wall_s=wall,
                    wall_total_s=time.perf_counter() - t_wall0)
        verdicts = settle_fields(settle, n_samples * ts, dwell, finite.astype(bool))
        res = BatchResult(x0=x0.copy(), x_final=x_final, xc_final=xc, finite=finite.astype(bool), **verdicts,
                          info=info, metrics={"band": band, "chatter": chatter, "refused": refused.astype(np.int64),
                                              "u_final": u_final})
        if measures:
            res.metrics.update(energy=meas[:, 0], u_max=meas[:, 1], chatter_index=meas[:, 2],
                               nonfinite_at=np.where(meas[:, 3] >= 0, meas[:, 3] * ts, np.nan))
        if rec:
            t = np.arange(n_rec) * rec * ts
            # rows a trajectory did not reach (it stopped: no longer finite, or cancelled) hold NaN
            missing = record[:, :, 0] != t[None, :]
            missing[:, 0] = False
            record[missing] = np.nan
            lay_cols = np.cumsum([1, self._nx, self._nu])
            res.history.update(t=t, x=record[:, :, 1:lay_cols[1]], u=record[:, :, lay_cols[1]:lay_cols[2]],
                               xc=record[:, :, lay_cols[2]:])
        return res
