"""Running a study: chunk by chunk in this process, or on a ``dask.distributed`` cluster.

Both runners compute the same tasks (:meth:`Study.tasks`) and put the results
in the same order, so a study gives the same numbers, bit for bit, on one
thread, on every core, and on a cluster. On a cluster each worker builds or
loads the compiled kernel itself (cached by hash), and a worker that dies
holding a chunk costs nothing but time: the scheduler runs the chunk again
elsewhere, from the same seed. Dask is imported only when a scheduler is given.
"""

from __future__ import annotations

import time

import numpy as np

from aftc_sym import AftcError

from .._progress import progress_bar
from ._sampled import SAMPLED_QUANTITIES
from ._study import Study, run_task

__all__ = ["run_study", "assemble", "ClusterLost"]


class ClusterLost(AftcError, RuntimeError):
    """The Dask scheduler (or the connection to it) went away while a study ran on it."""


def assemble(study: Study, results: list) -> dict:
    """Per-trajectory arrays of every (controller, scale), from the task results in any order.

    Returns ``{"<quantity>": (C, S, N[, k])}`` (controllers, scales, trajectories): settle time, finite,
    late, marginal, energy, chatter, u_max, nonfinite_at, x_final and b_hat_final (NaN columns for a controller with fewer
    estimates than the most); in the sampled mode also chatter_index and refused.
    """
    ci = {c: i for i, c in enumerate(study.controllers)}
    si = {s: i for i, s in enumerate(study.disturbance_scales)}
    C, S, N = len(ci), len(si), study.n
    # the estimates: as many columns as the controller with the most; NaN for a controller with fewer (none)
    nb = max((np.asarray(r["b_hat_final"]).shape[1] for r in results), default=0)
    out = {"b_hat_final": np.full((C, S, N, nb), np.nan)}
    for r in results:
        rows = study.chunk_rows(r["chunk"])
        i, j = ci[r["controller"]], si[r["scale"]]
        for key in ("settle_time", "finite", "late", "marginal", "energy", "chatter", "u_max", "nonfinite_at",
                    "x_final", *(k for k in SAMPLED_QUANTITIES if k in r)):
            v = np.asarray(r[key])
            if key not in out:
                out[key] = np.full((C, S, N) + v.shape[1:], np.nan if v.dtype.kind == "f" else False, dtype=v.dtype)
            out[key][i, j, rows] = v
        b = np.asarray(r["b_hat_final"])
        out["b_hat_final"][i, j, rows, :b.shape[1]] = b
    return out


def _draws(study: Study, cl) -> tuple:
    x0, spread = [], {k: [] for k in sorted(study.param_spread)}
    for c in range(study.n_chunks):
        xc, sc = study.draws(c, cl)
        x0.append(xc)
        for k, v in sc.items():
            spread[k].append(v)
    return np.vstack(x0), {k: np.concatenate(v) for k, v in spread.items()}


def on_cluster(fn, tasks, *, scheduler, dask_client, on_result, what: str) -> str:
    """``fn`` over ``tasks`` on a ``dask.distributed`` cluster, ``on_result(r)`` for each result as it arrives
    (in any order); returns the scheduler's address.

    ``scheduler`` is an address, or ``dask_client`` a connected ``Client`` (kept open). A scheduler that goes
    away is :class:`ClusterLost`, one line that names ``what`` to run again.
    """
    from concurrent.futures import CancelledError

    from distributed import Client, as_completed
    from distributed.comm import CommClosedError

    client = dask_client if dask_client is not None else Client(scheduler)
    address = scheduler or client.scheduler.address
    done = 0
    t0 = time.perf_counter()
    try:
        # pure=False: a chunk is run again (not taken from a dead worker's memory) when its worker dies;
        # retries only for errors raised by the task itself, the scheduler reschedules lost ones
        for fut in as_completed(client.map(fn, tasks, pure=False, retries=2)):
            on_result(fut.result())
            done += 1
    except (CancelledError, CommClosedError) as exc:
        # a dead scheduler cancels every future (FutureCancelledError): not a bug of the study
        raise ClusterLost(f"the Dask scheduler at {address} went away after {time.perf_counter() - t0:.1f} s "
                          f"({type(exc).__name__}: {str(exc).splitlines()[0][:160] if str(exc) else 'no reason'}"
                          f"); {done} of {len(tasks)} chunks were done, nothing was written; run {what} "
                          "again") from None
    finally:
        if dask_client is None:
            client.close()
    return address


def run_study(study: Study, *, threads: int | None = None, scheduler: str | None = None, progress: bool = True,
              dask_client=None) -> tuple:
    """Run every task; returns ``(assembled arrays, x0, spread values, info)``.

    ``scheduler`` is the address of a ``dask.distributed`` scheduler (or
    ``dask_client`` a connected ``Client``); without either, the chunks run
    here one after the other, each on ``threads`` OpenMP threads.
    """
    cl = study.check()
    tasks = study.tasks()
    total = sum(t.rows for t in tasks)
    bar = progress_bar(total, enabled=progress, desc="montecarlo", unit="traj")
    t0 = time.perf_counter()
    results = []
    kernel_s = 0.0
    try:
        if scheduler is None and dask_client is None:
            for t in tasks:
                r = run_task(t, threads=threads)
                kernel_s += r["wall_s"]
                results.append(r)
                bar.update(t.rows)
            where = "local"
        else:
            def collect(r):
                nonlocal kernel_s
                kernel_s += r["wall_s"]
                results.append(r)
                bar.update(study.chunk_rows(r["chunk"]).stop - study.chunk_rows(r["chunk"]).start)

            address = on_cluster(run_task, tasks, scheduler=scheduler, dask_client=dask_client, on_result=collect,
                                 what="the study")
            where = f"dask {address}"
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    data = assemble(study, results)
    x0, spread = _draws(study, cl)
    info = {"wall_s": wall, "kernel_s": kernel_s, "tasks": len(tasks), "runner": where, "trajectories": total,
            "settle_tol": results[0]["settle_tol"] if results else None}
    return data, x0, spread, info
