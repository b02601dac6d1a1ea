"""The closed loop: plant (Eq. 14 / 43) under the AFTC law, as named CasADi Functions.

Augmented state ``xa = (X1, X2, Z, Bh)``: for the paper's example
``(x1, x2, z, b0_hat, b1_hat)``. ``Z`` is the integral of Eq. (16) and ``Bh`` the
adaptive estimates of Eqs. (30)-(31), so the whole loop is one ODE.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ._law import AFTCLaw
from ._plants import Plant, hps
from ._surface import NTSMSurface
from ._validate import ParameterError, as_vector

__all__ = ["ClosedLoop", "paper_closed_loop"]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A plant under the AFTC law; builds every Function the toolkit uses.

    Parameters
    ----------
    plant : Plant
    law : AFTCLaw
        Its surface dimension must equal ``plant.n``.

    Examples
    --------
    >>> cl = paper_closed_loop()
    >>> cl.name, cl.state_names
    ('hps_aftc', ('x1', 'x2', 'z', 'b0_hat', 'b1_hat'))
    >>> rhs = cl.rhs_function()
    >>> rhs.name_in(), rhs.name_out()
    (['t', 'xa', 'p'], ['xa_dot'])
    """

    plant: Plant
    law: AFTCLaw

    def __post_init__(self):
        if not isinstance(self.plant, Plant):
            raise TypeError(f"plant must be a Plant, got {type(self.plant).__name__}")
        if not isinstance(self.law, AFTCLaw):
            raise TypeError(f"law must be an AFTCLaw, got {type(self.law).__name__}")
        if self.law.n != self.plant.n:
            raise ParameterError(f"law.surface.n must equal plant.n = {self.plant.n}, got {self.law.n}")

    # -- sizes and names ------------------------------------------------------
    @property
    def name(self) -> str:
        return f"{self.plant.name}_aftc"

    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def nb(self) -> int:
        return self.law.n_estimates

    @property
    def nxa(self) -> int:
        return 3 * self.n + self.nb

    def _vec_names(self, base: str) -> list:
        return [base] if self.n == 1 else [f"{base}_{i}" for i in range(self.n)]

    @property
    def state_names(self) -> tuple:
        b = [f"b{i}_hat" for i in range(self.nb)]
        return tuple(self._vec_names("x1") + self._vec_names("x2") + self._vec_names("z") + b)

    def split(self, xa):
        """``(X1, X2, Z, Bh)`` slices of an augmented state (SX or numpy, last axis)."""
        n = self.n
        cuts = ((0, n), (n, 2 * n), (2 * n, 3 * n), (3 * n, self.nxa))
        if isinstance(xa, np.ndarray):
            return tuple(xa[..., lo:hi] for lo, hi in cuts)
        return tuple(xa[lo:hi] for lo, hi in cuts)

    def initial_state(self, x0=None) -> np.ndarray:
        """``xa(0) = (x0, Z(0) = 0, Bh(0))``; ``x0`` defaults to the plant's."""
        x0 = self.plant.x0 if x0 is None else x0
        x0 = as_vector("x0", x0, 2 * self.n)
        return np.concatenate([x0, np.zeros(self.n), self.law.b_hat0])

    # -- symbolic pieces ------------------------------------------------------
    def _symbols(self):
        t = ca.SX.sym("t")
        xa = ca.SX.sym("xa", self.nxa)
        p = ca.SX.sym("p", self.plant.n_params)
        return t, xa, p

    def _loop(self, t, xa, p):
        x1, x2, z, bh = self.split(xa)
        f, g, d = self.plant.expressions(x1, x2, t, p)
        u, s = self.law.control(x1, x2, z, bh, f, g)
        x2_dot = f + d + ca.mtimes(g, u)                       # Eq. (14) / (43)
        z_dot = self.law.surface.equivalent_term(x1, x2)        # Eq. (16), integrand
        bh_dot = self.law.adaptation(x1, x2, s)                 # Eqs. (30)-(31)
        return ca.vertcat(x2, x2_dot, z_dot, bh_dot), u, s

    def rhs_function(self) -> ca.Function:
        """``xa_dot = rhs(t, xa, p)``: the closed-loop ODE, disturbance included."""
        t, xa, p = self._symbols()
        xdot, _, _ = self._loop(t, xa, p)
        return ca.Function(f"{self.name}_rhs", [t, xa, p], [xdot], ["t", "xa", "p"], ["xa_dot"])

    def output_function(self) -> ca.Function:
        """``(u, s) = out(t, xa, p)``: control input of Eq. (29) and sliding variable."""
        t, xa, p = self._symbols()
        _, u, s = self._loop(t, xa, p)
        return ca.Function(f"{self.name}_out", [t, xa, p], [u, s], ["t", "xa", "p"], ["u", "s"])

    def rk4_step_function(self) -> ca.Function:
        """``xa_next = rk4(t, xa, p, dt)``: one classical RK4 step of the closed loop.

        The control is re-evaluated in every stage (the law is a continuous-time
        feedback), which is what the paper's continuous analysis describes.
        """
        t, xa, p = self._symbols()
        dt = ca.SX.sym("dt")
        xdot, _, _ = self._loop(t, xa, p)
        f = ca.Function("f", [t, xa, p], [xdot])
        k1 = f(t, xa, p)
        k2 = f(t + dt / 2, xa + dt / 2 * k1, p)
        k3 = f(t + dt / 2, xa + dt / 2 * k2, p)
        k4 = f(t + dt, xa + dt * k3, p)
        xn = xa + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"{self.name}_rk4", [t, xa, p, dt], [xn], ["t", "xa", "p", "dt"], ["xa_next"])

    def open_loop_function(self) -> ca.Function:
        """``x_dot = ol(t, x, p)``: the uncontrolled plant (u = 0) with its disturbance."""
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", 2 * self.n)
        p = ca.SX.sym("p", self.plant.n_params)
        return ca.Function(f"{self.plant.name}_open_loop", [t, x, p], [self.plant.open_loop_rhs(x, t, p)],
                           ["t", "x", "p"], ["x_dot"])


