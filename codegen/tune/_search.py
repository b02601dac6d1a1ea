"""The search of ``aftc tune``: CMA-ES (the ``cmaes`` package) over the unit cube, a population per call.

The baseline (the model's own gains) is evaluated first; then each
generation's population is asked of CMA-ES, evaluated in one call of the
evaluator (one kernel call with gains as run-time inputs, or one study per
candidate), ranked (:func:`~codegen.tune._objective.rank_key`: infeasible
candidates after every feasible one) and told back as ranks, which is all
CMA-ES uses of the values. The last generation is cut to what is left of
the budget (and not told back). Everything depends on the seed alone: CMA-ES
draws from it, and the evaluator draws the same trajectories for every
candidate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aftc_sym import AftcError, ParameterError

from ._objective import assess, rank_key

__all__ = ["SearchResult", "search", "require_cmaes", "INSTALL_HINT", "SIGMA0"]

INSTALL_HINT = "pip install 'aftc[tune]' (or, in a checkout, pip install -e '.[tune]')"
#: The initial step size in the unit cube: a quarter of every range.
SIGMA0 = 0.25


class MissingOptimiser(AftcError, ImportError):
    """The optional ``tune`` dependency group is not installed."""

    exit_status = 3


def require_cmaes():
    """The ``cmaes`` module, or one clear error saying how to install it."""
    try:
        import cmaes
    except ImportError:
        raise MissingOptimiser(f"aftc tune needs the optimiser of the optional group 'tune' (the cmaes package): "
                               f"{INSTALL_HINT}") from None
    return cmaes


@dataclass
class SearchResult:
    """Every evaluation in order (the baseline first) and why the search stopped.

    ``history[i]`` is ``{"gains", "metrics", "objective", "violation", "feasible", "generation"}``;
    ``constraints`` the constraints as applied (a bound relative to the baseline made absolute); ``stopped`` is
    ``"budget"``, ``"converged"`` (CMA-ES's own stopping test) or ``"interrupted"``.
    """

    history: list = field(default_factory=list)
    constraints: tuple = ()
    stopped: str = "budget"
    population: int = 0
    sigma0: float = SIGMA0

    @property
    def best_index(self) -> int:
        return min(range(len(self.history)), key=lambda i: rank_key(self.history[i], i))

    @property
    def best(self) -> dict:
        return self.history[self.best_index]

    def best_so_far(self) -> list:
        """The objective of the best feasible candidate after each evaluation (None before the first)."""
        out, best = [], None
        for h in self.history:
            if h["feasible"] and (best is None or h["objective"] < best):
                best = h["objective"]
            out.append(best)
        return out


def _check_budget(budget) -> int:
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ParameterError(f"--budget must be an integer >= 1 (candidate evaluations, the baseline's "
                             f"included), got {budget!r}")
    return int(budget)


def search(evaluate, space, objective, constraints, *, budget: int, seed: int, population: int | None = None,
           sigma0: float = SIGMA0, progress: bool = True, stream=None) -> SearchResult:
    """Minimise ``objective`` subject to ``constraints`` over ``space`` with CMA-ES.

    Parameters
    ----------
    evaluate : callable
        ``evaluate([{name: value}, ...]) -> [statistics, ...]``: one dict of montecarlo's per-entry
        statistics per candidate, all on the same trajectories.
    space : SearchSpace
    objective : Objective
    constraints : sequence of Constraint
    budget : int
        Candidate evaluations, the baseline's included (>= 1).
    seed : int
        Seed of CMA-ES.
    population : int, optional
        Candidates per generation (default: CMA-ES's ``4 + floor(3 ln d)``).
    sigma0 : float
        Initial step size in the unit cube.
    progress : bool
        A tqdm bar with the best objective so far.

    Returns
    -------
    SearchResult
        Interrupted (Ctrl-C) after the baseline: what was evaluated so far, ``stopped="interrupted"``.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> from codegen.tune import parse_tune, parse_objective, parse_constraints
    >>> sp = parse_tune("k1=1:10,eta=5:30", "aftc", load_model("hps").controller)
    >>> def evaluate(cands):     # a toy: settle_p95 smallest at k1 = 3, eta = 20
    ...     return [{"settle_p95": (c["k1"] - 3) ** 2 + (c["eta"] - 20) ** 2 / 25, "success_rate": 1.0}
    ...             for c in cands]
    >>> r = search(evaluate, sp, parse_objective(None), parse_constraints(None), budget=150, seed=1,
    ...            progress=False)
    >>> round(r.best["gains"]["k1"], 1), round(r.best["gains"]["eta"], 0), len(r.history)
    (3.0, 20.0, 150)
    """
    cmaes = require_cmaes()
    budget = _check_budget(budget)
    if population is not None and (isinstance(population, bool) or not isinstance(population, (int, np.integer))
                                   or population < 4):
        # below 4 CMA-ES keeps one parent and its rank-mu update has a zero learning rate (a division by zero)
        raise ParameterError(f"--population must be an integer >= 4, got {population!r}")
    from .._progress import progress_bar

    # CMA-ES's default population (its Eq. 48), recorded even when the budget ends before the first generation
    pop = int(population) if population is not None else 4 + int(math.floor(3 * math.log(space.dim)))
    result = SearchResult(sigma0=sigma0, population=pop)
    bar = progress_bar(budget, enabled=progress, desc="tune", unit="eval", stream=stream)

    def record(values: list, stats: list, generation: int) -> list:
        if len(stats) != len(values):
            raise RuntimeError(f"the evaluator returned {len(stats)} results for {len(values)} candidates")
        keys = []
        for v, s in zip(values, stats):
            a = assess(s, objective, constraints)
            result.history.append({"gains": dict(v), "metrics": dict(s), **a, "generation": generation})
            keys.append(rank_key(a, len(result.history) - 1))
        best = result.best
        bar.update(len(values))
        # drawn at every population (one per second or slower in a real study), whatever tqdm's own interval
        bar.set_postfix_str(f"best {objective.text} = {best['objective']:.4g}" if best["feasible"]
                            else "no feasible candidate yet", refresh=True)
        return keys

    try:
        stats0 = evaluate([space.baseline()])
        # a bound relative to the baseline is fixed by the baseline's training statistics, here and held out
        constraints = tuple(c.resolve(stats0[0]) for c in constraints) if stats0 else tuple(constraints)
        result.constraints = constraints
        record([space.baseline()], stats0, 0)
        if budget > 1:
            # start at the baseline (inside the cube; a baseline outside the range starts at its nearest point)
            mean = np.clip(space.to_unit(space.baseline()), 0.0, 1.0)
            opt = cmaes.CMA(mean=mean, sigma=sigma0, bounds=np.tile([0.0, 1.0], (space.dim, 1)), seed=seed,
                            population_size=pop)
            generation = 0
            while len(result.history) < budget:
                generation += 1
                k = min(opt.population_size, budget - len(result.history))
                xs = [opt.ask() for _ in range(opt.population_size)][:k]
                values = [space.from_unit(x) for x in xs]
                keys = record(values, evaluate(values), generation)
                if k < opt.population_size:
                    break                       # the budget ends inside this generation: nothing more to tell
                # ranks, not values: CMA-ES uses only the order, and a rank orders infeasible after feasible
                order = sorted(range(k), key=lambda i: keys[i])
                ranks = np.empty(k)
                ranks[order] = np.arange(k, dtype=float)
                opt.tell([(x, float(r)) for x, r in zip(xs, ranks)])
                if opt.should_stop():
                    result.stopped = "converged"
                    break
    except KeyboardInterrupt:
        if not result.history:
            raise
        result.stopped = "interrupted"
    finally:
        bar.close()
    return result
