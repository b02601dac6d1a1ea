"""The signed power of Eq. (6) and the Euclidean norm, with finite derivatives at 0.

``x^[a] = sign(x) |x|^a``. The naive CasADi form ``sign(x)*fabs(x)**a`` is exact
in value but its derivative, ``a*sign(x)*sign(x)*fabs(x)**(a-1)``, is ``0*inf`` =
NaN at ``x = 0``; likewise ``d||x||/dx = x/||x||`` is ``0/0`` at the origin. A
NaN in the Jacobian stops CVODES at once when a run starts at the origin.

Both functions below evaluate the power/root at a *safe argument* (1 where the
true argument is 0) and select 0 with ``if_else``. Away from 0 the value is the
exact expression; at 0 the value is exactly 0 and the derivative is 0 (a finite
choice: the true one-sided derivative is infinite for a < 1). The derivative of
the safe argument is 0 at 0, so no 0*inf product is ever formed.

The exponent 1/2 (the paper's ``alpha1``) is written with ``sqrt`` instead of
``pow``: exact, and several times cheaper in generated C. CasADi has no cube
root, so 2/3 stays a ``pow`` here; the SIMD batch generator emits ``cbrt``.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca

from ..core._validate import ParameterError

__all__ = ["signed_power", "safe_norm"]


def _abs_power(r, a: float):
    """``r**a`` for ``r > 0``, with cheap exact forms for common rationals."""
    frac = Fraction(a).limit_denominator(64)
    if abs(float(frac) - a) > 1e-15:
        return r ** a
    if frac == 1:
        return r
    if frac == Fraction(1, 2):
        return ca.sqrt(r)
    if frac == Fraction(3, 2):
        return r * ca.sqrt(r)
    if frac == Fraction(1, 4):
        return ca.sqrt(ca.sqrt(r))
    return r ** a


def signed_power(x, a):
    """Signed power ``x^[a] = sign(x) |x|^a`` of Eq. (6), element by element.

    Parameters
    ----------
    x : casadi.SX or casadi.MX or float
        Argument (scalar or column vector).
    a : float or sequence of float
        Exponent, one per element of ``x`` or one for all. Must be numeric:
        the exponent decides the code's structure (``sqrt`` vs ``pow``).

    Returns
    -------
    Expression of the shape of ``x``; exactly 0 at ``x = 0`` with derivative 0.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> f = ca.Function("f", [x], [signed_power(x, 0.5), ca.jacobian(signed_power(x, 0.5), x)])
    >>> [float(v) for v in f(-4.0)]
    [-2.0, 0.25]
    >>> [float(v) for v in f(0.0)]
    [0.0, 0.0]
    """
    x = ca.SX(x) if isinstance(x, (int, float)) else x
    n = x.numel()
    exps = [float(a)] * n if not hasattr(a, "__len__") else [float(v) for v in a]
    if len(exps) != n:
        raise ParameterError(f"signed_power: expected 1 or {n} exponents, received {len(exps)}")
    out = []
    for i in range(n):
        xi = x[i]
        if exps[i] == 1.0:
            out.append(xi)
            continue
        zero = xi == 0
        xs = ca.if_else(zero, 1, xi)
        out.append(ca.if_else(zero, 0, ca.sign(xs) * _abs_power(ca.fabs(xs), exps[i])))
    return ca.vertcat(*out) if n > 1 else out[0]


def safe_norm(x):
    """Euclidean norm ``||x||`` whose derivative is 0, not NaN, at ``x = 0``.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [safe_norm(x), ca.jacobian(safe_norm(x), x)])
    >>> float(f([3.0, 4.0])[0]), f([0.0, 0.0])[1].full().ravel().tolist()
    (5.0, [0.0, 0.0])
    """
    r2 = ca.sumsqr(x)
    zero = r2 == 0
    return ca.if_else(zero, 0, ca.sqrt(ca.if_else(zero, 1, r2)))
