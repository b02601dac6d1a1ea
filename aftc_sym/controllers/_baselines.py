"""The controllers the paper argues against, beside the AFTC law in the same framework.

Every baseline is a :class:`~aftc_sym.Controller`, so it runs through the same
closed loop, CVODES and RK4 references, generated C, SIMD kernel and firmware
wrapper as the AFTC law. Each knows the plant's nominal ``F`` and ``G`` (with
the parameters it believes, ``p_model``), works in the tracking errors
``E1 = X1 - R``, ``E2 = X2 - R'`` with the feed-forward ``R''`` (regulation:
``R = 0``), and, except LQR, has the AFTC law's reaching term ``eta S`` and a
*fixed* switching gain ``K`` in place of the adaptive estimates:

    U = -G^-1 [ F - R'' + N(E1, E2) + eta S + K sw(S) ]

where ``N`` is the surface's equivalent term (what ``S' = 0`` asks of ``E2'``)
and ``sw`` is ``sign``, the boundary layer ``S/(|S|+rho)`` of Remark 2 or, in
the sampled controller step, the implicit projection of
:mod:`aftc_sym.controllers._implicit` (``clip(S_k / (Ts mu K), -1, 1)``, ``mu`` the surface's
reaching factor, :meth:`SlidingModeBaseline.reaching_factor`). Per
surface (``x^[a] = sign(x)|x|^a``, element by element for ``n > 1``):

========  ====================================  ============================================
kind      surface ``S``                         equivalent term ``N``
========  ====================================  ============================================
smc       ``E2 + c E1``                         ``c E2``
tsm       ``E2 + beta E1^[q/p]``                ``beta (q/p) |E1|^(q/p-1) E2``  (singular)
ftsm      ``E2 + alpha E1 + beta E1^[q/p]``     ``alpha E2 + beta (q/p) |E1|^(q/p-1) E2``
ntsm      ``E1 + (1/beta) E2^[p/q]``            ``beta (q/p) E2^[2-p/q]`` (Feng, Yu, Man)
========  ====================================  ============================================

The TSM and FTSM term is infinite at ``E1 = 0`` with ``E2 != 0`` (the
singularity of Remark 1). It is written as it is, ``|E1|^(q/p-1)`` with no
regularisation, so that its non-finite control shows in every back end and is
reported (:mod:`aftc_sym.simulation._metrics`), never hidden.

``aftc_fixed`` is the AFTC surface and law with the estimates frozen at given
bounds (what the adaptation brings, isolated), and ``lqr`` is state feedback on
the feedback-linearised plant, ``U = G^-1 (-F + R'' - Kp E1 - Kd E2)``, with
``(Kp, Kd)`` from ``control.lqr`` on the double integrator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from fractions import Fraction

import casadi as ca
import numpy as np

from ._controller import SWITCHES, ControlInputs, Controller, sym
from ..core._catalog import CONTROLLER_TITLES
from ..core._errors import ParameterError
from ..core._layout import Block, axis_names
from ._implicit import implicit_projection, require_sample_period
from ._law import REGRESSORS, AFTCLaw, paper_law
from ._power import signed_power
from ._surface import GAIN_NAMES as SURFACE_GAINS
from ..core._validate import ModelTypeError, _fmt, as_vector, check_finite_scalar, check_int, check_nonnegative, \
    check_positive

__all__ = ["SlidingModeBaseline", "LinearSMC", "TerminalSMC", "FastTerminalSMC", "NonsingularTSM",
           "FixedBoundAFTC", "LQRFeedback", "CONTROLLERS", "make_controller", "needs_bounds", "default_controllers",
           "controller_option_names", "lqr_gains"]


def _apply_g_inverse(ci: ControlInputs, bracket, n: int):
    """``-G^-1 bracket``: a division for n = 1, a linear solve otherwise (never an explicit inverse)."""
    return -bracket / ci.g if n == 1 else -ca.solve(ci.g, bracket)


@dataclass(frozen=True, eq=False)
class SlidingModeBaseline(Controller):
    """Common part of the sliding-mode baselines: reaching term, fixed switching gain, switch, limits.

    Subclasses define the surface (:meth:`surface`), its equivalent term
    (:meth:`equivalent`) and their own gains; they have no controller state.

    Parameters
    ----------
    n : int
        Dimension of ``X1`` (and ``U``).
    eta : float or sequence of float
        Reaching gain (``eta S`` in the bracket), > 0; default 15 as the paper's AFTC law.
    k_sw : float or sequence of float
        Fixed switching gain ``K`` (the bound on the disturbance the designer
        must know beforehand), >= 0; default 1.
    switch : {"sign", "boundary", "implicit"}
        ``sign(S)``, Remark 2's ``S/(|S|+rho)``, or the implicit projection of
        the sampled step (refused in continuous time).
    rho : float
        Boundary-layer width, > 0.
    u_min, u_max : float or sequence of float, optional
        Actuator limits (none by default).
    """

    n: int = 1
    eta: object = 15.0
    k_sw: object = 1.0
    switch: str = "sign"
    rho: float = 0.01
    u_min: object = None
    u_max: object = None

    #: the surface's own gains (run-time, one per axis) and exponents (compiled in); class attributes
    surface_gains = ()
    exponents = ()
    _COMMON = ("eta", "k_sw", "switch", "rho", "u_min", "u_max")

    def __post_init__(self):
        n = check_int("n", self.n, low=1)
        object.__setattr__(self, "n", n)
        if self.switch not in SWITCHES:
            raise ParameterError(f"switch must be one of {SWITCHES}, got {self.switch!r}")
        eta = as_vector("eta", self.eta, n)
        check_positive("eta", eta)
        k_sw = as_vector("k_sw", self.k_sw, n)
        check_nonnegative("k_sw", k_sw)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "k_sw", k_sw)
        object.__setattr__(self, "rho", check_finite_scalar("rho", self.rho, low=0))
        for name in self.surface_gains:
            v = as_vector(name, getattr(self, name), n)
            check_positive(name, v)
            object.__setattr__(self, name, v)
        self._check_exponents()
        self._limits(self, n)

    def _check_exponents(self):
        pass

    @property
    def option_names(self) -> tuple:
        return self.surface_gains + self.exponents + self._COMMON

    # -- the Controller interface ------------------------------------------------------
    def gain_layout(self) -> tuple:
        n = self.n
        return tuple((g, n) for g in self.surface_gains) + (("eta", n), ("k_sw", n), ("rho", 1))

    def gains(self) -> dict:
        g = {name: getattr(self, name).copy() for name in self.surface_gains}
        g.update(eta=self.eta.copy(), k_sw=self.k_sw.copy(), rho=np.array([self.rho]))
        return g

    def gain_bounds(self) -> dict:
        out = {name: (0.0, True) for name in self.surface_gains + ("eta", "rho")}
        out["k_sw"] = (0.0, False)
        return out

    def tunable_entries(self) -> tuple:
        # the surface's gains, eta and K; rho where the boundary layer reads it. The exponents stay compiled in.
        out = tuple((g, getattr(self, g), "axis", True, "gain", g) for g in self.surface_gains)
        out += (("eta", self.eta, "axis", True, "gain", "eta"), ("k_sw", self.k_sw, "axis", False, "gain", "k_sw"))
        if self.switch == "boundary":
            out += (("rho", [self.rho], "scalar", True, "gain", "rho"),)
        return out

    def options(self) -> dict:
        d = {"controller": self.kind}
        d.update({name: getattr(self, name).tolist() for name in self.surface_gains})
        d.update({name: float(getattr(self, name)) for name in self.exponents})
        d.update(eta=self.eta.tolist(), k_sw=self.k_sw.tolist(), switch=self.switch, rho=self.rho,
                 u_min=None if self.u_min is None else self.u_min.tolist(),
                 u_max=None if self.u_max is None else self.u_max.tolist())
        return d

    def name_suffix(self) -> str:
        return {"boundary": "_bl", "implicit": "_im"}.get(self.switch, "") + super().name_suffix()

    def switching(self, s, gains=None, *, threshold=None):
        if self.switch == "sign":
            return ca.sign(s)
        if self.switch == "implicit":
            return implicit_projection(s, threshold)
        rho = self.rho if gains is None else gains["rho"]
        return s / (ca.fabs(s) + sym(rho))

    # -- what a surface provides ----------------------------------------------------------
    def surface(self, e1, e2, gains):
        raise NotImplementedError

    def equivalent(self, e1, e2, gains):
        raise NotImplementedError

    def reaching_factor(self, e1, e2, gains):
        """``mu >= 0`` of the reaching law ``S' = mu (-eta S - K sw(S) + D)`` this control imposes.

        With ``U`` as below, ``E2' = -N - eta S - K sw(S) + D``. A surface
        ``S = E2 + c(E1)`` (smc, tsm, ftsm) has ``S' = E2' + c'(E1) E2 = E2' + N``,
        so ``mu = 1``; the NTSM overrides this.
        """
        return 1

    def control(self, ci: ControlInputs):
        gn = ci.gains
        s = self.surface(ci.e1, ci.e2, gn)
        threshold = None
        if self.switch == "implicit":
            # the band Ts mu K of the implicit reaching law (I), per axis (aftc_sym.controllers._implicit)
            threshold = require_sample_period(ci.ts) * self.reaching_factor(ci.e1, ci.e2, gn) * sym(gn["k_sw"])
        bracket = ci.f + self.equivalent(ci.e1, ci.e2, gn) + sym(gn["eta"]) * s \
            + sym(gn["k_sw"]) * self.switching(s, gn, threshold=threshold)
        if ci.rdd is not None:
            bracket = bracket - ci.rdd
        return self.saturate(_apply_g_inverse(ci, bracket, self.n)), s

    def _law_text(self) -> str:
        law = {"sign": "sign", "boundary": f"boundary layer rho = {self.rho:g}", "implicit": "implicit"}[self.switch]
        return f"eta = {_fmt(self.eta)}, K = {_fmt(self.k_sw)}, {law}"


def _rational(a: float) -> float:
    """``a`` rounded to the nearest small rational when within 1e-12 (2 - 5/3 is 1/3, not 1/3 - 1 ulp)."""
    fr = Fraction(a).limit_denominator(64)
    return float(fr) if abs(float(fr) - a) < 1e-12 else a


def _check_ratio(name: str, value, low: float, high: float) -> float:
    v = check_finite_scalar(name, value)
    if not low < v < high:
        raise ParameterError(f"{name} must be in ({low:g}, {high:g}), got {v!r}")
    return v


@dataclass(frozen=True, eq=False)
class LinearSMC(SlidingModeBaseline):
    """Conventional sliding mode: ``S = E2 + c E1``; on ``S = 0``, ``E1`` decays as ``exp(-c t)``.

    Examples
    --------
    >>> law = LinearSMC(c=2)
    >>> law.gain_labels(), law.n_state
    (('c', 'eta', 'k_sw', 'rho'), 0)
    """

    c: object = 2.0
    kind = "smc"
    surface_gains = ("c",)

    def surface(self, e1, e2, gains):
        return e2 + sym(gains["c"]) * e1

    def equivalent(self, e1, e2, gains):
        return sym(gains["c"]) * e2

    def describe(self) -> str:
        return f"SMC, linear surface s = x2 + c x1, c = {_fmt(self.c)}, {self._law_text()}"


@dataclass(frozen=True, eq=False)
class TerminalSMC(SlidingModeBaseline):
    """Terminal sliding mode: ``S = E2 + beta E1^[q/p]``, finite time on ``S = 0``, singular at ``E1 = 0``.

    The equivalent term ``beta (q/p) |E1|^(q/p-1) E2`` is infinite where
    ``E1 = 0`` and ``E2 != 0`` (Remark 1); it is left as it is.

    Examples
    --------
    >>> import casadi as ca
    >>> law = TerminalSMC()
    >>> f = ca.Function("n", [e1 := ca.SX.sym("e1"), e2 := ca.SX.sym("e2")],
    ...                 [law.equivalent(e1, e2, law.numeric_gains())])
    >>> float(f(0.0, 1.0)), round(float(f(1.0, 1.0)), 12)
    (inf, 1.2)
    """

    beta: object = 2.0
    q_p: float = 0.6
    kind = "tsm"
    surface_gains = ("beta",)
    exponents = ("q_p",)
    rk4_rtol = 1e-2
    rk4_note = "|x1|^(q/p-1) in u is not Lipschitz at x1 = 0: RK4 loses its order there"
    rounding_sensitive = True
    rounding_note = ("|x1|^(q/p-1) amplifies a last-bit difference once |x1| < 1e-7, so trajectories of two "
                     "correct implementations part near the origin")
    rounding_radius = 1e-3

    def _check_exponents(self):
        object.__setattr__(self, "q_p", _check_ratio("q_p", self.q_p, 0.0, 1.0))

    def _power_term(self, e1, e2, gains):
        # beta (q/p) |E1|^(q/p - 1) E2: d/dt of beta E1^[q/p]; pow(0, negative) = inf, deliberately
        return sym(gains["beta"]) * self.q_p * ca.fabs(e1) ** (self.q_p - 1.0) * e2

    def surface(self, e1, e2, gains):
        return e2 + sym(gains["beta"]) * signed_power(e1, self.q_p)

    def equivalent(self, e1, e2, gains):
        return self._power_term(e1, e2, gains)

    def describe(self) -> str:
        return f"TSM, s = x2 + beta x1^[q/p], beta = {_fmt(self.beta)}, q/p = {self.q_p:g}, {self._law_text()}"


@dataclass(frozen=True, eq=False)
class FastTerminalSMC(TerminalSMC):
    """Fast terminal sliding mode: ``S = E2 + alpha E1 + beta E1^[q/p]``; the TSM's singular term stays."""

    alpha: object = 2.0
    kind = "ftsm"
    surface_gains = ("alpha", "beta")

    def surface(self, e1, e2, gains):
        return e2 + sym(gains["alpha"]) * e1 + sym(gains["beta"]) * signed_power(e1, self.q_p)

    def equivalent(self, e1, e2, gains):
        return sym(gains["alpha"]) * e2 + self._power_term(e1, e2, gains)

    def describe(self) -> str:
        return (f"FTSM, s = x2 + alpha x1 + beta x1^[q/p], alpha = {_fmt(self.alpha)}, beta = {_fmt(self.beta)}, "
                f"q/p = {self.q_p:g}, {self._law_text()}")


