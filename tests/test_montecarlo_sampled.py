"""``aftc montecarlo --sampled TS``: the firmware loop's per-trajectory measures against the symbolic sampled loop,
the noise streams per chunk, and results independent of the scheduling (threads, a Dask cluster)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import aftc_sym as A
from aftc_sym import ModelSpec
from aftc_sym.simulation._chattering import chattering_index
from codegen.cli import main
from codegen.montecarlo import SampledMode, Study, run_study, statistics

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")

QUANTITIES = ("settle_time", "finite", "late", "marginal", "energy", "chatter", "u_max", "nonfinite_at", "x_final",
              "b_hat_final", "chatter_index", "refused")
NOISE = (1e-4, 1e-3)


def _same(a: dict, b: dict) -> None:
    for k in QUANTITIES:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def implicit_study(**kw) -> Study:
    base = dict(spec=ModelSpec("hps", options={"switch": "implicit"}), controllers=("aftc", "lqr"), n=6, seed=5,
                disturbance_scales=(1.5,), param_spread={"h": 0.2}, t_final=2.0, chunk=16,
                settle_tol=1e-2, sampled=SampledMode(2e-3, noise=NOISE, noise_seed=9, delay=True))
    base.update(kw)
    return Study(**base)


def test_sampled_measures_against_the_symbolic_loop():
    """Every trajectory run again by aftc_sym.discrete_closed_loop with its draws and its chunk's noise stream."""
    st = implicit_study(t_final=4.0, box=((-1.0, 1.0), (-1.0, 1.0)))
    data, x0, spread, _ = run_study(st, threads=2, progress=False)
    base = st.spec.build()
    names = base.param_names
    # the stream of chunk 0, drawn from its own seed (noise_seed, 0), trajectory by trajectory
    from codegen.embedded._sampled import SampledLoop

    seed = int(np.random.SeedSequence([9, 0]).generate_state(1, np.uint64)[0])
    n = int(round(st.t_final / 2e-3))
    for i, ctrl in enumerate(st.controllers):
        # LQR has no switching term: the sign-law base (as aftc compare --sampled builds it)
        src = base if ctrl != "lqr" else base.with_options(switch="sign", adapt=None)
        cl = A.replace_controller(src, ctrl).with_disturbance_scale()
        loop = SampledLoop(cl)
        want = {k: [] for k in ("settle_time", "marginal", "energy", "chatter", "u_max", "chatter_index")}
        for k in range(st.n):
            p = dict(zip(names, base.p_plant.tolist()), h=spread["h"][k], d_scale=1.5)
            tr = A.discrete_closed_loop(cl, x0=x0[k], t_final=st.t_final, ts=2e-3, params=p, delay=True,
                                        noise_values=loop.noise(seed, k, n + 1, NOISE))
            np.testing.assert_allclose(data["x_final"][i, 0, k], tr.x[-1], rtol=1e-8, atol=1e-12)
            m = A.trajectory_metrics(tr, settle_tol=1e-2)
            v = A.settle_verdicts(tr.t, tr.x, 1e-2)
            want["settle_time"].append(np.nan if m["settle_time"] is None else m["settle_time"])
            want["marginal"].append(bool(v["marginal"]))
            for key in ("energy", "chatter", "u_max"):
                want[key].append(m[key])
            want["chatter_index"].append(chattering_index(tr.t, tr.u))
            assert m["nonfinite_at"] is None
        np.testing.assert_allclose(data["settle_time"][i, 0], want["settle_time"], rtol=1e-12)
        np.testing.assert_array_equal(data["marginal"][i, 0], want["marginal"])
        np.testing.assert_allclose(data["energy"][i, 0], want["energy"], rtol=1e-9)
        np.testing.assert_allclose(data["chatter"][i, 0], want["chatter"], rtol=1e-8)
        np.testing.assert_allclose(data["u_max"][i, 0], want["u_max"], rtol=1e-9)
        np.testing.assert_allclose(data["chatter_index"][i, 0], want["chatter_index"], rtol=1e-6)
        assert np.all(np.isnan(data["nonfinite_at"][i, 0])) and not data["refused"][i, 0].any()
        s = statistics(st, data)[ctrl]["1.5"]
        ok = np.isfinite(want["settle_time"])
        assert s["success_rate"] == pytest.approx(ok.mean())
        assert s["chatter_index_median"] == pytest.approx(np.median(want["chatter_index"]), rel=1e-6)
        assert s["energy_median"] == pytest.approx(np.median(want["energy"]), rel=1e-9)
    assert 0 < np.mean(np.isfinite(data["settle_time"])) < 1        # both verdicts met: the comparison means something


