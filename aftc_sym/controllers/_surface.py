"""The nonsingular terminal sliding surface with an integral term, Eq. (16).

``S = X2 + Z``, ``Z' = K1 X1^[A1] + K2 X2^[A2] + K3 X1 + K4 X1^3``, ``Z(0) = 0``,
element by element for ``X1, X2`` in R^n (Remark 4, Eq. 44); ``n = 1`` is the
paper's scalar surface. The upper limit of the integral in the printed Eq. (16)
is a typo for ``t`` (see docs/corrections.md), so ``Z`` is a controller state and
``S(0) = X2(0)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ._power import signed_power
from ..core._validate import ParameterError, _fmt, as_vector, check_open_unit, check_positive

__all__ = ["NTSMSurface"]

GAIN_NAMES = ("k1", "k2", "k3", "k4")


def _sym(v):
    # numpy arrays times SX give object arrays; DM keeps the product in CasADi.
    return ca.DM(v) if isinstance(v, np.ndarray) else v


@dataclass(frozen=True, eq=False)
class NTSMSurface:
    """Nonsingular terminal sliding surface of Eq. (16) / Eq. (44).

    Parameters
    ----------
    k1, k2, k3, k4 : float or sequence of float
        Positive gains (diagonals of ``K1..K4`` when ``n > 1``).
    alpha1 : float or sequence of float
        Exponent in (0, 1).
    alpha2 : float or sequence of float, optional
        Defaults to ``2 alpha1 / (1 + alpha1)``, the only value the homogeneity
        argument of Theorem 1 admits; a value that contradicts it is an error.
    n : int
        Dimension of ``X1`` (1 for the paper's example).

    After construction every gain and exponent is a float array of length n.

    Examples
    --------
    >>> surf = NTSMSurface(k1=5, k2=10, k3=10, k4=5, alpha1=0.5)
    >>> round(float(surf.alpha2[0]), 12)
    0.666666666667
    """

    k1: object = 5.0
    k2: object = 10.0
    k3: object = 10.0
    k4: object = 5.0
    alpha1: object = 0.5
    alpha2: object = None
    n: int = 1

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise ParameterError(f"n must be an integer >= 1, got {self.n!r}")
        for name in GAIN_NAMES:
            v = as_vector(name, getattr(self, name), self.n)
            check_positive(name, v)
            object.__setattr__(self, name, v)
        a1 = as_vector("alpha1", self.alpha1, self.n)
        check_open_unit("alpha1", a1)
        a2_required = 2 * a1 / (1 + a1)
        if self.alpha2 is not None:
            a2 = as_vector("alpha2", self.alpha2, self.n)
            if not np.allclose(a2, a2_required, rtol=0, atol=1e-12):
                raise ParameterError(
                    f"alpha2 must equal 2*alpha1/(1+alpha1) = {_fmt(a2_required)}, got {_fmt(a2)}"
                )
        object.__setattr__(self, "alpha1", a1)
        object.__setattr__(self, "alpha2", a2_required)

    def gains(self) -> dict:
        """Numeric gains ``k1..k4`` as length-n arrays."""
        return {k: getattr(self, k).copy() for k in GAIN_NAMES}

    def equivalent_term(self, x1, x2, gains=None):
        """``K1 X1^[A1] + K2 X2^[A2] + K3 X1 + K4 X1^3``: the integrand of Eq. (16).

        ``gains`` may override ``k1..k4`` with symbols (for a controller whose
        gains are run-time inputs); the exponents always stay numeric, since
        they decide the code's structure.
        """
        g = {k: _sym(v) for k, v in (self.gains() if gains is None else gains).items()}
        return (
            g["k1"] * signed_power(x1, self.alpha1)
            + g["k2"] * signed_power(x2, self.alpha2)
            + g["k3"] * x1
            + g["k4"] * x1**3
        )

    def s(self, x2, z):
        """Sliding variable ``S = X2 + Z``, Eq. (16)."""
        return x2 + z

    def lyapunov_v1(self, x1, x2):
        """``V1`` of Eq. (20), summed over the n channels (numpy arrays, last axis n)."""
        x1 = np.asarray(x1, dtype=float)
        x2 = np.asarray(x2, dtype=float)
        a1 = self.alpha1
        v = (
            self.k1 / (a1 + 1) * np.abs(x1) ** (a1 + 1)
            + 0.5 * x2**2
            + 0.5 * self.k3 * x1**2
            + 0.25 * self.k4 * x1**4
        )
        return v.sum(axis=-1)
