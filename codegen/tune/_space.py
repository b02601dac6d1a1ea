"""The search space of ``aftc tune``: which gains vary, over which range, in which coordinates.

A controller's tunable gains are scalar coordinates. A gain with one value
per axis (``k1``, ``eta``, ``c``, ``k_sw``) is one coordinate that sets every
axis to the same value; a gain with one value per regressor or weight
(``kappa``, ``bounds``, ``q``, ``b_hat0``) is one coordinate per element,
named like :meth:`aftc_sym.Controller.gain_labels` does (``kappa0``,
``kappa1``; ``b_hat0_0``, ``b_hat0_1``). Exponents (``alpha1``, ``q_p``) are not tunable: they pick the
power functions compiled into the kernels.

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

__all__ = ["Gain", "SearchSpace", "TUNABLE", "DEFAULT_FACTOR", "tunable_gains", "parse_tune"]

#: The gains ``aftc tune`` varies by default, per controller (the model's values are the baseline).
TUNABLE = {
    "aftc": ("k1", "k2", "k3", "k4", "eta", "kappa"),
    "aftc_fixed": ("k1", "k2", "k3", "k4", "eta", "bounds"),
    "smc": ("c", "eta", "k_sw"),
    "tsm": ("beta", "eta", "k_sw"),
    "ftsm": ("alpha", "beta", "eta", "k_sw"),
    "ntsm": ("beta", "eta", "k_sw"),
    "lqr": ("q", "r"),
}
#: Gains that may be tuned when asked (``--tune``) but are left out of the default set.
EXTRA = {"aftc": ("b_hat0",)}
#: Gains with one value per regressor or weight: one coordinate per element.
PER_ELEMENT = ("kappa", "bounds", "q", "b_hat0")
#: Lower end of each gain's domain and whether it is excluded: Eq. (16) k1..k4 > 0, Eq. (29) eta > 0,
#: Eqs. (30)-(31) kappa > 0 and b_hat(0) >= 0; the baselines' surface gains > 0, K >= 0; LQR weights > 0.
_DOMAIN = {"k_sw": False, "b_hat0": False, "bounds": False}
#: The default range: the model's value divided and multiplied by this, on a log scale.
DEFAULT_FACTOR = 4.0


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


def _coordinates(controller: str, ctrl, names) -> dict:
    """``{coordinate name: (option, index, model value)}`` for the options ``names`` of the built ``ctrl``."""
    opts = ctrl.options()
    out = {}
    for opt in names:
        if opt not in opts or opts[opt] is None:
            continue
        v = np.atleast_1d(np.asarray(opts[opt], dtype=float))
        if opt in PER_ELEMENT:
            for i, x in enumerate(v):
                # kappa0, kappa1 as gain_labels() names them; b_hat0_0 where the name ends in a digit
                out[f"{opt}_{i}" if opt[-1].isdigit() else f"{opt}{i}"] = (opt, i, float(x))
        else:
            # one value for every axis; the model's own per-axis values start the search at their geometric mean
            if np.all(v == v[0]):
                mid = float(v[0])
            else:
                mid = float(np.exp(np.mean(np.log(v)))) if np.all(v > 0) else float(np.mean(v))
            out[opt] = (opt, None, mid)
    return out


def tunable_gains(controller: str, ctrl) -> dict:
    """Every gain of ``controller`` (built as ``ctrl``) that ``--tune`` may name, with its default range.

    Returns ``({name: Gain}, [names of the default set])``: the default set (:data:`TUNABLE`) first, then the
    gains tuned only when asked (:data:`EXTRA`). A gain's default range is its model value divided and multiplied by
    :data:`DEFAULT_FACTOR` on a log scale; a model value of 0 gets ``[0, 1]``, linear.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> cl = load_model("hps")
    >>> g, default = tunable_gains("aftc", cl.controller)
    >>> default, list(g)[7:], (g["kappa1"].lo, g["kappa1"].hi, g["kappa1"].log)
    (['k1', 'k2', 'k3', 'k4', 'eta', 'kappa0', 'kappa1'], ['b_hat0_0', 'b_hat0_1'], (0.0125, 0.2, True))
    """
    out = {}
    for names, default in ((TUNABLE.get(controller, ()), True), (EXTRA.get(controller, ()), False)):
        for name, (opt, idx, v) in _coordinates(controller, ctrl, names).items():
            if v > 0:
                lo, hi, log = v / DEFAULT_FACTOR, v * DEFAULT_FACTOR, True
            else:
                lo, hi, log = 0.0, 1.0, False
            out[name] = (Gain(name, opt, idx, v, lo, hi, log), default)
    return {k: g for k, (g, _) in out.items()}, [k for k, (_, d) in out.items() if d]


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
        return np.array([float(g.to_unit(values[g.name])) for g in self.gains])

    def from_unit(self, u) -> dict:
        """``{name: value}`` of a unit-cube point (clipped to ``[0, 1]``: the range's ends)."""
        u = np.asarray(u, dtype=float)
        return {g.name: float(g.from_unit(u[i])) for i, g in enumerate(self.gains)}

    def baseline(self) -> dict:
        """``{name: the model's value}``."""
        return {g.name: g.default for g in self.gains}

    def options(self, values: dict, ctrl) -> dict:
        """The controller options that set ``values``, where they differ from the model's (``ctrl``, the built
        controller): ``{"k1": 2.0, "kappa": [1.2, 0.05]}``.

        Elements of a per-regressor gain that are not searched keep the model's value; a per-axis gain at its
        model value (:meth:`baseline`) keeps the model's own per-axis values, so that the baseline's options
        are ``{}``, the model itself.
        """
        opts = ctrl.options()
        out = {}
        for g in self.gains:
            model = [float(x) for x in np.atleast_1d(opts[g.option])]
            v = float(values[g.name])
            if g.index is None:
                if v != g.default:
                    out[g.option] = v
            else:
                cur = out.get(g.option, model)
                cur = list(cur)
                cur[g.index] = v
                if cur != model or g.option in out:
                    out[g.option] = cur
        return out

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
    known, default = tunable_gains(controller, ctrl)
    if not known:
        raise ParameterError(f"controller {controller!r} declares no tunable gains")
    if text is None:
        return SearchSpace(controller, tuple(known[k] for k in default))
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
        strict = _DOMAIN.get(g0.option, True)
        if log and lo <= 0:
            raise ParameterError(f"--tune {name}: a log range needs LO > 0, got LO = {lo:g}")
        if lo < 0 or (strict and lo == 0):
            raise ParameterError(f"--tune {name}: the gain must be {'> 0' if strict else '>= 0'}, so LO must be "
                                 f"{'> 0' if strict else '>= 0'}, got LO = {lo:g}")
        gains.append(Gain(name, g0.option, g0.index, g0.default, lo, hi, log))
    return SearchSpace(controller, tuple(gains))
