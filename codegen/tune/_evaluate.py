"""Evaluating candidate gain sets: montecarlo's per-entry statistics of each, on the same trajectories.

An evaluator is a callable ``evaluate([{gain: value}, ...]) -> [statistics, ...]``
(one dict of :func:`codegen.montecarlo.statistics`' per-entry statistics per
candidate). Every candidate runs on the study's initial states, parameter
draws and disturbance scale (common random numbers), so that candidates
differ only by their gains.

:class:`StudyEvaluator` runs one :class:`~codegen.montecarlo.Study` per
candidate with the candidate's gains as the controller's options: exact, the
same path as ``aftc montecarlo --gain``, and each gain set compiles (or finds
in the cache) a kernel of its own.
"""

from __future__ import annotations

import dataclasses
import logging
from contextlib import contextmanager

__all__ = ["StudyEvaluator", "quiet_dask_logs"]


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
