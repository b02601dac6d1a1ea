"""What ``aftc tune`` minimises and what a candidate must satisfy, and how candidates are ranked.

The objective is one of montecarlo's per-entry statistics or a weighted sum
of them (``settle_p95+0.01*energy_median``); constraints bound others
(``success_rate>=0.99``, ``u_max_p95<=50``), by a number or relative to the
baseline, the model's own gains (``u_max_p95<=1.2*baseline``). Candidates are ranked
lexicographically: every feasible candidate before every infeasible one;
feasible ones by the objective, infeasible ones by their constraint
violation (the sum over the constraints of how far each is missed, relative
to its bound), so that an infeasible candidate never wins and the search is
still led towards the feasible region. A candidate whose objective is
undefined (no trajectory settled: no settle-time quantile) is infeasible.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from aftc_sym import ParameterError

__all__ = ["Objective", "Constraint", "parse_objective", "parse_constraints", "assess", "rank_key",
           "OBJECTIVE_METRICS", "CONSTRAINT_METRICS", "DEFAULT_OBJECTIVE", "DEFAULT_CONSTRAINTS"]

#: Statistics of montecarlo.json an objective may weigh (each to be made small).
OBJECTIVE_METRICS = ("settle_p95", "settle_median", "energy_median", "chatter_median", "u_max_p95")
#: Statistics a constraint may bound (``b_hat_final_max``: the largest of the final estimates).
CONSTRAINT_METRICS = ("success_rate", "success_rate_1s_margin", "marginal_rate", "settle_median", "settle_p95",
                      "energy_median", "chatter_median", "u_max_p95", "b_hat_final_max", "singular_count",
                      "diverged_count")
DEFAULT_OBJECTIVE = "settle_p95"
DEFAULT_CONSTRAINTS = ("success_rate>=0.99",)

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def metric_value(metrics: dict, name: str):
    """The number ``name`` of one entry's statistics (None where undefined); ``b_hat_final_max`` is the
    largest of the final estimates' maxima."""
    v = metrics.get(name)
    if name == "b_hat_final_max":
        if not v:
            raise ParameterError("b_hat_final_max: this controller has no estimates (only the AFTC law adapts "
                                 "any); leave out that constraint")
        vals = [x for x in v if x is not None]
        return max(vals) if len(vals) == len(v) else None
    return None if v is None else float(v)


@dataclass(frozen=True)
class Objective:
    """``sum_i w_i metric_i``, to be minimised; ``text`` is how it was written."""

    terms: tuple            # ((weight, metric), ...)
    text: str

    def __call__(self, metrics: dict):
        total = 0.0
        for w, m in self.terms:
            v = metric_value(metrics, m)
            if v is None or not math.isfinite(v):
                return None
            total += w * v
        return total


@dataclass(frozen=True)
class Constraint:
    """``metric >= bound`` (``op`` ">=") or ``metric <= bound``; with ``factor``, the bound is ``factor`` times
    the baseline's value of ``metric`` (``u_max_p95<=1.2*baseline``), set by :meth:`resolve` once the baseline
    has run (``bound`` None until then)."""

    metric: str
    op: str
    bound: float | None
    factor: float | None = None

    @property
    def text(self) -> str:
        if self.factor is None:
            return f"{self.metric}{self.op}{self.bound:g}"
        rel = f"{self.metric}{self.op}{self.factor:g}*baseline"
        return rel if self.bound is None else f"{rel} = {self.bound:.6g}"

    def resolve(self, baseline: dict) -> "Constraint":
        """The constraint with a relative bound made absolute from the baseline's statistics."""
        if self.factor is None:
            return self
        v = metric_value(baseline, self.metric)
        if v is None or not math.isfinite(v):
            raise ParameterError(f"--constraint {self.metric}{self.op}{self.factor:g}*baseline: the baseline's "
                                 f"{self.metric} is undefined (no settled trajectory), so the bound is too; give "
                                 "a number")
        return Constraint(self.metric, self.op, self.factor * v, self.factor)

    def violation(self, metrics: dict) -> float:
        """0 when satisfied, else how far it is missed relative to the bound (inf: the metric is undefined)."""
        if self.bound is None:
            raise ValueError(f"{self.text}: a bound relative to the baseline is resolved before use")
        v = metric_value(metrics, self.metric)
        if v is None or not math.isfinite(v):
            return math.inf
        miss = self.bound - v if self.op == ">=" else v - self.bound
        return max(0.0, miss) / max(abs(self.bound), 1e-12)


