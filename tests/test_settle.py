"""Settle verdicts: the tolerance (one on ||x||, or one per block), the minimum dwell, late and marginal runs.

The expectations are analytic (hand-made signals whose crossings are known in
closed form) or the numpy definition of :mod:`aftc_sym.simulation._metrics` applied to
the states the compiled kernels themselves record step by step, so each
kernel's in-loop bookkeeping is checked against an independent evaluation of
the same definition.
"""

from __future__ import annotations

import json
import math
import shutil
import textwrap

import numpy as np
import pytest

import aftc_sym as A
from aftc_sym import ParameterError
from aftc_sym.simulation._metrics import (check_settle_tol, default_dwell, settle_entries, settle_ratio, settle_time,
                               settle_verdicts, settle_weights, verdicts_from_entries)
from codegen._batch_result import marginal_message
from codegen.cli import main

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")


# -- the definition, on hand-made trajectories ---------------------------------------------------------

def test_default_dwell_is_half_a_second_or_a_tenth_of_the_horizon():
    assert default_dwell(10.0) == 0.5
    assert default_dwell(5.0) == 0.5
    assert default_dwell(2.0) == pytest.approx(0.2)
    assert default_dwell(0.0) == 0.0


def test_exponential_decay_settles_at_the_first_grid_time_past_its_crossing():
    # ||x(t)|| = a exp(-t) crosses tol at t* = ln(a / tol); the settle time is the first grid time after it
    t = np.linspace(0.0, 10.0, 1001)               # dt = 0.01
    a, tol = 2.0, 1e-3
    x = np.column_stack([a * np.exp(-t), np.zeros_like(t)])
    t_star = math.log(a / tol)                     # 7.6009...
    want = t[np.searchsorted(t, t_star, side="right")]
    assert settle_time(t, x, tol) == pytest.approx(want, abs=1e-12)
    assert 7.60 < want <= 7.61
    # the same run cut at t* + 0.3 s: below for 0.3 s before the end, less than the dwell of 0.5 s... but the
    # dwell of a horizon of 7.9 s is still 0.5 s: late, not settled
    cut = t <= t_star + 0.3
    v = settle_verdicts(t[cut], x[cut], tol)
    assert not v["settled"] and v["late"] and math.isnan(v["settle_time"])
    # given a dwell of 0.2 s it is settled, at the same time
    assert settle_time(t[cut], x[cut], tol, dwell=0.2) == pytest.approx(want, abs=1e-12)


def test_the_dwell_boundary_is_inclusive_on_the_grid():
    t = np.round(np.arange(0, 1001) * 0.01, 12)    # 0 .. 10 s
    x = np.zeros((t.size, 2))
    k = int(round(9.5 / 0.01))                      # entry exactly 0.5 s before the end
    x[:k, 0] = 1.0
    assert settle_time(t, x) == pytest.approx(9.5)
    x[k, 0] = 1.0                                   # one step later: 0.49 s below, late
    v = settle_verdicts(t, x)
    assert v["late"] and not v["settled"]


def test_a_late_excursion_restarts_the_settle_time():
    t = np.linspace(0.0, 10.0, 101)
    x = np.zeros((t.size, 2))
    x[:20, 0] = 1.0                                 # above until t = 1.9
    x[70, 1] = 2e-3                                 # one sample above at t = 7
    assert settle_time(t, x) == pytest.approx(7.1)
    x[97, 1] = 2e-3                                 # and one 0.3 s before the end: late
    assert math.isnan(settle_time(t, x))
    assert settle_verdicts(t, x)["late"]


