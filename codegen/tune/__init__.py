"""Gains chosen by a robust Monte Carlo objective: ``aftc tune``.

A Monte Carlo study of one controller (:mod:`codegen.montecarlo`) is the
objective: CMA-ES (the ``cmaes`` package, the optional group ``tune``)
searches the controller's gains in normalised coordinates, a whole
population per evaluation, with constraints on the study's statistics
(infeasible candidates never win); the baseline (the model's own gains) and
the best are then run on held-out draws the search never saw.
"""

from ._evaluate import CandidateEvaluator, StudyEvaluator
from ._objective import (CONSTRAINT_METRICS, DEFAULT_CONSTRAINTS, DEFAULT_OBJECTIVE, OBJECTIVE_METRICS, Constraint,
                         Objective, assess, parse_constraints, parse_objective, rank_key)
from ._report import FILES, format_summary, write_results
from ._run import SCHEMA, montecarlo_cli, tune, tuned_controller
from ._search import INSTALL_HINT, SearchResult, require_cmaes, search
from ._space import Gain, SearchSpace, parse_tune, tunable_gains

__all__ = ["CONSTRAINT_METRICS", "DEFAULT_CONSTRAINTS", "DEFAULT_OBJECTIVE", "FILES",
           "INSTALL_HINT", "OBJECTIVE_METRICS", "SCHEMA", "CandidateEvaluator", "Constraint", "Gain", "Objective",
           "SearchResult", "SearchSpace", "StudyEvaluator", "assess", "format_summary", "montecarlo_cli",
           "parse_constraints", "parse_objective", "parse_tune", "rank_key", "require_cmaes", "search", "tunable_gains",
           "tune", "tuned_controller", "write_results"]