@dataclass(frozen=True, eq=False)
class NonsingularTSM(SlidingModeBaseline):
    """Nonsingular TSM of Feng, Yu and Man (the paper's reference 19): ``S = E1 + (1/beta) E2^[p/q]``.

    With ``1 < p/q < 2`` the equivalent term ``beta (q/p) E2^[2-p/q]`` has a
    positive exponent, so the control is finite everywhere.
    """

    beta: object = 2.0
    p_q: float = 5.0 / 3.0
    kind = "ntsm"
    surface_gains = ("beta",)
    exponents = ("p_q",)
    rk4_rtol = 1e-2
    rk4_note = "x2^[2-p/q] in u is not Lipschitz at x2 = 0: RK4 loses its order there"

    def _check_exponents(self):
        object.__setattr__(self, "p_q", _check_ratio("p_q", self.p_q, 1.0, 2.0))

    def surface(self, e1, e2, gains):
        return e1 + signed_power(e2, self.p_q) / sym(gains["beta"])

    def equivalent(self, e1, e2, gains):
        return sym(gains["beta"]) / self.p_q * signed_power(e2, _rational(2.0 - self.p_q))

    def reaching_factor(self, e1, e2, gains):
        # S = E1 + (1/beta) E2^[p/q]: S' = E2 + (p/q)/beta |E2|^(p/q-1) E2', and with E2' = -N - eta S - K sw + D,
        # N = beta (q/p) E2^[2-p/q], the E2 terms cancel: S' = mu (-eta S - K sw + D), mu = (p/q)/beta |E2|^(p/q-1)
        # (>= 0, 0 at E2 = 0 where the band of the implicit law closes and sigma = sign(S)).
        return self.p_q / sym(gains["beta"]) * ca.fabs(e2) ** _rational(self.p_q - 1.0)

    def describe(self) -> str:
        return f"NTSM, s = x1 + (1/beta) x2^[p/q], beta = {_fmt(self.beta)}, p/q = {self.p_q:g}, {self._law_text()}"


