"""Tunable gains at run time: the kernel with per-trajectory gains, run_candidates, replay, bad gains.

References are independent of the ``p_gain`` path: the numpy re-implementation of the paper's equations
(conftest), and the closed loop rebuilt with the gains compiled in (``Controller.with_gains``) and
integrated by ``aftc_sym.simulate``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from aftc_sym import CONTROLLERS, ModelSpec, ParameterError, load_model, paper_closed_loop, replace_controller, \
    simulate
from codegen.simd import SimdBatch

T, DT = 1.0, 1e-3


@pytest.fixture(scope="module")
def hps_batch():
    return SimdBatch(paper_closed_loop(), portable=True)


def _rk4(rhs, xa, t_final, dt):
    t = 0.0
    for _ in range(int(round(t_final / dt))):
        k1 = rhs(t, xa)
        k2 = rhs(t + dt / 2, xa + dt / 2 * k1)
        k3 = rhs(t + dt / 2, xa + dt / 2 * k2)
        k4 = rhs(t + dt, xa + dt * k3)
        xa = xa + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return xa


def _defaults(ctrl):
    return np.array([g.default for g in ctrl.tunable_gains()])


def _final(tr) -> np.ndarray:
    return np.concatenate([tr.x[-1], *[v[-1] for v in tr.xc.values()]])


def test_kernel_per_trajectory_gains_match_the_paper_equations_and_the_rebuilt_loop(hps_batch, paper):
    cl = hps_batch.cl
    names = cl.controller.tunable_names()
    assert names == ("k1", "k2", "k3", "k4", "eta", "kappa0", "kappa1", "b_hat0_0", "b_hat0_1")
    x0 = np.array([[-2.0, 1.0], [1.5, -0.5], [0.7, 2.0]])
    G = np.tile(_defaults(cl.controller), (3, 1))
    G[1] = [7.0, 6.0, 12.0, 2.0, 25.0, 1.5, 0.2, 0.05, 0.0]
    G[2] = [3.0, 14.0, 8.0, 9.0, 9.0, 0.5, 0.01, 0.0, 0.1]
    res = hps_batch.batch(x0, t_final=T, dt=DT, progress=False, gains=G, history={"index": [2, 1], "every": 100})
    assert res.info["gains"]["per trajectory"] == ["k1", "k2", "k3", "k4", "eta", "kappa0", "kappa1"]
    got = np.hstack([res.x_final, res.xc_final["z"], res.xc_final["b_hat"]])
    for j in range(3):
        g = dict(zip(names, G[j]))
        surface = dict(paper.surface, **{k: g[k] for k in ("k1", "k2", "k3", "k4")})
        law = dict(paper.law, eta=g["eta"], kappa0=g["kappa0"], kappa1=g["kappa1"])
        rhs, _ = paper.make_closed_loop_rhs(surface=surface, law=law)
        want = _rk4(rhs, np.array([*x0[j], 0.0, g["b_hat0_0"], g["b_hat0_1"]]), T, DT)
        np.testing.assert_allclose(got[j], want, rtol=1e-9, atol=1e-11)
        tuned = cl.with_controller(cl.controller.with_gains(g))
        tr = simulate(tuned, x0=x0[j], t_final=T, dt=DT)
        np.testing.assert_allclose(got[j], _final(tr), rtol=1e-11, atol=1e-13)
        if j:                                   # the recorded control, from each trajectory's own gains
            h = list(res.history["index"]).index(j)
            np.testing.assert_allclose(res.history["u"][h, :, 0], tr.u[::100, 0], rtol=1e-9, atol=1e-9)
    # the three trajectories did differ by their gains
    assert np.min(np.abs(got[1] - got[0])) > 0 and np.min(np.abs(got[2] - got[1])) > 0


def test_kernel_per_trajectory_gains_n2_against_the_rebuilt_loop():
    cl = load_model("arm2")
    sb = SimdBatch(cl, portable=True)
    names = cl.controller.tunable_names()
    x0 = np.array([[-0.5, 0.8, 0.0, 0.0], [0.9, -0.6, 0.3, -0.2]])
    G = np.tile(_defaults(cl.controller), (2, 1))
    G[1, names.index("k1")], G[1, names.index("eta")], G[1, names.index("kappa0")] = 6.0, 14.0, 30.0
    G[0, names.index("k3")], G[0, names.index("b_hat0_2")] = 5.0, 0.3
    res = sb.batch(x0, t_final=0.5, dt=DT, progress=False, gains=G, metrics=True)
    got = np.hstack([res.x_final, *res.xc_final.values()])
    for j in range(2):
        tuned = cl.with_controller(cl.controller.with_gains(dict(zip(names, G[j]))))
        tr = simulate(tuned, x0=x0[j], t_final=0.5, dt=DT)
        np.testing.assert_allclose(got[j], _final(tr), rtol=1e-10, atol=1e-12)
        u = tr.u
        energy = DT * (np.sum(u * u) - 0.5 * (np.sum(u[0] ** 2) + np.sum(u[-1] ** 2)))
        assert res.metrics["energy"][j] == pytest.approx(energy, rel=1e-9)


def test_default_gains_reproduce_the_compiled_in_kernel_and_functions_exactly(hps_batch):
    cl = hps_batch.cl
    x0 = np.array([[-2.0, 1.0], [1.0, 1.0], [0.5, -2.0]])
    G = np.tile(_defaults(cl.controller), (3, 1))
    G[2, 0] = 6.0                               # one trajectory off the defaults: the kernel with gains as inputs
    with_gains = hps_batch.batch(x0, t_final=T, dt=DT, progress=False, gains=G)
    assert with_gains.info["gains"] != "compiled in"
    plain = hps_batch.batch(x0[:2], t_final=T, dt=DT, progress=False)
    assert plain.info["gains"] == "compiled in"
    np.testing.assert_array_equal(with_gains.x_final[:2], plain.x_final)
    np.testing.assert_array_equal(with_gains.b_hat_final[:2], plain.b_hat_final)
    # the initial estimates alone: the compiled-in kernel, started from them
    start = hps_batch.batch(x0, t_final=T, dt=DT, progress=False, gains={"b_hat0_0": [0.0, 0.3, 0.0]})
    assert start.info["gains"] == "compiled in"
    tr = simulate(cl.with_controller(cl.controller.with_gains({"b_hat0_0": 0.3})), x0=x0[1], t_final=T, dt=DT)
    np.testing.assert_allclose(np.concatenate([start.x_final[1], start.xc_final["z"][1], start.b_hat_final[1]]),
                               _final(tr), rtol=1e-11, atol=1e-13)
    np.testing.assert_array_equal(start.x_final[0], plain.x_final[0])
    # every controller's step, with its tunable gains as inputs at the model's values, is the compiled-in one
    rng = np.random.default_rng(5)
    for base in (paper_closed_loop(), load_model("arm2")):
        for name in CONTROLLERS:
            c = replace_controller(base, name)
            g = c.with_gain_inputs()
            xa = np.concatenate([rng.uniform(-1, 1, c.nx), np.abs(rng.uniform(0, 1, c.nxa - c.nx))])
            a = c.rk4_step_function()(0.3, xa, c.p_plant, c.p_model, DT)
            b = g.rk4_step_function()(0.3, xa, c.p_plant, c.p_model, g.gain_vector(), DT)
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f"{base.name} {name}")


def test_run_candidates_equals_separate_studies():
    from codegen.montecarlo import Study, run_candidates, run_study, statistics

    common = dict(seed=4, t_final=2.0, chunk=16, param_spread={"h": 0.1}, disturbance_scales=(1.0, 2.0))
    study = Study(ModelSpec("hps"), ("aftc",), 24, **common)
    cands = [{}, {"eta": 30.0, "k1": 3.0}, {"kappa0": 2.0, "b_hat0_1": 0.05}]
    out = run_candidates(study, "aftc", cands, progress=False)
    assert [o["gains"]["eta"] for o in out] == [15.0, 30.0, 15.0]
    for c, o in zip(cands, out):
        # the independent path: a study of its own, the gains given as the controller's options
        options = {"kappa": [2.0, 0.05], "b_hat0": [0.0, 0.05]} if "kappa0" in c else c
        own = Study(ModelSpec("hps"), ("aftc",), 24, gains={"aftc": options} if options else {}, **common)
        data, *_ = run_study(own, progress=False)
        ref = statistics(own, data)["aftc"]
        for scale in ("1", "2"):
            for key in ("success_rate", "marginal_rate", "late_count", "singular_count", "diverged_count"):
                assert o["scales"][scale][key] == ref[scale][key], (c, scale, key)
            for key in ("settle_median", "settle_p95"):
                assert o["scales"][scale][key] == pytest.approx(ref[scale][key], abs=DT), (c, scale, key)
            for key in ("energy_median", "chatter_median", "u_max_p95"):
                assert o["scales"][scale][key] == pytest.approx(ref[scale][key], rel=1e-9), (c, scale, key)
            assert o["scales"][scale]["b_hat_final_max"] == pytest.approx(ref[scale]["b_hat_final_max"], rel=1e-9)
        assert o["energy_median"] == o["scales"]["1"]["energy_median"]
    assert out[0]["energy_median"] != out[1]["energy_median"]


def test_montecarlo_replays_tunable_gains_given_by_name(tmp_path):
    from codegen.cli import main

    from codegen.montecarlo import Study, replay_options, run_candidates, run_study, statistics

    args = ["montecarlo", "--n", "16", "--chunk", "16", "--t-final", "1", "--controllers", "aftc,smc", "--seed", "2",
            "--no-figures", "--no-progress", "--quiet"]
    assert main(args + ["--gain", "aftc.kappa1=0.2", "--gain", "aftc.b_hat0_0=0.1", "--gain", "smc.k_sw=2",
                        "--out", str(tmp_path / "a")]) == 0
    doc = json.loads((tmp_path / "a" / "montecarlo.json").read_text())
    own = Study(ModelSpec("hps"), ("aftc", "smc"), 16, seed=2, t_final=1.0, chunk=16,
                gains={"aftc": {"kappa": [1.0, 0.2], "b_hat0": [0.1, 0.0]}, "smc": {"k_sw": 2.0}})
    ref = statistics(own, run_study(own, progress=False)[0])
    for c in ("aftc", "smc"):
        assert doc["results"][c]["1"]["energy_median"] == pytest.approx(ref[c]["1"]["energy_median"], rel=1e-12)
        assert doc["results"][c]["1"]["b_hat_final_max"] == pytest.approx(ref[c]["1"]["b_hat_final_max"], rel=1e-12)
    # a candidate's gains, every digit, replayed through the command line
    study = Study(ModelSpec("hps"), ("aftc",), 16, seed=2, t_final=1.0, chunk=16)
    cand = run_candidates(study, "aftc", [{"k1": 5.0 / 3.0, "eta": 0.1 + 17.2}], progress=False)[0]
    assert main(args[:8] + ["aftc"] + args[9:] + replay_options("aftc", cand["gains"])
                + ["--out", str(tmp_path / "b")]) == 0
    doc = json.loads((tmp_path / "b" / "montecarlo.json").read_text())
    assert doc["settings"]["gains"]["aftc"]["k1"] == 5.0 / 3.0
    for key in ("success_rate", "settle_median", "settle_p95"):
        assert doc["results"]["aftc"]["1"][key] == pytest.approx(cand[key], abs=1e-3)
    assert doc["results"]["aftc"]["1"]["energy_median"] == pytest.approx(cand["energy_median"], rel=1e-9)


@pytest.mark.parametrize("gains, words", [
    ({"k9": 1.0}, ["k9", "k1", "kappa0"]),
    (np.ones(4), ["shape (4,)", "(3, 9)", "k1"]),
    ({"eta": [1.0, np.nan, 2.0]}, ["eta", "> 0", "nan", "rows [1]"]),
    ({"kappa0": -1.0}, ["kappa0", "> 0", "-1.0"]),
    ({"b_hat0_1": -0.5}, ["b_hat0_1", ">= 0", "-0.5"]),
    ({"k1": [1.0, 2.0]}, ["k1", "shape (3,)", "(2,)"]),
])
def test_bad_gains_are_one_clear_error(hps_batch, gains, words):
    x0 = np.zeros((3, 2))
    with pytest.raises(ParameterError) as exc:
        hps_batch.batch(x0, t_final=0.01, dt=DT, progress=False, gains=gains)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_bad_candidates_and_gain_names_are_one_clear_error():
    from codegen.montecarlo import Study, run_candidates

    study = Study(ModelSpec("hps"), ("aftc",), 16, t_final=0.1, chunk=16)
    with pytest.raises(ParameterError, match=r"shape \(m, 9\).*got shape \(2, 3\)"):
        run_candidates(study, "aftc", np.ones((2, 3)), progress=False)
    with pytest.raises(ParameterError, match=r"gain c .*> 0, got -2.0"):
        run_candidates(study, "smc", [{"c": -2.0}], progress=False)
    with pytest.raises(ParameterError, match=r"unknown gain\(s\) \['alpha1'\]"):
        run_candidates(study, "aftc", [{"alpha1": 0.6}], progress=False)     # an exponent: compiled in
    with pytest.raises(ParameterError, match=r"gain_names: 'b_hat0_0' .*initial state"):
        paper_closed_loop().with_gain_inputs(("k1", "b_hat0_0"))
    with pytest.raises(ParameterError, match=r"gain kappa0 must be finite and > 0, got -1.0"):
        paper_closed_loop().controller.replace(kappa0=-1.0)


def test_a_planted_wrong_gain_column_fails_the_verify_rows(hps_batch, monkeypatch):
    from codegen.verify._gains import gain_rows

    rows = gain_rows(hps_batch.cl, n_traj=6, t_final=0.5, kernel=hps_batch)
    assert all(r.passed for r in rows), [(r.name, r.max_rel) for r in rows]
    batch = SimdBatch.batch

    def swapped(self, x0, **kw):           # k1 and k2 read from each other's column
        G = np.array(kw.pop("gains"))
        G[:, [0, 1]] = G[:, [1, 0]]
        return batch(self, x0, gains=G, **kw)

    monkeypatch.setattr(SimdBatch, "batch", swapped)
    bad = gain_rows(hps_batch.cl, n_traj=6, t_final=0.5, kernel=hps_batch)
    assert not all(r.passed for r in bad)
    assert max(r.max_rel for r in bad) > 1e-6


def test_compiled_casadi_batch_takes_per_trajectory_gains():
    from codegen import CompiledModel

    cl = paper_closed_loop()
    m = CompiledModel.for_closed_loop(cl, gains=True)
    names = cl.controller.tunable_names()
    x0 = np.array([[-2.0, 1.0], [1.5, -0.5]])
    gains = {"k2": [10.0, 4.0], "kappa1": [0.05, 0.3], "b_hat0_0": [0.2, 0.0]}
    res = m.batch(x0, t_final=T, dt=DT, gains=gains, progress=False)
    for j in range(2):
        g = {k: v[j] for k, v in gains.items()}
        tr = simulate(cl.with_controller(cl.controller.with_gains(g)), x0=x0[j], t_final=T, dt=DT)
        np.testing.assert_allclose(np.concatenate([res.x_final[j], res.xc_final["z"][j], res.xc_final["b_hat"][j]]),
                                   _final(tr), rtol=1e-11, atol=1e-13)
    assert names[0] == "k1"
    with pytest.raises(ParameterError, match="compiled in"):
        CompiledModel.for_closed_loop(cl).batch(x0, t_final=0.01, dt=DT, gains=gains, progress=False)


def test_run_candidates_on_a_dask_cluster_equals_the_local_run():
    distributed = pytest.importorskip("distributed")
    from codegen.montecarlo import Study, run_candidates

    study = Study(ModelSpec("hps"), ("aftc",), 32, seed=6, t_final=1.0, chunk=16)
    cands = np.array([[5.0, 10.0, 10.0, 5.0, 15.0, 1.0, 0.05, 0.0, 0.0],
                      [8.0, 10.0, 10.0, 5.0, 20.0, 1.0, 0.05, 0.0, 0.1]])
    local = run_candidates(study, "aftc", cands, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        remote = run_candidates(study, "aftc", cands, progress=False, dask_client=client)
    assert remote == local