def test_block_tolerances_measure_positions_and_rates_apart():
    t = np.linspace(0.0, 10.0, 11)
    # constant x1 = 5e-4 rad, x2 = 5e-3 rad/s: ||x|| = 5.02e-3
    x = np.tile([5e-4, 5e-3], (t.size, 1))
    assert math.isnan(settle_time(t, x, 1e-3))              # the whole-state norm is above 1e-3
    assert settle_time(t, x, 1e-2) == 0.0
    assert settle_time(t, x, (1e-3, 1e-2)) == 0.0           # ||x1|| < 1e-3 and ||x2|| < 1e-2
    assert math.isnan(settle_time(t, x, (1e-3, 1e-3)))      # x2 above its tolerance
    assert math.isnan(settle_time(t, x, (1e-4, 1e-2)))      # x1 above its tolerance
    # n = 2: the blocks are (x1_1, x1_2) and (x2_1, x2_2), each by its Euclidean norm
    x4 = np.tile([3e-4, 4e-4, 3e-3, 4e-3], (t.size, 1))     # ||x1|| = 5e-4, ||x2|| = 5e-3
    assert settle_time(t, x4, (5.01e-4, 5.01e-3)) == 0.0
    assert math.isnan(settle_time(t, x4, (4.99e-4, 5.01e-3)))
    assert math.isnan(settle_time(t, x4, (5.01e-4, 4.99e-3)))
    np.testing.assert_allclose(settle_ratio(x4[:1], (1e-3, 1e-2)), [0.5])   # max(5e-4/1e-3, 5e-3/1e-2)
    # a NaN in either block is never below
    x4[-1, 3] = np.nan
    assert math.isnan(settle_time(t, x4, (1.0, 1.0)))
    x4[-1, 3] = 0.0
    x4[-1, 0] = np.inf
    assert math.isnan(settle_time(t, x4, (1.0, 1.0)))


@pytest.mark.parametrize("level, marginal", [(0.3, False), (0.7, True), (1.5, True), (3.0, False)])
def test_marginal_means_the_verdict_changes_with_half_or_twice_the_tolerance(level, marginal):
    # a constant ||x|| = level * tol: settled at f * tol exactly where level < f
    tol = 1e-3
    t = np.linspace(0.0, 10.0, 101)
    x = np.tile([level * tol, 0.0], (t.size, 1))
    v = settle_verdicts(t, x, tol)
    assert bool(v["settled"]) == (level < 1)
    assert bool(v["marginal"]) == marginal


def test_marginal_by_the_dwell_alone():
    # below 2 tol all along, below tol only for the last 0.3 s: late at tol, settled at 2 tol -> marginal
    t = np.linspace(0.0, 10.0, 101)
    x = np.tile([1.5e-3, 0.0], (t.size, 1))
    x[-3:, 0] = 0.0
    v = settle_verdicts(t, x)
    assert v["late"] and v["marginal"]