@dataclass(frozen=True, eq=False)
class FixedBoundAFTC(AFTCLaw):
    """The AFTC surface and law of Eqs. (16), (29) with the estimates frozen at ``bounds``.

    No adaptation (Eqs. 30-31 switched off): the bracket's bound term is
    ``(sum_i bounds_i phi_i) sw(S)`` with the designer's bounds; the state is
    ``z`` alone. Compared with ``aftc`` it isolates what the adaptive laws
    bring; with the true bounds it is the law a designer who knew them would use.

    Parameters
    ----------
    bounds : sequence of float
        One per regressor, each >= 0 (the paper's example: the true 0.1, 0.2).
    """

    bounds: object = None
    kind = "aftc_fixed"
    option_names = ("k1", "k2", "k3", "k4", "alpha1", "alpha2", "eta", "bounds", "switch", "rho", "regressors",
                    "u_min", "u_max")

    def __post_init__(self):
        super().__post_init__()
        if self.dead_zone is not None or self.leakage is not None:
            raise ParameterError("aftc_fixed has no adaptation: dead_zone and leakage do not apply")
        nb = len(REGRESSORS[self.regressors][0])
        if self.bounds is None:
            raise ParameterError(f"aftc_fixed needs bounds (one per regressor {REGRESSORS[self.regressors][0]}, "
                                 f"each >= 0): the plant declares no d_bound of {nb} values; give them with "
                                 f"--gain bounds={','.join(['B'] * nb)} (aftc compare: --gain "
                                 f"aftc_fixed.bounds={','.join(['B'] * nb)}; Python: bounds=...)")
        b = as_vector("bounds", self.bounds, nb)
        check_nonnegative("bounds", b)
        object.__setattr__(self, "bounds", b)

    def state_blocks(self) -> tuple:
        return (Block("z", self.n, axis_names("z", self.n)),)

    def gain_layout(self) -> tuple:
        n, nb = self.n, self.n_estimates
        return (("k1", n), ("k2", n), ("k3", n), ("k4", n), ("eta", n), ("bounds", nb), ("rho", 1))

    def gains(self) -> dict:
        g = self.surface.gains()
        g.update(eta=self.eta.copy(), bounds=self.bounds.copy(), rho=np.array([self.rho]))
        return g

    def gain_bounds(self) -> dict:
        out = {k: (0.0, True) for k in (*SURFACE_GAINS, "eta", "rho")}
        out["bounds"] = (0.0, False)
        return out

    def tunable_entries(self) -> tuple:
        out = self._surface_entries()
        out += (("bounds", self.bounds, "vector", False, "gain", "bounds"),)
        return out + self._rho_entry()

    def initial_state(self) -> np.ndarray:
        return np.zeros(self.n)

    def options(self) -> dict:
        d = super().options()
        for k in ("kappa", "b_hat0", "dead_zone", "leakage", "adapt"):
            d.pop(k, None)
        d["bounds"] = self.bounds.tolist()
        return d

    def _replace(self, **options):
        if "regressors" in options and options["regressors"] != self.regressors:
            # another number of regressors: the bounds must be given anew (kappa is unused here)
            options.setdefault("bounds", None)
            options["kappa"] = np.ones(len(REGRESSORS[options["regressors"]][0])) \
                if options["regressors"] in REGRESSORS else self.kappa
        return super()._replace(**options)

    def control(self, ci: ControlInputs):
        frozen = dict(ci.xc, b_hat=ci.gains["bounds"])
        return super().control(replace(ci, xc=frozen))

    def state_rate(self, ci: ControlInputs, s) -> dict:
        return {"z": self.surface.equivalent_term(ci.e1, ci.e2, {k: ci.gains[k] for k in SURFACE_GAINS})}

    def describe(self) -> str:
        law = {"sign": "sign law", "boundary": f"boundary layer rho = {self.rho:g}",
               "implicit": "implicit switch"}[self.switch]
        return f"AFTC with fixed bounds {_fmt(self.bounds)} (no adaptation), {law}"


