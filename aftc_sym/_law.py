"""The adaptive finite-time control law: Eq. (29) with Eqs. (30)-(31), Remark 2, Remark 4.

Control, Eq. (29) / Eq. (46) (bracket and ``||x||`` restored, see docs/corrections.md):

    U = -G^-1 [ F + K1 X1^[A1] + K2 X2^[A2] + K3 X1 + K4 X1^3 + H S
                + (sum_i Bh_i phi_i(X1, X2)) sw(S) ]

Adaptation, Eqs. (30)-(31) / (47)-(49):  ``Bh_i' = kappa_i ||S|| phi_i(X1, X2)``.

The disturbance bound is a sum of unknown gains times known *regressors*
``phi_i``. The paper's scalar law uses ``phi = (1, ||x||)`` with ``x = (x1, x2)``
("state_norm", Assumption 1 with the norm restored); Remark 4 uses
``phi = (1, ||X1||, ||X2||)`` ("split_norm"). One code path serves both.

``sw`` is ``sign`` (the paper's law) or the boundary layer ``S/(|S|+rho)`` of
Remark 2, element by element.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ._power import safe_norm
from ._surface import NTSMSurface, _sym
from ._validate import ParameterError, as_vector, check_finite_scalar, check_nonnegative, check_positive

__all__ = ["AFTCLaw", "REGRESSORS", "SWITCHES"]

SWITCHES = ("sign", "boundary")
REGRESSORS = {
    # name: (labels, builder(x1, x2) -> list of SX scalars)
    "state_norm": (("1", "||x||"), lambda x1, x2: [1, safe_norm(ca.vertcat(x1, x2))]),
    "split_norm": (("1", "||X1||", "||X2||"), lambda x1, x2: [1, safe_norm(x1), safe_norm(x2)]),
}


@dataclass(frozen=True, eq=False)
class AFTCLaw:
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
    switch : {"sign", "boundary"}
        ``"sign"`` is the paper's law; ``"boundary"`` is Remark 2's
        ``s/(|s|+rho)``, which continuous-time integrators (CVODES) can handle.
    rho : float
        Boundary-layer width, > 0; used only when ``switch="boundary"``.
    regressors : {"state_norm", "split_norm"}
        ``(1, ||x||)`` as in the paper's scalar law, or ``(1, ||X1||, ||X2||)``
        as in Remark 4.
    u_min, u_max : float or sequence of float, optional
        Actuator limits. The paper has none (default); when given, ``U`` is
        saturated element by element -- an explicit, documented clip.

    Examples
    --------
    >>> law = AFTCLaw(NTSMSurface(), eta=15, kappa=(1, 0.05))
    >>> law.n_estimates, law.switch
    (2, 'sign')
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

    def __post_init__(self):
        if not isinstance(self.surface, NTSMSurface):
            raise TypeError(f"surface must be an NTSMSurface, got {type(self.surface).__name__}")
        n = self.surface.n
        if self.switch not in SWITCHES:
            raise ParameterError(f"switch must be one of {SWITCHES}, got {self.switch!r}")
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
        for name in ("u_min", "u_max"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, as_vector(name, v, n))
        if self.u_min is not None and self.u_max is not None and not np.all(self.u_min < self.u_max):
            raise ParameterError(f"u_min must be < u_max, got u_min={self.u_min.tolist()}, u_max={self.u_max.tolist()}")
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "kappa", kappa)
        object.__setattr__(self, "b_hat0", b0)
        object.__setattr__(self, "rho", rho)

    @property
    def n(self) -> int:
        return self.surface.n

    @property
    def n_estimates(self) -> int:
        return len(REGRESSORS[self.regressors][0])

    @property
    def regressor_labels(self) -> tuple:
        return REGRESSORS[self.regressors][0]

    def gains(self) -> dict:
        """Run-time gains: ``k1..k4`` (n each), ``eta`` (n), ``kappa`` (nb), ``rho`` (1)."""
        g = self.surface.gains()
        g.update(eta=self.eta.copy(), kappa=self.kappa.copy(), rho=np.array([self.rho]))
        return g

    def regressor(self, x1, x2):
        """The regressor vector ``phi(X1, X2)`` (column of length ``n_estimates``)."""
        return ca.vertcat(*REGRESSORS[self.regressors][1](x1, x2))

    def switching(self, s, gains=None):
        """``sign(S)`` or the boundary layer ``S/(|S|+rho)`` (Remark 2), element-wise."""
        if self.switch == "sign":
            return ca.sign(s)
        rho = self.rho if gains is None else gains["rho"]
        return s / (ca.fabs(s) + _sym(rho))

    def control(self, x1, x2, z, b_hat, f, g, gains=None):
        """``U`` of Eq. (29) / Eq. (46) and ``S`` of Eq. (16).

        ``f`` (n) and ``g`` (n x n) are the plant's known dynamics evaluated at
        the current state; the disturbance is never an argument.
        """
        gn = self.gains() if gains is None else gains
        s = self.surface.s(x2, z)
        bound = ca.dot(b_hat, self.regressor(x1, x2))
        bracket = (
            f
            + self.surface.equivalent_term(x1, x2, {k: gn[k] for k in ("k1", "k2", "k3", "k4")})
            + _sym(gn["eta"]) * s
            + bound * self.switching(s, gn)
        )
        # Eq. (29): u = -(1/g)[...]; Eq. (46): U = -G^-1 [...]. g is 1x1 for n = 1.
        u = -bracket / g if self.n == 1 else -ca.solve(g, bracket)
        if self.u_min is not None:
            u = ca.fmax(u, ca.DM(self.u_min))
        if self.u_max is not None:
            u = ca.fmin(u, ca.DM(self.u_max))
        return u, s

    def adaptation(self, x1, x2, s, gains=None):
        """``Bh_i' = kappa_i ||S|| phi_i``: Eqs. (30)-(31) (``||x||`` restored) and (47)-(49)."""
        gn = self.gains() if gains is None else gains
        s_norm = ca.fabs(s) if self.n == 1 else safe_norm(s)
        return _sym(gn["kappa"]) * s_norm * self.regressor(x1, x2)
