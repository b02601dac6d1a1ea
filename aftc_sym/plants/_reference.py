"""References for trajectory tracking: ``R(t)``, ``R'(t)``, ``R''(t)`` as CasADi expressions of time.

Remark 4 says the method serves "stabilization or trajectory tracking". The
surface and the law stay those of Eqs. (44)-(49), written in the error
coordinates ``E1 = X1 - R``, ``E2 = X2 - R'``, and the law gains the
feed-forward ``-R''`` inside the bracket of Eq. (46) (see
:meth:`aftc_sym.AFTCLaw.control`). Regulation is no reference at all
(``R = 0``, the paper's law unchanged).

A reference is a small frozen object of ``n`` axes with :meth:`Reference.terms`
giving ``(R, R', R'')`` at a (symbolic) time, each an ``n x 1`` SX column, so
every back end derives the same values from the same expressions: CVODES and
RK4 integrate them, the generated closed-loop step and the SIMD kernel
compute them per time step, and the firmware test loop evaluates them with
CasADi's generated C (``<m>_reference``) and hands them to the controller per
sample. A reference is chosen by name with its parameters
(:func:`make_reference`, ``aftc ... --reference sine --ref-param
amplitude=0.5``); each parameter takes one value for every axis or one value
per axis.

==============  ================================================================
``setpoint``    ``R = value``, ``R' = R'' = 0``
``sine``        ``R = offset + amplitude sin(2 pi frequency t + phase)``,
                frequency in Hz, phase in rad
``quintic``     a rest-to-rest move from ``start`` to ``end`` over
                ``[t0, t0 + duration]``, ``R = start + (end - start) q(tau)`` with
                ``q = 10 tau^3 - 15 tau^4 + 6 tau^5`` and
                ``tau = (t - t0) / duration`` clipped to ``[0, 1]``: position,
                velocity and acceleration are continuous and the velocity and
                acceleration are 0 at both ends
==============  ================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..core._catalog import REFERENCE_PARAMS
from ..core._errors import ModelTypeError, ParameterError
from ..core._validate import reject_unknown

__all__ = ["REFERENCES", "Quintic", "Reference", "SetPoint", "Sinusoid", "make_reference", "reference_from_json"]


def _axes(kind: str, name: str, value, n: int | None) -> np.ndarray:
    """``value`` as a float vector of ``n`` axes (a single value is taken for every axis)."""
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        raise ModelTypeError(f"reference {kind!r}: {name} must be a number or a sequence of numbers, "
                             f"got {value!r}") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ParameterError(f"reference {kind!r}: {name} must be one value or one per axis, got {value!r}")
    if n is not None and arr.size not in (1, n):
        raise ParameterError(f"reference {kind!r}: {name} must have 1 or n = {n} values, got {arr.size} "
                             f"({arr.tolist()})")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"reference {kind!r}: {name} must be finite, got {arr.tolist()}")
    return arr


def _dim(kind: str, values: dict, n: int | None) -> int:
    sizes = {v.size for v in values.values() if v.size > 1}
    if len(sizes) > 1:
        raise ParameterError(f"reference {kind!r}: parameters give different numbers of axes "
                             f"{ {k: v.size for k, v in values.items()} }")
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError(f"reference {kind!r}: n must be an integer >= 1, got {n!r}")
        return int(n)
    return sizes.pop() if sizes else 1


def _column(values: np.ndarray):
    return ca.DM(values.reshape(-1, 1))


class Reference:
    """Base class of the references: ``n`` axes, a ``kind``, and ``terms(t) -> (R, R', R'')``.

    Subclasses are frozen dataclasses whose fields are float vectors of
    length ``n``; :attr:`param_names` lists them in order.
    """

    kind = "reference"
    param_names: tuple = ()
    n: int = 1

    def terms(self, t):  # pragma: no cover - abstract
        """``(R, R', R'')`` at time ``t`` (SX scalar), each an ``n x 1`` SX column."""
        raise NotImplementedError

    def params(self) -> dict:
        """``{parameter: list of n floats}`` (JSON types)."""
        return {k: getattr(self, k).tolist() for k in self.param_names}

    def to_json(self) -> dict:
        """``{"kind": ..., "params": {...}}``: what a :class:`~aftc_sym.ModelSpec` records."""
        return {"kind": self.kind, "params": self.params()}

    def describe(self) -> str:
        def fmt(v):
            return f"{v[0]:g}" if np.all(v == v[0]) else "(" + ", ".join(f"{x:g}" for x in v) + ")"

        return f"{self.kind} reference: " + ", ".join(f"{k} {fmt(getattr(self, k))}" for k in self.param_names)

    def _init(self, values: dict, n) -> None:
        arrays = {k: _axes(self.kind, k, v, n) for k, v in values.items()}
        n = _dim(self.kind, arrays, n)
        for k, v in arrays.items():
            object.__setattr__(self, k, np.full(n, v[0]) if v.size == 1 else v.copy())
        object.__setattr__(self, "n", n)


@dataclass(frozen=True, eq=False)
class SetPoint(Reference):
    """A constant set point: ``R = value``, ``R' = R'' = 0``.

    Parameters
    ----------
    value : float or sequence of float
        One value for every axis, or one per axis.
    n : int, optional
        Number of axes (default: the length of ``value``).

    Examples
    --------
    >>> import casadi as ca
    >>> ref = SetPoint(value=(0.5, -0.25))
    >>> r, rd, rdd = ref.terms(ca.SX.sym("t"))
    >>> ref.n, ca.evalf(r).full().ravel().tolist(), ca.evalf(rd).full().ravel().tolist()
    (2, [0.5, -0.25], [0.0, 0.0])
    """

    value: object = 0.0
    n: int | None = None

    kind = "setpoint"
    param_names = REFERENCE_PARAMS["setpoint"]

    def __post_init__(self):
        self._init({"value": self.value}, self.n)

    def terms(self, t):
        zero = ca.DM.zeros(self.n, 1)
        return ca.SX(_column(self.value)), ca.SX(zero), ca.SX(zero)


@dataclass(frozen=True, eq=False)
class Sinusoid(Reference):
    """``R = offset + amplitude sin(2 pi frequency t + phase)`` on every axis.

    Parameters
    ----------
    amplitude : float or sequence of float
        >= 0, in the units of ``X1``.
    frequency : float or sequence of float
        >= 0, in Hz.
    offset : float or sequence of float
        Centre of the motion (default 0).
    phase : float or sequence of float
        In rad (default 0).
    n : int, optional
        Number of axes (default: the longest parameter).

    Examples
    --------
    >>> import casadi as ca, math
    >>> ref = Sinusoid(amplitude=2.0, frequency=0.5, offset=1.0)
    >>> t = ca.SX.sym("t")
    >>> f = ca.Function("r", [t], list(ref.terms(t)))
    >>> [round(float(v), 12) for v in f(0.5)]          # quarter period: peak, R' = 0, R'' = -A w^2
    [3.0, 0.0, -19.739208802179]
    """

    amplitude: object = 0.0
    frequency: object = 0.0
    offset: object = 0.0
    phase: object = 0.0
    n: int | None = None

    kind = "sine"
    param_names = REFERENCE_PARAMS["sine"]

    def __post_init__(self):
        self._init({k: getattr(self, k) for k in self.param_names}, self.n)
        for k in ("amplitude", "frequency"):
            v = getattr(self, k)
            if not np.all(v >= 0):
                raise ParameterError(f"reference 'sine': {k} must be >= 0, got {v.tolist()}")

    def terms(self, t):
        w = _column(2 * math.pi * self.frequency)
        a = _column(self.amplitude)
        arg = w * t + _column(self.phase)
        s, c = ca.sin(arg), ca.cos(arg)
        return _column(self.offset) + a * s, (a * w) * c, -(a * w * w) * s


@dataclass(frozen=True, eq=False)
class Quintic(Reference):
    """A smooth rest-to-rest move from ``start`` to ``end`` over ``[t0, t0 + duration]``.

    ``R = start + (end - start)(10 tau^3 - 15 tau^4 + 6 tau^5)`` with
    ``tau = (t - t0)/duration`` clipped to ``[0, 1]``; ``R'`` and ``R''`` are
    its derivatives, 0 at both ends, so position, velocity and acceleration
    are continuous for all ``t``.

    Parameters
    ----------
    start, end : float or sequence of float
        Positions before and after the move.
    duration : float or sequence of float
        Length of the move in s, > 0.
    t0 : float or sequence of float
        Start of the move in s, >= 0 (default 0).
    n : int, optional
        Number of axes (default: the longest parameter).

    Examples
    --------
    >>> import casadi as ca
    >>> ref = Quintic(start=0.0, end=1.0, duration=2.0, t0=1.0)
    >>> t = ca.SX.sym("t")
    >>> f = ca.Function("r", [t], list(ref.terms(t)))
    >>> [[round(float(v), 12) for v in f(tt)] for tt in (0.0, 2.0, 5.0)]   # before, half-way, after
    [[0.0, 0.0, 0.0], [0.5, 0.9375, 0.0], [1.0, 0.0, 0.0]]
    """

    start: object = 0.0
    end: object = 0.0
    duration: object = 1.0
    t0: object = 0.0
    n: int | None = None

    kind = "quintic"
    param_names = REFERENCE_PARAMS["quintic"]

    def __post_init__(self):
        self._init({k: getattr(self, k) for k in self.param_names}, self.n)
        if not np.all(self.duration > 0):
            raise ParameterError(f"reference 'quintic': duration must be > 0, got {self.duration.tolist()}")
        if not np.all(self.t0 >= 0):
            raise ParameterError(f"reference 'quintic': t0 must be >= 0, got {self.t0.tolist()}")

    def terms(self, t):
        T = _column(self.duration)
        step = _column(self.end - self.start)
        tau = ca.fmin(ca.fmax((t - _column(self.t0)) / T, 0), 1)
        tau2 = tau * tau
        q = tau2 * tau * (10 + tau * (-15 + 6 * tau))
        dq = tau2 * (30 + tau * (-60 + 30 * tau))
        ddq = tau * (60 + tau * (-180 + 120 * tau))
        return _column(self.start) + step * q, (step / T) * dq, (step / (T * T)) * ddq


#: References by name (``--reference NAME``).
REFERENCES = {"setpoint": SetPoint, "sine": Sinusoid, "quintic": Quintic}


def make_reference(kind: str, *, n: int | None = None, **params) -> Reference | None:
    """The reference ``kind`` with ``params`` (``"none"``: regulation, returns None).

    Unknown kinds and unknown parameters are errors naming the known ones.

    Examples
    --------
    >>> make_reference("sine", n=2, amplitude=(0.5, 0.3), frequency=0.25).amplitude.tolist()
    [0.5, 0.3]
    >>> make_reference("none") is None
    True
    """
    if kind in (None, "none"):
        if params:
            raise ParameterError(f"reference 'none' (regulation) takes no parameters, got {sorted(params)}")
        return None
    if kind not in REFERENCES:
        raise ParameterError(f"reference must be one of {['none', *REFERENCES]}, got {kind!r}")
    cls = REFERENCES[kind]
    reject_unknown(f"reference {kind!r}", params, cls.param_names)
    return cls(**params, n=n)


def reference_from_json(d, *, n: int | None = None) -> Reference | None:
    """The reference a ``{"kind": ..., "params": {...}}`` record describes (``{"kind": "none"}``: None)."""
    if not isinstance(d, dict) or "kind" not in d:
        raise ParameterError(f"a reference record must be {{'kind': ..., 'params': {{...}}}}, got {d!r}")
    return make_reference(d["kind"], n=n, **(d.get("params") or {}))