def lqr_gains(q, r: float) -> tuple:
    """``(Kp, Kd)`` of ``control.lqr`` on the double integrator ``e1' = e2, e2' = v``.

    With ``Q = diag(q1, q2)`` and ``R = r`` the Riccati solution is closed
    form, ``Kp = sqrt(q1/r)``, ``Kd = sqrt(q2/r + 2 Kp)``; the test suite
    checks ``control.lqr`` against it.

    Examples
    --------
    >>> kp, kd = lqr_gains((900.0, 229.0), 1.0)
    >>> round(kp, 9), round(kd, 9)
    (30.0, 17.0)
    """
    import control

    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K, _, _ = control.lqr(A, B, np.diag(np.asarray(q, dtype=float)), np.array([[float(r)]]))
    K = np.asarray(K, dtype=float).ravel()
    return float(K[0]), float(K[1])


@dataclass(frozen=True, eq=False)
class LQRFeedback(Controller):
    """LQR on the feedback-linearised plant: ``U = G^-1 (-F + R'' - Kp E1 - Kd E2)``.

    The plant's known part is cancelled and each axis becomes the double
    integrator ``E1'' = v`` (plus the disturbance), stabilised by the LQR gain
    for the weights ``Q = diag(q)``, ``R = r``. The defaults ``q = (900, 229)``,
    ``r = 1`` give ``Kp = 30``, ``Kd = 17``: closed-loop poles at -2 and -15,
    those of the linear sliding mode's ``c = 2`` and ``eta = 15``, so that the
    two differ only by the switching term. No robust term: the disturbance is
    rejected only as far as the linear gains reach.

    The returned "sliding variable" is ``E2 + (Kp/Kd) E1``, the combination
    ``v = -Kd S`` feeds back.
    """

    n: int = 1
    q: object = (900.0, 229.0)
    r: float = 1.0
    u_min: object = None
    u_max: object = None
    kp: object = None
    kd: object = None

    kind = "lqr"
    option_names = ("q", "r", "u_min", "u_max", "kp", "kd")

    def __post_init__(self):
        object.__setattr__(self, "n", check_int("n", self.n, low=1))
        q = as_vector("q", self.q, 2)
        check_positive("q", q)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "r", check_finite_scalar("r", self.r, low=0))
        kp, kd = lqr_gains(q, self.r)
        # kp, kd given (a tuned pair, aftc tune) replace the Riccati solution's; None keeps it
        for name in ("kp", "kd"):
            v = getattr(self, name)
            if v is not None:
                v = check_finite_scalar(name, v, low=0)
                object.__setattr__(self, name, v)
        object.__setattr__(self, "_k", (kp if self.kp is None else self.kp, kd if self.kd is None else self.kd))
        self._limits(self, self.n)

    @property
    def gain_kp(self) -> float:
        """``Kp`` in effect: ``kp`` if given, else the Riccati solution's."""
        return self._k[0]

    @property
    def gain_kd(self) -> float:
        """``Kd`` in effect: ``kd`` if given, else the Riccati solution's."""
        return self._k[1]

    def gain_layout(self) -> tuple:
        return (("kp", self.n), ("kd", self.n))

    def gains(self) -> dict:
        return {"kp": np.full(self.n, self.gain_kp), "kd": np.full(self.n, self.gain_kd)}

    def tunable_entries(self) -> tuple:
        return (("kp", [self.gain_kp], "scalar", True, "gain", "kp"), ("kd", [self.gain_kd], "scalar", True, "gain", "kd"))

    def option_value(self, option):
        return {"kp": self.gain_kp, "kd": self.gain_kd}.get(option) if option in ("kp", "kd") \
            else super().option_value(option)

    def option_is_scalar(self, option) -> bool:
        return option in ("kp", "kd", "r")

    def gain_bounds(self) -> dict:
        return {"kp": (0.0, True), "kd": (0.0, True)}

    def options(self) -> dict:
        # kp, kd only where given, so that the plain LQR's options (and hashes) stay as they were
        return {"controller": self.kind, "q": self.q.tolist(), "r": self.r,
                "u_min": None if self.u_min is None else self.u_min.tolist(),
                "u_max": None if self.u_max is None else self.u_max.tolist(),
                **{k: getattr(self, k) for k in ("kp", "kd") if getattr(self, k) is not None}}

    def control(self, ci: ControlInputs):
        gn = ci.gains
        kp, kd = sym(gn["kp"]), sym(gn["kd"])
        bracket = ci.f + kp * ci.e1 + kd * ci.e2
        if ci.rdd is not None:
            bracket = bracket - ci.rdd
        return self.saturate(_apply_g_inverse(ci, bracket, self.n)), ci.e2 + kp / kd * ci.e1

    def describe(self) -> str:
        return (f"LQR on the feedback-linearised plant, Q = diag({_fmt(self.q)}), R = {self.r:g}: "
                f"Kp = {self.gain_kp:.6g}, Kd = {self.gain_kd:.6g}")