def test_sampled_results_do_not_depend_on_the_scheduling():
    distributed = pytest.importorskip("distributed")
    st = implicit_study(n=40, controllers=("aftc",), disturbance_scales=(1.0, 2.0), t_final=1.0)
    a, x0a, _, _ = run_study(st, threads=1, progress=False)
    b, x0b, _, _ = run_study(st, threads=2, progress=False)
    _same(a, b)
    np.testing.assert_array_equal(x0a, x0b)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        c, _, _, _ = run_study(st, progress=False, dask_client=client)
    _same(a, c)
    d, _, _, _ = run_study(implicit_study(n=40, controllers=("aftc",), disturbance_scales=(1.0, 2.0), t_final=1.0,
                                          sampled=SampledMode(2e-3, noise=NOISE, noise_seed=10, delay=True)),
                           threads=2, progress=False)
    np.testing.assert_array_equal(d["x_final"].shape, a["x_final"].shape)
    assert not np.array_equal(d["x_final"], a["x_final"])            # another noise seed, other noise


def test_every_chunk_has_its_own_noise():
    """The same initial state in row 0 of two chunks: the same run without noise, another with it (a stream
    per chunk, not the chunk's row index alone)."""
    x0 = np.tile([[1.0, -0.5]], (32, 1))
    kw = dict(x0=x0, n=32, controllers=("aftc",), param_spread={}, t_final=1.0)
    quiet, _, _, _ = run_study(implicit_study(sampled=SampledMode(2e-3), **kw), threads=2, progress=False)
    np.testing.assert_array_equal(quiet["x_final"][0, 0, 0], quiet["x_final"][0, 0, 16])
    noisy, _, _, _ = run_study(implicit_study(**kw), threads=2, progress=False)
    assert not np.array_equal(noisy["x_final"][0, 0, 0], noisy["x_final"][0, 0, 16])
    assert not np.array_equal(noisy["x_final"][0, 0, 0], noisy["x_final"][0, 0, 1])   # and per row


def test_montecarlo_sampled_command(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["montecarlo", "--controllers", "aftc,lqr", "--n", "16", "--chunk", "16", "--t-final", "1",
                 "--sampled", "2e-3", "--switch", "implicit", "--adapt", "measured", "--noise", "1e-4", "1e-3",
                 "--delay", "--out", str(out), "--no-progress", "--no-figures"]) == 0
    doc = json.loads((out / "montecarlo.json").read_text())
    assert doc["settings"]["sampled"] == {"ts": 2e-3, "substeps": 1, "noise": [1e-4, 1e-3], "noise_seed": 0,
                                          "delay": True, "switch": "implicit", "adapt": "measured"}
    r = doc["results"]["aftc"]["1"]
    assert {"chatter_index_median", "refused_count"} <= set(r) and r["n"] == 16
    with np.load(out / "trajectories.npz") as z:
        assert json.loads(str(z["meta"]))["settings"] == doc["settings"]
        assert z["chatter_index"].shape == (2, 1, 16) and z["refused"].dtype.kind == "i"
    text = capsys.readouterr().out
    assert "chattering index median" in text and "samples of the firmware loop (Ts = 0.002 s)" in text
    # without --sampled the settings say so
    assert main(["montecarlo", "--controllers", "aftc", "--n", "16", "--chunk", "16", "--t-final", "0.5",
                 "--out", str(tmp_path / "c"), "--no-progress", "--no-figures", "--quiet"]) == 0
    assert json.loads((tmp_path / "c" / "montecarlo.json").read_text())["settings"]["sampled"] is None


