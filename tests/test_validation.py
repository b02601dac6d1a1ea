"""Every validation error names the parameter, the allowed range and the value received."""

import re

import casadi as ca
import numpy as np
import pytest

from aftc_sym import (AFTCLaw, ClosedLoop, NTSMSurface, ParameterError, Plant, SignLawNotSupported, hps,
                      paper_closed_loop, simulate)


def _zero(*_):
    return ca.SX(0)


def _one(*_):
    return ca.SX(1)


def _plant(**kw):
    args = dict(name="p", n=1, params={"a": 1.0}, f=_zero, g=_one, d=_zero)
    args.update(kw)
    return Plant(**args)


def _cl(**law_kw):
    return paper_closed_loop(**law_kw)


S = NTSMSurface()

# (callable, exception type, regex on the message: parameter, range and value received)
CASES = {
    # -- NTSMSurface --------------------------------------------------------
    "alpha2 contradicts 2a1/(1+a1)": (lambda: NTSMSurface(alpha1=0.5, alpha2=0.7), ParameterError,
                                      r"alpha2 must equal 2\*alpha1/\(1\+alpha1\) = 0\.666666\d*, got 0\.7$"),
    "alpha2 vector contradicts": (lambda: NTSMSurface(alpha1=[0.5, 0.6], alpha2=[2 / 3, 0.7], n=2),
                                  ParameterError, r"alpha2 must equal .* = \[0\.666\d*, 0\.7(5|49)\d*\], got \[0\.666\d*, 0\.7\]$"),
    "alpha1 = 1": (lambda: NTSMSurface(alpha1=1.0), ParameterError, r"alpha1 must be in \(0, 1\), got 1\.0$"),
    "alpha1 > 1": (lambda: NTSMSurface(alpha1=1.2), ParameterError, r"alpha1 must be in \(0, 1\), got 1\.2$"),
    "alpha1 = 0": (lambda: NTSMSurface(alpha1=0.0), ParameterError, r"alpha1 must be in \(0, 1\), got 0\.0$"),
    "alpha1 < 0": (lambda: NTSMSurface(alpha1=-0.5), ParameterError, r"alpha1 must be in \(0, 1\), got -0\.5$"),
    "alpha1 one channel bad": (lambda: NTSMSurface(alpha1=[0.5, 1.5], n=2), ParameterError,
                               r"alpha1 must be in \(0, 1\), got \[0\.5, 1\.5\]$"),
    "k1 negative": (lambda: NTSMSurface(k1=-1.0), ParameterError, r"k1 must be > 0, got -1\.0$"),
    "k2 zero": (lambda: NTSMSurface(k2=0.0), ParameterError, r"k2 must be > 0, got 0\.0$"),
    "k3 negative in channel 2": (lambda: NTSMSurface(k3=[1.0, -2.0], n=2), ParameterError,
                                 r"k3 must be > 0, got \[1\.0, -2\.0\]$"),
    "k4 negative": (lambda: NTSMSurface(k4=-5), ParameterError, r"k4 must be > 0, got -5\.0$"),
    "k1 not finite": (lambda: NTSMSurface(k1=np.inf), ParameterError, r"k1 must be finite, got inf$"),
    "k2 wrong length": (lambda: NTSMSurface(k2=[1, 2, 3], n=2), ParameterError,
                        r"size of k2; expected one number \(for all 2\) or 2 values, received 3"),
    "k3 not a number": (lambda: NTSMSurface(k3="x"), TypeError, r"k3 must be a number .* got 'x'"),
    "surface n = 0": (lambda: NTSMSurface(n=0), ParameterError, r"n must be an integer >= 1, got 0"),
    "surface n float": (lambda: NTSMSurface(n=1.5), ParameterError, r"n must be an integer >= 1, got 1\.5"),
    # -- AFTCLaw ------------------------------------------------------------
    "law surface type": (lambda: AFTCLaw("surface"), TypeError, r"surface must be an NTSMSurface, got str"),
    "eta negative": (lambda: AFTCLaw(S, eta=-1.0), ParameterError, r"eta must be > 0, got -1\.0$"),
    "eta wrong length": (lambda: AFTCLaw(S, eta=[1.0, 2.0]), ParameterError,
                         r"size of eta; expected 1 value, received 2"),
    "kappa zero": (lambda: AFTCLaw(S, kappa=(1.0, 0.0)), ParameterError, r"kappa must be > 0, got \[1\.0, 0\.0\]$"),
    "kappa wrong length": (lambda: AFTCLaw(S, kappa=(1.0, 2.0, 3.0)), ParameterError,
                           r"size of kappa; expected one number \(for all 2\) or 2 values, received 3"),
    "kappa split_norm length": (lambda: AFTCLaw(S, kappa=(1.0, 2.0), regressors="split_norm"), ParameterError,
                                r"size of kappa; expected one number \(for all 3\) or 3 values, received 2"),
    "b_hat0 negative": (lambda: AFTCLaw(S, b_hat0=(-1.0, 0.0)), ParameterError,
                        r"b_hat0 must be >= 0, got \[-1\.0, 0\.0\]$"),
    "b_hat0 wrong length": (lambda: AFTCLaw(S, b_hat0=(0.0,) * 3), ParameterError,
                            r"size of b_hat0; expected one number \(for all 2\) or 2 values, received 3"),
    "switch unknown": (lambda: AFTCLaw(S, switch="tanh"), ParameterError,
                       r"switch must be one of \('sign', 'boundary', 'implicit'\), got 'tanh'"),
    "regressors unknown": (lambda: AFTCLaw(S, regressors="norm"), ParameterError,
                           r"regressors must be one of \('state_norm', 'split_norm'\), got 'norm'"),
    "regressors not a string": (lambda: AFTCLaw(S, regressors=["state_norm"]), ParameterError,
                                r"regressors must be one of .*, got \['state_norm'\]"),
    "rho zero": (lambda: AFTCLaw(S, rho=0.0), ParameterError, r"rho must be in \(0, inf\), got 0\.0"),
    "rho negative": (lambda: AFTCLaw(S, switch="boundary", rho=-0.01), ParameterError,
                     r"rho must be in \(0, inf\), got -0\.01"),
    "rho infinite": (lambda: AFTCLaw(S, rho=np.inf), ParameterError, r"rho must be finite, got inf"),
    "rho not a number": (lambda: AFTCLaw(S, rho="small"), TypeError, r"rho must be a real number, got 'small'"),
    "u_min = u_max": (lambda: AFTCLaw(S, u_min=1.0, u_max=1.0), ParameterError,
                      r"u_min must be < u_max, got u_min=\[1\.0\], u_max=\[1\.0\]"),
    "u_min > u_max": (lambda: AFTCLaw(NTSMSurface(n=2), regressors="split_norm", kappa=1, u_min=[-1, 3], u_max=[1, 2]),
                      ParameterError, r"u_min must be < u_max, got u_min=\[-1\.0, 3\.0\], u_max=\[1\.0, 2\.0\]"),
    "u_max wrong length": (lambda: AFTCLaw(S, u_max=[1.0, 2.0]), ParameterError,
                           r"size of u_max; expected 1 value, received 2"),
    # -- Plant --------------------------------------------------------------
    "plant name": (lambda: _plant(name="Hps"), ParameterError, r"name must match .* got 'Hps'"),
    "plant n": (lambda: _plant(n=0), ParameterError, r"n must be an integer >= 1, got 0"),
    "plant x0 length": (lambda: _plant(x0=(1.0, 2.0, 3.0)), ParameterError, r"x0 must have length 2n = 2, got 3"),
    "plant x0 not finite": (lambda: _plant(x0=(1.0, np.nan)), ParameterError, r"x0 must be finite, got nan"),
    "plant f shape": (lambda: _plant(f=lambda *a: ca.SX.zeros(2)), ParameterError,
                      r"plant 'p': f must have shape \(1, 1\), got \(2, 1\)"),
    "plant g shape": (lambda: _plant(n=2, f=lambda *a: ca.SX.zeros(2), d=lambda *a: ca.SX.zeros(2)),
                      ParameterError, r"plant 'p': g must have shape \(2, 2\), got \(1, 1\)"),
    "plant d shape": (lambda: _plant(d=lambda *a: ca.SX.zeros(1, 2)), ParameterError,
                      r"plant 'p': d must have shape \(1, 1\), got \(1, 2\)"),
    "plant param name": (lambda: _plant(params={"A": 1.0}), ParameterError, r"parameter name must match .* got 'A'"),
    "plant param not finite": (lambda: _plant(params={"a": np.nan}), ParameterError,
                               r"parameter a must be finite, got nan"),
    "plant param not a number": (lambda: _plant(params={"a": "one"}), TypeError,
                                 r"parameter a must be a real number, got 'one'"),
    "plant override unknown": (lambda: hps().param_vector({"zz": 1.0}), ParameterError,
                               r"unknown parameter 'zz' for plant 'hps'; known: \['a', 'b', 'q', 'h', 'w'"),
    "plant override not a number": (lambda: hps().param_vector({"h": "x"}), TypeError,
                                    r"parameter h must be a real number, got 'x'"),
    # -- ClosedLoop ---------------------------------------------------------
    "closed loop plant type": (lambda: ClosedLoop("hps", AFTCLaw(S)), TypeError, r"plant must be a Plant, got str"),
    "closed loop law type": (lambda: ClosedLoop(hps(), S), TypeError, r"controller must be a Controller \(e\.g\. AFTCLaw\), got NTSMSurface"),
    "closed loop dimension": (lambda: ClosedLoop(hps(), AFTCLaw(NTSMSurface(n=2), kappa=1, regressors="split_norm")),
                              ParameterError, r"controller dimension must equal plant\.n = 1, got 2"),
    "closed loop x0 length": (lambda: _cl().initial_state([1.0, 2.0, 3.0]), ParameterError,
                              r"size of x0; expected one number \(for all 2\) or 2 values, received 3"),
    # -- simulate -----------------------------------------------------------
    "simulate cl type": (lambda: simulate("hps"), TypeError, r"cl must be a ClosedLoop, got str"),
    "simulate method": (lambda: simulate(_cl(), method="euler"), ParameterError,
                        r"method must be one of \('rk4', 'cvodes'\), got 'euler'"),
    "t_final not multiple of dt": (lambda: simulate(_cl(), t_final=0.0105, dt=1e-3), ParameterError,
                                   r"t_final must be a positive whole multiple of dt = 0\.001, got t_final = 0\.0105"),
    "t_final below dt": (lambda: simulate(_cl(), t_final=1e-3, dt=1e-2), ParameterError,
                         r"dt must be <= t_final = 0\.001, got dt = 0\.01"),
    "t_final negative": (lambda: simulate(_cl(), t_final=-1.0), ParameterError,
                         r"t_final must be in \(0, inf\), got -1\.0"),
    "t_final nan": (lambda: simulate(_cl(), t_final=np.nan), ParameterError, r"t_final must be finite, got nan"),
    "dt zero": (lambda: simulate(_cl(), dt=0.0), ParameterError, r"dt must be in \(0, inf\), got 0\.0"),
    "dt not a number": (lambda: simulate(_cl(), dt="fine"), TypeError, r"dt must be a real number, got 'fine'"),
    "simulate x0 length": (lambda: simulate(_cl(), t_final=0.01, dt=1e-3, x0=[1, 2, 3]), ParameterError,
                           r"size of x0; expected one number \(for all 2\) or 2 values, received 3"),
    "simulate x0 not finite": (lambda: simulate(_cl(), t_final=0.01, dt=1e-3, x0=[1, np.nan]), ParameterError,
                               r"x0 must be finite, got \[1\.0, nan\]$"),
    "simulate unknown param": (lambda: simulate(_cl(), t_final=0.01, dt=1e-3, params={"zz": 1.0}), ParameterError,
                               r"unknown plant parameter 'zz' for plant 'hps'; known: \["),
    "simulate rk4 with cvodes option": (lambda: simulate(_cl(), t_final=0.01, dt=1e-3, reltol=1e-6), TypeError,
                                        r"simulate\(method='rk4'\) got unknown keyword\(s\) \['reltol'\]; "
                                        r"allowed: \[\]"),
    "simulate unknown keyword": (lambda: simulate(_cl(switch="boundary"), method="cvodes", t_final=0.01, dt=1e-3,
                                                  rtol=1e-6), TypeError,
                                 r"got unknown keyword\(s\) \['rtol'\]; "
                                 r"allowed: \['abstol', 'max_num_steps', 'reltol'\]"),
    "simulate reltol": (lambda: simulate(_cl(switch="boundary"), method="cvodes", t_final=0.01, dt=1e-3, reltol=-1.0),
                        ParameterError, r"reltol must be in \(0, inf\), got -1\.0"),
    "simulate abstol": (lambda: simulate(_cl(switch="boundary"), method="cvodes", t_final=0.01, dt=1e-3, abstol=0.0),
                        ParameterError, r"abstol must be in \(0, inf\), got 0\.0"),
    "simulate max_num_steps": (lambda: simulate(_cl(switch="boundary"), method="cvodes", t_final=0.01, dt=1e-3,
                                                max_num_steps=0), ParameterError,
                               r"max_num_steps must be an integer >= 1, got 0"),
    "simulate max_num_steps float": (lambda: simulate(_cl(switch="boundary"), method="cvodes", t_final=0.01,
                                                      dt=1e-3, max_num_steps=10.5), ParameterError,
                                     r"max_num_steps must be an integer >= 1, got 10\.5"),
    "cvodes with sign law": (lambda: simulate(_cl(switch="sign"), method="cvodes", t_final=0.01, dt=1e-3),
                             SignLawNotSupported, r"switch='boundary'.*method='rk4'"),
    # -- paper_closed_loop --------------------------------------------------
    "paper unknown keyword": (lambda: paper_closed_loop(gain=3), TypeError,
                              r"controller 'aftc' got unknown keyword\(s\) \['gain'\]; allowed: \[.*'alpha1'.*'rho'"),
    "paper switch": (lambda: paper_closed_loop(switch="sat"), ParameterError, r"switch must be one of .* got 'sat'"),
    "paper rho": (lambda: paper_closed_loop(switch="boundary", rho=0.0), ParameterError,
                  r"rho must be in \(0, inf\), got 0\.0"),
    "paper alpha2": (lambda: paper_closed_loop(alpha2=0.9), ParameterError,
                     r"alpha2 must equal 2\*alpha1/\(1\+alpha1\) = 0\.666\d*, got 0\.9$"),
    "paper alpha1": (lambda: paper_closed_loop(alpha1=1.0), ParameterError, r"alpha1 must be in \(0, 1\), got 1\.0$"),
    "paper eta": (lambda: paper_closed_loop(eta=-15), ParameterError, r"eta must be > 0, got -15\.0$"),
    "paper u limits": (lambda: paper_closed_loop(u_min=5, u_max=-5), ParameterError,
                       r"u_min must be < u_max, got u_min=\[5\.0\], u_max=\[-5\.0\]"),
}


