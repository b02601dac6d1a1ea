"""Signed power (Eq. 6) and the state norm: exact values, finite derivatives at 0."""

import casadi as ca
import numpy as np
import pytest

from aftc_sym import ParameterError, safe_norm, signed_power

EXPONENTS = [0.5, 2 / 3, 0.3, 1.0, 0.25, 1.5]
XS = np.concatenate([-np.logspace(-12, 3, 40), [0.0], np.logspace(-12, 3, 40), [-7.3, -1.0, 1.0, 2.5]])


def _scalar_functions(a):
    x = ca.SX.sym("x")
    y = signed_power(x, a)
    dy = ca.jacobian(y, x)
    d2y = ca.jacobian(dy, x)
    return ca.Function("f", [x], [y, dy, d2y])


@pytest.mark.parametrize("a", EXPONENTS)
def test_signed_power_values_match_numpy(a):
    f = _scalar_functions(a)
    val = np.array([float(f(x)[0]) for x in XS])
    ref = np.sign(XS) * np.abs(XS) ** a
    np.testing.assert_allclose(val, ref, rtol=2e-16 * 4, atol=0)


@pytest.mark.parametrize("a", EXPONENTS)
def test_signed_power_derivative_is_analytic_away_from_zero(a):
    f = _scalar_functions(a)
    xs = XS[np.abs(XS) > 0]
    der = np.array([float(f(x)[1]) for x in xs])
    ref = a * np.abs(xs) ** (a - 1)
    np.testing.assert_allclose(der, ref, rtol=1e-14, atol=0)
    # second derivative: a (a-1) |x|^(a-2) sign(x)
    sec = np.array([float(f(x)[2]) for x in xs])
    ref2 = a * (a - 1) * np.abs(xs) ** (a - 2) * np.sign(xs)
    np.testing.assert_allclose(sec, ref2, rtol=1e-13, atol=1e-300)


@pytest.mark.parametrize("a", EXPONENTS)
def test_signed_power_at_zero_is_zero_with_finite_derivatives(a):
    val, der, sec = (float(v) for v in _scalar_functions(a)(0.0))
    assert val == 0.0
    assert np.isfinite(der) and np.isfinite(sec)
    if a == 1.0:
        assert der == 1.0
    else:
        assert der == 0.0


def test_signed_power_naive_form_really_gives_nan_at_zero():
    # The reason signed_power exists: the textbook form has a NaN derivative at 0.
    x = ca.SX.sym("x")
    naive = ca.sign(x) * ca.fabs(x) ** 0.5
    assert np.isnan(float(ca.Function("g", [x], [ca.jacobian(naive, x)])(0.0)))


def test_signed_power_vector_with_per_element_exponents():
    x = ca.SX.sym("x", 3)
    a = [0.5, 2 / 3, 1.0]
    y = signed_power(x, a)
    f = ca.Function("f", [x], [y, ca.jacobian(y, x)])
    pt = np.array([-4.0, 0.0, -3.0])
    val, jac = (np.asarray(v) for v in f(pt))
    np.testing.assert_allclose(val.ravel(), np.sign(pt) * np.abs(pt) ** np.array(a), rtol=1e-15)
    np.testing.assert_allclose(np.diag(jac), [0.5 * 4**-0.5, 0.0, 1.0], rtol=1e-15)
    assert np.count_nonzero(jac - np.diag(np.diag(jac))) == 0
    with pytest.raises(ValueError, match=r"expected 1 or 3 exponents, received 2"):
        signed_power(x, [0.5, 0.5])


def test_signed_power_wrong_exponent_count_is_a_parameter_error():
    with pytest.raises(ParameterError):
        signed_power(ca.SX.sym("x", 2), [0.5, 0.5, 0.5])


def _norm_functions(n):
    x = ca.SX.sym("x", n)
    y = safe_norm(x)
    g = ca.jacobian(y, x)
    h = ca.jacobian(g, x)
    return ca.Function("f", [x], [y, g, h])


@pytest.mark.parametrize("n", [1, 2, 4])
def test_safe_norm_matches_numpy_and_its_gradient_is_x_over_norm(n):
    f = _norm_functions(n)
    rng = np.random.default_rng(n)
    for scale in (1e-150, 1e-8, 1.0, 1e8):
        for _ in range(10):
            x = rng.normal(size=n) * scale
            val, grad, _ = (np.asarray(v) for v in f(x))
            np.testing.assert_allclose(val.item(), np.linalg.norm(x), rtol=1e-15)
            np.testing.assert_allclose(grad.ravel(), x / np.linalg.norm(x), rtol=1e-14, atol=1e-300)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_safe_norm_is_zero_with_finite_derivatives_at_origin(n):
    val, grad, hess = (np.asarray(v) for v in _norm_functions(n)(np.zeros(n)))
    assert val.item() == 0.0
    assert np.all(np.isfinite(grad)) and np.all(grad == 0)
    assert np.all(np.isfinite(hess))
    # one component zero only: still the exact gradient
    x = np.zeros(n)
    x[0] = -3.0
    grad = np.asarray(_norm_functions(n)(x)[1]).ravel()
    np.testing.assert_allclose(grad, x / 3.0, rtol=1e-15)
