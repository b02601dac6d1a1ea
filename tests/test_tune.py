"""``aftc tune``: constraint handling and CMA-ES on toy objectives whose optimum is known (a fake evaluator, no
kernels), determinism for a seed, Ctrl-C, one clear error per bad option, and end to end on the compiled batch:
the best's ``cli`` replayed through ``aftc montecarlo`` gives ``best.heldout``, here and on a Dask cluster."""

from __future__ import annotations

import json
import math
import re
import shutil

import pytest

from aftc_sym import load_model
from codegen.cli import main
from codegen.tune import parse_constraints, parse_objective, parse_tune, search
from codegen.tune import _run as tune_run

pytest.importorskip("cmaes")
HAS_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None
CTRL = load_model("hps").controller


# -- toys: statistics as analytic functions of the gains ---------------------------------------------------------
def toy(c: dict, seed: int = 0) -> dict:
    """settle_p95 smallest at k1 = 3, eta = 20; u_max_p95 = k1 (so u_max_p95 <= 2 moves the optimum to k1 = 2);
    success_rate below 0.99 for eta < 8. The seed shifts the numbers a little (held-out draws differ)."""
    k1, eta = c["k1"], c["eta"]
    return {"settle_p95": (k1 - 3.0) ** 2 + (eta - 20.0) ** 2 / 25.0 + 1.0 + 1e-3 * seed,
            "energy_median": 10 * k1 + eta, "u_max_p95": k1, "success_rate": 1.0 if eta >= 8 else 0.5}


def space(text="k1=1:10,eta=5:30"):
    return parse_tune(text, "aftc", CTRL)


@pytest.mark.parametrize("bound", ["u_max_p95<=2", "u_max_p95<=0.4*baseline"])    # the baseline's is k1 = 5
def test_toy_optimum_with_a_constraint_and_infeasible_never_wins(bound):
    sp = space()
    obj = parse_objective("settle_p95")
    free = search(lambda cs: [toy(c) for c in cs], sp, obj, parse_constraints(["none"]), budget=150, seed=2,
                  progress=False)
    assert free.best["gains"]["k1"] == pytest.approx(3.0, abs=0.05)
    assert free.best["gains"]["eta"] == pytest.approx(20.0, abs=1.0)
    cons = parse_constraints([bound, "success_rate>=0.99"])
    r = search(lambda cs: [toy(c) for c in cs], sp, obj, cons, budget=150, seed=2, progress=False)
    best = r.best
    # the constrained optimum of the toy: k1 on the bound 2, eta unchanged at 20 (analytic)
    assert best["feasible"] and best["gains"]["k1"] <= 2.0
    assert best["gains"]["k1"] == pytest.approx(2.0, abs=0.05)
    assert best["gains"]["eta"] == pytest.approx(20.0, abs=1.0)
    # infeasible candidates with a smaller objective than the best were evaluated (an objective-only ranking
    # would have picked one), and every infeasible one has a positive violation
    infeasible = [h for h in r.history if not h["feasible"]]
    assert any(h["objective"] < best["objective"] for h in infeasible)
    assert all(h["violation"] > 0 for h in infeasible)
    assert len(r.history) == 150 and r.history[0]["generation"] == 0
    assert r.constraints[0].bound == pytest.approx(2.0, rel=1e-12)


def test_nothing_feasible_the_least_violating_wins():
    # success_rate peaks (0.9, below the 0.99 asked) at k1 = 6: the violation (0.99 - rate) / 0.99 decides
    def ev(cs):
        return [{"settle_p95": c["k1"], "success_rate": 0.9 - 0.05 * (c["k1"] - 6.0) ** 2} for c in cs]

    r = search(ev, space(), parse_objective(None), parse_constraints(None), budget=100, seed=0, progress=False)
    assert not any(h["feasible"] for h in r.history)
    assert r.best["gains"]["k1"] == pytest.approx(6.0, abs=0.1)
    assert r.best["violation"] == pytest.approx((0.99 - 0.9) / 0.99, rel=1e-2)