def test_verdicts_from_entries_leave_out_diverged_runs():
    e = np.array([[np.nan, 9.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    v = verdicts_from_entries(e, 10.0, 0.5, finite=[True, True, False])
    assert v["settled"].tolist() == [True, True, False]
    assert v["marginal"].tolist() == [True, False, False]      # row 0: not below tol/2 at the end
    assert v["late"].tolist() == [False, False, False]
    np.testing.assert_array_equal(v["settle_time"], [9.0, 0.0, np.nan])


def test_weights_reproduce_the_two_definitions():
    rng = np.random.default_rng(0)
    x = rng.normal(scale=1e-3, size=(500, 4))
    a, b = np.sum(x[:, :2] ** 2, axis=1), np.sum(x[:, 2:] ** 2, axis=1)
    for tol in ((1.3e-3,), (1e-3, 2e-3)):
        w = settle_weights(tol)
        q1, q2 = w[0] * a + w[1] * b, w[2] * a + w[3] * b
        for f in (0.5, 1.0, 2.0):
            below = (q1 < f * f) & (q2 < f * f)
            np.testing.assert_array_equal(below, settle_ratio(x, tol) < f)


@pytest.mark.parametrize("tol, words", [
    (-1e-3, ("settle_tol", "> 0", "-0.001")), (0.0, ("settle_tol", "> 0", "0.0")),
    (float("nan"), ("settle_tol", "finite")), ((1e-3, 2e-3, 3e-3), ("one value", "two", "3 values")),
    ((), ("one value", "0 values")), ("1e-3", ("settle_tol", "'1e-3'")),
])
def test_bad_tolerances_are_refused_naming_the_parameter(tol, words):
    with pytest.raises(ParameterError) as err:
        check_settle_tol(tol)
    for w in words:
        assert w in str(err.value)


def test_bad_dwell_is_refused():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ParameterError, match=r"dwell must be a finite number >= 0 \(s\), got -0.1"):
        settle_time(t, np.zeros((11, 2)), dwell=-0.1)


def test_a_plant_declares_its_default_tolerance_and_step():
    p = A.hps()
    import dataclasses

    q = dataclasses.replace(p, settle_tol=(1e-3, 1e-2), dt=1e-4)
    assert q.settle_tol == (1e-3, 1e-2) and q.dt == 1e-4
    assert A.resolve_settle_tol(None, q) == (1e-3, 1e-2)
    assert A.resolve_settle_tol(5e-3, q) == (5e-3,)
    assert A.resolve_settle_tol(None, p) == (A.SETTLE_TOL,)
    with pytest.raises(ParameterError, match="plant settle_tol must be one value"):
        dataclasses.replace(p, settle_tol=(1e-3, 1e-2, 1e-1))
    with pytest.raises(ParameterError, match="plant settle_tol must be finite numbers > 0, got -0.001"):
        dataclasses.replace(p, settle_tol=-1e-3)
    with pytest.raises(ParameterError, match=r"plant dt must be in \(0, horizon = 10\] s, got 20"):
        dataclasses.replace(p, dt=20.0)


# -- marginal counts on a constructed batch ---------------------------------------------------------------

def _constructed_batch():
    """100 runs of 10 s whose verdicts are known by construction: 7 marginal, 60 settled, 3 late."""
    t = np.linspace(0.0, 10.0, 201)
    tol = 1e-3
    x = np.zeros((100, t.size, 2))
    x[:, :40, 0] = 1.0                            # every run above tol at t = 0 .. 1.95, below from 2.0
    x[60:90, :, 1] = 5.0 * tol                    # 30 never below 2 tol: not settled, not marginal
    x[90:97, 40:, 1] = 0.8 * tol                  # 7 below tol but above tol/2 to the end: marginal
    x[97:, 40:, 1] = 5.0 * tol                    # 3 late at every factor: below only over the last 0.2 s
    x[97:, -5:, 1] = 0.0
    return t, x, tol


def test_marginal_count_of_a_constructed_batch():
    t, x, tol = _constructed_batch()
    v = settle_verdicts(t, x, tol)
    assert int(v["marginal"].sum()) == 7
    assert int(v["settled"].sum()) == 67
    assert int(v["late"].sum()) == 3
    np.testing.assert_array_equal(np.nonzero(v["marginal"])[0], np.arange(90, 97))
    e = settle_entries(t, x, tol)
    assert e.shape == (100, 3)
    np.testing.assert_allclose(e[0], [2.0, 2.0, 2.0])


def test_the_marginal_line_names_the_band_and_what_resolves_it():
    t, x, tol = _constructed_batch()
    v = settle_verdicts(t, x, tol)
    finite = np.ones(100, bool)
    line = marginal_message(v["marginal"], v["settled"], x[:, -1], finite, tol, 1e-3)
    # the band: the 99th percentile of the final ||x|| / tol of the settled (0) and marginal (0.8) runs: 0.8,
    # then k = max(4 * 0.8, 4) = 4
    assert "7.0 % of the trajectories are marginal" in line
    assert "about 0.0008" in line
    # 1e-3 / 4 = 2.5e-4: the next of 1, 2, 5 x 10^k below is 2e-4 (and it divides 10 s)
    assert "try --dt 0.0002 or --settle-tol 0.004" in line
    assert "--dt 0.0001 " in marginal_message(v["marginal"], v["settled"], x[:, -1], finite, tol, 1e-3,
                                              t_final=0.0003)
    # a wider band: final states at 2.5 tol among the marginal runs -> k = 10
    xf = x[:, -1].copy()
    xf[90:97, 1] = 2.5 * tol
    assert "--settle-tol 0.01" in marginal_message(v["marginal"], v["settled"], xf, finite, tol, 1e-3)
    # at or under 1 %: no line
    one = np.zeros(100, bool)
    one[0] = True
    assert marginal_message(one, v["settled"], x[:, -1], finite, tol, 1e-3) is None
    two = one.copy()
    two[1] = True
    assert marginal_message(two, v["settled"], x[:, -1], finite, tol, 1e-3) is not None
    # two tolerances: a band and a suggestion per block
    line2 = marginal_message(v["marginal"], v["settled"], x[:, -1], finite, (1e-3, 2e-3), 1e-3)
    assert "--settle-tol" in line2 and "||x1||, ||x2||" in line2


# -- the compiled kernels against the numpy definition ---------------------------------------------------

@pytest.fixture(scope="module")
def paper():
    return A.paper_closed_loop()


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("settle-cache")


def _kernel_vs_numpy(res, tol, dt, t_final):
    h = res.history
    assert h["x"].shape[1] == int(round(t_final / dt)) + 1
    v = settle_verdicts(h["t"], h["x"], tol)
    np.testing.assert_array_equal(res.settle_time, v["settle_time"])
    np.testing.assert_array_equal(res.late, v["late"])
    np.testing.assert_array_equal(res.marginal, v["marginal"])
    return v


X0 = np.random.default_rng(1).uniform(-3, 3, (40, 2))


@needs_cc
@pytest.mark.parametrize("tol", [1e-3, (1e-3, 2e-3), (2e-4, 5e-3)])
def test_simd_kernel_settle_time_and_marginal_flag_follow_the_definition(paper, cache, tol):
    from codegen.simd import SimdBatch

    res = SimdBatch(paper, cache_dir=cache).batch(X0, t_final=4.0, dt=1e-3, progress=False, settle_tol=tol,
                                                  history={"index": list(range(40)), "every": 1})
    v = _kernel_vs_numpy(res, tol, 1e-3, 4.0)
    # the horizon leaves runs in every class, so the comparison can tell them apart
    assert v["settled"].any() and v["late"].any() and v["marginal"].any()
    # and it would fail on the definition without the dwell (the old one)
    bare = verdicts_from_entries(settle_entries(res.history["t"], res.history["x"], tol), 4.0, 0.0)
    assert not np.array_equal(bare["settle_time"], res.settle_time, equal_nan=True)
    assert res.info["settle_tol"] == (tol if isinstance(tol, float) else list(tol))
    assert res.info["settle_dwell"] == pytest.approx(0.4)


@needs_cc
def test_casadi_batch_and_sampled_loop_follow_the_definition(paper, cache):
    from codegen import CompiledModel
    from codegen.embedded._sampled import SampledLoop
    from codegen.simd import SimdBatch

    tol = (1e-3, 2e-3)
    cm = CompiledModel.for_closed_loop(paper, cache_dir=cache).batch(X0, t_final=4.0, dt=1e-3, progress=False,
                                                                     settle_tol=tol)
    simd = SimdBatch(paper, cache_dir=cache).batch(X0, t_final=4.0, dt=1e-3, progress=False, settle_tol=tol,
                                                   history={"index": list(range(40)), "every": 1})
    _kernel_vs_numpy(simd, tol, 1e-3, 4.0)
    # CasADi's generated step and the SIMD kernel agree to rounding; the verdicts of the two are equal
    np.testing.assert_array_equal(cm.marginal, simd.marginal)
    np.testing.assert_array_equal(cm.late, simd.late)
    np.testing.assert_allclose(cm.settle_time, simd.settle_time, atol=1.5e-3)
    loop = SampledLoop(paper, cache_dir=cache)
    res = loop.run(X0[:8], t_final=4.0, ts=1e-3, settle_tol=tol, record_every=1, progress=False)
    h = res.history
    v = settle_verdicts(h["t"], h["x"], tol)
    np.testing.assert_array_equal(res.settle_time, v["settle_time"])
    np.testing.assert_array_equal(res.marginal, v["marginal"])


# -- the command line -----------------------------------------------------------------------------------

def _err_line(capsys):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("aftc") and "error" in ln]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["--settle-tol", "1e-3", "2e-3", "3e-3"], ("--settle-tol", "one value", "two", "3 values")),
    (["--settle-tol", "-1e-3"], ("--settle-tol", "> 0", "-1e-3")),
    (["--settle-tol", "0"], ("--settle-tol", "> 0", "'0'")),
    (["--settle-tol", "inf"], ("--settle-tol", "finite", "inf")),
    (["--settle-dwell", "-0.5"], ("--settle-dwell", ">= 0", "-0.5")),
])
@pytest.mark.parametrize("command", ["simulate", "batch", "montecarlo", "compare", "reproduce", "sampling"])
def test_bad_settle_options_are_one_line_and_exit_2(command, argv, words, tmp_path, capsys):
    out = {"simulate": ["--out", str(tmp_path / "o.csv")], "batch": ["--n", "2", "--out", str(tmp_path / "o.npz")],
           "montecarlo": ["--n", "16", "--out", str(tmp_path / "mc")], "compare": ["--out", str(tmp_path / "c")],
           "reproduce": ["--out", str(tmp_path / "r")], "sampling": ["--out", str(tmp_path / "s")]}[command]
    try:
        rc = main([command, *out, *argv])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    line = _err_line(capsys)
    for w in words:
        assert w in line, line
    assert not any(tmp_path.iterdir())