# -- the registry ---------------------------------------------------------------------------

def _shared(base: Controller, n: int) -> dict:
    """Options a baseline takes over from the model's own controller: reaching gain, switch, limits."""
    out = {}
    if isinstance(base, (AFTCLaw, SlidingModeBaseline)):
        out.update(eta=base.eta, switch=base.switch, rho=base.rho)
    out.update(u_min=base.u_min, u_max=base.u_max)
    return {k: v for k, v in out.items() if v is not None}


def _sliding(cls):
    def build(base, plant):
        return cls(n=plant.n, **_shared(base, plant.n))
    return build


def _aftc(base, plant):
    if isinstance(base, AFTCLaw) and not isinstance(base, FixedBoundAFTC):
        return base
    return paper_law(plant.n).replace(**_shared(base, plant.n))


def _aftc_fixed(base, plant, bounds=None):
    law = _aftc(base, plant)
    nb = law.n_estimates
    if bounds is None:
        bounds = tuple(plant.d_bound) if len(plant.d_bound) == nb else None
    fields = {k: getattr(law, k) for k in ("surface", "eta", "kappa", "switch", "rho", "regressors", "u_min",
                                           "u_max")}
    return FixedBoundAFTC(bounds=bounds, **fields)


def needs_bounds(name: str, base: Controller, plant) -> bool:
    """True when ``name`` is ``aftc_fixed`` and ``plant`` declares no ``d_bound`` it could freeze the estimates at.

    Such a controller can only be built with ``bounds`` given; the default
    controller sets of ``compare`` and ``montecarlo`` skip it with a note.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> cl = load_model("hps")                  # declares d_bound = (0.1, 0.2)
    >>> needs_bounds("aftc_fixed", cl.controller, cl.plant), needs_bounds("smc", cl.controller, cl.plant)
    (False, False)
    """
    if name != "aftc_fixed":
        return False
    return len(plant.d_bound) != _aftc(base, plant).n_estimates