def parse_objective(text: str | None) -> Objective:
    """``METRIC`` or ``[W*]METRIC+[W*]METRIC...`` with weights > 0 -> :class:`Objective`.

    Examples
    --------
    >>> o = parse_objective("settle_p95+0.01*energy_median")
    >>> o.terms, o({"settle_p95": 2.0, "energy_median": 300.0})
    (((1.0, 'settle_p95'), (0.01, 'energy_median')), 5.0)
    """
    text = DEFAULT_OBJECTIVE if text is None else text
    terms = []
    for term in text.replace(" ", "").split("+"):
        m = re.fullmatch(rf"(?:({_NUMBER})\*)?([a-z_0-9]+)", term)
        if not m:
            raise ParameterError(f"--objective: expected METRIC or W*METRIC+W*METRIC..., got {text!r}")
        w = 1.0 if m.group(1) is None else float(m.group(1))
        if m.group(2) not in OBJECTIVE_METRICS:
            raise ParameterError(f"--objective: unknown metric {m.group(2)!r}; known: {', '.join(OBJECTIVE_METRICS)}")
        if not (math.isfinite(w) and w > 0):
            raise ParameterError(f"--objective: a weight must be a finite number > 0, got {m.group(1)} for "
                                 f"{m.group(2)}")
        if any(m.group(2) == t for _, t in terms):
            raise ParameterError(f"--objective: {m.group(2)} appears twice in {text!r}")
        terms.append((w, m.group(2)))
    return Objective(tuple(terms), text)


def parse_constraints(items) -> tuple:
    """``["METRIC>=V", "METRIC<=V", "METRIC<=F*baseline", ...]`` (None: the default; ``["none"]``: no
    constraint) -> Constraints; ``F*baseline`` (or ``baseline``) bounds by F times the baseline's value.

    Examples
    --------
    >>> [c.text for c in parse_constraints(["success_rate>=0.99", "u_max_p95<=50", "energy_median<=1.1*baseline"])]
    ['success_rate>=0.99', 'u_max_p95<=50', 'energy_median<=1.1*baseline']
    >>> parse_constraints(["u_max_p95<=baseline"])[0].resolve({"u_max_p95": 166.0}).text
    'u_max_p95<=1*baseline = 166'
    """
    items = list(DEFAULT_CONSTRAINTS if items is None else items)
    if [i.strip() for i in items] == ["none"]:
        return ()
    out = []
    for item in items:
        m = re.fullmatch(rf"([a-z_0-9]+)(>=|<=)(?:({_NUMBER})|(?:({_NUMBER})\*)?baseline)", item.replace(" ", ""))
        if not m:
            raise ParameterError(f"--constraint: expected METRIC>=V, METRIC<=V or METRIC<=F*baseline (or none), "
                                 f"got {item!r}")
        if m.group(1) not in CONSTRAINT_METRICS:
            raise ParameterError(f"--constraint {item}: unknown metric {m.group(1)!r}; known: "
                                 f"{', '.join(CONSTRAINT_METRICS)}")
        if m.group(3) is not None:
            c = Constraint(m.group(1), m.group(2), float(m.group(3)))
            _check_satisfiable(item, c)
        else:
            factor = 1.0 if m.group(4) is None else float(m.group(4))
            if not (math.isfinite(factor) and factor > 0):
                raise ParameterError(f"--constraint {item}: the factor of the baseline must be a finite number > 0, "
                                     f"got {m.group(4)}")
            c = Constraint(m.group(1), m.group(2), None, factor)
        if any(o.metric == c.metric and o.op == c.op for o in out):
            raise ParameterError(f"--constraint: {c.metric}{c.op} given twice")
        out.append(c)
    return tuple(out)


def _check_satisfiable(item: str, c: Constraint) -> None:
    """Refuse an absolute bound no candidate can meet: rates lie in [0, 1], every other statistic is >= 0 (a
    percent typed for a rate, ``success_rate>=99``, would otherwise run the whole budget for nothing)."""
    if not math.isfinite(c.bound):
        raise ParameterError(f"--constraint {item}: the bound must be a finite number, got {c.bound!r}")
    if c.metric.endswith("_rate"):
        if not 0.0 <= c.bound <= 1.0:
            raise ParameterError(f"--constraint {item}: {c.metric} is a fraction, so its bound must be in [0, 1] "
                                 f"(0.99 for 99 %), got {c.bound:g}")
    elif c.op == "<=" and c.bound < 0:
        raise ParameterError(f"--constraint {item}: {c.metric} is >= 0, so an upper bound must be >= 0, got "
                             f"{c.bound:g}")


def assess(metrics: dict, objective: Objective, constraints) -> dict:
    """``{"objective": v or None, "violation": v >= 0, "feasible": bool}`` of one candidate's statistics."""
    obj = objective(metrics)
    violation = sum(c.violation(metrics) for c in constraints)
    return {"objective": obj, "violation": violation, "feasible": obj is not None and violation == 0.0}


def rank_key(a: dict, index: int) -> tuple:
    """Sort key of an assessed candidate: feasible ones first by objective, then infeasible ones by violation
    (an undefined objective counts as an infinite violation), the evaluation index last (ties: the earlier)."""
    if a["feasible"]:
        return (0, a["objective"], index)
    return (1, a["violation"] if a["objective"] is not None else math.inf, index)
