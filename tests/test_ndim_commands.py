"""The commands on a user's model with n = 3, and model files that travel (other folders, Dask workers).

The model is written here: three decoupled, damped double integrators with
input gains 1, 2 and 0.5 and no declared ``d_bound`` (so ``aftc_fixed`` has no
bounds unless given). Expectations come from the model's definition (its
sizes, the documented defaults) or from ``hashlib`` and the C replay's own
count of rows, never from the outputs of the code under test.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from aftc_sym import ModelError, ModelSpec
from codegen.cli import main

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")

N = 3
TRIPLE = textwrap.dedent('''
    import casadi as ca
    import aftc_sym as A

    P = {"c": 0.5, "b0": 1.0, "b1": 2.0, "b2": 0.5, "d_0": 0.05}


    def model():
        plant = A.Plant(
            name="triple", n=3, params=P,
            f=lambda x1, x2, t, p: -p["c"] * x2,
            g=lambda x1, x2, t, p: ca.diag(ca.vertcat(p["b0"], p["b1"], p["b2"])),
            d=lambda x1, x2, t, p: p["d_0"] * ca.vertcat(ca.sin(t), ca.cos(2 * t), ca.sin(3 * t)),
            x0=(0.5, -0.3, 0.2, 0.0, 0.1, 0.0), box=(-1.0, 1.0), horizon=2.0)
        law = A.AFTCLaw(A.NTSMSurface(k1=5, k2=10, k3=10, k4=5, alpha1=0.5, n=3), eta=15, kappa=(1.0, 0.05))
        return A.ClosedLoop(plant, law)
''')


@pytest.fixture
def model_dir(tmp_path):
    d = tmp_path / "user"
    d.mkdir()
    (d / "triple.py").write_text(TRIPLE)
    return d


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """The n = 3 model's folder, generated once for the module (its file kept apart from the other tests')."""
    d = tmp_path_factory.mktemp("triple-model")
    (d / "triple.py").write_text(TRIPLE)
    out = tmp_path_factory.mktemp("triple-generated")
    assert main(["codegen", "--model", f"{d / 'triple.py'}:model", "--out", str(out), "--quiet"]) == 0
    return d / "triple.py", out / "triple_aftc"


# -- memcheck's replay of bad samples ---------------------------------------------------------

def _replay(generated, tmp_path, rows=None):
    from codegen.embedded._memcheck import memcheck

    path, folder = generated
    cl = ModelSpec(f"{path}:model").build()
    rep = memcheck(cl, folder, tmp_path / "build", valgrind=False, fuzz=False, cppcheck=False,
                   replay_only=True, replay_rows=rows)
    return rep.results["sanitizers: main_host (replay of edge samples)"]


def test_memcheck_replays_bad_n3_samples_in_rows_of_1_plus_2n(generated, tmp_path):
    from codegen.embedded._memcheck import EDGE_SAMPLES, edge_samples

    path, _ = generated
    rows = edge_samples(ModelSpec(f"{path}:model").build())
    assert {len(r.split(",")) for r in rows} == {1 + 2 * N}
    r = _replay(generated, tmp_path)
    assert r["status"] == "ok", r
    # six template rows hold a NaN or an infinity (in t, x1 or x2): each must be refused
    non_finite = [s for s in EDGE_SAMPLES if any(v in s for v in ("nan", "inf"))]
    assert len(non_finite) == 6
    assert r["rows"] == len(EDGE_SAMPLES) and r["refused"] >= len(non_finite)


def test_memcheck_replay_fails_on_wrong_rows(generated, tmp_path):
    # a short row (one value missing) stops the replay; so do rows of the n = 1 layout (t, x1, x2)
    short = _replay(generated, tmp_path, rows=["0,0,0,0,0,0,0", "0.001,1,1,1,1,1"])
    assert short["status"] == "FAIL" and "row 1 has 6 values, expected 7" in short["detail"]
    n1 = _replay(generated, tmp_path, rows=["0,0,0", "0.001,nan,0"])
    assert n1["status"] == "FAIL" and "has 3 values, expected 7" in n1["detail"]
    # a replay that refused fewer rows than hold non-finite values is a failure, not "ok, refused 0":
    # a finite row of 1e308 may be refused by the range check, but a NaN row must be
    nan_rows = ["0,0,0,0,0,0,0", "0.001,nan,nan,nan,0,0,0", "0.002,0,0,0,0,0,0"]
    ok = _replay(generated, tmp_path, rows=nan_rows)
    assert ok["status"] == "ok" and ok["refused"] == 1


# -- sampling and drift with default options ---------------------------------------------------

def test_sampling_and_drift_on_n3_with_default_noise(generated, tmp_path, capsys):
    path, _ = generated
    model = f"{path}:model"
    out = tmp_path / "s"
    assert main(["sampling", "--model", model, "--ts", "1e-3", "--t-final", "0.5", "--out", str(out),
                 "--quiet"]) == 0
    data = json.loads((out / "sampling.json").read_text())
    # the documented default: 1e-4 on every x1 and 1e-3 on every x2
    assert data["noise"] == [1e-4] * N + [1e-3] * N
    assert len(data["rows"]) == 3 and all(r["finite"] for r in data["rows"])
    assert len(data["rows"][0]["b_hat_final"]) == 2

    drift = tmp_path / "d"
    assert main(["drift", "--model", model, "--hours", "0.0005", "--record", "0.1", "--out", str(drift),
                 "--quiet"]) == 0
    d = json.loads((drift / "drift.json").read_text())
    assert d["noise"] == [1e-4] * N + [1e-3] * N and len(d["results"]) == 4

    # one --noise value is every state's
    assert main(["sampling", "--model", model, "--ts", "1e-3", "--t-final", "0.5", "--out", str(out),
                 "--noise", "2e-3", "--quiet"]) == 0
    assert json.loads((out / "sampling.json").read_text())["noise"] == [2e-3] * 2 * N


@pytest.mark.parametrize("argv, words", [
    (["sampling", "--noise", "1e-4", "1e-3"], ("--noise", "1 value", "6", "received 2")),
    (["sampling", "--x0", "0.5"], ("--x0", "expected 6 values", "received 1")),
    (["drift", "--noise", "1", "2", "3"], ("--noise", "received 3")),
    (["drift", "--x0", "1", "2", "3"], ("--x0", "expected 6 values", "received 3")),
])
def test_study_errors_come_before_the_first_run(generated, tmp_path, capsys, argv, words):
    path, _ = generated
    out = tmp_path / "o"
    code = main([*argv, "--model", f"{path}:model", "--out", str(out)])
    err = capsys.readouterr()
    assert code == 2
    assert all(w in err.err for w in words), err.err
    assert "Ts =" not in err.out and not (out / "sampling.json").exists() and not (out / "drift.json").exists()


# -- aftc_fixed without d_bound --------------------------------------------------------------

def test_compare_leaves_out_aftc_fixed_without_d_bound_and_takes_its_bounds_from_gain(generated, tmp_path,
                                                                                      capsys):
    path, _ = generated
    model = f"{path}:model"
    out = tmp_path / "c"
    common = ["compare", "--model", model, "--t-final", "0.2", "--dt", "1e-3", "--out", str(out), "--quiet"]
    assert main(common) == 0
    err = capsys.readouterr().err
    assert "aftc_fixed left out" in err and "--gain aftc_fixed.bounds=B,B" in err
    data = json.loads((out / "comparison.json").read_text())
    assert "aftc_fixed" not in data["controllers"] and "aftc" in data["controllers"]
    assert any("aftc_fixed left out" in note for note in data["settings"]["notes"])

    assert main(common + ["--controllers", "aftc_fixed", "--gain", "aftc_fixed.bounds=0.1,0.2"]) == 0
    data = json.loads((out / "comparison.json").read_text())
    assert data["controllers"]["aftc_fixed"]["options"]["bounds"] == [0.1, 0.2]
    # named explicitly without bounds: one error saying how to give them
    assert main(common + ["--controllers", "aftc,aftc_fixed"]) == 2
    assert "--gain aftc_fixed.bounds=B,B" in capsys.readouterr().err


def test_default_controller_set_of_montecarlo_skips_aftc_fixed(generated):
    from aftc_sym import CONTROLLERS
    from aftc_sym.controllers._baselines import default_controllers

    path, _ = generated
    cl = ModelSpec(f"{path}:model").build()
    names, notes = default_controllers(cl.controller, cl.plant)
    assert names == [n for n in CONTROLLERS if n != "aftc_fixed"] and len(notes) == 1
    hps = ModelSpec("hps").build()
    assert default_controllers(hps.controller, hps.plant) == (list(CONTROLLERS), [])


# -- model-file errors, --x0, the plant's horizon ---------------------------------------------

@pytest.mark.parametrize("f, words", [
    ("lambda x1, x2, t, p: None", ("f(x1, x2, t, p) returned None",)),
    ("lambda x1, x2, t, p: -x2 if x1[0] > 0 else x2", ("f(x1, x2, t, p) branches on a symbolic value",
                                                      "ca.if_else")),
])
def test_model_file_mistakes_get_one_line(model_dir, tmp_path, capsys, f, words):
    text = TRIPLE.replace('f=lambda x1, x2, t, p: -p["c"] * x2,', f"f={f},")
    assert text != TRIPLE
    (model_dir / "bad.py").write_text(text)
    code = main(["simulate", "--model", f"{model_dir / 'bad.py'}:model", "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert all(w in err for w in words), err


def test_simulate_and_compare_follow_the_plants_horizon(generated, tmp_path):
    path, _ = generated
    out = tmp_path / "o.npz"
    assert main(["simulate", "--model", f"{path}:model", "--dt", "1e-3", "--out", str(out)]) == 0
    t = np.load(out)["t"]
    assert t[-1] == pytest.approx(2.0)       # the model file's horizon, not 10 s
    cmp = tmp_path / "c"
    assert main(["compare", "--model", f"{path}:model", "--controllers", "aftc", "--dt", "1e-3", "--out", str(cmp),
                 "--quiet"]) == 0
    assert json.loads((cmp / "comparison.json").read_text())["settings"]["t_final"] == 2.0


# -- model files that travel -------------------------------------------------------------------

def test_spec_records_the_file_and_builds_without_it(model_dir, tmp_path, monkeypatch):
    from codegen import model_hash

    monkeypatch.chdir(model_dir)
    spec = ModelSpec("triple.py:model")                        # relative to this folder
    text = (model_dir / "triple.py").read_text()
    assert spec.model == f"{model_dir / 'triple.py'}:model"
    assert spec.file_sha256 == hashlib.sha256(text.encode()).hexdigest() and spec.file_text == text
    h = model_hash(spec.build())
    monkeypatch.chdir(tmp_path)
    (model_dir / "triple.py").unlink()
    again = ModelSpec.from_json(json.loads(json.dumps(spec.to_json())))
    assert model_hash(again.build()) == h
    with pytest.raises(ModelError, match="does not match its SHA-256"):
        replace(spec, file_text=text.replace("0.05", "0.5"))
    with pytest.raises(ModelError, match="does not exist"):
        ModelSpec(f"{model_dir / 'triple.py'}:model").build()


def test_manifests_record_the_file_and_check_from_another_folder(model_dir, tmp_path, monkeypatch):
    out = tmp_path / "gen"
    text = (model_dir / "triple.py").read_text()
    monkeypatch.chdir(model_dir)
    assert main(["codegen", "--model", "triple.py:model", "--out", str(out), "--quiet"]) == 0
    spec = json.loads((out / "triple_aftc" / "MANIFEST.json").read_text())["layout"]["spec"]
    assert spec["model"] == f"{model_dir / 'triple.py'}:model"
    assert spec["file_sha256"] == hashlib.sha256(text.encode()).hexdigest() and spec["file_text"] == text
    (model_dir / "triple.py").unlink()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    # the manifest's model text is code: run only when trusted (without the flag it is refused, exit 2)
    assert main(["codegen", "--check", str(out), "--all"]) == 2
    assert main(["codegen", "--check", str(out), "--all", "--trust-model-files"]) == 0
    # a manifest whose text was edited is refused, not built
    man = out / "triple_aftc" / "MANIFEST.json"
    doc = json.loads(man.read_text())
    doc["layout"]["spec"]["file_text"] = text.replace("0.05", "0.5")
    man.write_text(json.dumps(doc))
    assert main(["codegen", "--check", str(out), "--all", "--trust-model-files"]) == 2


def _built_here(spec):
    """On a worker: its folder, whether the file is there, and the hash of the model it builds."""
    from pathlib import Path as _Path

    from codegen import model_hash as _hash

    return os.getcwd(), _Path(spec.model.rpartition(":")[0]).exists(), _hash(spec.build())


def test_dask_workers_in_another_folder_build_the_model_without_its_file(model_dir, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    from codegen import model_hash

    other = tmp_path / "worker-folder"
    other.mkdir()
    monkeypatch.chdir(model_dir)
    spec = ModelSpec("triple.py:model")
    h = model_hash(spec.build())                               # the client has loaded the model
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster, distributed.Client(cluster) as client:
        client.run(os.chdir, str(other))
        (model_dir / "triple.py").unlink()
        cwd, exists, remote = client.submit(_built_here, spec, pure=False).result()
        assert Path(cwd) == other and not exists
        assert remote == h
        # a spec whose text was changed on the way (pickling skips the constructor's check) is refused there
        tampered = replace(spec)
        object.__setattr__(tampered, "file_text", spec.file_text.replace("0.05", "0.5"))
        with pytest.raises(ModelError, match="does not match its SHA-256"):
            client.submit(_built_here, tampered, pure=False).result()


# -- figures for n > 1 -----------------------------------------------------------------------

def test_trajectory_figure_gives_each_axis_one_colour_and_keeps_keys_off_the_data(generated):
    from matplotlib.colors import to_hex

    from aftc_sym import simulate
    from aftc_sym.studies._figures import _trajectory_figure

    path, _ = generated
    tr = simulate(ModelSpec(f"{path}:model").build(), t_final=0.1, dt=1e-3)
    fig = _trajectory_figure(tr, title="t" * 300, units=None)
    states, control, sliding, _ = fig.axes[:4]
    # states: x1_i then x2_i per axis; control and |s_i|: one line per axis; the same colour for axis i
    by_axis = [{to_hex(states.lines[2 * i].get_color()), to_hex(states.lines[2 * i + 1].get_color()),
                to_hex(control.lines[i].get_color()), to_hex(sliding.lines[i].get_color())} for i in range(N)]
    assert all(len(c) == 1 for c in by_axis) and len({c.pop() for c in by_axis}) == N
    assert np.allclose(states.lines[2].get_ydata(), tr.x1[:, 1])
    # no legend on the panels but the estimates' (above its data), a figure key for the axes
    assert [ax.get_legend() is not None for ax in fig.axes[:3]] == [False] * 3 and fig.legends
    assert max(len(line) for line in fig._suptitle.get_text().splitlines()) < 150


def test_montecarlo_map_axes_are_checked_before_any_run(generated, tmp_path, capsys):
    from codegen.montecarlo._report import check_map_axes

    assert check_map_axes(None, 2 * N) == (0, N) and check_map_axes((1, 4), 2 * N) == (1, 4)
    path, _ = generated
    out = tmp_path / "mc"
    for bad, words in ((["1", "6"], "in [0, 5]"), (["2", "2"], "two different")):
        code = main(["montecarlo", "--model", f"{path}:model", "--n", "16", "--controllers", "aftc",
                     "--map-axes", *bad, "--out", str(out), "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2 and "--map-axes" in err and words in err, err
        assert not (out / "montecarlo.json").exists()


def test_the_same_file_elsewhere_is_the_same_model(model_dir, tmp_path):
    from codegen import model_hash

    other = tmp_path / "checkout-2"
    other.mkdir()
    shutil.copy(model_dir / "triple.py", other / "triple.py")
    h = model_hash(ModelSpec(f"{model_dir / 'triple.py'}:model").build())
    assert model_hash(ModelSpec(f"{other / 'triple.py'}:model").build()) == h
    (other / "triple.py").write_text(TRIPLE.replace("0.05", "0.06"))
    assert model_hash(ModelSpec(f"{other / 'triple.py'}:model").build()) != h


def test_montecarlo_takes_aftc_fixed_bounds_from_gain(generated, tmp_path, capsys):
    path, _ = generated
    out = tmp_path / "mc"
    common = ["montecarlo", "--model", f"{path}:model", "--n", "16", "--chunk", "16", "--t-final", "0.1",
              "--controllers", "aftc_fixed", "--out", str(out), "--no-progress", "--no-figures", "--quiet"]
    assert main(common) == 2
    assert "--gain bounds=B,B" in capsys.readouterr().err and not (out / "montecarlo.json").exists()
    assert main(common + ["--gain", "aftc_fixed.bounds=0.1,0.2"]) == 0
    doc = json.loads((out / "montecarlo.json").read_text())
    assert doc["settings"]["gains"] == {"aftc_fixed": {"bounds": [0.1, 0.2]}}
    assert doc["results"]["aftc_fixed"]["1"]["n"] == 16
