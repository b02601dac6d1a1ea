"""Plant descriptions of the class of Eq. (14) / Eq. (43), and the example plants.

``X1' = X2``, ``X2' = F(X, t, p) + D(X, t, p) + G(X, t, p) U`` with ``G``
nonsingular. ``F`` and ``G`` are known to the controller; the disturbance ``D``
belongs to the simulated plant only. ``p`` are named parameters that a
simulation can change per run (and a batch per trajectory). The simulated
plant and the controller each get their own vector of them: the plant's truth
(``p_plant``) and what the controller believes (``p_model``, from which it
computes ``F`` and ``G``); both default to the nominal values.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable, Mapping

import casadi as ca
import numpy as np

from ..core._settle import check_settle_tol
from ..core._validate import ModelTypeError, ParameterError, check_bounds, check_finite_scalar

__all__ = ["Plant", "hps", "pendulum", "PLANTS"]

_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


def _box(box, m: int) -> tuple:
    """``((lo, hi), ...)`` for each of the ``m`` states, from one pair or ``m`` pairs."""
    arr = np.asarray(box, dtype=float)
    if arr.shape == (2,):
        arr = np.tile(arr, (m, 1))
    if arr.shape != (m, 2) or not np.all(np.isfinite(arr)) or not np.all(arr[:, 0] < arr[:, 1]):
        raise ParameterError(f"box must be one (lo, hi) pair with lo < hi or {m} of them, got {box!r}")
    return tuple((float(lo), float(hi)) for lo, hi in arr)


class _Params(dict):
    """The parameter mapping handed to ``f``, ``g`` and ``d``: a mistyped name is a clear error."""

    def __init__(self, plant: str, part: str, values: dict):
        super().__init__(values)
        self.plant, self.part = plant, part

    def __missing__(self, key):
        raise ParameterError(f"plant {self.plant!r}: {self.part}(x1, x2, t, p) reads parameter {key!r}, which "
                             f"the plant does not define; its parameters: {list(self)}")


@dataclass(frozen=True, eq=False)
class Plant:
    """A second-order plant ``X1' = X2, X2' = F + D + G U`` (Eq. 14, Eq. 43).

    Parameters
    ----------
    name : str
        C identifier prefix for everything generated from this plant
        (lower case, e.g. ``"hps"``).
    n : int
        Dimension of ``X1`` (and of ``U``).
    params : mapping of str to float
        Named parameters with their nominal values, in a fixed order.
    f, g, d : callable
        ``f(x1, x2, t, p)`` -> SX (n), ``g(x1, x2, t, p)`` -> SX (n x n),
        ``d(x1, x2, t, p)`` -> SX (n). ``p`` is a dict name -> SX scalar.
    x0 : sequence of float
        Default initial state ``(X1(0), X2(0))``, length 2n.
    d_bound : tuple of float, optional
        Known true bound ``|D| <= b0 + b1 ||x|| (+ b2 ...)`` for the nominal
        parameters, used by checks and documentation only, never by the controller.
    description : str
        One line for help texts.
    units : tuple of str, optional
        Units of ``X1``, ``X2`` and ``U`` for axis labels, e.g.
        ``("rad", "rad/s", "N m")``; empty strings when unitless (default).
    box : tuple, optional
        The region of initial states that batch studies and checks draw from:
        one ``(lo, hi)`` pair for every state, or one pair per state
        (``2n`` pairs). Default ``(-3, 3)``.
    horizon : float
        The default simulated time in s of checks and studies (default 10).
    settle_tol : float or (float, float), optional
        This plant's default settle tolerance: one number on ``||x||`` or two,
        on ``||x1||`` and ``||x2||`` (for states in different units, e.g. rad
        and rad/s); default the toolkit's :data:`aftc_sym.SETTLE_TOL` on ``||x||``.
    dt : float, optional
        The default RK4 step of the compiled batch studies (``batch``,
        ``montecarlo``) in s; default 1e-3. A plant whose sign-law band at
        1e-3 sits on its settle tolerance declares a finer one.
    bounds : mapping of str to tuple, optional
        Physical ranges of parameters: ``{name: (lo, hi)}`` for ``lo < value <
        hi`` (``None`` for no bound), or ``(lo, hi, False)`` to include the
        ends (``{"m": (0, None), "c": (0, None, False)}``: a mass > 0, a
        friction >= 0). A value outside is refused wherever parameters are
        set (``--param``, ``--model-param``, per-trajectory tables).
    magnitudes : tuple of float, optional
        State magnitudes beyond the ``box`` at which the model is still valid
        and ``aftc verify`` may evaluate it (points with every state at
        ``+-m``, all sign combinations of ``X1`` and ``X2``). Off (empty) by
        default: a model valid only near its box (Euler angles, which are
        singular at ``|pitch| = pi/2``) is never evaluated beyond it. Each
        must be finite and > 0.

    Examples
    --------
    >>> p = hps()
    >>> p.name, p.n, list(p.params)[:3]
    ('hps', 1, ['a', 'b', 'q'])
    """

    name: str
    n: int
    params: Mapping[str, float]
    f: Callable
    g: Callable
    d: Callable
    x0: tuple = ()
    d_bound: tuple = ()
    description: str = ""
    units: tuple = ("", "", "")
    box: tuple = (-3.0, 3.0)
    horizon: float = 10.0
    bounds: Mapping = field(default_factory=dict)
    settle_tol: tuple = ()
    dt: float | None = None
    magnitudes: tuple = ()
    _sym: dict = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ParameterError(f"name must match {_NAME_RE.pattern} (a C identifier prefix), got {self.name!r}")
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ParameterError(f"n must be an integer >= 1, got {self.n!r}")
        object.__setattr__(self, "n", int(self.n))
        params = dict(self.params)
        for k, v in params.items():
            if not isinstance(k, str) or not _NAME_RE.match(k):
                raise ParameterError(f"parameter name must match {_NAME_RE.pattern}, got {k!r}")
            params[k] = check_finite_scalar(f"parameter {k}", v)
        object.__setattr__(self, "params", params)
        x0 = tuple(check_finite_scalar("x0", v) for v in self.x0) if len(self.x0) else (0.0,) * (2 * self.n)
        if len(x0) != 2 * self.n:
            raise ParameterError(f"x0 must have length 2n = {2 * self.n}, got {len(x0)}")
        object.__setattr__(self, "x0", x0)
        for key in ("f", "g", "d"):
            if not callable(getattr(self, key)):
                raise ModelTypeError(f"plant.{key} must be a function (x1, x2, t, p) -> expression, got "
                                     f"{type(getattr(self, key)).__name__}")
        units = tuple(self.units)
        if len(units) != 3 or not all(isinstance(u, str) for u in units):
            raise ParameterError(f"units must be three strings (X1, X2, U), got {self.units!r}")
        object.__setattr__(self, "units", units)
        object.__setattr__(self, "box", _box(self.box, 2 * self.n))
        object.__setattr__(self, "horizon", check_finite_scalar("horizon", self.horizon, low=0))
        # () or None: no tolerance of its own (the toolkit's SETTLE_TOL applies)
        unset = self.settle_tol is None or (isinstance(self.settle_tol, (tuple, list)) and len(self.settle_tol) == 0)
        object.__setattr__(self, "settle_tol",
                           () if unset else check_settle_tol(self.settle_tol, name="plant settle_tol"))
        if self.dt is not None:
            dt = check_finite_scalar("dt", self.dt, low=0)
            if not dt > 0 or dt > self.horizon:
                raise ParameterError(f"plant dt must be in (0, horizon = {self.horizon:g}] s, got {self.dt!r}")
            object.__setattr__(self, "dt", dt)
        bounds = {}
        for k, b in dict(self.bounds or {}).items():
            if k not in params:
                raise ParameterError(f"bounds name an unknown parameter {k!r}; parameters: {list(params)}")
            if not isinstance(b, (tuple, list)) or len(b) not in (2, 3):
                raise ParameterError(f"bounds[{k!r}] must be (lo, hi) or (lo, hi, open), got {b!r}")
            lo, hi = (None if v is None else float(v) for v in b[:2])
            bounds[k] = (lo, hi, bool(b[2]) if len(b) == 3 else True)
        object.__setattr__(self, "bounds", bounds)
        if isinstance(self.magnitudes, (str, bytes)) or np.ndim(self.magnitudes) != 1:
            raise ParameterError(f"magnitudes must be a sequence of numbers > 0, got {self.magnitudes!r}")
        object.__setattr__(self, "magnitudes", tuple(check_finite_scalar("magnitudes", m, low=0)
                                                     for m in self.magnitudes))
        for k, v in params.items():
            self.check_values(k, v, what="nominal parameter")
        # Build the expressions once, on fixed symbols, and check their shapes.
        x1 = ca.SX.sym("x1", self.n)
        x2 = ca.SX.sym("x2", self.n)
        t = ca.SX.sym("t")
        p = ca.SX.sym("p", len(params))
        exprs = {}
        for key, shape in (("f", (self.n, 1)), ("g", (self.n, self.n)), ("d", (self.n, 1))):
            pd = _Params(self.name, key, {k: p[i] for i, k in enumerate(params)})
            where = f"plant {self.name!r}: {key}(x1, x2, t, p)"
            try:
                raw = getattr(self, key)(x1, x2, t, pd)
            except ParameterError:
                raise
            except Exception as exc:
                if "truth value" in str(exc):
                    # CasADi's own text names a C++ source line; what the user needs is the remedy
                    raise ParameterError(f"{where} branches on a symbolic value (a Python if, and/or, min/max or "
                                         f"abs() of a comparison on x1, x2, t or p): the arguments are CasADi "
                                         f"symbols, which have no truth value; write the branch as "
                                         f"ca.if_else(condition, a, b) (or ca.fmin/ca.fmax)") from None
                first = (str(exc).strip().splitlines() or [""])[0]
                raise ParameterError(f"{where} failed on symbolic arguments: {type(exc).__name__}: {first}") from exc
            if raw is None:
                raise ParameterError(f"{where} returned None (no return statement?); it must return a CasADi "
                                     f"expression of shape {shape}")
            try:
                e = ca.SX(raw)
            except Exception:
                raise ParameterError(f"{where} returned {type(raw).__name__}, not a CasADi expression or numbers "
                                     f"of shape {shape}") from None
            if e.shape != shape:
                raise ParameterError(f"plant {self.name!r}: {key} must have shape {shape}, got {e.shape}")
            exprs[key] = e
        object.__setattr__(self, "_sym", dict(x1=x1, x2=x2, t=t, p=p, **exprs))

    @property
    def n_params(self) -> int:
        return len(self.params)

    @property
    def param_names(self) -> tuple:
        return tuple(self.params)

    @property
    def p_nominal(self) -> np.ndarray:
        return np.array(list(self.params.values()), dtype=float)

    def param_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Nominal parameters with ``overrides`` applied; unknown names and values out of bounds are errors."""
        p = dict(self.params)
        for k, v in (overrides or {}).items():
            if k not in p:
                raise ParameterError(f"unknown parameter {k!r} for plant {self.name!r}; known: {list(p)}")
            p[k] = check_finite_scalar(f"parameter {k}", v)
            self.check_values(k, p[k])
        return np.array(list(p.values()), dtype=float)

    def check_values(self, name: str, values, *, what: str = "parameter") -> None:
        """Refuse values of parameter ``name`` (a number or an array) outside its :attr:`bounds`.

        Examples
        --------
        >>> pendulum().check_values("m", [0.5, 1.0])
        >>> pendulum().check_values("m", -1.0)
        Traceback (most recent call last):
        ...
        aftc_sym.core._errors.ParameterError: plant 'pendulum': parameter m must be > 0, got -1.0
        """
        check_bounds(f"plant {self.name!r}", self.bounds.get(name), name, values, what=what)

    def expressions(self, x1, x2, t, p):
        """``(F, G, D)`` substituted at the given (symbolic) arguments."""
        s = self._sym
        out = ca.substitute([s["f"], s["g"], s["d"]], [s["x1"], s["x2"], s["t"], s["p"]], [x1, x2, t, p])
        return tuple(out)

    def known(self, x1, x2, t, p):
        """``(F, G)``: what a controller computes, here with the parameters ``p`` it believes."""
        s = self._sym
        return tuple(ca.substitute([s["f"], s["g"]], [s["x1"], s["x2"], s["t"], s["p"]], [x1, x2, t, p]))

    def open_loop_rhs(self, x, t, p, u=0, *, disturbance: bool = True):
        """``x' `` of Eq. (14) with input ``u`` (0: uncontrolled) and, unless switched off, the disturbance."""
        x1, x2 = x[: self.n], x[self.n :]
        f, g, d = self.expressions(x1, x2, t, p)
        acc = f + d if disturbance else f
        return ca.vertcat(x2, acc + ca.mtimes(g, u * ca.DM.ones(self.n) if np.isscalar(u) else u))

    def state_labels(self) -> tuple:
        """Axis labels of ``X1`` and ``X2`` with their units (``x1 (rad)``)."""
        return tuple(f"{b} ({u})" if u else b for b, u in zip(("x1", "x2"), self.units[:2]))