@pytest.mark.parametrize("label", list(CASES))
def test_validation_message(label):
    make, exc, pattern = CASES[label]
    with pytest.raises(exc, match=pattern) as err:
        make()
    assert isinstance(err.value, (ValueError, TypeError))


def test_parameter_error_is_a_value_error():
    assert issubclass(ParameterError, ValueError)
    assert issubclass(SignLawNotSupported, ParameterError)


def test_valid_inputs_are_accepted_and_normalised():
    # the boundary of each range is respected on the valid side
    surf = NTSMSurface(k1=1e-9, k2=1, k3=1, k4=1, alpha1=1 - 1e-9, alpha2=2 * (1 - 1e-9) / (2 - 1e-9))
    assert surf.alpha1.shape == (1,) and surf.k1.dtype == float
    surf2 = NTSMSurface(k1=[1, 2], k2=3, k3=4, k4=5, alpha1=[0.5, 0.25], n=2)
    np.testing.assert_array_equal(surf2.k2, [3.0, 3.0])
    np.testing.assert_allclose(surf2.alpha2, [2 / 3, 0.4], rtol=1e-15)
    law = AFTCLaw(surf2, eta=1, kappa=0.5, regressors="split_norm", b_hat0=0, u_max=10)
    np.testing.assert_array_equal(law.kappa, [0.5] * 3)
    np.testing.assert_array_equal(law.b_hat0, [0.0] * 3)
    np.testing.assert_array_equal(law.u_max, [10.0, 10.0])
    assert law.u_min is None


