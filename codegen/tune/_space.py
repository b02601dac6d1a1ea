"""The search space of ``aftc tune``: which gains vary, over which range, in which coordinates.

The coordinates are the controller's tunable gains as it declares them
(:meth:`aftc_sym.Controller.tunable_gains`, :mod:`aftc_sym.controllers._tunable`):
a gain with one value per axis (``k1``, ``eta``, ``c``, ``k_sw``) is one
coordinate that sets every axis where the model's axes share a value
(``k1_0``, ``k1_1`` otherwise); a gain with one value per regressor is one
coordinate per element (``kappa0``, ``kappa1``, ``b_hat0_0``, ``b_hat0_1``).
Exponents (``alpha1``, ``q_p``) are not tunable: they pick the power
functions compiled into the kernels.

The optimiser searches the unit cube: each coordinate is mapped linearly, or
logarithmically where asked (``NAME=LO:HI:log``), from ``[LO, HI]`` to
``[0, 1]``, so that gains of very different magnitudes (``kappa0 = 1``,
``kappa1 = 0.05``) take steps of the same relative size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aftc_sym import ParameterError

__all__ = ["Gain", "SearchSpace", "tunable_gains", "parse_tune"]


@dataclass(frozen=True)
class Gain:
    """One coordinate of the search: ``name`` sets element ``index`` of option ``option`` (None: every axis).

    ``default`` is the model's value (the baseline), ``lo``/``hi`` the range searched, ``log`` the scale.
    """

    name: str
    option: str
    index: int | None
    default: float
    lo: float
    hi: float
    log: bool
    minimum: float = 0.0
    strict: bool = True

    def to_unit(self, v):
        v = np.asarray(v, dtype=float)
        if self.log:
            return (np.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def from_unit(self, u):
        u = np.asarray(u, dtype=float)
        if self.log:
            # exp of the interpolated logarithm; the ends exactly (the optimiser's bounds are [0, 1])
            return np.where(u >= 1.0, self.hi, np.where(u <= 0.0, self.lo, np.exp(
                math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))))
        return np.where(u >= 1.0, self.hi, np.where(u <= 0.0, self.lo, self.lo + u * (self.hi - self.lo)))

    def to_json(self) -> dict:
        return {"name": self.name, "lo": self.lo, "hi": self.hi, "scale": "log" if self.log else "linear",
                "model_value": self.default}


def tunable_gains(ctrl) -> dict:
    """Every gain of the built controller ``ctrl`` that ``--tune`` may name, over its default range.

    The controller declares them (:meth:`aftc_sym.Controller.tunable_gains`): names, the model's values and
    the documented default ranges, a factor of :data:`aftc_sym.RANGE_FACTOR` either way of the model's value
    on a log scale for a gain that must be > 0, ``[0, 4 d]`` linear for one that may be 0 (``[0, 1]`` at 0).

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> g = tunable_gains(load_model("hps").controller)
    >>> list(g), (g["kappa1"].lo, g["kappa1"].hi, g["kappa1"].log), (g["b_hat0_0"].lo, g["b_hat0_0"].hi)
    (['k1', 'k2', 'k3', 'k4', 'eta', 'kappa0', 'kappa1', 'b_hat0_0', 'b_hat0_1'], (0.0125, 0.2, True), (0.0, 1.0))
    """
    return {t.name: Gain(t.name, t.option, t.index, float(t.default), float(t.low), float(t.high), bool(t.log),
                         float(t.minimum), bool(t.strict)) for t in ctrl.tunable_gains()}


@dataclass(frozen=True)
class SearchSpace:
    """The coordinates searched, in order; maps between gains, the unit cube and controller options."""

    controller: str
    gains: tuple

    @property
    def names(self) -> tuple:
        return tuple(g.name for g in self.gains)

    @property
    def dim(self) -> int:
        return len(self.gains)

    def to_unit(self, values: dict) -> np.ndarray:
        """The unit-cube point of ``{name: value}`` (outside ``[0, 1]`` where a value is outside its range)."""
        with np.errstate(divide="ignore"):       # a model value of 0 on a log range: -inf, clipped by the caller
            return np.array([float(g.to_unit(values[g.name])) for g in self.gains])

    def from_unit(self, u) -> dict:
        """``{name: value}`` of a unit-cube point (clipped to ``[0, 1]``: the range's ends)."""
        u = np.asarray(u, dtype=float)
        return {g.name: float(g.from_unit(u[i])) for i, g in enumerate(self.gains)}

    def baseline(self) -> dict:
        """``{name: the model's value}``."""
        return {g.name: g.default for g in self.gains}

    def options(self, values: dict, ctrl) -> dict:
        """The controller options that set ``values`` where they differ from the model's (``ctrl``, the built
        controller): ``{"k1": [2.0], "kappa": [1.2, 0.05]}``; the baseline's are ``{}``, the model itself."""
        from aftc_sym.controllers._tunable import gain_options

        changed = {g.name: float(values[g.name]) for g in self.gains if float(values[g.name]) != g.default}
        return gain_options(ctrl, changed) if changed else {}

    def to_json(self) -> list:
        return [g.to_json() for g in self.gains]


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParameterError(f"--tune {what}: expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"--tune {what}: must be finite, got {text!r}")
    return v


def parse_tune(text: str | None, controller: str, ctrl) -> SearchSpace:
    """``NAME=LO:HI[:log],...`` (None: the default set over the default ranges) -> :class:`SearchSpace`.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> cl = load_model("hps")
    >>> sp = parse_tune("k1=1:20:log,eta=5:30", "aftc", cl.controller)
    >>> sp.names, sp.gains[0].log, sp.gains[1].log
    (('k1', 'eta'), True, False)
    """
    known = tunable_gains(ctrl)
    if not known:
        raise ParameterError(f"controller {controller!r} declares no tunable gains")
    if text is None:
        return SearchSpace(controller, tuple(known.values()))
    gains = []
    seen = set()
    for item in text.split(","):
        name, sep, rng = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"--tune: expected NAME=LO:HI[:log][,NAME=LO:HI[:log]...], got {item!r}")
        if name not in known:
            raise ParameterError(f"--tune {name}: not a tunable gain of controller {controller!r}; tunable: "
                                 f"{', '.join(known)}")
        if name in seen:
            raise ParameterError(f"--tune {name} given twice")
        seen.add(name)
        parts = rng.split(":")
        if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2].strip() not in ("log", "lin", "linear")):
            raise ParameterError(f"--tune {name}: expected LO:HI or LO:HI:log, got {rng!r}")
        lo, hi = _number(parts[0], f"{name} LO"), _number(parts[1], f"{name} HI")
        log = len(parts) == 3 and parts[2].strip() == "log"
        if not lo < hi:
            raise ParameterError(f"--tune {name}: LO must be < HI, got {lo:g}:{hi:g}")
        g0 = known[name]
        if log and lo <= 0:
            raise ParameterError(f"--tune {name}: a log range needs LO > 0, got LO = {lo:g}")
        op = ">" if g0.strict else ">="
        if lo < g0.minimum or (g0.strict and lo == g0.minimum):
            raise ParameterError(f"--tune {name}: the gain must be {op} {g0.minimum:g}, so LO must be {op} "
                                 f"{g0.minimum:g}, got LO = {lo:g}")
        gains.append(Gain(name, g0.option, g0.index, g0.default, lo, hi, log, g0.minimum, g0.strict))
    return SearchSpace(controller, tuple(gains))
