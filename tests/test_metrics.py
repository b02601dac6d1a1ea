"""Trajectory metrics against values computed by hand on simple signals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aftc_sym import ParameterError, Trajectory, trajectory_metrics
from aftc_sym.simulation._metrics import (chatter, energy, iae, ise, nonfinite_at, reach_time, settle_time, singular, time_below,
                               u_max)


def test_settle_and_reach_time_by_hand():
    t = np.arange(6.0)
    x = np.array([[2.0, 0], [0.5e-3, 0], [2e-3, 0], [0, 5e-4], [3e-4, 4e-4], [0, 0]])    # norms 2, 5e-4, 2e-3, ...
    assert settle_time(t, x) == 3.0                  # below 1e-3 from t = 3 to the end (t = 1 does not count)
    assert settle_time(t, x, 1e-2) == 1.0
    assert settle_time(t, x, 1e-5, dwell=0) == 5.0   # only the last sample (0) is below ...
    assert math.isnan(settle_time(t, x, 1e-5))       # ... for 0 s, less than the dwell min(0.5, 10 % of 5 s): late
    assert math.isnan(settle_time(t[:-1], x[:-1], 1e-5, dwell=0))   # not below at the end: never settled
    assert reach_time(t, np.array([[1.0], [0.0], [0.02], [0.005], [-0.001], [0.0]])) == 3.0
    # a non-finite sample is never below the tolerance
    x_bad = x.copy()
    x_bad[4] = np.nan
    assert settle_time(t, x_bad, dwell=0) == 5.0
    x_bad[5] = np.inf
    assert math.isnan(settle_time(t, x_bad))
    assert time_below(t, np.zeros(6), 1.0) == 0.0


def test_integrals_by_hand():
    t = np.linspace(0.0, 1.0, 11)
    x1 = t[:, None]                                     # |x1| = t: trapezoid exact, 1/2
    assert iae(t, x1) == pytest.approx(0.5, abs=1e-15)
    # t^2 on 11 points: trapezoid = 1/3 + h^2/6 exactly (h = 0.1)
    assert ise(t, x1) == pytest.approx(1 / 3 + 0.01 / 6, abs=1e-14)
    # two components: the 1-norm and the squared 2-norm add
    assert iae(t, np.column_stack([t, -2 * t])) == pytest.approx(1.5, abs=1e-14)
    tf = np.linspace(0.0, 2 * np.pi, 20001)
    assert energy(tf, np.sin(tf)[:, None]) == pytest.approx(np.pi, rel=1e-8)     # int sin^2 over a period
    assert energy(tf, 3 * np.ones((tf.size, 1))) == pytest.approx(9 * 2 * np.pi, rel=1e-12)


def test_u_max_chatter_singular_nonfinite_by_hand():
    t = np.linspace(0.0, 1.0, 5)
    u = np.array([[1.0], [-1.0], [1.0], [-1.0], [1.0]])
    assert u_max(u) == 1.0
    assert chatter(t, u) == pytest.approx(8.0)            # 4 jumps of 2 in 1 s
    assert chatter(t, np.full((5, 1), 7.0)) == 0.0        # a constant does not chatter
    ramp = np.linspace(0, 3, 5)[:, None]
    assert chatter(t, ramp) == pytest.approx(3.0)         # monotone: total variation = the change
    assert not singular(u)
    assert singular(np.array([[1.0], [2e6]]))             # |u| above 1e6
    assert not singular(np.array([[1.0], [2e6]]), threshold=1e7)
    assert singular(np.array([[1.0], [-np.inf]]))
    assert nonfinite_at(t, u) != nonfinite_at(t, u)       # NaN: none
    uu = u.copy()
    uu[2:] = np.nan
    assert nonfinite_at(t, uu) == 0.5
    assert u_max(uu) == math.inf


def test_batches_give_the_loop_over_trajectories():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 2, 201)
    x = rng.normal(size=(4, 201, 2)) * np.exp(-5 * t)[None, :, None]
    u = rng.normal(size=(4, 201, 1))
    for fn, args in ((settle_time, (t, x, 1e-2)), (iae, (t, x[..., :1])), (ise, (t, x[..., :1])), (energy, (t, u)),
                     (chatter, (t, u)), (nonfinite_at, (t, u))):
        batch = fn(*args)
        loop = [fn(*(a[i] if a.ndim == 3 else a for a in args[:2]), *args[2:]) for i in range(4)]
        np.testing.assert_array_equal(np.asarray(batch), np.asarray(loop))
    np.testing.assert_array_equal(u_max(u), [u_max(u[i]) for i in range(4)])
    np.testing.assert_array_equal(singular(u, 2.0), [singular(u[i], 2.0) for i in range(4)])


def test_trajectory_metrics_json_values():
    t = np.linspace(0.0, 1.0, 3)
    tr = Trajectory(t=t, x=np.array([[1.0, 0], [0, 0], [0, 0]]), u=np.array([[0.0], [np.inf], [np.nan]]),
                    s=np.zeros((3, 1)), xc={"b_hat": np.array([[0, 0], [1, 2], [3, np.nan]])})
    m = trajectory_metrics(tr)
    assert m["settle_time"] == 0.5 and m["reach_time"] == 0.0
    assert m["u_max"] == "inf" and m["singular"] is True and m["nonfinite_at"] == 0.5
    assert m["energy"] is None                            # a run with a non-finite u has no energy
    assert m["b_hat_final"] == [3.0, None]
    tr2 = Trajectory(t=t, x=np.zeros((3, 2)), u=np.zeros((3, 1)), s=np.zeros((3, 1)))
    assert trajectory_metrics(tr2)["b_hat_final"] is None and trajectory_metrics(tr2)["nonfinite_at"] is None


@pytest.mark.parametrize("call, message", [
    (lambda: settle_time(np.arange(3.0), np.zeros((4, 2))), "shape (..., 3, k)"),
    (lambda: settle_time(np.array([0.0, 2.0, 1.0]), np.zeros((3, 2))), "strictly increasing"),
    (lambda: settle_time(np.arange(3.0), np.zeros((3, 2)), 0.0), "settle_tol must be finite numbers > 0, got 0.0"),
    (lambda: singular(np.zeros((3, 1)), threshold=-1), "threshold must be"),
])
def test_bad_metric_inputs(call, message):
    with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        call()