@needs_cc
def test_batch_records_the_tolerance_and_flags_every_trajectory(tmp_path, capsys):
    from codegen import BatchResult

    out = tmp_path / "b.npz"
    assert main(["batch", "--n", "64", "--t-final", "4", "--settle-tol", "1e-4", "2e-4", "--settle-dwell", "0.25",
                 "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    res = BatchResult.load(out)
    assert res.info["settle_tol"] == [1e-4, 2e-4] and res.info["settle_dwell"] == 0.25
    assert res.info["dt"] == 1e-3                       # hps declares no dt: the batch default
    assert res.marginal.shape == (64,) and res.marginal.dtype == bool and res.late.shape == (64,)
    with np.load(out) as d:
        assert "marginal" in d.files
    assert "||x1|| < 0.0001 and ||x2|| < 0.0002" in text and "for at least 0.25 s" in text
    n_marg = int(res.marginal.sum())
    assert f"marginal {n_marg}" in text
    assert ("are marginal" in text) == (n_marg > 0.01 * 64)


@needs_cc
def test_montecarlo_json_has_a_marginal_rate_in_every_entry(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["montecarlo", "--n", "32", "--chunk", "32", "--controllers", "aftc,smc", "--disturbance-scale", "1",
                 "2", "--t-final", "3", "--settle-tol", "2e-4", "--out", str(out), "--no-figures",
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "montecarlo.json").read_text())
    assert doc["settings"]["settle_tol"] == 2e-4
    assert doc["settings"]["settle_dwell"] == pytest.approx(0.3)
    rates = [r["marginal_rate"] for by in doc["results"].values() for r in by.values()]
    assert len(rates) == 4 and all(0 <= r <= 1 for r in rates)
    with np.load(out / "trajectories.npz") as d:
        m = d["marginal"]
    assert m.shape == (2, 2, 32)
    np.testing.assert_allclose(sorted(rates), sorted(m.mean(axis=2).ravel()))
    assert ("are marginal" in text) == any(r > 0.01 for r in rates)


def test_simulate_records_the_tolerance_and_says_late(tmp_path, capsys):
    out = tmp_path / "run.npz"
    # the paper's run crosses 1e-3 at 2.4795 s: over 2.6 s it is below for 0.12 s, less than the 0.26 s dwell
    assert main(["simulate", "--t-final", "2.6", "--dt", "1e-3", "--out", str(out)]) == 0
    assert "late, not settled" in capsys.readouterr().out
    tr = A.Trajectory.load(out)
    assert tr.info["settle_tol"] == 1e-3 and tr.info["settle_dwell"] == pytest.approx(0.26)
    assert main(["simulate", "--t-final", "4", "--dt", "1e-3", "--settle-tol", "1e-3", "1e-2", "--out",
                 str(out)]) == 0
    assert "||x1|| < 0.001 and ||x2|| < 0.01 from t = " in capsys.readouterr().out
    assert A.Trajectory.load(out).info["settle_tol"] == [1e-3, 1e-2]


USER_MODEL = textwrap.dedent('''
    import aftc_sym as A


    def model():
        import dataclasses
        cl = A.paper_closed_loop()
        plant = dataclasses.replace(cl.plant, name="hpsdt", settle_tol=(2e-3, 2e-2), dt=5e-4, horizon=2.0)
        return A.ClosedLoop(plant, cl.law)
''')


@needs_cc
def test_a_model_declares_the_default_tolerance_and_step_of_batch(tmp_path, capsys):
    from codegen import BatchResult

    (tmp_path / "m.py").write_text(USER_MODEL)
    out = tmp_path / "b.npz"
    assert main(["batch", "--model", f"{tmp_path / 'm.py'}:model", "--n", "16", "--out", str(out),
                 "--no-progress"]) == 0
    res = BatchResult.load(out)
    assert res.info["dt"] == 5e-4 and res.info["n_steps"] == 4000
    assert res.info["settle_tol"] == [2e-3, 2e-2]
    assert "||x1|| < 0.002 and ||x2|| < 0.02" in capsys.readouterr().out


def test_a_study_checks_and_records_its_settle_options():
    from codegen.montecarlo import Study

    st = Study(A.ModelSpec("hps"), ("aftc",), 16, t_final=3.0, settle_tol=[1e-3, 1e-2])
    assert st.settle_tol == (1e-3, 1e-2) and st.dwell == pytest.approx(0.3)
    assert st.settings()["settle_tol"] == [1e-3, 1e-2] and st.settings()["settle_dwell"] == pytest.approx(0.3)
    with pytest.raises(ParameterError, match="settle_tol must be finite numbers > 0, got -0.001"):
        Study(A.ModelSpec("hps"), ("aftc",), 16, settle_tol=-1e-3)
    with pytest.raises(ParameterError, match=r"dwell must be a finite number >= 0 \(s\), got -1"):
        Study(A.ModelSpec("hps"), ("aftc",), 16, dwell=-1)


@needs_cc
def test_single_precision_kernel_follows_the_definition_on_its_own_states(paper, cache):
    from codegen.simd import SimdBatch

    tol = (1e-3, 2e-3)
    res = SimdBatch(paper, cache_dir=cache, precision="single").batch(
        X0, t_final=4.0, dt=1e-3, progress=False, settle_tol=tol, history={"index": list(range(40)), "every": 1})
    h = res.history
    v = settle_verdicts(h["t"], np.asarray(h["x"], dtype=np.float64), tol)
    # the kernel tests q < f^2 in float, numpy ||x|| / tol < f in double on the same float states: a sample
    # within a float rounding of a threshold could go either way, so one trajectory in 40 may differ
    differ = ~((res.settle_time == v["settle_time"]) | (np.isnan(res.settle_time) & np.isnan(v["settle_time"])))
    assert int(differ.sum()) <= 1
    assert int((res.marginal != v["marginal"]).sum()) <= 1 and int((res.late != v["late"]).sum()) <= 1
    assert v["settled"].sum() >= 5 and v["marginal"].sum() >= 5          # every class is there to be told apart
