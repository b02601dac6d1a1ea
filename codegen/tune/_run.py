"""``tune``: search the gains on a training study, then validate the baseline and the best on held-out draws.

The training study is the Monte Carlo study the user describes, drawn from
``seed``; the held-out study is the same study drawn from ``heldout_seed``
(other initial states and plant parameters), which the search never saw.
The result is the document ``tune.json`` holds.
"""

from __future__ import annotations

import dataclasses
import math
import time

from aftc_sym import ParameterError, replace_controller
from aftc_sym.core._schema import schema_meta

from ._evaluate import CandidateEvaluator, StudyEvaluator, quiet_dask_logs
from ._objective import assess
from ._search import SIGMA0, require_cmaes, search

__all__ = ["tune", "tuned_controller", "montecarlo_cli", "SCHEMA"]

#: The kind of ``tune.json`` (its keys are listed in the README's "Result files").
SCHEMA = "aftc.tune"


def tuned_controller(study):
    """The controller ``study`` runs, as the model builds it with the study's fixed options (the baseline)."""
    cl = study.check()
    name = study.controllers[0]
    return replace_controller(cl, name, options=study.gains.get(name)).controller


def _cli_value(v) -> str:
    # repr: the shortest text that reads back as the same double, so that a replay runs the same gains
    return ",".join(repr(float(x)) for x in v) if isinstance(v, (list, tuple)) else repr(float(v))


def montecarlo_cli(controller: str, options: dict) -> list:
    """The ``aftc montecarlo`` options that run ``controller`` with ``options`` on top of the model's.

    Examples
    --------
    >>> montecarlo_cli("aftc", {"k1": 2.5, "kappa": [1.25, 0.05]})
    ['--controllers', 'aftc', '--gain', 'aftc.k1=2.5', '--gain', 'aftc.kappa=1.25,0.05']
    """
    out = ["--controllers", controller]
    for k, v in options.items():
        out += ["--gain", f"{controller}.{k}={_cli_value(v)}"]
    return out


def _json_number(v):
    # an undefined constraint metric is an infinite violation: null in JSON, which has no infinity
    return v if v is None or math.isfinite(v) else None


def _entry(result, i) -> dict:
    h = result.history[i]
    return {"gains": h["gains"], "evaluation": i, "objective": h["objective"], "feasible": h["feasible"],
            "violation": _json_number(h["violation"]), "train": h["metrics"]}


def tune(study, space, objective, constraints, *, budget: int, heldout_seed: int, population: int | None = None,
         sigma0: float = SIGMA0, threads: int | None = None, scheduler: str | None = None, progress: bool = True,
         stream=None) -> tuple:
    """Tune the gains of ``study``'s controller; returns ``(tune.json's document, info)``.

    Parameters
    ----------
    study : Study
        One controller, one disturbance scale, drawn from ``study.seed`` (also CMA-ES's seed); ``study.gains``
        holds the controller's options that stay fixed.
    space : SearchSpace
    objective : Objective
    constraints : sequence of Constraint
    budget : int
        Training evaluations, the baseline's included.
    heldout_seed : int
        Seed of the held-out study (different from ``study.seed``).
    population : int, optional
        CMA-ES's population (default: its own, ``4 + floor(3 ln d)``).
    threads, scheduler
        Where the studies run (as ``aftc montecarlo``).

    ``info`` holds ``wall_s``, the training ``search_s``, ``stopped`` and the evaluator's ``kind``.
    """
    require_cmaes()
    if heldout_seed == study.seed:
        raise ParameterError(f"--heldout-seed must differ from --seed (held-out trajectories are ones the search "
                             f"never saw), got {heldout_seed} for both")
    ctrl = tuned_controller(study)
    controller = study.controllers[0]
    if any(c.metric == "b_hat_final_max" for c in constraints) and \
            not any(b.name == "b_hat" for b in ctrl.state_blocks()):
        raise ParameterError(f"--constraint b_hat_final_max: controller {controller!r} has no estimates (only the "
                             "AFTC law adapts any); leave out that constraint")
    held_study = dataclasses.replace(study, seed=heldout_seed)
    t0 = time.perf_counter()
    client = None
    with quiet_dask_logs(scheduler is not None):
        try:
            if scheduler is not None:
                from distributed import Client

                client = Client(scheduler)
            # the search on the kernel that reads the gains at run time, a population per call (in the sampled
            # mode, whose firmware loop run_candidates does not run, one study per candidate); the held-out runs
            # on montecarlo's own path, so that best.cli replays them bit for bit
            if getattr(study, "sampled", None) is None:
                train = CandidateEvaluator(study, threads=threads, client=client)
            else:
                train = StudyEvaluator(study, space, ctrl, threads=threads, client=client)
            held = StudyEvaluator(held_study, space, ctrl, threads=threads, client=client)
            result = search(train, space, objective, constraints, budget=budget, seed=study.seed,
                            population=population, sigma0=sigma0, progress=progress, stream=stream)
            search_s = time.perf_counter() - t0
            ib = result.best_index
            picks = [0] if ib == 0 else [0, ib]
            held_stats = held([result.history[i]["gains"] for i in picks])
        finally:
            if client is not None:
                client.close()
    held_of = dict(zip(picks, held_stats))

    def entry(i):
        e = _entry(result, i)
        e["heldout"] = held_of[i]
        a = assess(held_of[i], objective, result.constraints)
        e["heldout_objective"], e["heldout_feasible"] = a["objective"], a["feasible"]
        e["options"] = space.options(e["gains"], ctrl)
        return e

    baseline, best = entry(0), entry(ib)
    best["cli"] = montecarlo_cli(controller, best["options"])
    import cmaes

    settings = study.settings()
    for k in ("controllers", "gains", "seed"):
        settings.pop(k, None)
    settings = {"controller": controller, **settings,
                "disturbance_scale": study.disturbance_scales[0],
                "fixed_options": study.gains.get(controller, {}),
                "tune": space.to_json(), "objective": objective.text,
                "constraints": [c.text for c in result.constraints], "budget": budget,
                "optimiser": {"method": "CMA-ES", "library": f"cmaes {cmaes.__version__}",
                              "population": result.population, "sigma0": sigma0,
                              "coordinates": "each gain mapped to [0, 1], linearly or on a log scale"},
                "seed": study.seed, "heldout_seed": heldout_seed}
    settings.pop("disturbance_scales", None)
    doc = {**schema_meta(SCHEMA), "settings": settings, "baseline": baseline, "best": best,
           "stopped": result.stopped, "evaluations": len(result.history),
           "history": [{"gains": h["gains"], "objective": h["objective"], "feasible": h["feasible"],
                        "violation": _json_number(h["violation"]), "generation": h["generation"],
                        "metrics": h["metrics"]}
                       for h in result.history]}
    info = {"wall_s": time.perf_counter() - t0, "search_s": search_s, "stopped": result.stopped,
            "kind": getattr(train, "kind", type(train).__name__), "best_so_far": result.best_so_far()}
    return doc, info
