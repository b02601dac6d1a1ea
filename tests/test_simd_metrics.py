"""The SIMD kernel's measures of the control (energy, chattering, max |u|, first non-finite u) against
aftc_sym.trajectory_metrics of the symbolic RK4 run of the same trajectory."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest

import aftc_sym as A
from codegen.simd import SimdBatch

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


@pytest.mark.parametrize("model, controller, t_final", [("hps", None, 2.0), ("hps", "lqr", 2.0),
                                                        ("arm2", None, 0.5)])
def test_measures_against_symbolic(model, controller, t_final):
    cl = A.build_model(model, controller=controller)
    rng = np.random.default_rng(5)
    box = np.asarray(cl.plant.box)
    x0 = rng.uniform(box[:, 0], box[:, 1], (20, cl.nx))
    res = SimdBatch(cl, metrics=True).batch(x0, t_final=t_final, dt=1e-3, progress=False)
    assert res.info["metrics"] is True
    for i in (0, 7, 19):
        m = A.trajectory_metrics(A.simulate(cl, x0=x0[i], t_final=t_final, dt=1e-3))
        for k in ("energy", "u_max"):
            assert res.metrics[k][i] == pytest.approx(m[k], rel=1e-10), k
        assert res.metrics["chatter"][i] == pytest.approx(m["chatter"], rel=1e-7)
        assert np.isnan(res.metrics["nonfinite_at"][i]) and m["nonfinite_at"] is None
    # the kernel without measures gives the same trajectories (to rounding: the two are compiled apart)
    plain = SimdBatch(cl).batch(x0, t_final=t_final, dt=1e-3, progress=False)
    np.testing.assert_allclose(plain.x_final, res.x_final, rtol=1e-12, atol=1e-14)
    assert plain.metrics == {}


def test_measures_of_a_singular_run_and_single_precision():
    cl = A.build_model("hps", controller="tsm")
    x0 = np.array([[0.0, 1.0], [-2.0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # the singular start ends non-finite
        res = SimdBatch(cl, metrics=True).batch(x0, t_final=0.5, dt=1e-3, progress=False)
    assert res.metrics["nonfinite_at"][0] == 0.0 and res.metrics["u_max"][0] == np.inf
    assert np.isnan(res.metrics["nonfinite_at"][1]) and np.isfinite(res.metrics["u_max"][1])
    # single precision: the same measures to float accuracy over a short run
    cl = A.build_model("hps")
    x0 = np.random.default_rng(2).uniform(-3, 3, (16, 2)).astype(np.float32).astype(float)
    d = SimdBatch(cl, metrics=True).batch(x0, t_final=0.2, dt=1e-3, progress=False)
    s = SimdBatch(cl, metrics=True, precision="single").batch(x0, t_final=0.2, dt=1e-3, progress=False)
    for k in ("energy", "u_max"):
        np.testing.assert_allclose(s.metrics[k], d.metrics[k], rtol=1e-4)


def test_measures_refuse_a_committed_kernel():
    with pytest.raises(A.ParameterError, match="metrics=True generates its own kernel"):
        SimdBatch(A.load_model("hps"), source="generated/hps_aftc", metrics=True)