def default_controllers(base: Controller, plant, gains=None) -> tuple:
    """``(names, notes)``: every controller of :data:`CONTROLLERS` that can be built for ``plant``.

    ``aftc_fixed`` needs bounds: on a plant without ``d_bound`` it is left out
    (with a note saying how to include it) unless ``gains["aftc_fixed"]`` gives
    ``bounds``.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> cl = load_model("hps")
    >>> names, notes = default_controllers(cl.controller, cl.plant)
    >>> names == list(CONTROLLERS), notes
    (True, [])
    """
    names, notes = [], []
    for name in CONTROLLERS:
        if needs_bounds(name, base, plant) and "bounds" not in dict((gains or {}).get(name) or {}):
            nb = _aftc(base, plant).n_estimates
            notes.append(f"aftc_fixed left out: plant {plant.name!r} declares no d_bound to freeze its {nb} "
                         f"estimates at; to include it give --gain aftc_fixed.bounds={','.join(['B'] * nb)}")
            continue
        names.append(name)
    return names, notes


def controller_option_names(name: str, base: Controller, plant) -> tuple:
    """The options controller ``name`` takes, as built for ``plant`` (without building one that cannot be).

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> cl = load_model("hps")
    >>> "bounds" in controller_option_names("aftc_fixed", cl.controller, cl.plant)
    True
    """
    if needs_bounds(name, base, plant):
        return FixedBoundAFTC.option_names
    ctrl = make_controller(name, base, plant)
    return tuple(ctrl.option_names) + tuple(n for n in ctrl.tunable_names() if n not in ctrl.option_names)


