"""The result of a compiled batch simulation, shared by every batch back end."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# SETTLE_TOL (aftc_sym.simulation._metrics): ||x|| stays below it from the settle time to the end of the run
from aftc_sym import SETTLE_TOL, ParameterError
from aftc_sym.core._files import atomic_write
from aftc_sym.core._schema import check_schema, schema_meta

__all__ = ["BatchResult", "SETTLE_TOL", "SCHEMA"]

#: The kind of file :meth:`BatchResult.save` writes; its keys are listed in the README's "Result files".
SCHEMA = "aftc.batch"


@dataclass(eq=False)
class BatchResult:
    """Final values of many closed-loop trajectories.

    Attributes
    ----------
    x0 : (N, 2n) array
        Initial plant states.
    x_final : (N, 2n) array
    xc_final : dict of str to (N, k) arrays
        The controller's final state by block (AFTC: ``z``, ``b_hat``).
    settle_time : (N,) array
        First time after which ``||x|| < SETTLE_TOL`` holds to the end; NaN where
        it never settles within the horizon, or where the run diverged.
    finite : (N,) bool array
        False where the trajectory produced a non-finite value.
    info : dict
        Back end, t_final, dt, threads, flags, wall time and the rest.
    history : dict, optional
        Decimated histories for chosen trajectories, when asked for.
    metrics : dict of str to (N,) or (N, k) arrays, optional
        Per-trajectory measures a back end computed on the way (the
        sampled-data loop: ``band``, ``chatter``, ``refused``, ``u_final``).
    """

    x0: np.ndarray
    x_final: np.ndarray
    xc_final: dict
    settle_time: np.ndarray
    finite: np.ndarray
    info: dict = field(default_factory=dict)
    history: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    @property
    def n_traj(self) -> int:
        return self.x_final.shape[0]

    @property
    def b_hat_final(self) -> np.ndarray:
        """The final adaptive estimates, ``(N, nb)`` (``(N, 0)`` for a controller without)."""
        return self.xc_final.get("b_hat", np.zeros((self.n_traj, 0)))

    @property
    def settled(self) -> np.ndarray:
        """True where the trajectory is finite and settled within the horizon."""
        return self.finite & np.isfinite(self.settle_time)

    def ns_per_step(self) -> float:
        """Wall time per trajectory-step in nanoseconds (``info['wall_s']`` over N * steps)."""
        steps = int(round(self.info["t_final"] / self.info["dt"]))
        return 1e9 * self.info["wall_s"] / (self.n_traj * steps)

    def save(self, path) -> Path:
        """Write an ``.npz`` file, atomically: the arrays, ``options`` (the run's ``info`` as JSON) and
        ``meta`` (JSON: the schema ``aftc.batch`` and its version).

        Keys: ``x0``, ``x_final``, ``settle_time``, ``finite``, ``b_hat_final``,
        one ``xc_final_<block>`` per controller block, ``history_<name>`` and
        ``metric_<name>`` where the run recorded them.
        """
        path = Path(path)
        if path.suffix != ".npz":
            raise ParameterError(f"batch result file must end in .npz (lower case), got {path.name!r}")
        extra = {f"history_{k}": v for k, v in self.history.items()}
        extra.update({f"metric_{k}": v for k, v in self.metrics.items()})
        arrays = dict(x0=self.x0, x_final=self.x_final, settle_time=self.settle_time, finite=self.finite,
                      b_hat_final=self.b_hat_final, **{f"xc_final_{k}": v for k, v in self.xc_final.items()})
        options = json.dumps({**self.info, "blocks": list(self.xc_final)}, sort_keys=True, default=str)
        meta = json.dumps(schema_meta(SCHEMA), sort_keys=True)
        return atomic_write(path, lambda fh: np.savez(fh, meta=meta, options=options, **arrays, **extra))

    @classmethod
    def load(cls, path) -> "BatchResult":
        with np.load(Path(path)) as d:
            check_schema(json.loads(str(d["meta"])) if "meta" in d.files else {}, SCHEMA, path)
            info = json.loads(str(d["options"]))
            blocks = info.pop("blocks", [])
            history = {k[len("history_"):]: d[k] for k in d.files if k.startswith("history_")}
            metrics = {k[len("metric_"):]: d[k] for k in d.files if k.startswith("metric_")}
            return cls(x0=d["x0"], x_final=d["x_final"], xc_final={b: d[f"xc_final_{b}"] for b in blocks},
                       settle_time=d["settle_time"], finite=d["finite"], info=info, history=history,
                       metrics=metrics)
