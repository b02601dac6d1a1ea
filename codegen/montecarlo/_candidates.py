"""Candidate gain sets of one controller on one study: common random numbers, candidates stacked per kernel call.

:func:`run_candidates` evaluates ``m`` gain sets of a controller on the
initial states and plant-parameter draws of a :class:`Study` (its seed and
chunking: chunk ``c`` draws from ``(seed, c)`` exactly as ``run_study`` does),
so that the candidates differ by their gains alone. Within a chunk the
candidates and the disturbance scales are stacked along the trajectory axis
-- ``m x scales x rows`` trajectories, the gains and the disturbance scale
per trajectory -- and run in one call of the SIMD kernel that reads the gains
at run time (:meth:`codegen.SimdBatch.batch`, ``gains=``): one kernel call
per chunk, whatever ``m``. The chunks run
here or on a ``dask.distributed`` cluster, with the same numbers either way.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from aftc_sym import CONTROLLERS, ParameterError, replace_controller

from .._progress import progress_bar
from ._study import Study, _kernel

__all__ = ["run_candidates", "CandidateTask", "run_candidate_task", "replay_options"]


@dataclass(frozen=True)
class CandidateTask:
    """One chunk of a study at every disturbance scale, for every candidate gain set (what a Dask worker runs)."""

    study: Study
    controller: str
    gains: np.ndarray          # (m, n_gains) over the controller's tunable gains
    chunk: int

    @property
    def rows(self) -> int:
        r = self.study.chunk_rows(self.chunk)
        return (r.stop - r.start) * self.gains.shape[0] * len(self.study.disturbance_scales)


def run_candidate_task(task: CandidateTask, *, threads: int | None = None) -> dict:
    """Run one chunk for all candidates and scales in one kernel call; per-trajectory arrays of shape
    ``(m, scales, rows, ...)``."""
    study = task.study
    cl, kernel = _kernel(study, task.controller)
    x0, spread = study.draws(task.chunk, cl)
    m, S, k = task.gains.shape[0], len(study.disturbance_scales), x0.shape[0]
    # trajectory (i*S + j)*k + r: candidate i, scale j, row r of the chunk's draws (the same for all)
    params = {name: np.tile(v, m * S) for name, v in spread.items()}
    params["d_scale"] = np.tile(np.repeat(np.asarray(study.disturbance_scales, dtype=float), k), m)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # diverged trajectories are counted, not warned about
        res = kernel.batch(np.tile(x0, (m * S, 1)), t_final=study.t_final, dt=study.dt, params=params,
                           model_params=cl.p_model, threads=threads, progress=False, metrics=True,
                           settle_tol=study.settle_tol, dwell=study.dwell,
                           gains=np.repeat(task.gains, S * k, axis=0))

    def per(v):
        v = np.asarray(v)
        return v.reshape((m, S, k) + v.shape[1:])

    return {"chunk": task.chunk, "settle_tol": res.info["settle_tol"],
            "settle_time": per(res.settle_time), "finite": per(res.finite), "late": per(res.late),
            "marginal": per(res.marginal), "x_final": per(res.x_final), "b_hat_final": per(res.b_hat_final),
            "energy": per(res.metrics["energy"]), "chatter": per(res.metrics["chatter"]),
            "u_max": per(res.metrics["u_max"]), "nonfinite_at": per(res.metrics["nonfinite_at"]),
            "wall_s": res.info["wall_s"]}


def _candidate_rows(ctrl, candidates) -> np.ndarray:
    """``(m, n_gains)`` over ``ctrl``'s tunable gains from an array or a list of dicts, checked."""
    from .._gains import gain_rows

    names = ctrl.tunable_names()
    if isinstance(candidates, dict):
        raise ParameterError("candidates must be an (m, n_gains) array or a list of dicts (one per candidate), got "
                             "one dict; wrap it in a list")
    if isinstance(candidates, (list, tuple)) and candidates and all(isinstance(c, dict) for c in candidates):
        rows = [gain_rows(ctrl, c, 1)[0] for c in candidates]
        return np.vstack([np.atleast_2d(r)[0] for r in rows])
    try:
        G = np.array(candidates, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"candidates must be an (m, {len(names)}) array over {list(names)} or a list of dicts, "
                             f"got {type(candidates).__name__}") from None
    if G.ndim != 2 or G.shape[1] != len(names) or G.shape[0] < 1:
        raise ParameterError(f"candidates must have shape (m, {len(names)}) with m >= 1 (columns "
                             f"{', '.join(names)}), got shape {G.shape}")
    gain_rows(ctrl, G, G.shape[0])       # every value against its gain's bound
    return G


