"""``aftc montecarlo``: reproducible, independent of scheduling (threads, a Dask cluster, a killed worker),
and its statistics against per-trajectory symbolic runs and a numpy re-implementation of the mismatch path."""

from __future__ import annotations

import json
import os
import shutil
import threading
import time

import numpy as np
import pytest

import aftc_sym as A
from aftc_sym import ModelSpec
from codegen.cli import main
from codegen.montecarlo import Study, run_study, statistics

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")

QUANTITIES = ("settle_time", "finite", "energy", "chatter", "u_max", "nonfinite_at", "x_final", "b_hat_final")


def _same(a: dict, b: dict) -> None:
    for k in QUANTITIES:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def small_study(**kw) -> Study:
    base = dict(spec=ModelSpec("hps"), controllers=("aftc", "smc", "lqr"), n=80, seed=3,
                disturbance_scales=(0.5, 2.0), param_spread={"h": 0.2, "a": 0.1}, t_final=3.0, dt=1e-3, chunk=32)
    base.update(kw)
    return Study(**base)


def test_same_seed_same_result_and_threads_do_not_matter():
    st = small_study()
    a, x0a, spa, _ = run_study(st, threads=1, progress=False)
    b, x0b, spb, _ = run_study(st, threads=2, progress=False)
    _same(a, b)
    np.testing.assert_array_equal(x0a, x0b)
    np.testing.assert_array_equal(spa["h"], spb["h"])
    c, _, _, _ = run_study(small_study(seed=4), threads=2, progress=False)
    assert not np.array_equal(a["x_final"], c["x_final"])          # another seed, other draws
    # the draws are the chunk's own: the first chunk is the same in a study of other size
    d, x0d, _, _ = run_study(small_study(n=40), threads=2, progress=False)
    np.testing.assert_array_equal(x0d[:32], x0a[:32])
    np.testing.assert_array_equal(d["settle_time"][..., :32], a["settle_time"][..., :32])


def test_statistics_against_symbolic_runs():
    """Every trajectory of a small study, run again by aftc_sym.simulate with its drawn x0 and parameters."""
    # 1e-2: most runs settle within the 3 s (with the dwell of 0.3 s), so the medians are of something
    st = small_study(n=24, controllers=("aftc", "ntsm"), disturbance_scales=(1.0, 3.0), chunk=16, settle_tol=1e-2)
    data, x0, spread, _ = run_study(st, threads=2, progress=False)
    base = st.spec.build()
    names = base.param_names
    for i, ctrl in enumerate(st.controllers):
        cl = A.replace_controller(base, ctrl).with_disturbance_scale()
        for j, scale in enumerate(st.disturbance_scales):
            settle, energy, chatter, umax, marginal = [], [], [], [], []
            for k in range(st.n):
                p = dict(zip(names, base.p_plant.tolist()), h=spread["h"][k], a=spread["a"][k], d_scale=scale)
                tr = A.simulate(cl, x0=x0[k], t_final=st.t_final, dt=st.dt, params=p)
                m = A.trajectory_metrics(tr, settle_tol=1e-2)
                marginal.append(bool(A.settle_verdicts(tr.t, tr.x, 1e-2)["marginal"]))
                np.testing.assert_allclose(data["x_final"][i, j, k], tr.x[-1], rtol=1e-9, atol=1e-12)
                settle.append(np.nan if m["settle_time"] is None else m["settle_time"])
                energy.append(m["energy"])
                chatter.append(m["chatter"])
                umax.append(m["u_max"])
            np.testing.assert_array_equal(data["settle_time"][i, j], settle)
            np.testing.assert_array_equal(data["marginal"][i, j], marginal)
            np.testing.assert_allclose(data["energy"][i, j], energy, rtol=1e-9)
            np.testing.assert_allclose(data["chatter"][i, j], chatter, rtol=1e-6)
            np.testing.assert_allclose(data["u_max"][i, j], umax, rtol=1e-9)
            s = statistics(st, data)[ctrl][f"{scale:g}"]
            ok = np.isfinite(settle)
            assert s["success_rate"] == pytest.approx(ok.mean())
            assert s["marginal_rate"] == pytest.approx(np.mean(marginal))
            assert ok.any() and s["settle_median"] == pytest.approx(np.median(np.array(settle)[ok]))
            assert s["energy_median"] == pytest.approx(np.median(energy), rel=1e-9)


