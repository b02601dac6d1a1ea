"""Run batches on the SIMD kernel: inputs, padding, threads, progress, Ctrl-C, results.

:class:`SimdBatch` generates the kernel of :mod:`codegen.simd._generate` for a
closed loop (or takes a committed one), builds it (:mod:`codegen.simd._kernel`)
and runs batches through ctypes.

Fast-math stays inside the kernel and is made safe around it: every input is
checked finite before the run, and non-finite results are found afterwards on
the bit pattern by integer code that ``-ffinite-math-only`` cannot fold away.

Results do not depend on the thread count or the block size: the batch is
padded to whole vectors and blocks start at multiples of the vector width, so
every trajectory runs in a vector lane of the same code.

The kernel runs in a worker thread while the calling thread shows progress and
waits; Ctrl-C (or SIGTERM turned into an exception) sets the kernel's cancel
flag, every block stops at its next step, and the interrupt is re-raised with
nothing returned, so no partial result is ever written.
"""

from __future__ import annotations

import ctypes
import re
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from aftc_sym import ParameterError
from aftc_sym.simulation._metrics import settle_tol_json, settle_weights

from .._batch_inputs import named_rows
from .._batch_result import BatchResult, settle_fields, settle_options
from .._progress import progress_bar
from .._threads import available_cpus, resolve_threads
# The SX graph (plan_simd) and CasADi are imported where a kernel is planned: a kernel loaded from its
# warm-start record (codegen.simd._warm) needs neither.
from ._kernel import LANES, MAX_BLOCK, Kernel, StaleKernel, aligned, check_vector_width

#: numpy types of the kernel's state and of its settle marks, per precision
_DTYPES = {"double": (np.float64, np.float64), "single": (np.float32, np.int32)}
#: Longest run a single-precision kernel takes (its settle marks are C ints).
MAX_STEPS_SINGLE = 2**31 - 3

__all__ = ["SimdBatch", "available_cpus"]


def _generator_version(src) -> str:
    """The SIMD generator's version of a kernel (a recorded one carries it; else the generator's own)."""
    recorded = getattr(src, "generator_version", None)
    if recorded is not None:
        return recorded
    from ._generate import SIMD_GENERATOR_VERSION

    return SIMD_GENERATOR_VERSION


class _Progress:
    """:func:`codegen._progress.progress_bar` fed from the kernel's counter; shown only when the run
    lasts more than ``delay`` seconds, so short batches print nothing."""

    def __init__(self, total: int, desc: str, delay: float = 0.5):
        self.total, self.delay, self.desc = total, delay, desc
        self.bar, self.done = None, 0
        self.t0 = time.perf_counter()

    def update(self, done: int):
        if self.bar is None:
            if time.perf_counter() - self.t0 < self.delay:
                return
            self.bar = progress_bar(self.total, desc=self.desc, unit="traj-step")
        done = min(done, self.total)
        if done > self.done:
            self.bar.update(done - self.done)
            self.done = done

    def close(self, done: int):
        if self.bar is not None:
            self.update(done)
            self.bar.close()