def test_progress_bar_shows_the_best_so_far():
    import io

    buf = io.StringIO()
    r = search(lambda cs: [toy(c) for c in cs], space(), parse_objective(None), parse_constraints(None), budget=12,
               seed=0, progress=True, stream=buf)
    shown = [float(v) for v in re.findall(r"best settle_p95 = ([0-9.]+)", buf.getvalue())]
    # the last value shown is the best feasible objective of all 12 evaluations (4 significant digits)
    assert shown and shown[-1] == pytest.approx(r.best["objective"], rel=1e-3)
    assert "12/12" in buf.getvalue()


def test_log_coordinates_and_weighted_objective():
    g = space("kappa1=0.01:1:log,k1=2:4").gains
    # the middle of a log range is the geometric mean, of a linear one the arithmetic mean
    assert float(g[0].from_unit(0.5)) == pytest.approx(math.sqrt(0.01 * 1.0), rel=1e-12)
    assert float(g[1].from_unit(0.5)) == pytest.approx(3.0, rel=1e-12)
    assert float(g[0].to_unit(0.1)) == pytest.approx(0.5, rel=1e-12)
    o = parse_objective("settle_p95+0.01*energy_median")
    assert o({"settle_p95": 2.0, "energy_median": 300.0}) == pytest.approx(2.0 + 3.0)
    assert o({"settle_p95": None, "energy_median": 300.0}) is None        # undefined: nothing settled


class FakeEvaluator:
    """In place of the study evaluator: the toy, shifted by the study's seed; ``stop_at`` raises Ctrl-C."""

    calls = 0
    stop_at = None

    def __init__(self, study, *args, **kw):
        self.seed = study.seed
        self.kind = "toy"

    def __call__(self, cands):
        FakeEvaluator.calls += 1
        if FakeEvaluator.calls == FakeEvaluator.stop_at:
            raise KeyboardInterrupt
        return [toy(c, self.seed) for c in cands]


