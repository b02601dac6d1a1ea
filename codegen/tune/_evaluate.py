"""Evaluating candidate gain sets: montecarlo's per-entry statistics of each, on the same trajectories.

An evaluator is a callable ``evaluate([{gain: value}, ...]) -> [statistics, ...]``
(one dict of :func:`codegen.montecarlo.statistics`' per-entry statistics per
candidate). Every candidate runs on the study's initial states, parameter
draws and disturbance scale (common random numbers), so that candidates
differ only by their gains.

:class:`CandidateEvaluator` runs a whole population in one
:func:`codegen.montecarlo.run_candidates` call: the candidates stacked along
the trajectory axis of one kernel that reads the gains at run time, one
kernel call per chunk whatever the population. The search uses it.

:class:`StudyEvaluator` runs one :class:`~codegen.montecarlo.Study` per
candidate with the candidate's gains as the controller's options, compiled
into the kernel: the path of ``aftc montecarlo --gain``, so that its numbers
are the ones a replay of the result through ``aftc montecarlo`` prints, bit
for bit. The held-out runs of the baseline and the best use it. The two
agree to rounding: the settle times exactly, energies, chattering and the
estimates to about 1e-15 relative (the compiler folds constant gains
differently from gains read at run time).
"""

from __future__ import annotations

import dataclasses
import logging
from contextlib import contextmanager

__all__ = ["CandidateEvaluator", "StudyEvaluator", "quiet_dask_logs"]


@contextmanager
def quiet_dask_logs(enabled: bool):
    """Silence ``distributed``'s loggers while a cluster is used (a lost scheduler is one line, ClusterLost;
    the client's reconnect attempts would each log a traceback), as ``aftc montecarlo`` does."""
    levels = {}
    if enabled:
        import distributed  # noqa: F401  (its loggers exist, with their configured levels, once it is imported)

        for name in ["distributed", *(n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]:
            levels[name] = logging.getLogger(name).level
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)


class StudyEvaluator:
    """``evaluate(candidates)``: one study of ``study``'s single controller per candidate.

    Parameters
    ----------
    study : Study
        One controller, one disturbance scale; its ``gains`` are the options held fixed.
    space : SearchSpace
        Turns a candidate ``{gain: value}`` into the controller's options.
    ctrl : Controller
        The controller as the model builds it (its options are the baseline).
    threads : int, optional
        OpenMP threads per chunk here.
    client : distributed.Client, optional
        Run the chunks on this cluster instead.
    """

    def __init__(self, study, space, ctrl, *, threads=None, client=None):
        if len(study.controllers) != 1 or len(study.disturbance_scales) != 1:
            raise ValueError("a tuning study has one controller and one disturbance scale")
        self.study, self.space, self.ctrl = study, space, ctrl
        self.threads, self.client = threads, client
        self.controller = study.controllers[0]
        self.kind = "one study per candidate"

    def options(self, values: dict) -> dict:
        """The controller's options of one candidate: the fixed ones, then the candidate's."""
        return {**self.study.gains.get(self.controller, {}), **self.space.options(values, self.ctrl)}

    def __call__(self, candidates: list) -> list:
        from ..montecarlo import run_study, statistics

        out = []
        scale = f"{self.study.disturbance_scales[0]:g}"
        for values in candidates:
            opts = self.options(values)
            st = dataclasses.replace(self.study, gains={self.controller: opts} if opts else {})
            data, _, _, _ = run_study(st, threads=self.threads, progress=False, dask_client=self.client)
            out.append(statistics(st, data)[self.controller][scale])
        return out


class CandidateEvaluator:
    """``evaluate(candidates)``: the whole population in one :func:`~codegen.montecarlo.run_candidates` call.

    Parameters
    ----------
    study : Study
        One controller, one disturbance scale; its ``gains`` are the options held fixed.
    threads : int, optional
        OpenMP threads per chunk here.
    client : distributed.Client, optional
        Run the chunks on this cluster instead.
    """

    def __init__(self, study, *, threads=None, client=None):
        if len(study.controllers) != 1 or len(study.disturbance_scales) != 1:
            raise ValueError("a tuning study has one controller and one disturbance scale")
        self.study, self.threads, self.client = study, threads, client
        self.controller = study.controllers[0]
        self.kind = "run_candidates, a population per kernel call"

    def groups(self, m: int) -> int:
        """How many groups a population of ``m`` is cut into: one here; on a cluster one per worker thread (at
        most ``m``), since ``run_candidates`` sends a chunk with all its candidates as one task, and a study of
        one chunk would otherwise keep one worker busy."""
        if self.client is None:
            return 1
        workers = self.client.scheduler_info().get("workers", {})
        threads = sum(int(w.get("nthreads", 1)) for w in workers.values()) or 1
        return max(1, min(m, threads))

    def __call__(self, candidates: list) -> list:
        from ..montecarlo import run_candidates

        cands = [dict(c) for c in candidates]
        k = self.groups(len(cands))
        if k == 1:
            out = run_candidates(self.study, self.controller, cands, threads=self.threads, progress=False,
                                 dask_client=self.client)
        else:
            from concurrent.futures import ThreadPoolExecutor

            # contiguous groups, their results put back in order; every trajectory of the kernel is computed
            # alone (one lane), so how the candidates are grouped changes no number
            bounds = [round(i * len(cands) / k) for i in range(k + 1)]
            parts = [cands[a:b] for a, b in zip(bounds, bounds[1:]) if b > a]
            with ThreadPoolExecutor(len(parts)) as pool:
                done = list(pool.map(lambda part: run_candidates(self.study, self.controller, part, progress=False,
                                                                 dask_client=self.client), parts))
            out = [r for part in done for r in part]
        # the statistics of the study's one scale, as montecarlo.json has them per entry
        return [{k_: v for k_, v in r.items() if k_ not in ("gains", "scales")} for r in out]
