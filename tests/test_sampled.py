"""The controller as firmware runs it: sampling, sub-steps, noise, delay, the remedies against drift.

References are independent of the code under test: a numpy sampled-data loop
written here from Eqs. (14), (16), (29)-(31) (forward-Euler controller state,
RK4 plant with the input held), analytic properties of the dead zone and the
leakage, and statistics of the noise.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

import aftc_sym as A
from codegen.cli import main

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")

HPS = dict(a=4 / 3, b=3.776, q=4.6e-6, h=34 / 3, w=1.8)
K1, K2, K3, K4, A1, A2, ETA, KAPPA0, KAPPA1 = 5.0, 10.0, 10.0, 5.0, 0.5, 2 / 3, 15.0, 1.0, 0.05


def _sp(x, a):
    return math.copysign(abs(x) ** a, x) if x != 0 else 0.0


def _f(t, x1, x2):
    return -HPS["a"] * x2 - HPS["b"] * math.sin(x1) + HPS["q"] * math.cos(x1) * math.sin(x1) + HPS["h"] * math.cos(
        HPS["w"] * t)


def _numpy_loop(ts, n_samples, noise, delay, substeps, dead_zone=None, leakage=None):
    """The paper's sampled-data loop, written from the equations (scalars, plain Python)."""
    x = np.array([-2.0, 1.0])
    z, b = 0.0, np.zeros(2)
    u_prev = 0.0
    rows = []
    for k in range(n_samples + 1):
        t = k * ts
        x1, x2 = x + noise[k]
        eq = K1 * _sp(x1, A1) + K2 * _sp(x2, A2) + K3 * x1 + K4 * x1 ** 3     # Eq. (16) integrand
        s = x2 + z
        xn = math.hypot(x1, x2)
        u = -(_f(t, x1, x2) + eq + ETA * s + (b[0] + b[1] * xn) * np.sign(s))  # Eq. (29), g = 1
        rows.append([t, *x, s, u, z, *b])
        rate = np.array([KAPPA0 * abs(s), KAPPA1 * abs(s) * xn])              # Eqs. (30)-(31)
        if dead_zone is not None and abs(s) < dead_zone:
            rate[:] = 0.0
        if leakage is not None:
            rate = rate - leakage * b
        z, b = z + ts * eq, b + ts * rate
        applied = u_prev if delay else u
        u_prev = u
        if k == n_samples:
            break
        h = ts / substeps
        for i in range(substeps):
            tt = t + i * h

            def rhs(tau, y):
                d = 0.2 * math.sin(3 * tau) * y[1] + 0.1 * math.cos(2 * tau)
                return np.array([y[1], _f(tau, *y) + d + applied])

            k1 = rhs(tt, x)
            k2 = rhs(tt + h / 2, x + h / 2 * k1)
            k3 = rhs(tt + h / 2, x + h / 2 * k2)
            k4 = rhs(tt + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(rows)


@pytest.fixture(scope="module")
def loop():
    from codegen.embedded._sampled import SampledLoop

    return SampledLoop(A.paper_closed_loop())


@pytest.mark.parametrize("ts, substeps, with_noise, delay", [(1e-3, 1, False, False), (2e-3, 3, True, True),
                                                             (5e-3, 2, True, False)])
def test_symbolic_sampled_loop_matches_numpy(ts, substeps, with_noise, delay):
    n = 400
    noise = np.random.default_rng(3).normal(0, 1, (n + 1, 2)) * [1e-4, 1e-3] if with_noise else np.zeros((n + 1, 2))
    tr = A.discrete_closed_loop(A.paper_closed_loop(), t_final=n * ts, ts=ts, substeps=substeps,
                                noise_values=noise if with_noise else None, delay=delay)
    ref = _numpy_loop(ts, n, noise, delay, substeps)
    np.testing.assert_allclose(tr.as_table(), ref, rtol=1e-9, atol=1e-10)
    assert tr.info["substeps"] == substeps and tr.info["delay"] is delay


@pytest.mark.parametrize("ts, substeps, delay", [(1e-3, 1, False), (1e-3, 4, True), (1e-2, 2, False)])
def test_firmware_loop_equals_the_symbolic_loop_with_the_same_noise(loop, ts, substeps, delay):
    n = int(round(10 / ts))
    noise = [1e-4, 1e-3]
    res = loop.run(np.array([[-2.0, 1.0], [0.5, -1.0]]), t_final=10, ts=ts, substeps=substeps, noise=noise,
                   delay=delay, seed=11, record_every=1, progress=False)
    for j, x0 in enumerate(([-2.0, 1.0], [0.5, -1.0])):
        nv = loop.noise(11, j, n + 1, noise)                 # what the C loop drew for trajectory j
        tr = A.discrete_closed_loop(A.paper_closed_loop(), x0=x0, t_final=10, ts=ts, substeps=substeps,
                                    noise_values=nv, delay=delay)
        np.testing.assert_allclose(res.history["x"][j], tr.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.history["u"][j], tr.u, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.history["xc"][j], np.hstack([tr.z, tr.b_hat]), rtol=0, atol=1e-12)
        want = A.settle_verdicts(tr.t, tr.x, 1e-3)["settle_time"]      # below 1e-3 to the end, for 0.5 s
        assert res.settle_time[j] == pytest.approx(want, abs=1e-12) or (np.isnan(res.settle_time[j]) and np.isnan(want))
        last = tr.t >= 9.0
        assert res.metrics["band"][j] == pytest.approx(tr.x_norm[last].max(), rel=1e-12)
        assert res.metrics["chatter"][j] == pytest.approx(np.abs(np.diff(tr.u[:, 0])).sum() / 10, rel=1e-9)
    assert int(res.metrics["refused"].sum()) == 0


def test_noise_streams_are_gaussian_seeded_and_per_trajectory(loop):
    a = loop.noise(5, 0, 200_000, [2.0, 0.5])
    assert np.array_equal(a, loop.noise(5, 0, 200_000, [2.0, 0.5]))            # the same seed, the same stream
    assert not np.array_equal(a[:100], loop.noise(5, 1, 100, [2.0, 0.5]))     # another trajectory, another stream
    assert not np.array_equal(a[:100], loop.noise(6, 0, 100, [2.0, 0.5]))
    n = a.shape[0]
    for c, std in enumerate((2.0, 0.5)):
        v = a[:, c] / std
        assert abs(v.mean()) < 5 / math.sqrt(n)
        assert abs(v.var() - 1) < 5 * math.sqrt(2 / n)
        # the fourth moment of a normal variate is 3
        assert abs(np.mean(v ** 4) - 3) < 0.1
        assert abs(np.mean(np.abs(v) > 1.959964) - 0.05) < 0.003


def test_results_do_not_depend_on_the_thread_count(loop):
    x0 = np.random.default_rng(2).uniform(-3, 3, (9, 2))
    kw = dict(t_final=2.0, ts=1e-3, noise=[1e-4, 1e-3], seed=4, delay=True, progress=False)
    one, two = loop.run(x0, threads=1, **kw), loop.run(x0, threads=2, **kw)
    for a, b in ((one.x_final, two.x_final), (one.b_hat_final, two.b_hat_final), (one.settle_time, two.settle_time),
                 (one.metrics["chatter"], two.metrics["chatter"])):
        assert np.array_equal(a, b, equal_nan=True)


def test_dead_zone_and_leakage_change_the_estimates_as_the_equations_say():
    n, ts = 3000, 1e-3           # past the reaching phase (about 0.65 s), well into sliding
    noise = np.random.default_rng(9).normal(0, 1, (n + 1, 2)) * [1e-4, 1e-3]
    for opts in ({"dead_zone": 5e-3}, {"leakage": 0.5}, {"dead_zone": 2e-3, "leakage": 0.2}):
        cl = A.paper_closed_loop(**opts)
        assert cl.name == "hps_aftc" + ("_dz" if "dead_zone" in opts else "") + ("_lk" if "leakage" in opts else "")
        tr = A.discrete_closed_loop(cl, t_final=n * ts, ts=ts, noise_values=noise)
        ref = _numpy_loop(ts, n, noise, False, 1, dead_zone=opts.get("dead_zone"), leakage=opts.get("leakage"))
        np.testing.assert_allclose(tr.as_table(), ref, rtol=1e-9, atol=1e-10)
        if "dead_zone" in opts and "leakage" not in opts:
            frozen = np.abs(tr.s[:-1, 0]) < opts["dead_zone"]
            assert frozen.sum() > 50
            assert np.array_equal(tr.b_hat[1:][frozen], tr.b_hat[:-1][frozen])  # inside the dead zone: no change


def test_leakage_keeps_the_estimates_below_the_analytic_bound(loop):
    # b' = kappa |s| phi - sigma b, so b(t) <= max(b(0), sup(kappa |s| phi) / sigma); forward Euler keeps it
    # (b_{k+1} is a convex combination of b_k and kappa |s_k| phi_k / sigma when Ts sigma <= 1).
    sigma = 0.5
    cl = A.paper_closed_loop(leakage=sigma)
    tr = A.discrete_closed_loop(cl, t_final=20.0, ts=1e-3, noise=[1e-4, 1e-3], seed=1)
    s = np.abs(tr.s[:, 0])
    bound0 = np.max(KAPPA0 * s) / sigma
    bound1 = np.max(KAPPA1 * s * tr.x_norm) / sigma * (1 + 1e-3)   # phi1 = ||x|| of the measurement, ~ ||x||
    assert tr.b_hat[:, 0].max() <= bound0 * (1 + 1e-12)
    assert tr.b_hat[:, 1].max() <= max(bound1, 2 * np.max(KAPPA1 * s * (tr.x_norm + 2e-3)) / sigma)


def test_estimates_drift_without_a_remedy_and_stay_bounded_with_one(loop):
    # 10 minutes at 1 kHz with noise, in the compiled firmware loop: b0_hat keeps growing under the
    # paper's law, and levels off with leakage (and with a dead zone above the noise's |s|).
    from codegen.embedded._sampled import SampledLoop

    x0 = np.array([[-2.0, 1.0]])
    kw = dict(t_final=600.0, ts=1e-3, noise=[1e-4, 1e-3], seed=0, record_every=60_000, progress=False)
    plain = loop.run(x0, **kw).history["xc"][0][:, 1]
    assert np.all(np.diff(plain[1:]) > 0) and plain[-1] > 3 * plain[1]          # grows the whole time
    for opts in ({"leakage": 1e-2}, {"dead_zone": 5e-3}):
        b = SampledLoop(A.paper_closed_loop(**opts)).run(x0, **kw).history["xc"][0][:, 1]
        assert b[-1] < 1.2 * b[2] and b.max() < 0.2, (opts, b)                   # levels off after 2 minutes


def test_refused_samples_hold_the_output_and_are_counted(loop):
    # a plant state that leaves the double range is no longer finite: the trajectory ends and says so
    res = loop.run(np.array([[1e200, 1e200], [-2.0, 1.0]]), t_final=0.1, ts=1e-3, progress=False)
    assert list(res.finite) == [False, True] and np.isnan(res.settle_time[0])


def test_sampled_commands_write_their_files(tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(["simulate", "--sampled", "1e-3", "--substeps", "2", "--noise", "1e-4", "1e-3", "--delay",
                 "--t-final", "1", "--out", str(out)]) == 0
    tr = A.Trajectory.load(out)
    assert tr.info["method"] == "sampled-data" and tr.info["delay"] is True and tr.info["noise"] == [1e-4, 1e-3]
    assert "chattering" in capsys.readouterr().out
    assert main(["batch", "--sampled", "1e-3", "--n", "5", "--t-final", "1", "--noise", "1e-4", "1e-3",
                 "--precision", "single", "--out", str(tmp_path / "b.npz"), "--no-progress"]) == 0
    with np.load(tmp_path / "b.npz") as d:
        assert d["x_final"].shape == (5, 2) and d["metric_band"].shape == (5,)
        assert json.loads(str(d["options"]))["precision"] == "single"
    assert main(["sampling", "--ts", "1e-3", "5e-3", "--t-final", "2", "--out", str(tmp_path / "samp"),
                 "--quiet"]) == 0
    data = json.loads((tmp_path / "samp" / "sampling.json").read_text())
    assert len(data["rows"]) == 6 and (tmp_path / "samp" / "sampling.png").stat().st_size > 20_000
    assert main(["drift", "--hours", "0.01", "--record", "1", "--out", str(tmp_path / "drift"), "--quiet"]) == 0
    drift = json.loads((tmp_path / "drift" / "drift.json").read_text())
    assert [r["variant"] for r in drift["results"]][0] == "as given" and len(drift["results"]) == 4
    assert "|" in (tmp_path / "drift" / "drift.md").read_text()


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--noise", "1e-3", "--out", "x.csv"], ("--noise", "--sampled")),
    (["simulate", "--sampled", "1e-3", "--method", "cvodes", "--out", "x.csv"], ("--method",)),
    (["simulate", "--sampled", "3e-3", "--t-final", "1", "--out", "x.csv"], ("t_final", "ts = 0.003")),
    (["batch", "--sampled", "1e-3", "--backend", "simd", "--n", "2", "--out", "x.npz"], ("--backend simd",)),
    (["batch", "--precision", "single", "--backend", "casadi", "--n", "2", "--out", "x.npz"],
     ("--precision single", "--backend simd and to the firmware loop")),
    (["sampling", "--ts", "3e-3", "--out", "o"], ("t_final", "3e-3", "0.003")),
])
def test_sampled_options_are_checked(argv, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert any(w in err for w in words), err