# -- the paper's example ------------------------------------------------------

def hps() -> Plant:
    """Chaotic horizontal platform system, Eq. (50), with the paper's disturbance.

    ``x2' = -a x2 - b sin x1 + q cos x1 sin x1 + h cos(w t) + d + u``, ``g = 1``,
    ``d = d_x2 sin(d_w1 t) x2 + d_0 cos(d_w0 t)`` = ``0.2 sin(3t) x2 + 0.1 cos(2t)``,
    so ``|d| <= 0.1 + 0.2 ||x||``.
    """

    def f(x1, x2, t, p):
        return -p["a"] * x2 - p["b"] * ca.sin(x1) + p["q"] * ca.cos(x1) * ca.sin(x1) + p["h"] * ca.cos(p["w"] * t)

    def g(x1, x2, t, p):
        return ca.SX(1)

    def d(x1, x2, t, p):
        return p["d_x2"] * ca.sin(p["d_w1"] * t) * x2 + p["d_0"] * ca.cos(p["d_w0"] * t)

    return Plant(
        name="hps",
        n=1,
        params={"a": 4 / 3, "b": 3.776, "q": 4.6e-6, "h": 34 / 3, "w": 1.8,
                "d_x2": 0.2, "d_w1": 3.0, "d_0": 0.1, "d_w0": 2.0},
        f=f, g=g, d=d,
        x0=(-2.0, 1.0),
        d_bound=(0.1, 0.2),
        description="chaotic horizontal platform system, Eq. (50)",
        units=("rad", "rad/s", "rad/s^2"),
        # sin, cos and polynomials: the model holds at any state, so verify also tries |x| = 1e3, 1e6
        magnitudes=(1e3, 1e6),
    )