def paper_closed_loop(*, switch: str = "sign", rho: float = 0.01, **law_overrides) -> ClosedLoop:
    """The paper's example: HPS of Eq. (50) with the gains of Section 4.

    ``k1 = 5, k2 = 10, k3 = 10, k4 = 5, alpha1 = 1/2`` (so ``alpha2 = 2/3``),
    ``eta = 15, kappa0 = 1, kappa1 = 0.05`` (printed "alpha1 = 0.05", a typo),
    ``b0_hat(0) = b1_hat(0) = 0``. The paper gives no ``rho``; 0.01 is ours.

    Examples
    --------
    >>> cl = paper_closed_loop(switch="boundary", rho=0.02)
    >>> cl.law.rho
    0.02
    """
    surface_keys = {"k1", "k2", "k3", "k4", "alpha1", "alpha2"}
    surf_kw = {k: law_overrides.pop(k) for k in list(law_overrides) if k in surface_keys}
    allowed = {"eta", "kappa", "b_hat0", "u_min", "u_max"}
    unknown = sorted(set(law_overrides) - allowed)
    if unknown:
        raise TypeError(f"paper_closed_loop got unknown keyword(s) {unknown}; allowed: "
                        f"{sorted(allowed | surface_keys | {'switch', 'rho'})}")
    surface = NTSMSurface(**{**dict(k1=5, k2=10, k3=10, k4=5, alpha1=0.5), **surf_kw})
    law = AFTCLaw(surface, **{**dict(eta=15, kappa=(1.0, 0.05), b_hat0=(0.0, 0.0)), **law_overrides},
                  switch=switch, rho=rho)
    return ClosedLoop(hps(), law)
