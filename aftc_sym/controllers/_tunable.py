"""Tunable gains: the gains of a controller that may change at run time, with their default tuning ranges.

A controller declares which of its options are gains a tuner may change
without rebuilding the code (:meth:`Controller.tunable_gains`): the surface,
reaching and adaptation gains of the AFTC law (``k1..k4``, ``eta``,
``kappa``, the initial estimates ``b_hat0``), the baselines' surface gains,
``eta`` and the fixed switching gain ``k_sw``, the bounds of ``aftc_fixed``
and the LQR gains ``kp``, ``kd``; ``rho`` only where the boundary layer uses
it. Exponents (``alpha1``, ``q_p``, ``p_q``) are not tunable at run time:
they decide which power functions the code evaluates (``sqrt``, ``cbrt`` or
``pow``), so they stay compiled in.

Every tunable gain is one scalar with a name:

* a per-axis gain (``k1``, ``eta``, ``c``, ...) is one name for every axis
  where the axes share a value (the paper's Remark 4 gives the same gains to
  every axis), otherwise one name per axis, ``k1_0``, ``k1_1``, ...;
* a gain with one value per regressor is one name per value: ``kappa0``,
  ``kappa1``, ``bounds0``, ..., and ``b_hat0_0``, ``b_hat0_1`` for the
  initial estimates (an underscore where the option's name ends in a digit).

The default tuning range, documented here and used by ``aftc tune`` unless a
range is given: for a gain that must be > 0, ``[d/4, 4 d]`` on a log scale
around the model's value ``d`` (a factor of 4 either way); for a gain that may
be 0 (``b_hat0``, ``k_sw``, ``bounds``), ``[0, 4 d]`` on a linear scale, or
``[0, 1]`` where ``d = 0``.

``target`` says where a gain enters: ``"gain"`` is an element of the
controller's run-time gain vector (:meth:`Controller.gain_layout`), which a
closed loop built with ``gain_names`` reads from its ``p_gain`` input;
``"state"`` is an element of the controller's initial state (``b_hat0``),
which a batch sets per trajectory in ``xa(0)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core._errors import ParameterError

__all__ = ["TunableGain", "RANGE_FACTOR", "tunable_from_options", "check_gain_values", "gain_options"]

#: The default tuning range of a positive gain is ``[d / RANGE_FACTOR, d * RANGE_FACTOR]`` (log scale).
RANGE_FACTOR = 4.0


@dataclass(frozen=True)
class TunableGain:
    """One tunable scalar gain of a controller.

    Attributes
    ----------
    name : str
        ``k1``, ``kappa0``, ``b_hat0_1``, ``k1_0`` (per axis, where the axes differ).
    option : str
        The controller option it sets (``k1``, ``kappa``, ``b_hat0``).
    index : int or None
        The element of the option's vector it sets; None: every element (a per-axis gain shared by the axes).
    default : float
        The model's value.
    low, high : float
        The default tuning range.
    log : bool
        True where the default range is searched on a log scale.
    minimum : float
        The gain must exceed ``minimum`` (``>=`` if not ``strict``).
    strict : bool
    target : {"gain", "state"}
        An element of the gain vector (``layout`` names it) or of the initial state (``layout`` names the block).
    layout : str
        The gain-layout entry or the state block.
    """

    name: str
    option: str
    index: int | None
    default: float
    low: float
    high: float
    log: bool
    minimum: float = 0.0
    strict: bool = True
    target: str = "gain"
    layout: str = ""

    def check(self, value, *, where: str = "") -> None:
        """A ParameterError naming the gain, its allowed range and the value, unless ``value`` is allowed."""
        arr = np.asarray(value, dtype=float)
        ok = np.isfinite(arr) & ((arr > self.minimum) if self.strict else (arr >= self.minimum))
        if not np.all(ok):
            bad = arr.ravel()[~ok.ravel()]
            op = ">" if self.strict else ">="
            rows = ""
            if arr.ndim and arr.size > 1:
                rows = f" (rows {np.nonzero(~ok.ravel())[0][:10].tolist()})"
            raise ParameterError(f"gain {self.name}{where} must be finite and {op} {self.minimum:g}, got "
                                 f"{float(bad[0])!r}{rows}")

    def range_text(self) -> str:
        return f"{self.low:.6g}:{self.high:.6g}" + (":log" if self.log else "")


def _element_names(option: str, size: int) -> list:
    sep = "_" if option[-1].isdigit() else ""
    return [f"{option}{sep}{i}" for i in range(size)]


def tunable_from_options(entries) -> tuple:
    """Tunable gains from ``(option, values, kind, strict, target, layout)`` entries.

    ``kind`` is ``"axis"`` (one name when the axes share the value) or
    ``"vector"`` (one name per element); ``strict`` True for a gain that must be
    > 0, False for one that may be 0.
    """
    out = []
    for option, values, kind, strict, target, layout in entries:
        v = np.atleast_1d(np.asarray(values, dtype=float))
        if kind == "axis" and np.all(v == v[0]):
            items = [(option, None, float(v[0]))]
        elif v.size == 1 and kind == "scalar":
            items = [(option, None, float(v[0]))]
        else:
            items = [(nm, i, float(x)) for i, (nm, x) in enumerate(zip(_element_names(option, v.size), v))]
        for nm, idx, d in items:
            if strict:
                low, high, log = d / RANGE_FACTOR, d * RANGE_FACTOR, True
            else:
                low, high, log = 0.0, (RANGE_FACTOR * d if d > 0 else 1.0), False
            out.append(TunableGain(nm, option, idx, d, low, high, log, 0.0, bool(strict), target, layout or option))
    return tuple(out)


def _by_name(ctrl) -> dict:
    return {g.name: g for g in ctrl.tunable_gains()}


def check_gain_values(ctrl, values: dict) -> dict:
    """``{name: float}`` checked against ``ctrl``'s tunable gains (unknown names, shape, range)."""
    known = _by_name(ctrl)
    out = {}
    for k, v in dict(values).items():
        if k not in known:
            raise ParameterError(f"unknown tunable gain {k!r} of controller {ctrl.kind!r}; tunable: "
                                 f"{', '.join(known) or 'none'}")
        try:
            x = float(np.asarray(v, dtype=float))
        except (TypeError, ValueError):
            raise ParameterError(f"gain {k} must be one number, got {v!r}") from None
        known[k].check(x)
        out[k] = x
    return out


def gain_options(ctrl, values: dict) -> dict:
    """The controller options (``{"kappa": [2.0, 0.05]}``) that set the tunable gains ``values``.

    Options not named keep the controller's current values; a per-axis name sets every axis.
    """
    known = _by_name(ctrl)
    values = check_gain_values(ctrl, values)
    opts = {}
    for k, x in values.items():
        g = known[k]
        if g.option not in opts:
            opts[g.option] = np.atleast_1d(np.asarray(ctrl.option_value(g.option), dtype=float)).copy()
        if g.index is None:
            opts[g.option][:] = x
        else:
            opts[g.option][g.index] = x
    return {k: (float(v[0]) if ctrl.option_is_scalar(k) else v.tolist()) for k, v in opts.items()}