def test_determinism_heldout_and_interrupt(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tune_run, "CandidateEvaluator", FakeEvaluator)
    monkeypatch.setattr(tune_run, "StudyEvaluator", FakeEvaluator)
    def args(seed):
        return ["tune", "--n", "32", "--t-final", "2", "--tune", "k1=1:10,eta=5:30", "--budget", "20", "--seed",
                str(seed), "--heldout-seed", "9", "--no-progress", "--quiet", "--no-figures"]

    argv = args(4)
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    a = (tmp_path / "a" / "tune.json").read_text()
    assert a == (tmp_path / "b" / "tune.json").read_text()
    doc = json.loads(a)
    assert doc["settings"]["seed"] == 4 and doc["settings"]["heldout_seed"] == 9
    assert len(doc["history"]) == 20 == doc["evaluations"]
    assert doc["baseline"]["gains"] == {"k1": 5.0, "eta": 15.0} and doc["baseline"]["evaluation"] == 0
    best = doc["best"]
    assert best["train"] == toy(best["gains"], 4) and best["heldout"] == toy(best["gains"], 9)
    assert best["objective"] == min(h["objective"] for h in doc["history"] if h["feasible"])
    assert best["cli"][:2] == ["--controllers", "aftc"]
    assert main([*args(5), "--out", str(tmp_path / "c")]) == 0
    assert json.loads((tmp_path / "c" / "tune.json").read_text())["history"] != doc["history"]
    # Ctrl-C in the third population: the evaluations before it are written, the best among them, exit 130
    monkeypatch.setattr(FakeEvaluator, "calls", 0)
    monkeypatch.setattr(FakeEvaluator, "stop_at", 3)
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "d")]) == 130
    d = json.loads((tmp_path / "d" / "tune.json").read_text())
    assert d["stopped"] == "interrupted" and d["evaluations"] == 1 + d["settings"]["optimiser"]["population"]
    assert d["best"]["heldout"] == toy(d["best"]["gains"], 9)
    assert "interrupted after" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--tune", "zeta=1:2"], "--tune zeta: not a tunable gain of controller 'aftc'"),
    (["--tune", "k1=3:3"], "--tune k1: LO must be < HI, got 3:3"),
    (["--tune", "k1=0:3:log"], "--tune k1: a log range needs LO > 0"),
    (["--tune", "k1=0:3"], "the gain must be > 0"),
    (["--tune", "k1=1:x"], "--tune k1 HI: expected a number"),
    (["--objective", "settle_p99"], "--objective: unknown metric 'settle_p99'"),
    (["--objective", "settle_p95+-1*energy_median"], "a weight must be a finite number > 0, got -1"),
    (["--constraint", "speed<=3"], "--constraint speed<=3: unknown metric 'speed'"),
    (["--constraint", "u_max_p95<3"], "expected METRIC>=V, METRIC<=V or METRIC<=F*baseline"),
    (["--constraint", "u_max_p95<=0*baseline"], "the factor of the baseline must be a finite number > 0, got 0"),
    (["--controller", "smc", "--constraint", "b_hat_final_max<=1"], "controller 'smc' has no estimates"),
    (["--constraint", "success_rate>=99"], "success_rate is a fraction, so its bound must be in [0, 1] (0.99 for "
                                            "99 %), got 99"),
    (["--constraint", "u_max_p95<=-5"], "u_max_p95 is >= 0, so an upper bound must be >= 0, got -5"),
    (["--budget", "0"], "--budget must be an integer >= 1 (candidate evaluations, the baseline's included), got 0"),
    (["--population", "3"], "--population must be an integer >= 4, got 3"),
    (["--heldout-seed", "0"], "--heldout-seed must differ from --seed"),
    (["--sampled", "0.001", "--dt", "1e-4"], "--dt 0.0001: the sampled-data loop steps the plant by --sampled TS"),
    (["--substeps", "2"], "--substeps: only with the sampled-data loop"),
    (["--switch", "implicit"], "--switch implicit needs a sample period"),
    (["--gain", "aftc.k1=3", "--tune", "k1=1:5"], "a gain held fixed cannot also be tuned"),
])
def test_bad_options_one_clear_error(argv, message, tmp_path, capsys):
    try:
        rc = main(["tune", "--n", "16", "--out", str(tmp_path / "o"), "--no-progress", *argv])
    except SystemExit as exc:          # argparse's own checks
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_without_the_tune_group_one_line_says_how_to_install(monkeypatch, capsys, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "cmaes", None)         # import cmaes raises ImportError
    rc = main(["tune", "--n", "16", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 3 and len(err.splitlines()) == 1 and "pip install 'aftc[tune]'" in err


def test_satisfiable_bounds_are_accepted():
    # the edges of the ranges are bounds a candidate can meet
    assert [c.text for c in parse_constraints(["success_rate>=1", "marginal_rate<=0", "u_max_p95<=0"])] == \
        ["success_rate>=1", "marginal_rate<=0", "u_max_p95<=0"]


@pytest.mark.skipif(not HAS_CC, reason="no C compiler on PATH")
def test_no_feasible_candidate_exits_1_and_writes_the_closest(tmp_path, capsys):
    out = tmp_path / "t"
    rc = main(["tune", "--n", "16", "--t-final", "1", "--tune", "k1=2:12:log", "--budget", "4", "--population", "4",
               "--constraint", "settle_p95<=1e-6", "--out", str(out), "--no-progress", "--quiet", "--no-figures"])
    err = capsys.readouterr().err
    assert rc == 1 and "no candidate met settle_p95<=1e-06" in err
    assert json.loads((out / "tune.json").read_text())["best"]["feasible"] is False


@pytest.mark.skipif(not HAS_CC, reason="no C compiler on PATH")
def test_end_to_end_replay_through_montecarlo(tmp_path):
    study = ["--n", "48", "--t-final", "3", "--param-spread", "h=0.1", "--chunk", "32"]
    out = tmp_path / "t"
    assert main(["tune", *study, "--tune", "k1=2:12:log,eta=8:30", "--budget", "6", "--population", "4",
                 "--seed", "3", "--heldout-seed", "8", "--out", str(out), "--no-progress", "--quiet"]) == 0
    doc = json.loads((out / "tune.json").read_text())
    for f in ("objective.png", "tradeoff.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = doc["best"]
    assert best["evaluation"] != 0, "the search found nothing better than the baseline: the replay shows little"

    def replay(seed, where):
        assert main(["montecarlo", *study, "--seed", str(seed), *best["cli"], "--out", str(tmp_path / where),
                     "--no-progress", "--quiet", "--no-figures"]) == 0
        return json.loads((tmp_path / where / "montecarlo.json").read_text())["results"]["aftc"]["1"]

    assert replay(8, "held") == best["heldout"]
    # the training draws give the training statistics (from the kernel that reads the gains at run time: the
    # same settle times, the rest to rounding), which differ from the held-out ones, so that the equality above
    # is not one any seed would pass
    train = replay(3, "train")
    assert train != best["heldout"]
    for k, v in train.items():
        if k in ("settle_median", "settle_p95", "success_rate", "n", "diverged_count", "singular_count"):
            assert best["train"][k] == v, k
        else:
            assert best["train"][k] == pytest.approx(v, rel=1e-12, abs=1e-12), k


@pytest.mark.skipif(not HAS_CC, reason="no C compiler on PATH")
def test_local_and_on_a_local_cluster_the_same(tmp_path):
    distributed = pytest.importorskip("distributed")
    argv = ["tune", "--n", "32", "--t-final", "2", "--chunk", "16", "--tune", "k1=2:12:log,eta=8:30", "--budget", "5",
            "--population", "4", "--seed", "1", "--constraint", "none", "--no-progress", "--quiet", "--no-figures"]
    assert main([*argv, "--out", str(tmp_path / "local")]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        assert main([*argv, "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "dask")]) == 0
    # the chunks draw from (seed, chunk) and the results are put in order, and on the cluster each population is
    # cut into a group per worker: neither where the chunks ran nor how the candidates were grouped matters
    assert (tmp_path / "local" / "tune.json").read_text() == (tmp_path / "dask" / "tune.json").read_text()


@pytest.mark.skipif(not HAS_CC, reason="no C compiler on PATH")
def test_sampled_mode_one_study_per_candidate_replays(tmp_path):
    # in the firmware loop at 1 kHz, with measurement noise: the search and the held-out runs both take
    # montecarlo's own path, so both replay exactly
    study = ["--n", "32", "--t-final", "2", "--chunk", "32", "--sampled", "0.001", "--noise", "1e-4"]
    out = tmp_path / "t"
    assert main(["tune", *study, "--tune", "k1=2:12:log,eta=8:30", "--budget", "5", "--population", "4",
                 "--seed", "2", "--heldout-seed", "5", "--constraint", "none", "--out", str(out), "--no-progress",
                 "--quiet"]) == 0
    doc = json.loads((out / "tune.json").read_text())
    assert doc["settings"]["sampled"]["ts"] == 0.001
    best = doc["best"]
    for seed, key in ((5, "heldout"), (2, "train")):
        assert main(["montecarlo", *study, "--seed", str(seed), *best["cli"], "--out", str(tmp_path / key),
                     "--no-progress", "--quiet", "--no-figures"]) == 0
        got = json.loads((tmp_path / key / "montecarlo.json").read_text())["results"]["aftc"]["1"]
        assert got == best[key], key
    assert best["train"] != best["heldout"]
