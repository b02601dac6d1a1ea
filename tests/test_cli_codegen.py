"""The ``aftc codegen``, ``aftc batch`` and ``aftc verify`` commands."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from codegen.cli import main

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


def test_codegen_writes_and_check_detects_a_difference(tmp_path, capsys):
    assert main(["codegen", "--out", str(tmp_path)]) == 0
    assert "hps_aftc_step.c" in capsys.readouterr().out
    assert main(["codegen", "--check", str(tmp_path)]) == 0
    assert "identical" in capsys.readouterr().out
    step = tmp_path / "hps_aftc" / "hps_aftc_step.c"
    step.write_text(step.read_text() + "/* edited by hand */\n")
    assert main(["codegen", "--check", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "changed  hps_aftc/hps_aftc_step.c" in out and "lines differ" in out


def test_codegen_check_of_an_empty_folder_lists_missing_files(tmp_path, capsys):
    assert main(["codegen", "--check", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "missing  hps_aftc/hps_aftc_sim.c" in out and "missing  hps_aftc/MANIFEST.json" in out


def test_codegen_with_actuator_limits_gets_its_own_folder(tmp_path, capsys):
    assert main(["codegen", "--out", str(tmp_path), "--u-min", "-25", "--u-max", "25"]) == 0
    man = json.loads((tmp_path / "hps_aftc_sat" / "MANIFEST.json").read_text())
    assert man["layout"]["u_min"] == [-25.0] and man["layout"]["u_max"] == [25.0]
    assert not (tmp_path / "hps_aftc").exists()


def test_batch_with_random_states_writes_the_npz(tmp_path, capsys):
    out = tmp_path / "run.npz"
    assert main(["batch", "--n", "6", "--seed", "3", "--box", "-1", "1", "--t-final", "0.05", "--dt", "1e-3",
                 "--out", str(out), "--threads", "2", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "ns per trajectory-step" in printed and "trajectories per second" in printed
    with np.load(out) as d:
        assert d["x_final"].shape == (6, 2) and d["b_hat_final"].shape == (6, 2) and d["settle_time"].shape == (6,)
        opts = json.loads(str(d["options"]))
        x0 = d["x0"]
    assert opts["n"] == 6 and opts["seed"] == 3 and opts["box"] == [[-1.0, 1.0], [-1.0, 1.0]]
    assert opts["t_final"] == 0.05 and opts["dt"] == 1e-3 and opts["threads"] in (1, 2) and opts["switch"] == "sign"
    assert x0.min() >= -1 and x0.max() <= 1
    same = np.random.default_rng(3).uniform(-1, 1, (6, 2))
    assert np.array_equal(x0, same)


def test_batch_from_csv_with_params_matches_the_wrapper(tmp_path, capsys):
    from aftc_sym import paper_closed_loop
    from codegen import CompiledModel

    (tmp_path / "x0.csv").write_text("x1,x2\n-2,1\n0.5,-0.25\n")
    (tmp_path / "p.csv").write_text("h,a\n11.0,1.2\n9.0,1.4\n")
    out = tmp_path / "run.npz"
    assert main(["batch", "--x0", str(tmp_path / "x0.csv"), "--params", str(tmp_path / "p.csv"), "--t-final", "0.1",
                 "--dt", "1e-3", "--out", str(out), "--threads", "1", "--no-progress"]) == 0
    m = CompiledModel.for_closed_loop(paper_closed_loop())
    for i, (x0, p) in enumerate((([-2, 1], {"h": 11.0, "a": 1.2}), ([0.5, -0.25], {"h": 9.0, "a": 1.4}))):
        tr = m.simulate(x0, t_final=0.1, dt=1e-3, params=p)
        with np.load(out) as d:
            np.testing.assert_allclose(d["x_final"][i], tr.x[-1], rtol=1e-12)


def test_batch_rejects_bad_input_with_a_message(tmp_path, capsys):
    np.save(tmp_path / "x0.npy", np.zeros((3, 3)))
    rc = main(["batch", "--x0", str(tmp_path / "x0.npy"), "--t-final", "0.1", "--dt", "1e-3",
               "--out", str(tmp_path / "o.npz")])
    assert rc == 2
    assert "must be an (N, 2) array, one row per trajectory with columns x1, x2; got shape (3, 3)" in \
        capsys.readouterr().err


def test_verify_prints_a_table_and_passes(capsys):
    assert main(["verify", "--points", "3", "--no-cvodes"]) == 0
    out = capsys.readouterr().out
    assert "max abs" in out and "max rel" in out and "hps_aftc_rk4: xa_next" in out
    assert "checks within tolerance" in out


def test_batch_backend_registry():
    from codegen.cli._batch import BACKENDS, DEFAULT_BACKEND, make_backend

    assert DEFAULT_BACKEND in BACKENDS and "casadi" in BACKENDS
    with pytest.raises(ValueError, match=r"backend must be one of \[.*'casadi'.*\], got 'nope'"):
        make_backend("nope", None)


def test_batch_portable_simd_agrees_with_the_casadi_backend(tmp_path, capsys):
    # The portable kernel runs without fast-math, so only cbrt(x*x) for |x|^(2/3) separates it
    # from CasADi's pow: final states agree to rounding, estimates to 1e-12 relative.
    args = ["batch", "--n", "8", "--seed", "5", "--t-final", "0.5", "--dt", "1e-3", "--no-progress"]
    assert main([*args, "--portable", "--out", str(tmp_path / "s.npz")]) == 0
    assert "-march=native" not in capsys.readouterr().out
    assert main([*args, "--backend", "casadi", "--out", str(tmp_path / "c.npz")]) == 0
    s, c = np.load(tmp_path / "s.npz"), np.load(tmp_path / "c.npz")
    np.testing.assert_allclose(s["x_final"], c["x_final"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(s["b_hat_final"], c["b_hat_final"], rtol=1e-12)
    assert main([*args, "--portable", "--backend", "casadi", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--portable applies to --backend simd only" in capsys.readouterr().err