def run_candidates(study: Study, controller: str, candidates, *, scheduler: str | None = None,
                   threads: int | None = None, progress: bool = True, dask_client=None) -> list:
    """Evaluate candidate gain sets of ``controller`` on ``study``'s initial states and draws.

    Parameters
    ----------
    study : Study
        The study (model, box or ``x0``, seed, chunking, disturbance scales,
        parameter spread, horizon, settle tolerance); ``study.gains`` of
        ``controller`` are the base the candidates' gains replace.
    controller : str
        One of :data:`aftc_sym.CONTROLLERS` (it need not be among ``study.controllers``).
    candidates : (m, n_gains) array or list of dict
        Rows over the controller's tunable gains
        (:meth:`aftc_sym.Controller.tunable_names` as built for the study's
        model, e.g. ``k1, k2, k3, k4, eta, kappa0, kappa1, b_hat0_0, b_hat0_1``
        for the paper's law), or one dict per candidate naming some of them
        (the others keep the controller's values).
    scheduler : str, optional
        Address of a ``dask.distributed`` scheduler (or ``dask_client`` a
        connected ``Client``): the chunks run there; default here.
    threads : int, optional
        OpenMP threads per chunk here.
    progress : bool
        A progress bar over the trajectories (candidates x study).

    Returns
    -------
    list of dict
        One per candidate, in order: ``gains`` (name -> value), the
        statistics ``montecarlo.json`` has per entry (``success_rate``,
        ``success_rate_1s_margin``, ``settle_median``, ``settle_p95``,
        ``energy_median``, ``chatter_median``, ``u_max_p95``,
        ``b_hat_final_max``, ``marginal_rate``, ``late_count``,
        ``singular_count``, ``diverged_count``, ``n``) for the study's first
        disturbance scale at the top level, and ``scales``: ``{"<scale>":
        statistics}`` for every scale.

    Examples
    --------
    >>> from aftc_sym import ModelSpec
    >>> from codegen.montecarlo import Study, run_candidates
    >>> study = Study(ModelSpec("hps"), ("aftc",), 32, seed=1, t_final=2.0, chunk=16)
    >>> out = run_candidates(study, "aftc", [{}, {"eta": 30.0}], progress=False)
    >>> [round(c["gains"]["eta"], 1) for c in out], sorted(out[0]["scales"])
    ([15.0, 30.0], ['1'])
    >>> 0.0 <= out[1]["success_rate"] <= 1.0
    True
    """
    from ._report import statistics

    if controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r}; known: {', '.join(CONTROLLERS)}")
    if getattr(study, "sampled", None) is not None:
        # the kernel that reads the gains at run time is the continuous-time loop; the firmware loop of the
        # sampled mode has its gains compiled in
        raise ParameterError(f"run_candidates runs the continuous-time SIMD kernel; study.sampled must be None, "
                             f"got {study.sampled!r}")
    base = study.check()
    opts = study.gains.get(controller)
    ctrl = replace_controller(base, controller, options=opts).controller
    G = _candidate_rows(ctrl, candidates)
    names = ctrl.tunable_names()
    m = G.shape[0]
    tasks = [CandidateTask(study, controller, G, c) for c in range(study.n_chunks)]
    bar = progress_bar(sum(t.rows for t in tasks), enabled=progress, desc=f"{controller} x {m} candidates",
                       unit="traj")
    results = []
    try:
        if scheduler is None and dask_client is None:
            for t in tasks:
                results.append(run_candidate_task(t, threads=threads))
                bar.update(t.rows)
        else:
            results = _on_cluster(tasks, scheduler, dask_client, bar)
    finally:
        bar.close()
    # the per-trajectory arrays of each candidate, in montecarlo's (controllers, scales, n) layout
    view = replace(study, controllers=(controller,), gains={controller: opts} if opts else {})
    S, N = len(study.disturbance_scales), study.n
    out = []
    for i in range(m):
        data = {}
        for r in results:
            rows = study.chunk_rows(r["chunk"])
            for key in ("settle_time", "finite", "late", "marginal", "energy", "chatter", "u_max", "nonfinite_at",
                        "x_final", "b_hat_final"):
                v = np.asarray(r[key][i])                  # (S, rows, ...)
                if key not in data:
                    data[key] = np.full((1, S, N) + v.shape[2:], np.nan if v.dtype.kind == "f" else False,
                                        dtype=v.dtype)
                data[key][0, :, rows] = v
        stats = statistics(view, data)[controller]
        first = stats[f"{study.disturbance_scales[0]:g}"]
        out.append({"gains": dict(zip(names, G[i].tolist())), **first, "scales": stats})
    return out


def replay_options(controller: str, gains: dict) -> list:
    """``aftc montecarlo`` options that set ``gains`` (a candidate's ``gains``) for ``controller``.

    Every value is written with ``repr``, so the command line reads back the same double.

    Examples
    --------
    >>> replay_options("aftc", {"k1": 5.5, "kappa0": 0.1 + 0.2})
    ['--gain', 'aftc.k1=5.5', '--gain', 'aftc.kappa0=0.30000000000000004']
    """
    if controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r}; known: {', '.join(CONTROLLERS)}")
    out = []
    for name, value in dict(gains).items():
        out += ["--gain", f"{controller}.{name}={float(value)!r}"]
    return out


def _on_cluster(tasks, scheduler, dask_client, bar) -> list:
    """The tasks on a Dask cluster (as ``run_study`` runs its chunks); results in any order."""
    from ._run import on_cluster

    results = []

    def collect(r):
        results.append(r)
        bar.update(next(t.rows for t in tasks if t.chunk == r["chunk"]))

    on_cluster(run_candidate_task, tasks, scheduler=scheduler, dask_client=dask_client, on_result=collect,
               what="the candidates")
    return results
