"""A Monte Carlo study as plain data: what is drawn, in which chunks, and what each chunk computes.

A study runs every controller at every disturbance scale from the same
initial states and the same drawn plant parameters (common random numbers:
the controllers differ only by the law). The trajectories are cut into
chunks of a fixed size; chunk ``c`` draws its initial states and parameters
from its own seed ``(seed, c)``, so that the result depends on the seed and
the chunk size only, never on how the chunks are scheduled (one thread, all
cores, or the workers of a Dask cluster).

Everything here pickles: a :class:`Task` is what a Dask worker receives, and
:func:`run_task` is what it runs (the compiled kernel is built or loaded in
the worker's own process, cached by hash).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from aftc_sym import CONTROLLERS, ModelSpec, ParameterError, replace_controller
from aftc_sym.simulation._metrics import SINGULAR_U, check_dwell, check_settle_tol, settle_tol_json
from aftc_sym.controllers._implicit import require_sample_period
from aftc_sym.simulation._simulate import check_memory, step_count

from ._sampled import SampledMode, run_sampled_task, sampled_controller

__all__ = ["Study", "Task", "run_task", "PRECISIONS"]

PRECISIONS = ("double", "single")


def _check_positive(name, v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number > 0, got {v!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ParameterError(f"{name} must be a finite number > 0, got {v!r}")
    return v


@dataclass(frozen=True)
class Study:
    """What a Monte Carlo study runs.

    Parameters
    ----------
    spec : ModelSpec
        The model (plant, its truth and the controllers' model, the AFTC options).
    controllers : tuple of str
        Names of :data:`aftc_sym.CONTROLLERS`.
    n : int
        Trajectories per controller and disturbance scale.
    box : tuple of (lo, hi), optional
        Initial states uniform over this box, one pair per state (default: the plant's box).
    x0 : (n, 2n) array, optional
        Initial states given (from a file) instead of a box.
    seed : int
        Seed of every draw.
    disturbance_scales : tuple of float
        The plant's disturbance ``D`` is multiplied by each, one study each (>= 0).
    param_spread : dict
        ``{name: rel}``: the plant parameter ``name`` drawn per trajectory
        uniformly in ``nominal * (1 +- rel)``; the controllers keep ``p_model``.
    t_final : float
    dt : float, optional
        The RK4 step (default 1e-3); in the sampled mode the plant's step,
        ``ts / substeps`` (the default there; another value is refused).
    settle_tol : float or (float, float), optional
        The settle tolerance on ``||x||`` or on ``||x1||`` and ``||x2||``
        (default: the plant's, else :data:`aftc_sym.SETTLE_TOL`).
    dwell : float, optional
        Minimum time below it of a settled trajectory (default:
        :func:`aftc_sym.default_dwell` of ``t_final``).
    precision : {"double", "single"}
    chunk : int
        Trajectories per chunk (a multiple of 16, the kernel's block).
    gains : dict
        ``{controller: {option: value}}`` on top of each controller's defaults
        (``{"aftc_fixed": {"bounds": (0.1, 0.2)}}``, needed on a plant without ``d_bound``); a tunable gain
        may be named on its own (``{"aftc": {"kappa0": 2.0, "b_hat0_1": 0.1}}``), as
        :func:`~codegen.montecarlo.run_candidates` names them.
    sampled : SampledMode, optional
        Run every trajectory in the generated firmware loop at this sample
        period (:mod:`codegen.montecarlo._sampled`) instead of the SIMD kernel;
        ``dt`` is then the plant's step, ``ts / substeps``. The only mode of
        ``switch="implicit"``.
    """

    spec: ModelSpec
    controllers: tuple
    n: int
    box: tuple | None = None
    x0: np.ndarray | None = field(default=None, compare=False)
    seed: int = 0
    disturbance_scales: tuple = (1.0,)
    param_spread: dict = field(default_factory=dict)
    t_final: float = 10.0
    dt: float | None = None
    precision: str = "double"
    chunk: int = 4096
    gains: dict = field(default_factory=dict)
    settle_tol: tuple | None = None
    dwell: float | None = None
    sampled: SampledMode | None = None

    def __post_init__(self):
        if not isinstance(self.spec, ModelSpec):
            raise ParameterError(f"spec must be a ModelSpec, got {type(self.spec).__name__}")
        ctrls = tuple(self.controllers)
        if not ctrls:
            raise ParameterError("controllers must name at least one controller")
        for c in ctrls:
            if c not in CONTROLLERS:
                raise ParameterError(f"unknown controller {c!r}; known: {', '.join(CONTROLLERS)}")
        if len(set(ctrls)) != len(ctrls):
            raise ParameterError(f"controllers must not repeat a name, got {list(ctrls)}")
        object.__setattr__(self, "controllers", ctrls)
        gains = {k: dict(v) for k, v in dict(self.gains or {}).items() if v}
        for c in gains:
            if c not in ctrls:
                raise ParameterError(f"gains for {c!r}, which is not among the controllers {list(ctrls)}")
        object.__setattr__(self, "gains", gains)
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ParameterError(f"n must be an integer >= 1, got {self.n!r}")
        object.__setattr__(self, "n", int(self.n))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")
        scales = tuple(float(s) for s in self.disturbance_scales)
        if not scales or not all(np.isfinite(s) and s >= 0 for s in scales):
            raise ParameterError(f"disturbance scales must be finite numbers >= 0, got {list(self.disturbance_scales)}")
        if len(set(scales)) != len(scales):
            raise ParameterError(f"disturbance scales must not repeat, got {list(scales)}")
        object.__setattr__(self, "disturbance_scales", scales)
        for k, rel in dict(self.param_spread).items():
            if not (isinstance(rel, (int, float, np.floating)) and np.isfinite(rel) and 0 <= rel < 1):
                raise ParameterError(f"param spread {k}={rel!r}: the relative spread must be in [0, 1)")
        object.__setattr__(self, "param_spread", {k: float(v) for k, v in dict(self.param_spread).items()})
        object.__setattr__(self, "t_final", _check_positive("t_final", self.t_final))
        if self.sampled is not None and not isinstance(self.sampled, SampledMode):
            raise ParameterError(f"sampled must be a SampledMode, got {type(self.sampled).__name__}")
        if self.sampled is None:
            dt = 1e-3 if self.dt is None else self.dt
        else:
            dt = self.sampled.ts / self.sampled.substeps
            if self.dt is not None and not abs(_check_positive("dt", self.dt) - dt) <= 1e-12 * dt:
                raise ParameterError(f"dt must be ts / substeps = {dt:g} s in the sampled mode (the plant's step), "
                                     f"got {self.dt!r}; leave it out")
        object.__setattr__(self, "dt", _check_positive("dt", dt))
        if self.settle_tol is not None:
            object.__setattr__(self, "settle_tol", check_settle_tol(self.settle_tol))
        object.__setattr__(self, "dwell", check_dwell(self.dwell, self.t_final))
        if self.precision not in PRECISIONS:
            raise ParameterError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if isinstance(self.chunk, bool) or not isinstance(self.chunk, (int, np.integer)) or self.chunk < 16 \
                or self.chunk % 16:
            raise ParameterError(f"chunk must be a multiple of 16 (the kernel's block), got {self.chunk!r}")
        if self.x0 is not None:
            x0 = np.asarray(self.x0, dtype=float)
            if x0.shape[0] != self.n:
                raise ParameterError(f"x0 has {x0.shape[0]} rows but n = {self.n}")
            object.__setattr__(self, "x0", x0)

    # -- the model, checked once in the parent ------------------------------------------
    def check(self):
        """Build the model and every controller once (errors before any run); returns the base closed loop."""
        cl = self.spec.build()
        names = cl.param_names
        for k in self.param_spread:
            if k not in names:
                raise ParameterError(f"--param-spread {k}: unknown parameter of plant {cl.plant.name!r}; known: "
                                     f"{list(names)}")
        m = cl.nx
        if self.x0 is not None:
            if self.x0.ndim != 2 or self.x0.shape[1] != m:
                raise ParameterError(f"x0 must have shape ({self.n}, {m}), got {self.x0.shape}")
            if not np.all(np.isfinite(self.x0)):
                raise ParameterError("x0 must be finite")
        else:
            box = self.state_box(cl)
            if len(box) != m:
                raise ParameterError(f"box must have {m} (lo, hi) pairs, one per state, got {len(box)}")
        if self.sampled is None:
            if getattr(cl.controller, "switch", None) == "implicit":
                require_sample_period(None, "a Monte Carlo study with switch='implicit'")
            for c in self.controllers:
                replace_controller(cl, c, options=self.gains.get(c))
            step_count(self.t_final, self.dt)
        else:
            for c in self.controllers:
                sampled_controller(cl, c, self.gains.get(c))
            step_count(self.t_final, self.sampled.ts, dt_name="ts")
            self.sampled.noise_for(m)
        n_traj = self.n * len(self.controllers) * len(self.disturbance_scales)
        # per trajectory: its draws, metrics, final state and estimates, held by the chunk results, the
        # assembled arrays and the written npz (about three copies)
        per = 3 * 8 * (2 * m + len(self.param_spread) + 8 + 2 * cl.n)
        check_memory(n_traj * per, f"a study of {n_traj:,} trajectories ({len(self.controllers)} controllers x "
                                   f"{len(self.disturbance_scales)} disturbance scales x {self.n:,})",
                     "run fewer with --n, or split the study by --seed")
        return cl

    def state_box(self, cl) -> tuple:
        return tuple(self.box) if self.box is not None else tuple(cl.plant.box)

    # -- chunks and draws -------------------------------------------------------------
    @property
    def n_chunks(self) -> int:
        return -(-self.n // self.chunk)

    def chunk_rows(self, c: int) -> slice:
        return slice(c * self.chunk, min(self.n, (c + 1) * self.chunk))

    def draws(self, c: int, cl) -> tuple:
        """``(x0, spread values)`` of chunk ``c``: from the seed ``(seed, c)`` alone.

        ``spread values`` is ``{name: (rows,) array}`` of the drawn plant
        parameters (nominal: the model's ``p_plant``).
        """
        rows = self.chunk_rows(c)
        k = rows.stop - rows.start
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, c]))
        if self.x0 is not None:
            x0 = self.x0[rows]
        else:
            box = np.asarray(self.state_box(cl), dtype=float)
            x0 = rng.uniform(box[:, 0], box[:, 1], size=(k, box.shape[0]))
        nominal = dict(zip(cl.param_names, cl.p_plant.tolist()))
        spread = {}
        for name in sorted(self.param_spread):      # sorted: the draws do not depend on the option order
            rel = self.param_spread[name]
            spread[name] = nominal[name] * (1.0 + rng.uniform(-rel, rel, size=k))
        return x0, spread

    def tasks(self) -> list:
        """Every (controller, disturbance scale, chunk), in the order of the results."""
        return [Task(self, ctrl, scale, c) for ctrl in self.controllers for scale in self.disturbance_scales
                for c in range(self.n_chunks)]

    def settings(self) -> dict:
        return {"model": self.spec.to_json(), "controllers": list(self.controllers), "n": self.n,
                "box": None if self.box is None else [list(b) for b in self.box],
                "x0_from_file": self.x0 is not None, "seed": self.seed,
                "disturbance_scales": list(self.disturbance_scales), "param_spread": dict(self.param_spread),
                "t_final": self.t_final, "dt": self.dt, "precision": self.precision, "chunk": self.chunk,
                "singular_u": SINGULAR_U, **({"gains": self.gains} if self.gains else {}),
                "settle_tol": None if self.settle_tol is None else settle_tol_json(self.settle_tol),
                "settle_dwell": self.dwell,
                "sampled": None if self.sampled is None else self.sampled.to_json(self.spec.build().controller)}


@dataclass(frozen=True)
class Task:
    """One chunk of one controller at one disturbance scale."""

    study: Study
    controller: str
    scale: float
    chunk: int

    @property
    def rows(self) -> int:
        r = self.study.chunk_rows(self.chunk)
        return r.stop - r.start


_KERNELS: dict = {}


def _kernel(study: Study, controller: str):
    """The compiled batch of ``controller`` for this study, built once per process (and cached on disk by hash)."""
    from codegen.simd import SimdBatch

    import json

    gains = study.gains.get(controller)
    key = (json.dumps(study.spec.to_json(), sort_keys=True), controller, json.dumps(gains, sort_keys=True,
                                                                                   default=str),
           tuple(sorted(study.param_spread)), study.precision)
    if key not in _KERNELS:
        base = study.spec.build()
        cl = replace_controller(base, controller, options=gains).with_disturbance_scale()
        varying = tuple(sorted(study.param_spread)) + ("d_scale",)
        _KERNELS[key] = (cl, SimdBatch(cl, varying=varying, tie=False, precision=study.precision, metrics=True))
    return _KERNELS[key]


def run_task(task: Task, *, threads: int | None = None) -> dict:
    """Run one chunk in the compiled SIMD batch (in the firmware loop in the sampled mode); per-trajectory
    results as arrays (no trajectories kept)."""
    study = task.study
    if study.sampled is not None:
        return run_sampled_task(task, threads=threads)
    cl, kernel = _kernel(study, task.controller)
    x0, spread = study.draws(task.chunk, cl)
    params = {**spread, "d_scale": np.full(x0.shape[0], task.scale)}
    with warnings.catch_warnings():
        # diverged trajectories are counted in the statistics, not warned about chunk by chunk
        warnings.simplefilter("ignore", RuntimeWarning)
        res = kernel.batch(x0, t_final=study.t_final, dt=study.dt, params=params, model_params=cl.p_model,
                           threads=threads, progress=False, metrics=True, settle_tol=study.settle_tol,
                           dwell=study.dwell)
    b_hat = res.b_hat_final
    return {
        "controller": task.controller, "scale": task.scale, "chunk": task.chunk,
        "settle_time": res.settle_time, "finite": res.finite, "late": res.late, "marginal": res.marginal,
        "settle_tol": res.info["settle_tol"], "x_final": res.x_final, "b_hat_final": b_hat,
        "energy": res.metrics["energy"], "chatter": res.metrics["chatter"], "u_max": res.metrics["u_max"],
        "nonfinite_at": res.metrics["nonfinite_at"], "wall_s": res.info["wall_s"],
    }
