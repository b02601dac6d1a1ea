"""The implicit (backward Euler) switching term of the sampled controller step.

Independent references: the implicit inclusion itself (``sigma in Sgn(s_{k+1})``
with ``(1 + Ts mu eta) s_{k+1} = s_k - Ts mu K sigma``), checked at the
projection's output on both branches and at ``K = 0``; and every controller's
discrete step written again in numpy from the formulas (the control law with
``sigma`` in place of ``sign``, forward-Euler ``z`` and estimates), for ``n = 1``
(the paper's plant) and ``n = 2`` (a coupled plant built here).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from aftc_sym import (AFTCLaw, ClosedLoop, ParameterError, Plant, build_model, controller_step_function,
                      discrete_closed_loop, make_controller, paper_law, simulate)
from aftc_sym.controllers._implicit import implicit_projection, predicted_surface


# -- the projection against its definition ---------------------------------------------------

def _inclusion_holds(s, thr, eta_ts, sigma, *, ball=False, tol=1e-12):
    """``sigma in Sgn(s_next)`` (or the subdifferential of ||.|| for the ball) with s_next from (I)."""
    s, sigma = np.atleast_1d(s), np.atleast_1d(sigma)
    s_next = (s - thr * sigma) / (1 + eta_ts)
    if ball:
        nn = np.linalg.norm(s_next)
        if nn > tol:
            return bool(np.allclose(sigma, s_next / nn, rtol=0, atol=1e-9))
        return bool(np.linalg.norm(sigma) <= 1 + tol)
    ok = []
    for sn, sg in zip(s_next, sigma):
        ok.append(abs(sg - np.sign(sn)) <= 1e-9 if abs(sn) > tol else abs(sg) <= 1 + tol)
    return all(ok)


def _proj(s, thr, ball=False):
    return np.asarray(implicit_projection(ca.DM(s), ca.DM(thr), ball=ball)).ravel()


def test_projection_solves_the_inclusion_on_both_branches_and_at_zero_gain():
    rng = np.random.default_rng(0)
    inside = outside = 0
    for _ in range(400):
        s = rng.normal(0, 1, 3) * 10.0 ** rng.uniform(-4, 0)
        thr = 10.0 ** rng.uniform(-4, 0, 3)
        sigma = _proj(s, thr)
        assert np.all(np.abs(sigma) <= 1)
        assert _inclusion_holds(s, thr, 0.015, sigma)
        inside += int(np.sum(np.abs(s) <= thr))
        outside += int(np.sum(np.abs(s) > thr))
        # inside the band the next s is exactly 0 (the discrete sliding mode), outside sigma = sign(s)
        band = np.abs(s) <= thr
        np.testing.assert_allclose(sigma[band], s[band] / thr[band], rtol=1e-15)
        np.testing.assert_array_equal(sigma[~band], np.sign(s[~band]))
    assert inside > 100 and outside > 100            # both branches were exercised
    # K = 0: the band is empty, sigma = sign(s), no division by zero
    np.testing.assert_array_equal(_proj([0.3, -2e-9, 0.0], [0.0, 0.0, 0.0]), [1.0, -1.0, 0.0])
    assert _inclusion_holds([0.3, -2e-9], np.zeros(2), 0.0, _proj([0.3, -2e-9], [0.0, 0.0]))
    # one threshold shared by the axes (the AFTC law's K = Bh . phi)
    np.testing.assert_allclose(_proj([0.5, -3.0], 1.0), [0.5, -1.0])


def test_unit_ball_projection_solves_the_norm_inclusion():
    rng = np.random.default_rng(1)
    for _ in range(200):
        s = rng.normal(0, 1, 2) * 10.0 ** rng.uniform(-3, 0)
        thr = 10.0 ** rng.uniform(-3, 0)
        sigma = _proj(s, thr, ball=True)
        assert np.linalg.norm(sigma) <= 1 + 1e-15
        assert _inclusion_holds(s, thr, 0.0, sigma, ball=True)
    np.testing.assert_allclose(_proj([3.0, 4.0], 0.0, ball=True), [0.6, 0.8])
    np.testing.assert_array_equal(_proj([0.0, 0.0], 0.0, ball=True), [0.0, 0.0])


def test_the_inclusion_check_fails_on_wrong_projections():
    s, thr = np.array([0.2, -0.5, 3.0]), np.array([1.0, 1.0, 1.0])
    assert _inclusion_holds(s, thr, 0.0, _proj(s, thr))
    assert not _inclusion_holds(s, thr, 0.0, np.clip(s / (2 * thr), -1, 1))    # half the band
    assert not _inclusion_holds(s, thr, 0.0, np.sign(s))                      # the explicit sign
    assert not _inclusion_holds([3.0, 4.0], 1.0, 0.0, np.clip([3.0, 4.0], -1, 1), ball=True)   # box, not ball


def test_predicted_surface_is_zero_inside_the_band():
    s, thr = ca.DM([0.5, -3.0, 2.0]), ca.DM([1.0, 1.0, 0.0])
    sn = np.asarray(predicted_surface(s, thr, ca.DM([0.5, 0.5, 0.5]), implicit_projection(s, thr))).ravel()
    np.testing.assert_allclose(sn, [0.0, -2.0 / 1.5, 2.0 / 1.5])


# -- the discrete step against numpy, every controller with the option, n = 1 and n = 2 -------

def _sp(x, a):
    return np.sign(x) * np.abs(x) ** a


def hps_f(t, x1, x2):
    return -4 / 3 * x2 - 3.776 * np.sin(x1) + 4.6e-6 * np.cos(x1) * np.sin(x1) + 34 / 3 * np.cos(1.8 * t)


G2 = np.array([[2.0, 0.5], [0.3, 1.0]])


def _coupled():
    """n = 2: x2' = -0.4 x2 - sin(x1) + G U + D, with a constant non-diagonal G."""
    def f(x1, x2, t, p):
        return -p["c"] * x2 - ca.sin(x1)

    def g(x1, x2, t, p):
        return ca.DM(G2)

    def d(x1, x2, t, p):
        return ca.vertcat(0.1 * ca.sin(t), 0.05 * x2[0])

    return Plant(name="cpl", n=2, params={"c": 0.4}, f=f, g=g, d=d, x0=(0.5, -0.3, 0.0, 0.2),
                 d_bound=(0.1, 0.05, 0.05))


