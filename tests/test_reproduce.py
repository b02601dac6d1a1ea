"""The paper's example end to end: Lyapunov exponents, the sliding variable, reproduce().

Independent facts used: the sum of the Lyapunov exponents equals the time
average of the trace of the Jacobian (Liouville); a linear damped oscillator has
both exponents equal to minus half its damping; the sliding variable obeys
``s' = d - eta s - B sw(s)`` with ``B >= b0_hat >= 0``, which bounds ``|s|``
after reaching; the closed loop re-integrated by the numpy RK4 of conftest; the
true disturbance bound and the finite settling of a few seconds from the paper.
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from aftc_sym import (ParameterError, SignLawNotSupported, hps, largest_lyapunov_exponent, lyapunov_spectrum,
                      open_loop_trajectory, pendulum, reproduce)
from aftc_sym.studies._reproduce import FIGURES

A_HPS = 4 / 3                  # damping a of Eq. (50): trace of the Jacobian is -a + 0.2 sin(3t)
OFF = {"h": 0.0, "d_x2": 0.0, "d_0": 0.0}   # no forcing, no disturbance: a linearly damped pendulum


# -- Lyapunov exponents ----------------------------------------------------------

def test_hps_largest_exponent_is_positive_and_stays_positive():
    est = largest_lyapunov_exponent(hps(), t_final=1000, dt=5e-3, renorm_every=200, transient=50)
    assert est.exponent > 0
    # Converged in sign: the running average is positive over the whole second half.
    assert np.all(est.running[est.running.shape[0] // 2:, 0] > 0)
    assert est.info["x0"] == [-2.0, 1.0]


def test_hps_exponents_sum_to_the_mean_trace_of_the_jacobian():
    # Liouville: lambda1 + lambda2 = time average of div F = -a (sin(3t) averages to 0).
    est = lyapunov_spectrum(hps(), t_final=500, dt=1e-2, renorm_every=100, transient=20)
    assert est.exponents.sum() == pytest.approx(-A_HPS, abs=2e-3)
    assert est.exponents[0] > 0 > est.exponents[1]


def test_unforced_damped_hps_has_both_exponents_minus_half_the_damping():
    # x1'' = -a x1' - (b - q) x1 near its rest point, underdamped: both exponents -a/2.
    est = lyapunov_spectrum(hps(), params=OFF, t_final=300, dt=1e-2, renorm_every=100, transient=20)
    np.testing.assert_allclose(est.exponents, -A_HPS / 2, atol=1e-2)


def test_damped_pendulum_is_not_chaotic():
    c = pendulum().params["c"]
    est = lyapunov_spectrum(pendulum(), t_final=500, dt=1e-2, renorm_every=100, transient=20)
    assert est.exponents[0] < 0
    assert est.exponents.sum() == pytest.approx(-c, abs=2e-3)   # trace -c + d_x2 cos t, mean -c


def test_open_loop_trajectory_matches_scipy(paper):
    from scipy.integrate import solve_ivp

    def rhs(t, x):
        return [x[1], paper.hps_f(t, x[0], x[1]) + paper.hps_d(t, x[0], x[1])]

    t, x = open_loop_trajectory(hps(), t_final=10.0, dt=1e-3, every=100)
    ref = solve_ivp(rhs, (0, 10), paper.x0, method="DOP853", t_eval=t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x, ref.y.T, atol=1e-7)


@pytest.mark.parametrize("kwargs, words", [
    (dict(renorm_every=0), ("renorm_every", ">= 1", "0")),
    (dict(transient=2000.0, t_final=1000.0), ("transient", "1000", "2000")),
    (dict(n_exponents=3), ("n_exponents", "[1, 2]", "3")),
    (dict(dt=-1.0), ("dt", "-1")),
    (dict(t_final=10.3, dt=1e-2, renorm_every=100, transient=0), ("t_final", "10.3")),
    (dict(x0=(1.0, 2.0, 3.0)), ("x0", "3")),
    (dict(params={"nope": 1.0}), ("nope",)),
])
def test_lyapunov_parameter_errors_name_the_parameter(kwargs, words):
    with pytest.raises(ParameterError) as exc:
        lyapunov_spectrum(hps(), **kwargs)
    for w in words:
        assert w in str(exc.value)


def test_lyapunov_rejects_unknown_keywords():
    with pytest.raises(TypeError, match="renorm"):
        largest_lyapunov_exponent(hps(), renorm=10)
    with pytest.raises(TypeError, match="Plant"):
        largest_lyapunov_exponent("hps")


# -- the sliding variable (Fig. 4) -----------------------------------------------

def test_sliding_variable_starts_at_x2_reaches_zero_and_stays_in_the_band(paper_sign_run):
    tr = paper_sign_run
    eta = 15.0
    b0, b1 = 0.1, 0.2
    # Eq. (16) with z(0) = 0: s(0) = x2(0) = 1.
    assert tr.s[0, 0] == pytest.approx(1.0, abs=1e-15)
    t_settle = tr.first_time_below(tr.x_norm, 1e-3)
    assert 1.0 <= t_settle <= 5.0                            # finite-time, "a few seconds"
    t_reach = tr.first_time_below(tr.s_norm, 1e-2)
    assert 0 < t_reach < t_settle
    # s' = d - eta s - B sw(s) with B >= b0_hat >= 0 gives d(s^2/2)/dt <= |s| (|d| - b0_hat - eta |s|):
    # after settling |s| cannot grow beyond (max|d| - b0_hat(t_settle)) / eta.
    k = int(np.searchsorted(tr.t, t_settle))
    d_max = b0 + b1 * tr.x_norm[k:].max()
    band = max(abs(tr.s[k, 0]), (d_max - tr.b_hat[k, 0]) / eta)
    dt = tr.t[1] - tr.t[0]
    step_slop = 2 * dt * (d_max + tr.b_hat[-1] @ [1.0, 1e-3])  # one RK4 step of the sign law
    assert np.max(tr.s_norm[k:]) <= band + step_slop
    assert band < 1e-2


# -- reproduce() -------------------------------------------------------------------

_FAST = dict(dt=1e-3, t_final=6.0, lyapunov_t_final=300, lyapunov_dt=1e-2, open_loop_t_final=50,
             open_loop_periods=100, verbose=False)
_KEYS = {"settle_time", "reach_time", "b0_hat_final", "b1_hat_final", "u_max", "x_final",
         "lyapunov_exponent_open_loop", "switch", "rho", "dt", "t_final", "integrator"}


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    return out, reproduce(out, **_FAST)


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_reproduce_writes_five_figures_and_the_summary(fast_run):
    from matplotlib.image import imread

    out, summary = fast_run
    for name in FIGURES:
        path = out / name
        w, h = _png_size(path)
        assert w >= 600 and h >= 400
        assert path.stat().st_size > 20_000
        img = imread(path)
        assert img[..., :3].std() > 0.05, f"{name} looks blank"
    on_disk = json.loads((out / "summary.json").read_text())
    assert _KEYS <= set(on_disk)
    assert on_disk == json.loads(json.dumps(summary))
    assert on_disk["switch"] == "sign" and on_disk["dt"] == 1e-3 and on_disk["t_final"] == 6.0
    assert on_disk["integrator"].startswith("casadi rk4")


def test_reproduce_summary_agrees_with_an_independent_numpy_run(fast_run, paper):
    _, summary = fast_run
    rhs, control = paper.make_closed_loop_rhs("hps", "sign")
    dt, n = 1e-3, 6000
    xa = paper.rk4_numpy(rhs, np.array([*paper.x0, 0.0, 0.0, 0.0]), dt, n)
    t = np.arange(n + 1) * dt
    u, s = np.array([control(tk, y) for tk, y in zip(t, xa)]).T

    def settle(signal, tol):
        above = np.nonzero(signal >= tol)[0]
        return t[above[-1] + 1]

    np.testing.assert_allclose(summary["x_final"], xa[-1, :2], atol=1e-9)
    assert summary["b0_hat_final"] == pytest.approx(xa[-1, 3], abs=1e-9)
    assert summary["b1_hat_final"] == pytest.approx(xa[-1, 4], abs=1e-9)
    assert summary["u_max"] == pytest.approx(np.max(np.abs(u)), rel=1e-9)
    assert summary["settle_time"] == pytest.approx(settle(np.hypot(xa[:, 0], xa[:, 1]), 1e-3), abs=1.5 * dt)
    assert summary["reach_time"] == pytest.approx(settle(np.abs(s), 1e-2), abs=1.5 * dt)


def test_reproduce_summary_meets_the_papers_claims(fast_run):
    _, summary = fast_run
    assert summary["lyapunov_exponent_open_loop"] > 0          # chaos, Figs. 1-2
    assert 1.0 <= summary["settle_time"] <= 5.0                 # finite time, a few seconds
    assert np.linalg.norm(summary["x_final"]) < 1e-3
    assert summary["b_hat_nondecreasing"] is True               # Theorem 2
    assert 0 < summary["b0_hat_final"] < math.inf and 0 < summary["b1_hat_final"] < math.inf
    assert summary["disturbance_bound_true"] == [0.1, 0.2]
    assert summary["disturbance_bound_ratio_max"] <= 1 + 1e-12  # Assumption 1, Eq. (15)


def test_reproduce_with_cvodes_needs_the_boundary_layer(tmp_path):
    with pytest.raises(SignLawNotSupported, match="boundary"):
        reproduce(tmp_path / "sign", method="cvodes", **{**_FAST, "lyapunov": False})
    assert not (tmp_path / "sign" / "summary.json").exists()


def test_reproduce_rejects_bad_options(tmp_path):
    with pytest.raises(TypeError, match="lyapunov_steps"):
        reproduce(tmp_path, lyapunov_steps=3)
    with pytest.raises(ParameterError, match="lyapunov_dt"):
        reproduce(tmp_path, lyapunov_dt=3e-3, verbose=False)
    with pytest.raises(ParameterError, match="switch"):
        reproduce(tmp_path, switch="tanh", verbose=False)
