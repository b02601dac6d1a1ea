"""``codegen.verify``: the comparisons pass on the generated code and fail on a wrong one."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from aftc_sym import paper_closed_loop
from codegen import CompiledModel
from codegen.verify import (RTOL, compare_arrays, compare_signals, function_points, run_verify, verify_functions,
                             verify_trajectory)

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


@pytest.fixture(scope="module")
def report():
    # the SIMD section on a small batch: its 10,000-trajectory run is aftc verify's (make verify, CI)
    return run_verify(points=10, generated=REPO / "generated", simd_trajectories=200)


def test_verify_passes_on_the_committed_code(report):
    assert report.passed, "\n".join(f"{r.section} {r.name}: {r.max_abs:.2e} {r.max_rel:.2e}" for r in report.failures())
    assert report.source.endswith("hps_aftc")


def test_verify_covers_every_generated_function_and_section(report):
    names = {r.name.split(":")[0] for r in report.rows}
    assert {"hps_aftc_step", "hps_aftc_step_f32", "hps_aftc_rk4", "hps_aftc_out", "hps_aftc_sim",
            "hps_aftc_rk4_time", "hps_aftc_rk4_core", "hps_aftc_batch", "hps_aftc_simd"} <= names
    assert {r.section for r in report.rows} == {"functions", "trajectory", "batch", "rk4 vs cvodes",
                                                 "simd kernel vs casadi"}
    notes = " ".join(r.note for r in report.rows if r.section == "functions")
    for group in ("random points", "corners and faces", "special points", "magnitude points"):
        assert group in notes
    # double precision rows hold the 1e-12 tolerance (the functions' widened where the reference is
    # ill-conditioned); the trajectory is the full 10 s run
    for r in report.rows:
        if r.section in ("functions", "trajectory", "batch") and "_f32" not in r.name:
            assert r.tolerance.startswith(f"{RTOL:g}") or r.tolerance.startswith(f"max({RTOL:g}|b|")
    assert max(r.n for r in report.rows if r.section == "trajectory") == 2 * 10001


def test_awkward_points_are_awkward():
    cl = paper_closed_loop()
    pts = {p.label: (p.x, p.xc) for p in function_points(cl, 0)}
    assert np.all(pts["x = 0"][0] == 0)
    assert pts["x1 = 0"][0][0] == 0 and pts["x2 = 0"][0][1] == 0
    x, xc = pts["s = 0"]
    assert x[1] + xc[0] == 0          # s = x2 + z, Eq. (16)
    assert np.all(pts["t = 0, xc(0)"][1] == 0)
    # hps declares its model valid at any state: the magnitude points go up to 1e6
    assert max(np.max(np.abs(p.x)) for p in function_points(cl, 0) if p.group == "magnitude") == 1e6


def test_verify_fails_on_code_of_a_different_model(tmp_path):
    # Compiled code of a loop with a different reaching gain must not pass as the paper's.
    other = CompiledModel.for_closed_loop(paper_closed_loop(eta=14.0), cache_dir=tmp_path)
    rows = verify_functions(paper_closed_loop(), other, points=5)
    failed = {r.name for r in rows if not r.passed}
    assert "hps_aftc_rk4: xa_next" in failed and "hps_aftc_out: u" in failed
    # the controller step takes its gains at run time, so it still agrees
    assert "hps_aftc_step: u" not in failed
    assert not all(r.passed for r in verify_trajectory(paper_closed_loop(), other, t_final=1.0))


def test_comparison_measures():
    r = compare_arrays("s", "y", [1.0, 2.0, 0.0], [1.0, 2.0 * (1 + 1e-13), 0.0])
    assert r.passed and r.max_rel == pytest.approx(1e-13 / (1 + 1e-13), rel=1e-3)
    assert not compare_arrays("s", "y", [1.0], [1.0 + 1e-10]).passed
    assert not compare_arrays("s", "y", [np.nan], [1.0]).passed
    assert compare_arrays("s", "y", [np.nan], [np.nan]).passed
    sig = compare_signals("t", "x", np.array([0.0, 1.0, -4.0]), np.array([1e-13, 1.0, -4.0]))
    assert sig.max_abs == 1e-13 and sig.max_rel == pytest.approx(2.5e-14) and sig.passed
    assert not compare_signals("t", "x", [0.0, 1.0], [0.0, 1.0 + 1e-9]).passed
