"""The result of a compiled batch simulation, shared by every batch back end."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# SETTLE_TOL (aftc_sym.simulation._metrics): ||x|| stays below it from the settle time to the end of the run
from aftc_sym import SETTLE_TOL, ParameterError
from aftc_sym.core._files import atomic_write
from aftc_sym.core._schema import check_schema, schema_meta
from aftc_sym.simulation._metrics import (check_dwell, check_settle_tol, resolve_settle_tol, settle_ratio,
                                         verdicts_from_entries)

__all__ = ["BatchResult", "SETTLE_TOL", "SCHEMA", "settle_options", "settle_fields", "marginal_message",
           "MARGINAL_WARN"]

#: The kind of file :meth:`BatchResult.save` writes; its keys are listed in the README's "Result files".
SCHEMA = "aftc.batch"

#: The fraction of marginal trajectories above which the batch commands say so.
MARGINAL_WARN = 0.01


def settle_options(cl, settle_tol, dwell, t_final: float) -> tuple:
    """``(tol, dwell)`` of a batch: the given ones checked, else the plant's tolerance and the default dwell."""
    tol = resolve_settle_tol(settle_tol, cl.plant)
    return tol, check_dwell(dwell, float(t_final))


def settle_fields(entries, t_end: float, dwell: float, finite) -> dict:
    """``settle_time``, ``late`` and ``marginal`` of a :class:`BatchResult` from the kernels' entry times."""
    v = verdicts_from_entries(entries, t_end, dwell, finite)
    return {"settle_time": v["settle_time"], "late": v["late"], "marginal": v["marginal"]}


def _nice_step(target: float, t_final: float | None) -> float:
    """The largest of 1, 2, 5 x 10^k at most ``target`` (and dividing ``t_final``, when given)."""
    e = math.floor(math.log10(target))
    for k in range(e, e - 12, -1):
        for m in (5, 2, 1):
            c = m * 10.0 ** k
            if c <= target * (1 + 1e-12) and (t_final is None or abs(t_final / c - round(t_final / c)) < 1e-9):
                return float(f"{c:.12g}")
    return target


def marginal_message(marginal, settled, x_final, finite, tol, dt: float, t_final: float | None = None, *,
                     step: str = "dt", of: str = "the trajectories") -> str | None:
    """One line when more than :data:`MARGINAL_WARN` of the trajectories are marginal, else None.

    The sign law keeps the state in a band whose width grows with the step;
    the band is estimated from the runs that reached it (settled or
    marginal) as the 99th percentile of their final state in units of the
    tolerance (``B``, :func:`aftc_sym.simulation._metrics.settle_ratio`): a final sample
    falls anywhere in the band, so over many runs the upper percentile is
    close to its edge (runs still converging at the end put it lower: hence at
    least a factor 4). A tolerance ``k = max(4 B, 4)``
    times larger, or (the band being proportional to ``dt`` for the sign law) a
    step ``k`` times smaller, puts half the tolerance above the band; the step
    proposed is the next 1, 2 or 5 x 10^k below that (dividing ``t_final``).
    ``step`` names the step and its option (``"sampled"``: the sample period of
    ``--sampled TS``); ``of`` names what the share is of.
    """
    marginal = np.asarray(marginal, dtype=bool)
    if not marginal.size or marginal.mean() <= MARGINAL_WARN:
        return None
    tol = check_settle_tol(tol)
    sel = (marginal | np.asarray(settled, dtype=bool)) & np.asarray(finite, dtype=bool)
    q = settle_ratio(np.asarray(x_final)[sel], tol)
    q = q[np.isfinite(q)]
    b = float(np.quantile(q, 0.99)) if q.size else 1.0
    k = max(4.0 * b, 4.0)
    band = " and ".join(f"{b * t:.2g}" for t in tol)
    what = "||x||" if len(tol) == 1 else "||x1||, ||x2||"
    return (f"note: {100 * marginal.mean():.1f} % of {of} are marginal (settled or not depending on "
            f"halving or doubling the settle tolerance): their residual {what} at the end, the switching term's band "
            f"at {'Ts' if step == 'sampled' else step} = {dt:g}, is about {band} (99th percentile of the final "
            f"states), against a tolerance of {' and '.join(f'{t:g}' for t in tol)}; to resolve it try "
            f"--{step} {_nice_step(dt / k, t_final):g} or "
            f"--settle-tol {' '.join(f'{t * k:.2g}' for t in tol)}")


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
        First time after which the state stays below the settle tolerance
        (``info['settle_tol']``: on ``||x||``, or on ``||x1||`` and ``||x2||``)
        to the end, for at least ``info['settle_dwell']`` s; NaN where it does
        not (never below at the end, late, or diverged).
    finite : (N,) bool array
        False where the trajectory produced a non-finite value.
    info : dict
        Back end, t_final, dt, threads, flags, wall time and the rest.
    history : dict, optional
        Decimated histories for chosen trajectories, when asked for.
    metrics : dict of str to (N,) or (N, k) arrays, optional
        Per-trajectory measures a back end computed on the way (the
        sampled-data loop: ``band``, ``chatter``, ``refused``, ``u_final``).
    late : (N,) bool array, optional
        Below the tolerance at the end, but for less than the dwell: not settled.
    marginal : (N,) bool array, optional
        The settled verdict changes when the tolerance is halved or doubled.
    """

    x0: np.ndarray
    x_final: np.ndarray
    xc_final: dict
    settle_time: np.ndarray
    finite: np.ndarray
    info: dict = field(default_factory=dict)
    history: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    late: np.ndarray | None = None
    marginal: np.ndarray | None = None

    def __post_init__(self):
        n = np.shape(self.settle_time)
        for name in ("late", "marginal"):
            v = getattr(self, name)
            setattr(self, name, np.zeros(n, dtype=bool) if v is None else np.asarray(v, dtype=bool))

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

    @property
    def marginal_rate(self) -> float:
        """The fraction of marginal trajectories (0 for an empty batch)."""
        return float(np.mean(self.marginal)) if self.marginal.size else 0.0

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
                      late=self.late, marginal=self.marginal,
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
                       metrics=metrics, late=d["late"] if "late" in d.files else None,
                       marginal=d["marginal"] if "marginal" in d.files else None)