def _known(n, t, x1, x2):
    if n == 1:
        return np.array([hps_f(t, x1[0], x2[0])]), np.eye(1)
    return -0.4 * x2 - np.sin(x1), G2


INSIDE = []      # per numpy step: was some axis inside the band |s| <= Ts mu K (the branch sigma = s/(Ts mu K))


def _sigma(s, thr):
    thr = np.broadcast_to(thr, s.shape)
    INSIDE.append(bool(np.any((thr > 0) & (np.abs(s) <= thr))))
    return np.where(thr > 0, np.clip(s / np.where(thr > 0, thr, 1), -1, 1), np.sign(s))


def numpy_step(ctrl, n, t, x, xc, ts):
    """The controller step of ``ctrl`` from the formulas, with the implicit sigma."""
    g = {k: np.asarray(v, dtype=float) for k, v in ctrl.gains().items()}
    x1, x2 = x[:n], x[n:]
    f, G = _known(n, t, x1, x2)
    eta = g["eta"]
    kind = ctrl.kind
    if kind in ("aftc", "aftc_fixed"):
        a1 = ctrl.surface.alpha1
        a2 = ctrl.surface.alpha2
        N = g["k1"] * _sp(x1, a1) + g["k2"] * _sp(x2, a2) + g["k3"] * x1 + g["k4"] * x1 ** 3
        z = xc[:n]
        s = x2 + z
        phi = (np.array([1.0, np.linalg.norm(x)]) if ctrl.regressors == "state_norm"
               else np.array([1.0, np.linalg.norm(x1), np.linalg.norm(x2)]))
        bh = xc[n:] if kind == "aftc" else g["bounds"]
        K = float(bh @ phi)
        thr = ts * K
        sig = _sigma(s, np.array(thr))
        u = -np.linalg.solve(G, f + N + eta * s + K * sig)
        if kind == "aftc_fixed":
            return u, s, z + ts * N
        sd = s if ctrl.adapt_mode == "measured" else (s - thr * sig) / (1 + ts * eta)
        return u, s, np.concatenate([z + ts * N, bh + ts * g["kappa"] * np.linalg.norm(sd) * phi])
    mu = np.ones(n)
    if kind == "smc":
        s, N = x2 + g["c"] * x1, g["c"] * x2
    elif kind == "tsm":
        s = x2 + g["beta"] * _sp(x1, ctrl.q_p)
        N = g["beta"] * ctrl.q_p * np.abs(x1) ** (ctrl.q_p - 1) * x2
    elif kind == "ftsm":
        s = x2 + g["alpha"] * x1 + g["beta"] * _sp(x1, ctrl.q_p)
        N = g["alpha"] * x2 + g["beta"] * ctrl.q_p * np.abs(x1) ** (ctrl.q_p - 1) * x2
    else:  # ntsm: S' = mu (-eta S - K sw + D), mu = (p/q)/beta |E2|^(p/q-1)
        pq = ctrl.p_q
        s = x1 + _sp(x2, pq) / g["beta"]
        N = g["beta"] / pq * _sp(x2, 2 - pq)
        mu = pq / g["beta"] * np.abs(x2) ** (pq - 1)
    K = g["k_sw"]
    sig = _sigma(s, ts * mu * K)
    return np.linalg.solve(G, -(f + N + eta * s + K * sig)), s, np.zeros(0)