@pytest.mark.parametrize("argv, message", [
    (["--n", "16", "--noise", "1e-4"], "--noise: only with the sampled-data loop; give --sampled TS"),
    (["--n", "16", "--delay"], "--delay: only with the sampled-data loop"),
    (["--n", "16", "--sampled", "1e-3", "--dt", "1e-3"], "leave out --dt"),
    (["--n", "16", "--sampled", "3e-3", "--t-final", "1"], "whole multiple"),
    (["--n", "16", "--sampled", "1e-3", "--noise", "1", "2", "3"], "--noise: expected 1 value"),
    (["--n", "16", "--sampled", "0"], "--sampled"),
])
def test_montecarlo_sampled_bad_input(argv, message, tmp_path, capsys):
    try:
        rc = main(["montecarlo", "--out", str(tmp_path / "o"), "--no-progress", *argv])
        one_line = True
    except SystemExit as exc:          # argparse's own checks (after its usage lines)
        rc, one_line = exc.code, False
    err = capsys.readouterr().err.strip()
    assert rc == 2 and (len(err.splitlines()) == 1 or not one_line), err
    assert message in err.splitlines()[-1] and "Traceback" not in err
    assert not (tmp_path / "o" / "montecarlo.json").exists()


@pytest.mark.parametrize("kw, message", [
    (dict(ts=-1e-3), "ts must be a finite number > 0"),
    (dict(ts=1e-3, substeps=0), "substeps must be an integer >= 1"),
    (dict(ts=1e-3, noise=(-1.0,)), "noise must be standard deviations >= 0"),
    (dict(ts=1e-3, delay="yes"), "delay must be True or False"),
])
def test_sampled_mode_bad_input(kw, message):
    with pytest.raises(A.ParameterError, match=message):
        SampledMode(**kw)
    assert SampledMode(1e-3, noise=1e-4).noise_for(2) == [1e-4, 1e-4]        # one value for every state
    with pytest.raises(A.ParameterError, match="expected 1 value .* or 2"):
        SampledMode(1e-3, noise=(1e-4, 1e-3, 1e-2)).noise_for(2)


def test_study_refuses_the_implicit_switch_without_a_sample_period():
    st = implicit_study(sampled=None)
    assert st.dt == 1e-3                     # the continuous study's step
    with pytest.raises(A.ParameterError, match="give --sampled TS"):
        st.check()
    assert implicit_study(sampled=SampledMode(2e-3, substeps=4)).dt == 5e-4      # the plant's step
    with pytest.raises(A.ParameterError, match="dt must be ts / substeps = 0.002 s"):
        implicit_study(dt=1e-3)


def test_the_marginal_note_of_a_sampled_run_proposes_a_sample_period():
    from codegen._batch_result import marginal_message

    marginal = np.ones(10, dtype=bool)
    x_final = np.full((10, 2), 6e-4)          # ||x|| 8.5e-4, on a tolerance of 1e-3
    line = marginal_message(marginal, np.zeros(10, bool), x_final, np.ones(10, bool), 1e-3, 5e-3, step="sampled")
    assert "band at Ts = 0.005" in line and "try --sampled 0.001 or" in line and "--dt" not in line
    assert "try --dt 0.001 or" in marginal_message(marginal, np.zeros(10, bool), x_final, np.ones(10, bool), 1e-3,
                                                    5e-3)


def test_the_success_against_ts_loop_of_the_docs(tmp_path, capsys):
    """docs/examples/montecarlo_vs_ts.py: one row per variant, law and period, each that run's own statistics."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "examples" / "montecarlo_vs_ts.py"
    spec = importlib.util.spec_from_file_location("montecarlo_vs_ts", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "vs"
    assert mod.main(["--n", "16", "--ts", "1e-3", "2e-3", "--rho", "0.1", "--t-final", "1", "--out", str(out)]) == 0
    doc = json.loads((out / "montecarlo_vs_ts.json").read_text())
    assert len(doc["rows"]) == 2 * 3 * 2 and (out / "montecarlo_vs_ts.png").read_bytes()[:4] == b"\x89PNG"
    row = next(r for r in doc["rows"] if r["variant"] == "noise, delay" and r["law"] == "implicit" and r["ts"] == 2e-3)
    run = json.loads((out / "noise_delay" / "implicit" / "ts_0.002" / "montecarlo.json").read_text())
    assert run["settings"]["sampled"] == {"ts": 2e-3, "substeps": 1, "noise": [1e-4, 1e-3], "noise_seed": 0,
                                          "delay": True, "switch": "implicit", "adapt": "predicted"}
    assert row["success_rate"] == run["results"]["aftc"]["1"]["success_rate"]
    assert "| boundary rho=0.1 |" in (out / "montecarlo_vs_ts.md").read_text()