def _lqr(base, plant):
    if base.switch == "implicit":
        raise ParameterError("controller 'lqr' has no switching term, so switch='implicit' does not apply to it "
                             "(give a sliding-mode controller: aftc, aftc_fixed, smc, tsm, ftsm, ntsm)")
    return LQRFeedback(n=plant.n, u_min=base.u_min, u_max=base.u_max)


#: Controller name -> (builder(model's controller, plant) -> Controller, one line).
CONTROLLERS = {
    "aftc": (_aftc, CONTROLLER_TITLES["aftc"]),
    "aftc_fixed": (_aftc_fixed, CONTROLLER_TITLES["aftc_fixed"]),
    "smc": (_sliding(LinearSMC), CONTROLLER_TITLES["smc"]),
    "tsm": (_sliding(TerminalSMC), CONTROLLER_TITLES["tsm"]),
    "ftsm": (_sliding(FastTerminalSMC), CONTROLLER_TITLES["ftsm"]),
    "ntsm": (_sliding(NonsingularTSM), CONTROLLER_TITLES["ntsm"]),
    "lqr": (_lqr, CONTROLLER_TITLES["lqr"]),
}


def make_controller(name: str, base: Controller, plant, *, options=None) -> Controller:
    """The controller ``name`` (:data:`CONTROLLERS`) for ``plant``, sharing the model controller's options.

    ``options`` are that controller's own (``{"c": 3}`` for ``smc``, ``{"bounds": (...)}``
    for ``aftc_fixed``), applied as it is built: ``aftc_fixed`` on a plant
    without ``d_bound`` can be built only with ``bounds`` given.

    ``base`` is the model's own controller: a baseline takes over its reaching
    gain ``eta``, switch, ``rho`` and actuator limits, so that a comparison
    changes one thing, the law. ``"aftc"`` is ``base`` itself when that is an
    AFTC law.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> cl = load_model("hps")
    >>> make_controller("smc", cl.controller, cl.plant).describe()
    'SMC, linear surface s = x2 + c x1, c = 2.0, eta = 15.0, K = 1.0, sign'
    >>> make_controller("aftc_fixed", cl.controller, cl.plant).bounds.tolist()
    [0.1, 0.2]
    """
    if not isinstance(base, Controller):
        raise ModelTypeError(f"base must be a Controller, got {type(base).__name__}")
    if name not in CONTROLLERS:
        raise ParameterError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    options = dict(options or {})
    if name == "aftc_fixed" and "bounds" in options:
        # the bounds are needed to build it at all (a plant without d_bound), so they go in first
        ctrl = _aftc_fixed(base, plant, bounds=options.pop("bounds"))
    else:
        ctrl = CONTROLLERS[name][0](base, plant)
    return ctrl.replace(**options) if options else ctrl