def test_validation_does_not_modify_valid_gains_silently():
    # no clamping: what is given is what is used
    law = AFTCLaw(NTSMSurface(k1=123.0, alpha1=0.9), eta=0.001, kappa=(7.0, 1e-6), rho=1e-9, switch="boundary")
    assert law.surface.k1[0] == 123.0 and law.eta[0] == 0.001 and law.rho == 1e-9
    assert law.kappa.tolist() == [7.0, 1e-6]
    assert re.fullmatch(r"0\.947368421052631\d*", repr(float(law.surface.alpha2[0])))


def test_physical_parameter_bounds():
    """A mass, length or inertia must be > 0 and a friction >= 0, wherever parameters are set."""
    import numpy as np

    import aftc_sym as A

    for call, msg in [
        (lambda: A.build_model("arm2", plant_params={"m1": -1.0}), "plant parameter m1 must be > 0, got -1.0"),
        (lambda: A.build_model("arm2", model_params={"lc2": 0.0}), "model parameter lc2 must be > 0"),
        (lambda: A.build_model("arm2", plant_params={"fv1": -0.1}), "fv1 must be >= 0"),
        (lambda: A.simulate(A.load_model("pendulum"), t_final=0.01, dt=1e-3, params={"l": 0.0}), "l must be > 0"),
        (lambda: A.Plant(name="p", n=1, params={"m": -1.0}, f=lambda *a: 0, g=lambda *a: 1, d=lambda *a: 0,
                         bounds={"m": (0, None)}), "nominal parameter m must be > 0"),
        (lambda: A.Plant(name="p", n=1, params={"m": 1.0}, f=lambda *a: 0, g=lambda *a: 1, d=lambda *a: 0,
                         bounds={"mass": (0, None)}), "unknown parameter 'mass'"),
    ]:
        with pytest.raises(A.ParameterError, match=re.escape(msg)):
            call()
    assert A.build_model("arm2", plant_params={"fv1": 0.0, "m1": 1.3}).p_plant[0] == 1.3    # the ends as stated
    from codegen.simd import SimdBatch

    with pytest.raises(A.ParameterError, match=re.escape("plant parameter m must be > 0, got -1.0 (rows [1])")):
        SimdBatch(A.load_model("pendulum"), portable=True).batch(np.zeros((3, 2)), t_final=0.01, dt=1e-3,
                                                                  params={"m": np.array([1.0, -1.0, 2.0])},
                                                                  progress=False)


@pytest.mark.parametrize("argv, message", [
    (["codegen", "--out", "x", "--all", "--reference", "sine"], "--reference: --all takes each model"),
    (["embedded", "--eta", "3"], "--eta: without --model every model folder"),
    (["memcheck", "--controller", "smc"], "--controller: without --model every model folder"),
])
def test_model_options_need_a_model(argv, message, capsys):
    from codegen.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err