def pendulum() -> Plant:
    """Damped pendulum with input gain: ``x2' = -(g0/l) sin x1 - c x2 + u/(m l^2) + d``.

    ``G = 1/(m l^2)`` is not 1, so the ``-G^-1`` of Eq. (29) is exercised.
    ``d = d_0 sin(d_w t) + d_x2 x2 cos(t)``, so ``|d| <= d_0 + d_x2 ||x||``.
    """

    def f(x1, x2, t, p):
        return -(p["g0"] / p["l"]) * ca.sin(x1) - p["c"] * x2

    def g(x1, x2, t, p):
        return 1 / (p["m"] * p["l"] ** 2)

    def d(x1, x2, t, p):
        return p["d_0"] * ca.sin(p["d_w"] * t) + p["d_x2"] * x2 * ca.cos(t)

    return Plant(
        name="pendulum",
        n=1,
        params={"g0": 9.81, "l": 0.5, "m": 0.8, "c": 0.1, "d_0": 0.3, "d_w": 2.0, "d_x2": 0.1},
        f=f, g=g, d=d,
        x0=(1.0, 0.0),
        d_bound=(0.3, 0.1),
        description="damped pendulum with input gain 1/(m l^2)",
        units=("rad", "rad/s", "N m"),
        bounds={"l": (0, None), "m": (0, None), "c": (0, None, False)},
        magnitudes=(1e3, 1e6),     # as hps: valid at any state
    )


PLANTS = {"hps": hps, "pendulum": pendulum}
