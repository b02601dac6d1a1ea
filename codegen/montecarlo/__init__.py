"""Robustness studies on the compiled batch: ``aftc montecarlo``.

Every controller of :data:`aftc_sym.CONTROLLERS` at every disturbance scale,
from initial states over a box and plant parameters drawn around the nominal
ones, in the SIMD kernel with per-trajectory metrics computed on the way
(no trajectory is stored), chunk by chunk here or on a ``dask.distributed``
cluster, with the same result either way. With ``sampled=SampledMode(ts)``
every trajectory runs in the generated firmware loop at sample period ``ts``
instead, measured on the way as well.
"""

from ._candidates import replay_options, run_candidates
from ._report import FILES, format_statistics, statistics, write_results
from ._run import assemble, run_study
from ._sampled import SampledMode
from ._study import PRECISIONS, Study, Task, run_task

__all__ = ["FILES", "PRECISIONS", "SampledMode", "Study", "Task", "assemble", "format_statistics", "replay_options",
           "run_candidates", "run_study", "run_task", "statistics", "write_results"]