def _numpy_closed_loop(x0, p_plant, scale, t_final, dt):
    """Eqs. (50), (16), (29)-(31) in numpy, vectorised over trajectories: the controller with the nominal
    model, the plant with its own parameters and the disturbance scaled."""
    nom = dict(a=4 / 3, b=3.776, q=4.6e-6, h=34 / 3, w=1.8)

    def f(t, x1, x2, p):
        return -p["a"] * x2 - p["b"] * np.sin(x1) + p["q"] * np.cos(x1) * np.sin(x1) + p["h"] * np.cos(p["w"] * t)

    def sp(x, a):
        return np.sign(x) * np.abs(x) ** a

    def rhs(t, s):
        x1, x2, z, b0, b1 = s
        sv = x2 + z
        zd = 5 * sp(x1, 0.5) + 10 * sp(x2, 2 / 3) + 10 * x1 + 5 * x1**3
        nx = np.sqrt(x1**2 + x2**2)
        u = -(f(t, x1, x2, nom) + zd + 15 * sv + (b0 + b1 * nx) * np.sign(sv))
        d = scale * (0.2 * np.sin(3 * t) * x2 + 0.1 * np.cos(2 * t))
        return np.array([x2, f(t, x1, x2, p_plant) + d + u, zd, np.abs(sv), 0.05 * np.abs(sv) * nx])

    s = np.vstack([x0.T, np.zeros((3, x0.shape[0]))])
    steps = int(round(t_final / dt))
    for k in range(steps):
        t = k * dt
        k1 = rhs(t, s)
        k2 = rhs(t + dt / 2, s + dt / 2 * k1)
        k3 = rhs(t + dt / 2, s + dt / 2 * k2)
        k4 = rhs(t + dt, s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s.T


def test_plant_mismatch_path_against_numpy():
    st = small_study(n=32, controllers=("aftc",), disturbance_scales=(1.5,), param_spread={"h": 0.3, "b": 0.2},
                     chunk=16)
    data, x0, spread, _ = run_study(st, threads=2, progress=False)
    # the draws: uniform in nominal (1 +- rel), the controller keeping the nominal model
    assert np.all(np.abs(spread["h"] / (34 / 3) - 1) <= 0.3) and np.all(np.abs(spread["b"] / 3.776 - 1) <= 0.2)
    assert spread["h"].std() > 0.05 * 34 / 3
    p = dict(a=4 / 3, b=spread["b"], q=4.6e-6, h=spread["h"], w=1.8)
    want = _numpy_closed_loop(x0, p, 1.5, st.t_final, st.dt)
    np.testing.assert_allclose(data["x_final"][0, 0], want[:, :2], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(data["b_hat_final"][0, 0], want[:, 3:], rtol=1e-8, atol=1e-10)


def test_dask_local_cluster_with_a_killed_worker():
    distributed = pytest.importorskip("distributed")
    st = small_study(n=96, chunk=16, t_final=4.0)
    local, _, _, _ = run_study(st, threads=2, progress=False)
    killed = {}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        def kill_one():
            # kill a worker process while it holds a chunk (its first one includes building the kernel)
            t0 = time.time()
            while time.time() - t0 < 60:
                busy = {w: t for w, t in client.processing().items() if t}
                if busy:
                    w = next(iter(busy))
                    pid = client.run(os.getpid, workers=[w])[w]
                    os.kill(pid, 9)
                    killed.update(worker=w, pid=pid, tasks=list(busy[w]))
                    return
                time.sleep(0.02)

        killer = threading.Thread(target=kill_one)
        killer.start()
        remote, _, _, info = run_study(st, dask_client=client, progress=False)
        killer.join()
    assert killed and killed["tasks"], "no worker was killed while holding a chunk"
    assert info["runner"].startswith("dask")
    _same(local, remote)


def test_montecarlo_command(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = main(["montecarlo", "--controllers", "aftc,tsm,lqr", "--n", "64", "--t-final", "3",
               "--disturbance-scale", "1", "4", "--param-spread", "h=0.1", "--chunk", "32", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    doc = json.loads((out / "montecarlo.json").read_text())
    assert set(doc["results"]) == {"aftc", "tsm", "lqr"}
    r = doc["results"]["aftc"]["1"]
    assert r["n"] == 64 and 0 <= r["success_rate_1s_margin"] <= r["success_rate"] <= 1
    assert len(r["b_hat_final_max"]) == 2 and doc["results"]["lqr"]["1"]["b_hat_final_max"] == []
    assert doc["settings"]["param_spread"] == {"h": 0.1} and doc["settings"]["disturbance_scales"] == [1.0, 4.0]
    z = np.load(out / "trajectories.npz")
    assert z["x0"].shape == (64, 2) and z["settle_time"].shape == (3, 2, 64) and z["param_h"].shape == (64,)
    for f in ("settle_map.png", "histograms.png", "success_vs_scale.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| `aftc` | 1 |" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--n", "10", "--controllers", "aftc,foo"], "unknown controller 'foo'"),
    (["--n", "10", "--param-spread", "zz=0.1"], "unknown parameter of plant 'hps'"),
    (["--n", "10", "--param-spread", "h=1.5"], "must be in [0, 1)"),
    (["--n", "10", "--chunk", "20"], "multiple of 16"),
    (["--n", "10", "--disturbance-scale", "-1"], "must be a finite number >= 0"),
    (["--n", "10", "--controller", "smc"], "use --controllers"),
    ([], "give one of --n"),
    (["--n", "10", "--box", "1", "-1"], "LO < HI"),
])
def test_montecarlo_bad_input(argv, message, tmp_path, capsys):
    try:
        rc = main(["montecarlo", "--out", str(tmp_path / "o"), "--no-progress", *argv])
    except SystemExit as exc:          # argparse's own checks
        rc = exc.code
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o" / "montecarlo.json").exists()