class SimdBatch:
    """The SIMD batch kernel of a closed loop, compiled and ready to run batches.

    Parameters
    ----------
    cl : aftc_sym.ClosedLoop or codegen.simd._warm.RecordedLoop, optional
        The closed loop; the paper's example (exact ``sign`` law) if omitted. A
        ``RecordedLoop`` (the command line's warm start) brings its kernel's
        facts: that kernel is loaded from its build record, or
        :class:`codegen.simd._warm.StaleRecord` is raised; nothing is planned
        or built, and no other kernel runs.
    varying, varying_model : sequence of str
        Plant (``p_plant``) and controller (``p_model``) parameters the kernel
        reads per trajectory. A batch that varies others gets a kernel that
        also reads those (generated and built once, then cached); results are
        the same either way up to the last bits of the vector math.
    tie : None, True or False
        Use the kernel built for ``p_model = p_plant`` (one parameter vector,
        the plant's ``F`` and the controller's copy merged) for batches where
        the two are equal: None (default) does so whenever they are; False
        always runs the general kernel (two parameter vectors).
    portable : bool
        Build with :data:`PORTABLE_FLAGS` (no ``-march=native``, no fast-math)
        instead of :data:`NATIVE_FLAGS`.
    precision : {"double", "single"}
        ``"single"``: state, estimates and per-trajectory parameters in float
        (twice the lanes per vector); the time ``t = k dt`` from the step index,
        the terms of time and shared parameters alone in double, rounded to
        float (see :func:`codegen.generate_simd`). Initial states and
        parameters are rounded to float; results are returned as float64
        arrays of the float values. Default ``"double"``.
    vector_width : None, 128, 256 or 512
        Vector width (bits) the native build asks the compiler to prefer; None
        (default): 512 where ``-march=native`` has AVX-512F, else the
        compiler's own choice. The choice and its reason are in ``describe()``
        and ``BatchResult.info["vector_width"]``, ``["vector_source"]``.
    cheap_powers : bool
        See :func:`codegen.generate_simd`; False with ``portable=True``
        reproduces CasADi's evaluation bit for bit.
    name : str, optional
        Symbol prefix (default ``cl.name``).
    source : path, optional
        A committed kernel (``<name>_simd.c`` or its folder, e.g.
        ``generated/hps_aftc``) to build instead of generating one; it must
        match ``cl`` and ``varying`` (:class:`StaleKernel` otherwise).
    flags : sequence of str, optional
        Explicit compiler flags (overrides ``portable``).
    cc, cache_dir
        Compiler and build cache, as for :func:`codegen.compile_shared`.

    Examples
    --------
    >>> import numpy as np
    >>> sb = SimdBatch(portable=True)
    >>> res = sb.batch(np.array([[-2.0, 1.0], [0.5, 0.0]]), t_final=0.01, dt=1e-3, progress=False)
    >>> res.x_final.shape, res.info["backend"], bool(res.finite.all())
    ((2, 2), 'simd', True)
    >>> f32 = SimdBatch(portable=True, precision="single")
    >>> f32.batch(np.array([[-2.0, 1.0]]), t_final=0.01, dt=1e-3, progress=False).info["precision"]
    'single'
    """

    def __init__(self, cl=None, *, varying=(), varying_model=(), tie=None, portable: bool = False,
                 precision: str = "double", vector_width=None, cheap_powers: bool = True, name=None, source=None,
                 flags=None, cc=None, cache_dir=None, metrics: bool = False):
        _plan = getattr(cl, "recorded_plan", None)        # a RecordedLoop brings its kernel's facts
        if _plan is None:
            from ._generate import check_precision

            self.precision = check_precision(precision)
        elif precision != _plan.precision or varying or varying_model or metrics or source is not None:
            raise ParameterError(f"a recorded kernel ({_plan.precision} precision, no varying parameters, no "
                                 "measures, no source) does not match the options asked for")
        else:
            self.precision = _plan.precision
        if metrics not in (True, False):
            raise ParameterError(f"metrics must be True or False, got {metrics!r}")
        if metrics and source is not None:
            raise ParameterError("source: committed kernels do not measure the control; metrics=True generates "
                                 "its own kernel (leave source out)")
        self.metrics = bool(metrics)
        vector_width = check_vector_width(vector_width)
        if vector_width is not None and (portable or flags is not None):
            raise ParameterError(f"vector_width applies to the native build only, got vector_width={vector_width} "
                                 "with " + ("portable=True" if portable else
                                            "explicit flags (put -mprefer-vector-width=N in the flags)"))
        if source is not None and self.precision != "double":
            raise ParameterError(f"source: committed kernels are double precision; precision={self.precision!r} "
                                 "generates its own kernel (leave source out)")
        if cl is None:
            from aftc_sym import paper_closed_loop

            cl = paper_closed_loop()
        if name is not None and name != cl.name:
            cl = cl.renamed(name)
        self.cl = cl
        self.name = cl.name
        self.portable = bool(portable)
        self._opts = dict(portable=self.portable, cc=cc, cache_dir=None if cache_dir is None else Path(cache_dir),
                          flags=None if flags is None else tuple(flags), vector_width=vector_width)
        self.cheap_powers = bool(cheap_powers)
        if tie not in (None, True, False):
            raise ParameterError(f"tie must be None (automatic), True or False, got {tie!r}")
        self.tie = tie
        # A committed kernel is the general one (its own p_model); otherwise start with the kernel the
        # model's defaults ask for.
        tied = False if source is not None else (tie if tie is not None else
                                                  bool(np.array_equal(cl.p_plant, cl.p_model)) and not varying_model)
        if _plan is not None:
            if _plan.tied != tied:
                raise ParameterError(f"a recorded kernel (tied={_plan.tied}) does not match tied={tied}")
            src = _plan
        else:
            from ._generate import plan_simd

            src = plan_simd(cl, varying=varying, varying_model=() if tied else varying_model, tied=tied,
                            cheap_powers=self.cheap_powers, precision=self.precision, metrics=self.metrics)
        source_file = None
        if source is not None:
            source_file = Path(source)
            if source_file.is_dir():
                source_file = source_file / src.c_name
            if not source_file.exists():
                raise StaleKernel(f"no kernel {source_file}; generate it with `aftc codegen`")
            m = re.search(r"model\+options hash ([0-9a-f]{16})", source_file.read_text())
            if not m or m.group(1) != src.digest:
                raise StaleKernel(f"{source_file} was generated for hash {m.group(1) if m else '?'}, but the model "
                                  f"and options give {src.digest}; regenerate it (aftc codegen)")
        self._output = {}              # the control's Function, for the last sample of measured runs
        self._gain_cl = None           # the loop with its tunable gains read at run time, made when first asked for
        self._recorded = _plan is not None
        self._key = (src.varying, src.varying_model, src.tied, self.metrics, None)
        self._kernels = {self._key: Kernel(src, source_file=source_file, record_only=_plan is not None,
                                           **self._opts)}

    # -- facts ----------------------------------------------------------------
    @property
    def varying(self) -> tuple:
        return self._key[0]

    @property
    def kernel(self) -> Kernel:
        return self._kernels[self._key]

    @property
    def flags(self) -> tuple:
        return self.kernel.flags

    @property
    def library(self):
        return self.kernel.library

    @property
    def vector(self):
        """The kernel's :class:`codegen.simd._kernel.VectorChoice`: width, instruction set, and why."""
        return self.kernel.vector

    def describe(self) -> str:
        """The kernel's build in one line: precision, compiler, flags, vector width, vector math, notes.

        Examples
        --------
        >>> SimdBatch(portable=True).describe()    # doctest: +ELLIPSIS
        'hps_aftc SIMD kernel (portable, double precision): ...; flags -std=c99 -O3 -fopenmp; ...'
        """
        k = self.kernel
        vm = ", ".join(k.vector_math) or "none"
        return (f"{self.cl.name} SIMD kernel ({k.build}, {self.precision} precision): {k.library.compiler}; "
                f"flags {' '.join(k.flags)}; {k.vector.describe()}; vector math {vm}"
                + "".join(f"; {n}" for n in k.notes))

    @property
    def gain_loop(self):
        """The closed loop with every tunable gain of the gain vector read at run time (``p_gain``)."""
        if self._gain_cl is None:
            self._gain_cl = self.cl.with_gain_inputs()
        return self._gain_cl

    def _kernel_for(self, key: tuple) -> Kernel:
        if key not in self._kernels:
            if self._recorded:
                raise ParameterError("a batch object loaded from a warm-start record runs its recorded kernel only "
                                     "(the model's own parameters, gains and no measures); build it from the "
                                     "closed loop")
            from ._generate import plan_simd

            cl = self.cl if key[4] is None else self.gain_loop
            src = plan_simd(cl, varying=key[0], varying_model=key[1], tied=key[2],
                            cheap_powers=self.cheap_powers, precision=self.precision, metrics=key[3],
                            varying_gains=() if key[4] is None else key[4])
            self._kernels[key] = Kernel(src, source_file=None, **self._opts)
        return self._kernels[key]

    # -- inputs ---------------------------------------------------------------
    def _params(self, what: str, base: np.ndarray, params, n_traj: int) -> np.ndarray:
        """One row ``(n_params,)`` where every trajectory has the same parameters, else ``(N, n_params)``.

        (A batch of a million trajectories with shared parameters then holds no million-row copies.)
        """
        names = self.cl.param_names
        if params is None:
            return np.array(base, dtype=float)
        if isinstance(params, dict):
            return named_rows(base, names, params, n_traj, label=f"{what} params",
                              unknown=lambda bad: f"unknown {what} parameter(s) {bad} for plant "
                                                  f"{self.cl.plant.name!r}; known: {list(names)}")
        arr = np.asarray(params, dtype=float)
        if arr.shape == (len(names),):
            return arr.copy()
        if arr.shape != (n_traj, len(names)):
            raise ParameterError(f"{what} params must be None, a dict, or have shape ({n_traj}, {len(names)}) "
                                 f"(columns {', '.join(names)}), got shape {arr.shape}")
        return arr

    def _check_values(self, name: str, arr: np.ndarray, single: bool) -> None:
        """Finite (and within the float range in single precision), naming the rows or parameters that are not."""
        names = self.cl.param_names if name != "x0" else None

        def where(bad):
            if arr.ndim == 1:
                return f"{[names[i] for i in np.nonzero(bad)[0]]} (every trajectory)"
            return f"rows {np.nonzero(bad.reshape(arr.shape[0], -1).any(axis=1))[0][:10].tolist()}"

        bad = ~np.isfinite(arr)
        if bad.any():
            raise ParameterError(f"{name} must be finite; {where(bad)} hold Inf or NaN")
        if single:
            big = np.abs(arr) > np.finfo(np.float32).max
            if big.any():
                raise ParameterError(f"{name} must be within the float range (|value| <= "
                                     f"{np.finfo(np.float32).max:.4g}) in single precision; {where(big)} are not")

    @staticmethod
    def _steps(t_final, dt) -> int:
        from aftc_sym.simulation._steps import step_count

        for name, v in (("t_final", t_final), ("dt", dt)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ParameterError(f"{name} must be a real number, got {v!r}")
        return step_count(float(t_final), float(dt))

    def _output_for(self, pg) -> ca.Function:
        key = pg is not None
        if key not in self._output:    # built once per batch object, not once per call (chunked studies)
            self._output[key] = (self.gain_loop if key else self.cl).output_function()
        return self._output[key]

    def _measures(self, marr: dict, final, pp, pm, n_traj: int, n_steps: int, dt: float, t_final: float,
                  pg=None) -> dict:
        """The kernel's sums over ``u_0 .. u_(n-1)`` completed with ``u_n`` at the final state (CasADi)."""
        import casadi as ca

        cl = self.cl
        xa_n = np.array(final, dtype=np.float64)                   # (N, nxa)
        PP = np.broadcast_to(pp, (n_traj, pp.shape[-1])) if pp.ndim == 1 else pp
        PM = np.broadcast_to(pm, (n_traj, pm.shape[-1])) if pm.ndim == 1 else pm
        out = self._output_for(pg).map(n_traj)
        extra = [] if pg is None else [ca.DM(np.ascontiguousarray(
            (np.broadcast_to(pg, (n_traj, pg.shape[-1])) if pg.ndim == 1 else pg).T))]
        with np.errstate(all="ignore"):
            u_n = np.asarray(out(t_final, ca.DM(xa_n.T), ca.DM(np.ascontiguousarray(PP.T)),
                                 ca.DM(np.ascontiguousarray(PM.T)), *extra)[0]).T.reshape(n_traj, cl.n)
            e2, tv, umax, nf = (marr[k][:n_traj] for k in ("e2", "tv", "umax", "nf"))
            uf, ul = marr["uf"][:, :n_traj].T, marr["ul"][:, :n_traj].T
            if n_steps == 0:          # the grid is t_0 alone: u_0 = u_n
                e2, tv, umax, uf, ul = np.zeros(n_traj), np.zeros(n_traj), np.zeros(n_traj), u_n, u_n
            energy = dt * (e2 - 0.5 * np.sum(uf * uf, axis=1) + 0.5 * np.sum(u_n * u_n, axis=1))
            total = tv + np.sum(np.abs(u_n - ul), axis=1)
            chatter = total / t_final if t_final > 0 else np.zeros(n_traj)
            bad_n = ~np.all(np.isfinite(u_n), axis=1)
            first = np.where(nf >= 0, nf * dt, np.where(bad_n, t_final, np.nan))
            u_max = np.where(np.isfinite(first), np.inf, np.maximum(umax, np.max(np.abs(u_n), axis=1)))
        return {"energy": energy, "chatter": chatter, "u_max": u_max, "nonfinite_at": first}

    # -- the run --------------------------------------------------------------
    def batch(self, x0, *, t_final: float, dt: float, params=None, model_params=None, threads: int | None = None,
              progress: bool = True, history=None, block: int | None = None, metrics: bool | None = None,
              settle_tol=None, dwell: float | None = None, gains=None) -> BatchResult:
        """Run the closed loop from every row of ``x0`` over ``[0, t_final]`` with RK4 steps ``dt``.

        Parameters
        ----------
        x0 : (N, 2n) array
            Initial plant states; the controller starts from its ``xc(0)``.
        t_final, dt : float
            Horizon (a whole multiple of ``dt``) and step.
        params : None, (N, n_params) array, (n_params,) array or dict
            The simulated plant's parameters (``p_plant``): the model's default;
            one row per trajectory (columns in ``cl.param_names`` order); one
            row for all; or name -> number or (N,) array.
        model_params : same forms
            The controller's parameters (``p_model``), default the model's.
        threads : int, optional
            OpenMP threads (default: the CPUs this process may use).
        progress : bool
            Show a progress bar when the run takes more than half a second.
        history : dict, optional
            ``{"index": [j, ...], "every": k}``: keep every k-th state (step 0
            included) of trajectories ``j``; returned in ``BatchResult.history``
            as ``t`` (R,), ``index`` (m,), ``x`` (m, R, 2n), one array per
            controller block (m, R, size), ``s`` and ``u`` (m, R, n).
        block : int, optional
            Trajectories per OpenMP task (rounded up to a multiple of 16).
        metrics : bool, optional
            Also measure the control of every trajectory on the way, in the
            kernel (default: as the batch was made, ``SimdBatch(metrics=)``):
            ``BatchResult.metrics`` then holds ``energy`` (trapezoid of
            ``||u||^2``), ``chatter`` (total variation of ``u`` per second),
            ``u_max`` (``max |u_i|``, inf where ``u`` was non-finite) and
            ``nonfinite_at`` (time of the first non-finite ``u``, NaN if none),
            each ``(N,)``, as :func:`aftc_sym.trajectory_metrics` defines them
            on the grid ``0, dt, ..., t_final`` -- without storing trajectories.
        settle_tol : float or (float, float), optional
            The settle tolerance, on ``||x||`` or on ``||x1||`` and ``||x2||``
            (default: the plant's, else :data:`aftc_sym.SETTLE_TOL`); the
            kernel tracks the entry times at half, one and two times it.
        dwell : float, optional
            Minimum time below the tolerance of a settled trajectory (default:
            :func:`aftc_sym.default_dwell` of ``t_final``).
        gains : None, dict, (n_gains,) or (N, n_gains) array
            The controller's tunable gains (:meth:`aftc_sym.Controller.tunable_names`, the columns' order),
            as ``params`` takes parameters: None runs the kernel with the model's gains compiled in; otherwise
            a kernel that reads them at run time -- shared scalars where every trajectory has the same,
            per-trajectory arrays for those that differ (the initial estimates ``b_hat0`` go into ``xa(0)``).
            Where every row equals the model's own gains, the compiled-in kernel runs.

        Returns
        -------
        BatchResult
            ``finite`` is False where the final state holds Inf or NaN (a
            warning says how many); their ``settle_time`` is NaN.
        """
        cl = self.cl
        t_wall0 = time.perf_counter()
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 2 or x0.shape[1] != cl.nx or x0.shape[0] < 1:
            raise ParameterError(f"x0 must have shape (N, {cl.nx}) with N >= 1 (columns "
                                 f"{', '.join(cl.layout.labels('x'))}), got shape {x0.shape}")
        n_traj = x0.shape[0]
        n_steps = self._steps(t_final, dt)
        tol, dwell = settle_options(cl, settle_tol, dwell, t_final)
        weights = np.array(settle_weights(tol), dtype=np.float64)
        real, mark = _DTYPES[self.precision]
        if self.precision == "single" and n_steps > MAX_STEPS_SINGLE:
            raise ParameterError(f"t_final/dt must be at most {MAX_STEPS_SINGLE} steps in single precision, got "
                                 f"{n_steps}")
        pp = self._params("plant", cl.p_plant, params, n_traj)
        pm = self._params("model", cl.p_model, model_params, n_traj)
        from .._gains import gain_rows, split_gains

        G, g_names = gain_rows(cl.controller, gains, n_traj)
        pg, state_cols = None, {}
        if G is not None:
            (graph_names, pg), state_cols = split_gains(cl.controller, G, g_names)
            defaults = np.array([g.default for g in cl.controller.tunable_gains() if g.target == "gain"])
            if np.all(pg == defaults):
                pg = None              # the model's own gain vector: the compiled-in kernel (today's speed path)
            elif real is np.float32:
                self._check_values("gains", pg, True)
        for name, arr in (("x0", x0), ("params", pp), ("model_params", pm)):
            self._check_values(name, arr, real is np.float32)
        for what, arr in (("plant parameter", pp), ("model parameter", pm)):
            for i, nm in enumerate(cl.param_names):
                cl.plant.check_values(nm, arr[..., i], what=what)
        threads = resolve_threads(threads)

        names = cl.param_names

        def varies(P):
            if P.ndim == 1:
                return ()
            differs = np.any(P != P[0], axis=0)
            return tuple(nm for i, nm in enumerate(names) if differs[i])

        vp, vm = varies(pp), varies(pm)
        same = bool(np.array_equal(pp, pm)) if pp.shape == pm.shape else bool(np.all(pp == pm))
        row_p, row_m = (pp if pp.ndim == 1 else pp[0]), (pm if pm.ndim == 1 else pm[0])
        if self.tie is True and not same:
            raise ParameterError("tie=True: this batch's p_model differs from its p_plant; use tie=None or False")
        tied = same and self.tie is not False
        vary_p = tuple(nm for nm in names if nm in set(self._key[0]) | set(vp))
        vary_m = () if tied else tuple(nm for nm in names if nm in set(self._key[1]) | set(vm))
        measure = self.metrics if metrics is None else metrics
        if measure not in (True, False):
            raise ParameterError(f"metrics must be True or False, got {metrics!r}")
        vary_g = None
        if pg is not None:
            vary_g = () if pg.ndim == 1 else tuple(nm for i, nm in enumerate(graph_names)
                                                   if np.any(pg[:, i] != pg[0, i]))
        key = (vary_p, vary_m, tied, bool(measure), vary_g)
        if key not in self._kernels and not tied and self._key[2] is False and self._key[3] == key[3] \
                and set(vary_p) <= set(self._key[0]) and set(vary_m) <= set(self._key[1]) and vary_g is None:
            key = self._key            # the kernel we have reads at least these per trajectory
        kern = self._kernel_for(key)
        src = kern.src
        if not kern.openmp:
            threads = 1

        n_pad = -(-n_traj // LANES) * LANES
        lay = cl.layout
        nxa, xs = cl.nxa, lay.slice("x")
        xa = aligned((nxa, n_pad), dtype=real)
        xa[:, :] = cl.initial_state(np.zeros(cl.nx))[:, None]
        xa[xs, :n_traj] = x0.T
        xa[xs, n_traj:] = x0[0][:, None]     # padding lanes repeat trajectory 0
        if state_cols:
            for (block_name, k), col in state_cols.items():      # b_hat0: the estimates' start, per trajectory
                c = lay.slice(block_name).start + k
                xa[c, :n_traj] = G[..., col]
                xa[c, n_traj:] = G[col] if G.ndim == 1 else G[0, col]

        def arrays(P, row, traj_names, shared_names, cols=names):
            vi = [cols.index(nm) for nm in traj_names]
            si = [cols.index(nm) for nm in shared_names]
            traj = aligned((max(len(vi), 1), n_pad), dtype=real)
            if vi:
                if P.ndim == 1:
                    traj[:, :] = P[vi][:, None]
                else:
                    traj[:, :n_traj] = P[:, vi].T
                    traj[:, n_traj:] = row[vi][:, None]      # padding lanes repeat trajectory 0
            shared = np.ascontiguousarray(row[si]) if si else np.zeros(1)
            return traj, shared

        p_traj, p_shared = arrays(pp, row_p, src.varying, src.shared)
        pm_traj, pm_shared = arrays(pm, row_m, src.varying_model, src.shared_model)
        g_ptrs = []
        if pg is not None:
            pg_traj, pg_shared = arrays(pg, pg if pg.ndim == 1 else pg[0], src.varying_gains, src.shared_gains,
                                        cols=graph_names)
            g_ptrs = [pg_traj.ctypes.data, pg_shared.ctypes.data]
        settle = aligned((3, n_pad), dtype=mark)      # rows: entry at tol/2, tol, 2 tol

        hist_idx, h_every, h_order = self._history(history, n_traj, n_steps)
        n_rec = n_steps // h_every + 1 if hist_idx.size else 0
        hist = np.zeros((hist_idx.size, n_rec, nxa) if hist_idx.size else 1, dtype=real)

        if block is None:
            per_thread = -(-n_pad // threads)
            block = min(MAX_BLOCK, -(-per_thread // LANES) * LANES)
        if isinstance(block, bool) or int(block) != block or block < 1:
            raise ParameterError(f"block must be an integer >= 1, got {block!r}")
        block = -(-int(block) // LANES) * LANES

        counter = ctypes.c_longlong(0)
        cancel = ctypes.c_int(0)
        total = n_pad * n_steps
        status = []
        n_u = cl.n
        marr = {k: aligned((n_pad,), dtype=np.float64) for k in ("e2", "tv", "umax", "nf")} if measure else {}
        if measure:
            marr.update(uf=aligned((n_u, n_pad), dtype=np.float64), ul=aligned((n_u, n_pad), dtype=np.float64))
        m_ptrs = [marr[k].ctypes.data for k in ("e2", "tv", "umax", "nf", "uf", "ul")] if measure else []

        def call():
            status.append(kern.run(n_pad, n_steps, float(dt), xa.ctypes.data, p_traj.ctypes.data,
                                   p_shared.ctypes.data, pm_traj.ctypes.data, pm_shared.ctypes.data, *g_ptrs,
                                   weights.ctypes.data,
                                   settle.ctypes.data, *m_ptrs, h_every, hist_idx.size,
                                   hist_idx.ctypes.data if hist_idx.size else None, hist.ctypes.data, threads, block,
                                   ctypes.addressof(counter), ctypes.addressof(cancel)))

        t0 = time.perf_counter()
        worker = threading.Thread(target=call, name=f"{src.name}_simd_batch", daemon=True)
        worker.start()
        bar = _Progress(total, f"{cl.name} simd batch") if progress else None
        try:
            while worker.is_alive():
                worker.join(0.1)
                if bar is not None:
                    bar.update(counter.value)
        except BaseException:
            cancel.value = 1            # Ctrl-C / SIGTERM: stop the kernel at its next step, return nothing
            worker.join()
            if bar is not None:
                bar.close(counter.value)
            raise
        if bar is not None:
            bar.close(counter.value)
        wall = time.perf_counter() - t0
        if status != [0]:
            raise RuntimeError(f"{src.name}_simd_batch rejected its arguments (status {status})")

        bad = np.zeros(n_pad, dtype=np.uint8)
        kern.nonfinite(n_pad, nxa, xa.ctypes.data, bad.ctypes.data)
        finite = bad[:n_traj] == 0
        idx = settle[:, :n_traj].T.astype(np.float64)
        verdicts = settle_fields(np.where(idx <= n_steps, idx * float(dt), np.nan), n_steps * float(dt), dwell, finite)
        final = xa[:, :n_traj].T
        n_bad = int(n_traj - finite.sum())
        if n_bad:
            warnings.warn(f"{n_bad} of {n_traj} trajectories ended with a non-finite state (rows "
                          f"{np.nonzero(~finite)[0][:10].tolist()}{' ...' if n_bad > 10 else ''}); see "
                          "BatchResult.finite", RuntimeWarning, stacklevel=2)
        ctrl = cl.controller
        info = dict(
            backend="simd", model=cl.name, controller=ctrl.kind, switch=ctrl.switch, rho=ctrl.rho, integrator="rk4",
            t_final=float(t_final), dt=float(dt), n_steps=n_steps, n_traj=n_traj, threads=threads,
            block=block, build=kern.build, flags=list(kern.flags), openmp=kern.openmp, compiler=kern.library.compiler,
            precision=self.precision, vector_width=kern.vector.width, vector_isa=kern.vector.isa,
            vector_source=kern.vector.source,
            library=str(kern.library.path), vector_math=kern.vector_math, notes=list(kern.notes),
            varying=list(src.varying), shared=list(src.shared), varying_model=list(src.varying_model), tied=src.tied,
            generator=f"simd {_generator_version(src)}", digest=src.digest,
            gains="compiled in" if pg is None else {"shared": list(src.shared_gains),
                                                    "per trajectory": list(src.varying_gains)},
            settle_tol=settle_tol_json(tol), settle_dwell=dwell,
            n_nonfinite=n_bad, wall_s=wall,
            params={nm: (float(row_p[i]) if nm not in vp else "per trajectory") for i, nm in enumerate(names)},
            model_params={nm: (float(row_m[i]) if nm not in vm else "per trajectory") for i, nm in enumerate(names)},
        )
        xc = {b.name: np.array(final[:, lay.slice(b.name)], dtype=np.float64) for b in ctrl.state_blocks()}
        measures = self._measures(marr, final, pp, pm, n_traj, n_steps, float(dt), float(t_final), pg) \
            if measure else {}
        info["metrics"] = bool(measure)
        res = BatchResult(x0=x0.copy(), x_final=np.array(final[:, xs], dtype=np.float64), xc_final=xc,
                          finite=finite, info=info, metrics=measures, **verdicts)
        if hist_idx.size:
            res.history.update(self._history_out(hist, h_order, hist_idx, h_every, n_rec, float(dt), pp, pm, pg))
        res.info["wall_total_s"] = time.perf_counter() - t_wall0
        return res

    @staticmethod
    def _history(history, n_traj, n_steps):
        if history is None:
            return np.zeros(0, dtype=np.int64), 1, None
        if not isinstance(history, dict):
            raise ParameterError(f"history must be a dict {{'index': [...], 'every': k}}, got "
                                 f"{type(history).__name__}")
        unknown = sorted(set(history) - {"index", "every"})
        if unknown:
            raise ParameterError(f"history got unknown key(s) {unknown}; allowed: ['every', 'index']")
        idx = np.atleast_1d(np.asarray(history.get("index", []), dtype=np.int64))
        every = history.get("every", 1)
        if isinstance(every, bool) or int(every) != every or every < 1:
            raise ParameterError(f"history['every'] must be an integer >= 1, got {every!r}")
        if idx.ndim != 1 or np.any(idx < 0) or np.any(idx >= n_traj) or np.unique(idx).size != idx.size:
            raise ParameterError(f"history['index'] must be distinct trajectory indices in [0, {n_traj}), got "
                                 f"{idx.tolist()}")
        order = np.argsort(idx, kind="stable")
        return np.ascontiguousarray(idx[order]), int(every), order

    @staticmethod
    def _rows(P: np.ndarray, rows) -> np.ndarray:
        """Rows ``rows`` of parameters given as one shared row or one row per trajectory."""
        return np.tile(P, (len(rows), 1)) if P.ndim == 1 else P[rows]

    def _history_out(self, hist, order, idx_sorted, every, n_rec, dt, pp, pm, pg=None) -> dict:
        cl = self.cl
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        xa = hist[inv].astype(np.float64)                # back to the caller's order
        t = np.arange(n_rec) * every * dt
        m = xa.shape[0]
        import casadi as ca

        out = self._output_for(pg).map(m * n_rec)
        rows = idx_sorted[inv]
        extra = [] if pg is None else [ca.DM(np.repeat(self._rows(pg, rows), n_rec, axis=0).T)]
        u, s = out(ca.DM(np.tile(t, m)).T, ca.DM(xa.reshape(-1, cl.nxa).T),
                   ca.DM(np.repeat(self._rows(pp, rows), n_rec, axis=0).T),
                   ca.DM(np.repeat(self._rows(pm, rows), n_rec, axis=0).T), *extra)
        lay = cl.layout
        blocks = {b.name: xa[..., lay.slice(b.name)] for b in cl.controller.state_blocks()}
        return dict(t=t, index=rows, x=xa[..., lay.slice("x")], **blocks,
                    s=np.asarray(s).T.reshape(m, n_rec, cl.n), u=np.asarray(u).T.reshape(m, n_rec, cl.n))