CASES = [("aftc", "measured"), ("aftc", "predicted"), ("aftc_fixed", None), ("smc", None), ("tsm", None),
         ("ftsm", None), ("ntsm", None)]


def _loop(name, adapt, n):
    if n == 1:
        base = build_model("hps", switch="implicit").controller
        plant = build_model("hps").plant
    else:
        plant = _coupled()
        base = paper_law(2).replace(switch="implicit", regressors="split_norm", kappa=(1.0, 0.5, 0.5))
    if adapt is not None:
        base = base.replace(adapt=adapt)
    ctrl = make_controller(name, base, plant)
    if name == "aftc_fixed" and n == 2:
        ctrl = ctrl.replace(bounds=(0.1, 0.05, 0.05))
    # a positive switching gain for the baselines, different per axis
    if name in ("smc", "tsm", "ftsm", "ntsm") and n == 2:
        ctrl = ctrl.replace(k_sw=(0.8, 0.3))
    return ClosedLoop(plant, ctrl)


@pytest.mark.parametrize("n", [1, 2])
@pytest.mark.parametrize("name,adapt", CASES)
def test_discrete_step_against_numpy(name, adapt, n):
    cl = _loop(name, adapt, n)
    assert cl.controller.switch == "implicit"
    step = controller_step_function(cl)
    rng = np.random.default_rng(7)
    kv = cl.controller.gain_vector()
    branches = set()
    for i in range(80):
        ts = [1e-4, 1e-3, 1e-2][i % 3]
        x = rng.normal(0, 1, 2 * n) * 10.0 ** rng.uniform(-9, 0, 2 * n)
        if i % 7 == 0:
            x[:n] = rng.uniform(0.5, 1.0, n)       # away from the TSM's singular x1 = 0
        t = rng.uniform(0, 10)
        xc = np.concatenate([rng.normal(0, 1e-3, n), rng.uniform(0, 0.3, cl.nxc - n)]) if cl.nxc else np.zeros(0)
        if cl.nxc > n and i % 5 == 0:
            xc[n:] = 0.0                           # K = 0: sign(s)
        u, s, xcn = (np.asarray(v).ravel() for v in step(x, t, xc, ts, kv, cl.p_model))
        wu, ws, wxc = numpy_step(cl.controller, n, t, x, xc, ts)
        np.testing.assert_allclose(s, ws, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(u, wu, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(xcn, wxc, rtol=1e-12, atol=1e-15)
        branches.add(INSIDE[-1])
    assert branches == {True, False}           # both branches of the projection were met


def test_numpy_step_is_not_the_sign_law():
    """The reference tells the implicit step from the explicit one: planted sign law, the check fails."""
    cl = _loop("aftc", "measured", 1)
    sign = controller_step_function(cl.with_options(switch="sign"))
    x, xc, ts = np.array([0.0, 1e-5]), np.array([0.0, 0.1, 0.0]), 1e-3
    u_sign = float(sign(x, 1.0, xc, ts, cl.controller.gain_vector(), cl.p_model)[0])
    wu, _, _ = numpy_step(cl.controller, 1, 1.0, x, xc, ts)
    assert abs(u_sign - wu[0]) > 0.05


# -- refusals -----------------------------------------------------------------------------------

def test_implicit_refused_without_a_sample_period():
    cl = build_model("hps", switch="implicit")
    with pytest.raises(ParameterError, match=r"give --sampled TS"):
        simulate(cl, t_final=0.01, dt=1e-3)
    with pytest.raises(ParameterError, match=r"give --sampled TS"):
        cl.controller_function()


def test_lqr_refuses_the_implicit_switch():
    cl = build_model("hps", switch="implicit")
    with pytest.raises(ParameterError, match=r"'lqr' has no switching term.*implicit"):
        make_controller("lqr", cl.controller, cl.plant)


def test_predicted_adaptation_needs_the_implicit_switch():
    with pytest.raises(ParameterError, match=r"adapt='predicted'.*needs switch='implicit', got switch='sign'"):
        paper_law().replace(adapt="predicted")
    with pytest.raises(ParameterError, match=r"adapt must be one of \('measured', 'predicted'\), got 'next'"):
        AFTCLaw(paper_law().surface, switch="implicit", adapt="next")


def test_names_and_options_record_the_law():
    cl = build_model("hps", switch="implicit")
    assert cl.name == "hps_aftc_im" and cl.controller.adapt_mode == "predicted"     # the default
    assert cl.controller.options()["adapt"] == "predicted"
    meas = build_model("hps", switch="implicit", adapt="measured")
    assert meas.name == "hps_aftc_im_meas" and meas.controller.options()["adapt"] == "measured"
    assert "adapt" not in build_model("hps").controller.options()       # the other laws' options as before
    assert build_model("hps").controller.adapt_mode == "measured"
    assert cl.controller.replace(switch="sign").adapt_mode == "measured"   # the default follows the switch


def test_cli_refuses_implicit_without_sampled_in_one_line(tmp_path, capsys):
    from codegen.cli import main

    try:
        rc = main(["simulate", "--switch", "implicit", "--out", str(tmp_path / "a.csv")])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "give --sampled TS" in err
    assert not (tmp_path / "a.csv").exists()


# -- generated code: the firmware loop, the command line, verify ----------------------------------

needs_cc = pytest.mark.skipif(__import__("shutil").which("cc") is None and __import__("shutil").which("gcc") is None,
                              reason="no C compiler on PATH")


@needs_cc
@pytest.mark.parametrize("opts, exact", [(dict(controller="smc"), True), (dict(), False),
                                         (dict(adapt="measured"), False)])
def test_firmware_loop_against_the_symbolic_sampled_loop(opts, exact):
    """The generated wrapper, step and plant in C against discrete_closed_loop, same noise, with the delay.

    Bit for bit where the law has no fractional power (smc); the AFTC step writes |x|^(2/3) with cbrt,
    whose last bit differs from CasADi's pow, and that loop amplifies rounding near the origin.
    """
    from codegen.embedded._sampled import SampledLoop

    cl = build_model("hps", switch="implicit", **opts)
    loop = SampledLoop(cl)
    ts, n, noise = 1e-3, 2000, [1e-4, 1e-3]
    res = loop.run(np.array([[-2.0, 1.0]]), t_final=n * ts, ts=ts, noise=noise, seed=5, delay=True,
                   record_every=1, progress=False)
    tr = discrete_closed_loop(cl, t_final=n * ts, ts=ts, noise_values=loop.noise(5, 0, n + 1, noise), delay=True)
    if exact:
        np.testing.assert_array_equal(res.history["x"][0], tr.x)
        np.testing.assert_array_equal(res.history["u"][0], tr.u)
    else:
        np.testing.assert_allclose(res.history["x"][0], tr.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.history["u"][0], tr.u, rtol=0, atol=1e-9 * np.abs(tr.u).max())
        np.testing.assert_allclose(res.history["xc"][0], np.hstack([tr.z, tr.b_hat]), rtol=0, atol=1e-12)
    assert int(res.metrics["refused"][0]) == 0


@needs_cc
def test_codegen_and_batch_with_the_implicit_switch(tmp_path, capsys):
    from codegen import read_manifest
    from codegen.cli import main

    assert main(["codegen", "--switch", "implicit", "--adapt", "measured", "--out", str(tmp_path), "--quiet"]) == 0
    folder = tmp_path / "hps_aftc_im_meas"
    man = read_manifest(folder)
    assert man["layout"]["switch"] == "implicit" and man["layout"]["sampled_only"] is True
    assert man["layout"]["controller_options"]["adapt"] == "measured"
    assert "Ts" in man["functions"]["hps_aftc_im_meas_step"]["inputs"][3]["name"]
    # no continuous-time code: no simulator, no SIMD kernel
    assert not list(folder.glob("*_sim.c")) and not list(folder.glob("*_simd.c"))
    out = tmp_path / "b.npz"
    assert main(["batch", "--sampled", "1e-3", "--switch", "implicit", "--n", "3", "--t-final", "0.5", "--seed", "2",
                 "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    with np.load(out) as d:
        x0, xf = d["x0"], d["x_final"]
    cl = build_model("hps", switch="implicit")
    for j in range(3):
        tr = discrete_closed_loop(cl, x0=x0[j], t_final=0.5, ts=1e-3)
        np.testing.assert_allclose(xf[j], tr.x[-1], rtol=0, atol=1e-12)


@needs_cc
def test_verify_covers_the_implicit_law_and_fails_on_a_wrong_step(tmp_path):
    from codegen import generate
    from codegen.verify import run_verify
    from codegen.verify._sampled import step_functions, step_rows

    cl = build_model("hps", switch="implicit")
    rep = run_verify(cl, points=10, generated=None, t_final=1.0)
    names = {r.section for r in rep.rows}
    assert names == {"functions", "sampled loop"} and not rep.failures()
    # planted: the predicted-adaptation step checked against the measured-adaptation model
    generate(cl, tmp_path)
    fns, _ = step_functions(tmp_path / cl.name, cl.name)
    wrong = build_model("hps", switch="implicit", adapt="measured").renamed(cl.name)
    assert any(not r.passed for r in step_rows(wrong, fns, points=10))


@needs_cc
def test_committed_implicit_folder_is_strict_c99_prefixed_and_heap_free(tmp_path):
    import shutil
    import subprocess
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "generated" / "hps_aftc_im"
    cc = shutil.which("cc") or shutil.which("gcc")
    for src in sorted(folder.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        proc = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", f"-I{folder}", "-c",
                               str(src), "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        nm = subprocess.run(["nm", "--defined-only", "-g", str(obj)], capture_output=True, text=True,
                            check=True).stdout.split()
        assert nm[2::3] and all(s.startswith("hps_aftc_im_") for s in nm[2::3]), (src.name, nm[2::3])
        undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout
        assert "malloc" not in undefined and "free" not in undefined


# -- the chattering index, by hand on constructed signals, and the study --------------------------

def test_chattering_index_by_hand():
    from aftc_sym.simulation._chattering import chattering_index, second_half_max, window_half_width

    ts = 1e-3
    t = np.arange(4001) * ts                       # 4 s; second half from t = 2 s
    h = window_half_width(ts)                      # 21 ms -> 2 h + 1 = 21 samples
    assert 2 * h + 1 == 21
    # a slow ramp is removed exactly by a centred moving average: index 0
    assert chattering_index(t, 5.0 + 3.0 * t) == pytest.approx(0.0, abs=1e-12)
    # a square wave of amplitude A switching every sample on top of a ramp: the 21-sample mean of
    # +-A is +-A/21 (11 of one sign, 10 of the other), so |u - MA| = A (1 - 1/21) at every sample
    a = 0.25
    sq = a * (-1.0) ** np.arange(t.size)
    assert chattering_index(t, 1.0 + 0.5 * t + sq) == pytest.approx(a * 20 / 21, rel=1e-12)
    # switching only in the first half does not count; a burst in the second half counts by its share
    first = np.where(t < 1.5, sq, 0.0)
    assert chattering_index(t, first) == pytest.approx(0.0, abs=1e-15)
    # n = 2: the mean runs over samples and inputs
    assert chattering_index(t, np.column_stack([sq, np.zeros_like(t)])) == pytest.approx(a * 20 / 21 / 2, rel=1e-12)
    # the second-half band: the largest norm from t = 2 s on (an earlier larger value ignored)
    x = np.column_stack([np.where(t < 1.0, 9.0, 0.0), np.where(np.isclose(t, 3.0), -0.5, 0.01)])
    assert second_half_max(t, x) == pytest.approx(0.5)
    with pytest.raises(ParameterError, match="shorter than the moving average window"):
        chattering_index(t[:20], sq[:20])


@needs_cc
def test_switch_study_writes_tables_and_checks_goals(tmp_path, capsys):
    import json

    from codegen.cli import main

    assert main(["sampling", "--switch", "sign,boundary,implicit", "--rho", "0.01", "--ts", "1e-3", "1e-2",
                 "--t-final", "4", "--out", str(tmp_path), "--quiet"]) == 0
    data = json.loads((tmp_path / "switching.json").read_text())
    assert data["laws"] == ["sign", "boundary rho=0.01", "implicit"]
    assert len(data["rows"]) == 3 * 2 * 3
    assert (tmp_path / "switching.png").stat().st_size > 20_000
    assert "| 0.001 | implicit |" in (tmp_path / "switching.md").read_text()
    assert len(data["goals"]) == 4 and all(isinstance(g["met"], bool) for g in data["goals"])
    # the implicit law against the sign law at Ts = 1 ms, measured by the chattering index of the run itself
    row = {(r["law"], r["ts"], r["variant"]): r for r in data["rows"]}
    sign, imp = row[("sign", 1e-3, "no noise")], row[("implicit", 1e-3, "no noise")]
    assert imp["chatter_index"] < sign["chatter_index"] / 10 and imp["band_x"] < sign["band_x"]
    # recomputed from an independent run: the symbolic sampled loop
    tr = discrete_closed_loop(build_model("hps", switch="implicit"), t_final=4, ts=1e-3)
    from aftc_sym.simulation._chattering import chattering_index

    assert imp["chatter_index"] == pytest.approx(chattering_index(tr.t, tr.u), rel=1e-6)
    capsys.readouterr()
    # a bad list is one line naming the option
    with pytest.raises(SystemExit) as exc:
        main(["sampling", "--switch", "sign,tanh", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "--switch must be one or more of sign, boundary, implicit" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["compare", "--switch", "implicit", "--out", "o"],
                                  ["montecarlo", "--switch", "implicit", "--n", "4", "--out", "o"],
                                  ["reproduce", "--switch", "implicit", "--out", "o"]])
def test_continuous_commands_refuse_the_implicit_switch_in_one_line(argv, tmp_path, capsys, monkeypatch):
    from codegen.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--sampled" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@needs_cc
def test_compare_sampled_mode_runs_the_implicit_law(tmp_path):
    from aftc_sym import compare
    from codegen.embedded._sampled import SampledLoop

    base = build_model("hps", switch="implicit")
    data = compare(base, controllers=["aftc", "smc", "lqr"], t_final=1.0, sampled=1e-3, verbose=False)
    st = data["settings"]
    assert st["method"] == "sampled-data" and st["dt"] == 1e-3 and st["switch"] == "implicit"
    # the AFTC row's final estimates against the generated firmware loop (an independent implementation)
    res = SampledLoop(base).run(np.array([[-2.0, 1.0]]), t_final=1.0, ts=1e-3, progress=False)
    np.testing.assert_allclose(data["controllers"]["aftc"]["b_hat_final"], res.b_hat_final[0], rtol=0, atol=1e-12)
    # LQR has no switching term: it runs as it is, the same as LQR beside the sign law
    plain = compare(build_model("hps"), controllers=["lqr"], t_final=1.0, sampled=1e-3, verbose=False)
    assert data["controllers"]["lqr"]["energy"] == plain["controllers"]["lqr"]["energy"]
    assert "implicit" in data["controllers"]["smc"]["description"]


def test_sampling_options_of_the_comparison_are_checked(tmp_path, capsys):
    from codegen.cli import main

    assert main(["sampling", "--d-scale", "5", "--ts", "1e-3", "--t-final", "1", "--out", str(tmp_path)]) == 2
    assert "--d-scale applies when laws are compared" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["sampling", "--switch", "sign,boundary", "--rho", "0.01,-1", "--out", str(tmp_path)])
    assert exc.value.code == 2 and "--rho must be one or more boundary-layer widths > 0" in capsys.readouterr().err
