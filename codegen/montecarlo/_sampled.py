"""The sampled mode of a Monte Carlo study: every chunk in the generated firmware loop instead of the SIMD kernel.

With ``Study(sampled=SampledMode(ts))`` each trajectory runs as a
microcontroller runs it (:class:`codegen.embedded._sampled.SampledLoop`): the
generated controller step at sample period ``ts`` on the generated plant with
a zero-order hold, optionally with measurement noise and a one-sample delay.
The loop measures every trajectory on the way, as the SIMD kernel does in
continuous time (running sums, no history): the settle entries at half, one
and two times the tolerance (so the same settled / late / marginal verdicts),
the energy (trapezoid of ``||u_k||^2``), ``max |u|``, the total variation of
``u`` per second (the continuous study's ``chatter``), the chattering index of
:mod:`aftc_sym.simulation._chattering`, the first non-finite ``u`` and the
samples the firmware refused. It is the mode of ``switch="implicit"``, which
exists only at a sample period.

The chunks, their draws and their order are the continuous study's
(:meth:`Study.tasks`, :meth:`Study.draws`); the measurement noise of chunk
``c`` comes from the seed ``(noise_seed, c)``, one stream per trajectory of
the chunk, the same for every controller and disturbance scale (common random
numbers), so the result depends on the seeds and the chunk size only.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass

import numpy as np

from aftc_sym import ParameterError, replace_controller

__all__ = ["SampledMode", "SAMPLED_QUANTITIES", "sampled_controller", "run_sampled_task"]

#: The per-trajectory quantities the sampled mode adds to the continuous study's.
SAMPLED_QUANTITIES = ("chatter_index", "refused")


@dataclass(frozen=True)
class SampledMode:
    """The sampled-data loop a study runs in.

    Parameters
    ----------
    ts : float
        Sample period of the controller, s (> 0; the horizon a whole multiple of it).
    substeps : int
        RK4 steps of the plant per sample (>= 1).
    noise : float or sequence of float, optional
        Standard deviation of the Gaussian measurement noise, one value or one per state (>= 0).
    noise_seed : int
        Seed of the noise; chunk ``c`` draws its streams from ``(noise_seed, c)``.
    delay : bool
        One-sample computation delay.

    Examples
    --------
    >>> SampledMode(1e-3, noise=1e-4).to_json()["ts"]
    0.001
    """

    ts: float
    substeps: int = 1
    noise: object = None
    noise_seed: int = 0
    delay: bool = False

    def __post_init__(self):
        try:
            ts = float(self.ts)
        except (TypeError, ValueError):
            raise ParameterError(f"ts must be a number > 0 (the sample period, s), got {self.ts!r}") from None
        if isinstance(self.ts, bool) or not (np.isfinite(ts) and ts > 0):
            raise ParameterError(f"ts must be a finite number > 0 (the sample period, s), got {self.ts!r}")
        object.__setattr__(self, "ts", ts)
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ParameterError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        object.__setattr__(self, "substeps", int(self.substeps))
        if self.noise is not None:
            v = np.atleast_1d(np.asarray(self.noise, dtype=float))
            if v.ndim != 1 or not np.all(np.isfinite(v) & (v >= 0)):
                raise ParameterError(f"noise must be standard deviations >= 0, one or one per state, got "
                                     f"{self.noise!r}")
            object.__setattr__(self, "noise", tuple(v.tolist()))
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, (int, np.integer)) \
                or not 0 <= self.noise_seed < 2**63:
            raise ParameterError(f"noise_seed must be an integer in [0, 2**63), got {self.noise_seed!r}")
        object.__setattr__(self, "noise_seed", int(self.noise_seed))
        if not isinstance(self.delay, (bool, np.bool_)):
            raise ParameterError(f"delay must be True or False, got {self.delay!r}")
        object.__setattr__(self, "delay", bool(self.delay))

    def noise_for(self, nx: int):
        """The noise as the loop takes it: None, or ``nx`` standard deviations."""
        if self.noise is None:
            return None
        if len(self.noise) not in (1, nx):
            raise ParameterError(f"noise: expected 1 value (for every state) or {nx} (one per state), received "
                                 f"{len(self.noise)}")
        return [self.noise[0]] * nx if len(self.noise) == 1 else list(self.noise)

    def chunk_seed(self, chunk: int) -> int:
        """The C loop's noise seed of chunk ``chunk``: from ``(noise_seed, chunk)`` alone."""
        return int(np.random.SeedSequence([self.noise_seed, chunk]).generate_state(1, np.uint64)[0])

    def to_json(self, controller=None) -> dict:
        out = {"ts": self.ts, "substeps": self.substeps, "noise": None if self.noise is None else list(self.noise),
               "noise_seed": self.noise_seed, "delay": self.delay}
        if controller is not None:
            # the model's switching law and adaptation (a baseline takes over the switch; LQR has none)
            out["switch"] = getattr(controller, "switch", None)
            mode = getattr(controller, "adapt_mode", None)
            out["adapt"] = mode if getattr(controller, "n_estimates", 0) else None
        return out


def sampled_controller(base, name: str, options=None):
    """``name`` built on ``base`` for the sampled loop: LQR, which has no switching term, runs as it is under the
    implicit law's study (built from the sign-law base), as in ``aftc compare --sampled``."""
    src = base
    if name == "lqr" and getattr(base.controller, "switch", None) == "implicit":
        plain = {"switch": "sign", **({"adapt": None} if "adapt" in base.controller.option_names else {})}
        src = base.with_options(**plain)
    return replace_controller(src, name, options=options)


_LOOPS: dict = {}


def _loop(study, controller: str):
    """The compiled firmware loop of ``controller`` for this study, built once per process (cached on disk)."""
    from ..embedded._sampled import SampledLoop

    gains = study.gains.get(controller)
    key = (json.dumps(study.spec.to_json(), sort_keys=True), controller,
           json.dumps(gains, sort_keys=True, default=str), study.precision)
    if key not in _LOOPS:
        cl = sampled_controller(study.spec.build(), controller, gains).with_disturbance_scale()
        _LOOPS[key] = (cl, SampledLoop(cl, precision=study.precision))
    return _LOOPS[key]


def run_sampled_task(task, *, threads: int | None = None) -> dict:
    """One chunk in the firmware loop; the per-trajectory results of :func:`codegen.montecarlo.run_task`
    (``nonfinite_at`` the time of the first non-finite ``u_k``) plus :data:`SAMPLED_QUANTITIES`."""
    study, mode = task.study, task.study.sampled
    cl, loop = _loop(study, task.controller)
    x0, spread = study.draws(task.chunk, cl)
    params = {**spread, "d_scale": np.full(x0.shape[0], task.scale)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = loop.run(x0, t_final=study.t_final, ts=mode.ts, substeps=mode.substeps, noise=mode.noise_for(cl.nx),
                       seed=mode.chunk_seed(task.chunk), delay=mode.delay, params=params, model_params=cl.p_model,
                       threads=threads, progress=False, settle_tol=study.settle_tol, dwell=study.dwell,
                       measures=True)
    m = res.metrics
    return {
        "controller": task.controller, "scale": task.scale, "chunk": task.chunk,
        "settle_time": res.settle_time, "finite": res.finite, "late": res.late, "marginal": res.marginal,
        "settle_tol": res.info["settle_tol"], "x_final": res.x_final, "b_hat_final": res.b_hat_final,
        "energy": m["energy"], "chatter": m["chatter"], "u_max": m["u_max"], "nonfinite_at": m["nonfinite_at"],
        "chatter_index": m["chatter_index"], "refused": m["refused"], "wall_s": res.info["wall_s"],
    }
