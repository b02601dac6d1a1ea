"""The adaptive finite-time control law: Eq. (29) with Eqs. (30)-(31), Remark 2, Remark 4.

Control, Eq. (29) / Eq. (46) (bracket and ``||x||`` restored, see docs/corrections.md):

    U = -G^-1 [ F - R'' + K1 E1^[A1] + K2 E2^[A2] + K3 E1 + K4 E1^3 + H S
                + (sum_i Bh_i phi_i(X1, X2)) sw(S) ]

with ``E1 = X1 - R``, ``E2 = X2 - R'`` (regulation: ``R = 0``, and the law is
the paper's), and adaptation, Eqs. (30)-(31) / (47)-(49):
``Bh_i' = kappa_i ||S|| phi_i(X1, X2)``.

The disturbance bound is a sum of unknown gains times known *regressors*
``phi_i`` of the measured state (the disturbance depends on the state, not on
the tracking error). The paper's scalar law uses ``phi = (1, ||x||)`` with
``x = (x1, x2)`` ("state_norm", Assumption 1 with the norm restored); Remark 4
uses ``phi = (1, ||X1||, ||X2||)`` ("split_norm"). One code path serves both.

``sw`` is ``sign`` (the paper's law) or the boundary layer ``S/(|S|+rho)`` of
Remark 2, element by element, or -- in the sampled controller step only -- the
implicit projection ``clip(S_k / (Ts K_k), -1, 1)`` of :mod:`aftc_sym.controllers._implicit`
with ``K_k = Bh_k . phi(x_k)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ._controller import SWITCHES, ControlInputs, Controller, estimate_block, sym
from ..core._layout import Block, axis_names
from ._implicit import ADAPTATIONS, implicit_projection, predicted_surface, require_sample_period
from ._power import safe_norm
from ._surface import GAIN_NAMES as SURFACE_GAINS
from ._surface import NTSMSurface
from ..core._validate import ModelTypeError, ParameterError, as_vector, check_finite_scalar, check_nonnegative, check_positive

__all__ = ["AFTCLaw", "REGRESSORS", "SWITCHES", "paper_law"]

REGRESSORS = {
    # name: (labels, builder(x1, x2) -> list of SX scalars)
    "state_norm": (("1", "||x||"), lambda x1, x2: [1, safe_norm(ca.vertcat(x1, x2))]),
    "split_norm": (("1", "||X1||", "||X2||"), lambda x1, x2: [1, safe_norm(x1), safe_norm(x2)]),
}

_SURFACE_OPTIONS = ("k1", "k2", "k3", "k4", "alpha1", "alpha2")


@dataclass(frozen=True, eq=False)
class AFTCLaw(Controller):
    """Adaptive finite-time sliding-mode control law, Eqs. (29)-(31).

    Parameters
    ----------
    surface : NTSMSurface
        The sliding surface of Eq. (16); fixes the dimension ``n``.
    eta : float or sequence of float
        Reaching gain (``H = diag(eta)``), > 0.
    kappa : sequence of float
        Adaptation gains, one per regressor, each > 0 (paper: ``kappa0 = 1``,
        ``kappa1 = 0.05``).
    b_hat0 : sequence of float
        Initial estimates, one per regressor, each >= 0 (paper: 0, 0).
    switch : {"sign", "boundary", "implicit"}
        ``"sign"`` is the paper's law; ``"boundary"`` is Remark 2's
        ``s/(|s|+rho)``, which continuous-time integrators (CVODES) can handle;
        ``"implicit"`` is the backward-Euler projection ``clip(s_k/(Ts K_k), -1, 1)``
        of the sampled controller step (:mod:`aftc_sym.controllers._implicit`), refused in
        continuous time.
    rho : float
        Boundary-layer width, > 0; used only when ``switch="boundary"``.
    regressors : {"state_norm", "split_norm"}
        ``(1, ||x||)`` as in the paper's scalar law, or ``(1, ||X1||, ||X2||)``
        as in Remark 4.
    u_min, u_max : float or sequence of float, optional
        Actuator limits. The paper has none (default); when given, ``U`` is
        saturated element by element -- an explicit, documented clip.
    dead_zone : float, optional
        ``epsilon > 0``: adaptation stops while ``||S|| < epsilon`` (a dead
        zone). Off by default (the paper's law). With measurement noise or a
        sample period ``|S|`` never reaches 0 and Eqs. (30)-(31) integrate
        for ever; the dead zone keeps the estimates bounded.
    leakage : float or sequence of float, optional
        ``sigma > 0``, one value or one per estimate: ``Bh_i' = kappa_i ||S||
        phi_i - sigma_i Bh_i`` (sigma-modification). Off by default. The
        estimates then stay bounded, and may decrease.
    adapt : {"measured", "predicted"}, optional
        With ``switch="implicit"``: what drives Eqs. (30)-(31) in the sampled
        step, the measured ``||S_k||`` or the predicted ``||S_{k+1}||`` of the
        implicit reaching law, which is 0 inside the band ``|S_k| <= Ts K_k``.
        Default (None): ``"predicted"`` with the implicit switch, the paper's
        ``"measured"`` otherwise (the only choice there). Why: on the paper's
        example it changes the 10 s run by little (settle time 2.539 s both at
        ``Ts = 1 ms``, ``b0_hat(10)`` 0.0848 against 0.0863) and it stops the
        noise below the band from feeding the estimates: over 24 h at 1 kHz
        with the measurement noise of the drift study ``b0_hat`` reaches 3.47
        against 98.0 with ``"measured"`` (README, the implicit switching term).
        See :attr:`adapt_mode` for the value in effect.

    Examples
    --------
    >>> law = AFTCLaw(NTSMSurface(), eta=15, kappa=(1, 0.05))
    >>> law.n_estimates, law.switch, law.gain_labels()
    (2, 'sign', ('k1', 'k2', 'k3', 'k4', 'eta', 'kappa0', 'kappa1', 'rho'))
    >>> law.replace(eta=20, k1=4).gains()["eta"].tolist(), law.replace(k1=4).surface.k1.tolist()
    ([20.0], [4.0])
    """

    surface: NTSMSurface
    eta: object = 15.0
    kappa: object = (1.0, 0.05)
    b_hat0: object = None
    switch: str = "sign"
    rho: float = 0.01
    regressors: str = "state_norm"
    u_min: object = None
    u_max: object = None
    dead_zone: object = None
    leakage: object = None
    adapt: object = None

    kind = "aftc"
    option_names = _SURFACE_OPTIONS + ("eta", "kappa", "b_hat0", "switch", "rho", "regressors", "u_min", "u_max",
                                       "dead_zone", "leakage", "adapt")

    def __post_init__(self):
        if not isinstance(self.surface, NTSMSurface):
            raise ModelTypeError(f"surface must be an NTSMSurface, got {type(self.surface).__name__}")
        n = self.surface.n
        if self.switch not in SWITCHES:
            raise ParameterError(f"switch must be one of {SWITCHES}, got {self.switch!r}")
        if self.adapt is not None and (not isinstance(self.adapt, str) or self.adapt not in ADAPTATIONS):
            raise ParameterError(f"adapt must be one of {ADAPTATIONS}, got {self.adapt!r}")
        if self.adapt == "predicted" and self.switch != "implicit":
            raise ParameterError(f"adapt='predicted' (the predicted |s_k+1| of the implicit law) needs "
                                 f"switch='implicit', got switch={self.switch!r}")
        if not isinstance(self.regressors, str) or self.regressors not in REGRESSORS:
            raise ParameterError(f"regressors must be one of {tuple(REGRESSORS)}, got {self.regressors!r}")
        nb = len(REGRESSORS[self.regressors][0])
        eta = as_vector("eta", self.eta, n)
        check_positive("eta", eta)
        kappa = as_vector("kappa", self.kappa, nb)
        check_positive("kappa", kappa)
        b0 = np.zeros(nb) if self.b_hat0 is None else as_vector("b_hat0", self.b_hat0, nb)
        check_nonnegative("b_hat0", b0)
        rho = check_finite_scalar("rho", self.rho, low=0)
        if self.dead_zone is not None:
            object.__setattr__(self, "dead_zone", check_finite_scalar("dead_zone", self.dead_zone, low=0))
        if self.leakage is not None:
            sigma = as_vector("leakage", self.leakage, nb)
            check_positive("leakage", sigma)
            object.__setattr__(self, "leakage", sigma)
        self._limits(self, n)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "kappa", kappa)
        object.__setattr__(self, "b_hat0", b0)
        object.__setattr__(self, "rho", rho)

    # -- the Controller interface ----------------------------------------------------
    @property
    def n(self) -> int:
        return self.surface.n

    @property
    def adapt_mode(self) -> str:
        """The adaptation in effect: ``adapt``, or its default (``"predicted"`` with the implicit switch)."""
        if self.adapt is not None:
            return self.adapt
        return "predicted" if self.switch == "implicit" else "measured"

    @property
    def n_estimates(self) -> int:
        return len(REGRESSORS[self.regressors][0])

    @property
    def nb(self) -> int:
        return self.n_estimates

    @property
    def regressor_labels(self) -> tuple:
        return REGRESSORS[self.regressors][0]

    def state_blocks(self) -> tuple:
        return (Block("z", self.n, axis_names("z", self.n)), estimate_block(self.n_estimates))

    def state_ranges(self, box) -> np.ndarray:
        """``Z`` over the mirror of the ``X2`` box (so ``S = X2 + Z`` of Eq. 16 takes both signs and 0);
        each estimate over ``[b_hat0_i, b_hat0_i + 2]`` (Eqs. 30-31 only raise them, without leakage)."""
        bx = np.asarray(box, dtype=float)[self.n: 2 * self.n]
        rows = [np.column_stack([-bx[:, 1], -bx[:, 0]])]
        for b in self.state_blocks()[1:]:
            b0 = self.b_hat0 if b.name == "b_hat" else np.zeros(b.size)
            rows.append(np.column_stack([b0, b0 + 2.0]))
        return np.vstack(rows)

    def gain_layout(self) -> tuple:
        n, nb = self.n, self.n_estimates
        layout = (("k1", n), ("k2", n), ("k3", n), ("k4", n), ("eta", n), ("kappa", nb), ("rho", 1))
        # the remedies are compiled in only when asked for: the paper's law keeps its gain vector
        if self.dead_zone is not None:
            layout += (("epsilon", 1),)
        if self.leakage is not None:
            layout += (("sigma", nb),)
        return layout

    def gains(self) -> dict:
        """Run-time gains: ``k1..k4`` (n each), ``eta`` (n), ``kappa`` (nb), ``rho`` (1), and with the
        remedies ``epsilon`` (1, the dead zone) and ``sigma`` (nb, the leakage)."""
        g = self.surface.gains()
        g.update(eta=self.eta.copy(), kappa=self.kappa.copy(), rho=np.array([self.rho]))
        if self.dead_zone is not None:
            g["epsilon"] = np.array([self.dead_zone])
        if self.leakage is not None:
            g["sigma"] = self.leakage.copy()
        return g

    def gain_bounds(self) -> dict:
        # Eq. (16): k1..k4 > 0; Eq. (29): eta > 0; Eqs. (30)-(31): kappa > 0; Remark 2: rho > 0;
        # the remedies: epsilon > 0, sigma > 0.
        return {k: (0.0, True) for k in ("k1", "k2", "k3", "k4", "eta", "kappa", "rho", "epsilon", "sigma")}

    def _surface_entries(self) -> tuple:
        s = self.surface
        return tuple((k, getattr(s, k), "axis", True, "gain", k) for k in SURFACE_GAINS) + \
            (("eta", self.eta, "axis", True, "gain", "eta"),)

    def _rho_entry(self) -> tuple:
        return (("rho", [self.rho], "scalar", True, "gain", "rho"),) if self.switch == "boundary" else ()

    def tunable_entries(self) -> tuple:
        # Eq. (16)'s k1..k4, Eq. (29)'s eta, Eqs. (30)-(31)'s kappa and the estimates' start b_hat(0); rho where
        # the boundary layer (Remark 2) reads it. alpha1, alpha2 pick the power functions: compiled in.
        out = self._surface_entries() + (("kappa", self.kappa, "vector", True, "gain", "kappa"),
                                         ("b_hat0", self.b_hat0, "vector", False, "state", "b_hat"))
        return out + self._rho_entry()

    def option_value(self, option):
        if option in _SURFACE_OPTIONS:
            return getattr(self.surface, option)
        return super().option_value(option)

    def initial_state(self) -> np.ndarray:
        """``(Z(0) = 0, Bh(0) = b_hat0)``."""
        return np.concatenate([np.zeros(self.n), self.b_hat0])

    def options(self) -> dict:
        s = self.surface
        return {
            "controller": self.kind,
            "k1": s.k1.tolist(), "k2": s.k2.tolist(), "k3": s.k3.tolist(), "k4": s.k4.tolist(),
            "alpha1": s.alpha1.tolist(), "alpha2": s.alpha2.tolist(),
            "eta": self.eta.tolist(), "kappa": self.kappa.tolist(), "b_hat0": self.b_hat0.tolist(),
            "switch": self.switch, "rho": self.rho, "regressors": self.regressors,
            "u_min": None if self.u_min is None else self.u_min.tolist(),
            "u_max": None if self.u_max is None else self.u_max.tolist(),
            "dead_zone": self.dead_zone,
            "leakage": None if self.leakage is None else self.leakage.tolist(),
            # only with the implicit law, so that the other laws' options (and hashes) stay as they were
            **({"adapt": self.adapt_mode} if self.switch == "implicit" else {}),
        }

    def _replace(self, **options):
        surf = {k: options.pop(k) for k in list(options) if k in _SURFACE_OPTIONS}
        surface = self.surface
        if surf:
            base = {k: getattr(surface, k) for k in _SURFACE_OPTIONS}
            if "alpha1" in surf and "alpha2" not in surf:
                base["alpha2"] = None            # follows alpha1 (Theorem 1)
            base.update(surf)
            surface = NTSMSurface(**base, n=surface.n)
        if "regressors" in options and options["regressors"] != self.regressors:
            # another number of estimates: kappa must be given anew; b_hat(0) defaults to 0
            options.setdefault("b_hat0", None)
        return replace(self, surface=surface, **options)

    def name_suffix(self) -> str:
        # boundary layer (Remark 2), dead zone, leakage and limits change the generated code
        return "".join(["_bl" if self.switch == "boundary" else "", "_im" if self.switch == "implicit" else "",
                        "_meas" if self.switch == "implicit" and self.adapt_mode == "measured" else "",
                        "_dz" if self.dead_zone is not None else "",
                        "_lk" if self.leakage is not None else "", super().name_suffix()])

    def describe(self) -> str:
        law = {"sign": "sign law", "boundary": f"boundary layer rho = {self.rho:g}",
               "implicit": f"implicit switch (adaptation on the {self.adapt_mode} |s|)"}[self.switch]
        extra = "".join([f", dead zone {self.dead_zone:g}" if self.dead_zone is not None else "",
                         f", leakage {', '.join(f'{v:g}' for v in self.leakage)}" if self.leakage is not None else ""])
        return f"AFTC, Eqs. (29)-(31), {law}{extra}"

    # -- the law -----------------------------------------------------------------------
    def regressor(self, x1, x2):
        """The regressor vector ``phi(X1, X2)`` (column of length ``n_estimates``)."""
        return ca.vertcat(*REGRESSORS[self.regressors][1](x1, x2))

    def switching(self, s, gains=None, *, bound=None, ts=None):
        """``sign(S)``, the boundary layer ``S/(|S|+rho)`` (Remark 2), element-wise, or the implicit
        ``clip(S_k/(Ts K_k), -1, 1)`` with ``K_k = bound`` (sampled step only: ``ts`` given)."""
        if self.switch == "sign":
            return ca.sign(s)
        if self.switch == "implicit":
            return implicit_projection(s, self._threshold(bound, ts))
        rho = self.rho if gains is None else gains["rho"]
        return s / (ca.fabs(s) + sym(rho))

    def _threshold(self, bound, ts):
        # Eq. (16) with Eq. (29): s' = x2' + z' = -eta s - K sign(s) + d, the reaching law (R) of
        # aftc_sym.controllers._implicit with mu = 1 (s contains x2 linearly, z' cancels the equivalent term); per axis
        # for Eq. (46) with the one K = Bh . phi shared by the axes. The band of (I) is Ts K.
        return require_sample_period(ts) * bound

    def control(self, ci: ControlInputs):
        """``U`` of Eq. (29) / Eq. (46) and ``S`` of Eq. (16), in error coordinates.

        ``ci.f`` (n) and ``ci.g`` (n x n) are the plant's known dynamics with the
        controller's parameters; the disturbance is never an argument.
        """
        gn = ci.gains
        s = self.surface.s(ci.e2, ci.xc["z"])
        bound = ca.dot(ci.xc["b_hat"], self.regressor(ci.x1, ci.x2))
        bracket = (
            ci.f
            + self.surface.equivalent_term(ci.e1, ci.e2, {k: gn[k] for k in SURFACE_GAINS})
            + sym(gn["eta"]) * s
            + bound * self.switching(s, gn, bound=bound, ts=ci.ts)
        )
        if ci.rdd is not None:
            bracket = bracket - ci.rdd          # tracking: E2' = F + D + G U - R''
        # Eq. (29): u = -(1/g)[...]; Eq. (46): U = -G^-1 [...]. g is 1x1 for n = 1.
        u = -bracket / ci.g if self.n == 1 else -ca.solve(ci.g, bracket)
        return self.saturate(u), s

    def state_rate(self, ci: ControlInputs, s) -> dict:
        """``Z'`` (the integrand of Eq. 16) and ``Bh_i' = kappa_i ||S|| phi_i`` (Eqs. 30-31, 47-49)."""
        gn = ci.gains
        z_dot = self.surface.equivalent_term(ci.e1, ci.e2, {k: gn[k] for k in SURFACE_GAINS})
        if self.switch == "implicit" and self.adapt_mode == "predicted":
            # Eqs. (30)-(31) driven by the S_{k+1} that the implicit reaching law (I) predicts: 0 inside the
            # band |S_k| <= Ts K_k, so measurement noise below the band does not feed the estimates.
            bound = ca.dot(ci.xc["b_hat"], self.regressor(ci.x1, ci.x2))
            thr = self._threshold(bound, ci.ts)
            s = predicted_surface(s, thr, ci.ts * sym(gn["eta"]), implicit_projection(s, thr))
        return {"z": z_dot, "b_hat": self.adaptation(ci.x1, ci.x2, s, gn, ci.xc["b_hat"])}

    def adaptation(self, x1, x2, s, gains=None, b_hat=None):
        """``Bh_i' = kappa_i ||S|| phi_i`` (Eqs. 30-31 with ``||x||`` restored, and 47-49), with the
        dead zone (``||S|| < epsilon``: 0) and the leakage (``- sigma_i Bh_i``) when they are on."""
        gn = self.numeric_gains() if gains is None else gains
        s_norm = ca.fabs(s) if self.n == 1 else safe_norm(s)
        rate = sym(gn["kappa"]) * s_norm * self.regressor(x1, x2)
        if self.dead_zone is not None:
            rate = ca.if_else(s_norm < gn["epsilon"], ca.DM.zeros(rate.shape), rate)
        if self.leakage is not None:
            if b_hat is None:
                raise ParameterError("adaptation with leakage needs the estimates b_hat")
            rate = rate - sym(gn["sigma"]) * b_hat
        return rate


def paper_law(n: int = 1) -> AFTCLaw:
    """The AFTC law with the gains of Section 4, for ``n`` axes (Remark 4: the same gains on each)."""
    # Section 4: k1 = 5, k2 = 10, k3 = 10, k4 = 5, alpha1 = 1/2 (so alpha2 = 2/3), eta = 15,
    # kappa0 = 1, kappa1 = 0.05 (printed "alpha1 = 0.05", a typo), b_hat(0) = 0.
    # The paper gives no rho; 0.01 is ours.
    surface = NTSMSurface(k1=5, k2=10, k3=10, k4=5, alpha1=0.5, n=n)
    return AFTCLaw(surface, eta=15, kappa=(1.0, 0.05), b_hat0=(0.0, 0.0), switch="sign", rho=0.01)
