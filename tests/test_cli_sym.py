"""The ``aftc reproduce`` and ``aftc simulate`` commands, and the help of every command.

The CLI is checked against the library it drives and against the numpy
reference equations of conftest; errors must exit with code 2 and name the
offending option or parameter.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

from aftc_sym import Trajectory, paper_closed_loop, simulate
from aftc_sym.studies._reproduce import FIGURES
from codegen.cli import build_parser, main


def _run(argv, capsys):
    """``aftc argv`` in process: (exit code, stdout, stderr); argparse errors exit via SystemExit."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


@pytest.mark.parametrize("command", ["reproduce", "simulate", "codegen", "batch", "verify", "embedded"])
def test_every_option_has_help_with_its_default(command):
    for action in _subparsers()[command]._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{command} {action.option_strings} has no help"
        assert "default" in action.help or action.required, f"{command} {action.option_strings}: no default stated"


def test_entry_point_help_lists_the_symbolic_commands():
    res = subprocess.run([sys.executable, "-m", "codegen", "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0
    for command in ("reproduce", "simulate", "codegen", "batch", "verify", "embedded"):
        assert command in res.stdout


def test_simulate_csv_and_npz_round_trip_and_match_the_numpy_reference(tmp_path, capsys, paper):
    gains = ["--k1", "4", "--k2", "8", "--k3", "9", "--k4", "3", "--alpha1", "0.6", "--eta", "12",
             "--kappa", "2", "0.1", "--x0", "-1.5", "0.5", "--t-final", "0.5", "--dt", "1e-3"]
    rc, out, err = _run(["simulate", *gains, "--out", str(tmp_path / "run.csv")], capsys)
    assert rc == 0, err
    assert "run.csv" in out
    rc, _, err = _run(["simulate", *gains, "--out", str(tmp_path / "run.npz")], capsys)
    assert rc == 0, err
    csv, npz = Trajectory.load(tmp_path / "run.csv"), Trajectory.load(tmp_path / "run.npz")
    for name in ("t", "x", "z", "s", "u", "b_hat"):
        np.testing.assert_array_equal(getattr(csv, name), getattr(npz, name), err_msg=name)
    assert csv.info == npz.info and csv.info["switch"] == "sign"

    a1 = 0.6
    surface = dict(k1=4.0, k2=8.0, k3=9.0, k4=3.0, a1=a1, a2=2 * a1 / (1 + a1))
    rhs, control = paper.make_closed_loop_rhs("hps", "sign", surface=surface,
                                              law=dict(eta=12.0, kappa0=2.0, kappa1=0.1))
    xa = paper.rk4_numpy(rhs, np.array([-1.5, 0.5, 0.0, 0.0, 0.0]), 1e-3, 500)
    np.testing.assert_allclose(npz.x, xa[:, :2], atol=1e-10)
    np.testing.assert_allclose(npz.b_hat, xa[:, 3:], atol=1e-10)
    u_ref = np.array([control(t, y)[0] for t, y in zip(npz.t, xa)])
    np.testing.assert_allclose(npz.u[:, 0], u_ref, atol=1e-8)


def test_simulate_params_plant_and_plot(tmp_path, capsys):
    rc, _, err = _run(["simulate", "--model", "pendulum", "--regressors", "split_norm", "--kappa", "1", "0.1", "0.1",
                       "--param", "c=0.3", "--param", "m=1.2", "--switch", "boundary", "--rho", "0.05",
                       "--method", "cvodes", "--t-final", "0.2", "--dt", "1e-2",
                       "--out", str(tmp_path / "p.npz"), "--plot", str(tmp_path / "p.png")], capsys)
    assert rc == 0, err
    tr = Trajectory.load(tmp_path / "p.npz")
    assert tr.info["params"]["c"] == 0.3 and tr.info["params"]["m"] == 1.2
    assert tr.info["method"] == "cvodes" and tr.info["rho"] == 0.05 and tr.b_hat.shape[1] == 3
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "p.png").stat().st_size > 20_000


def test_simulate_default_is_the_papers_example(tmp_path, capsys):
    rc, _, err = _run(["simulate", "--t-final", "0.05", "--dt", "1e-3", "--out", str(tmp_path / "d.npz")], capsys)
    assert rc == 0, err
    ref = simulate(paper_closed_loop(), t_final=0.05, dt=1e-3)
    np.testing.assert_array_equal(Trajectory.load(tmp_path / "d.npz").x, ref.x)


@pytest.mark.parametrize("argv, words", [
    (["--alpha1", "1.2"], ("alpha1", "(0, 1)", "1.2")),
    (["--eta", "-3"], ("eta", "> 0", "-3")),
    (["--kappa", "1"], ("kappa",)),
    (["--alpha2", "0.5"], ("alpha2",)),
    (["--param", "nope=1"], ("nope", "hps")),
    (["--param", "h"], ("--param", "NAME=VALUE")),
    (["--dt", "0"], ("--dt", "> 0")),
    (["--dt", "abc"], ("--dt", "abc")),
    (["--t-final", "1.0005", "--dt", "1e-3"], ("t_final", "dt")),
    (["--x0", "1", "2", "3"], ("x0", "3")),
    (["--model", "cartpole"], ("model", "cartpole", "hps")),
    (["--k1", "5", "5"], ("k1", "1 value", "2")),
    (["--dt", "-1e-3"], ("--dt", "> 0", "-1e-3")),
    (["--method", "cvodes"], ("sign", "boundary")),
    (["--out", "run.txt"], ("--out", ".csv", "run.txt")),
    (["--plot", "run.jpg"], ("--plot", "run.jpg")),
])
def test_simulate_bad_options_exit_2_naming_the_parameter(argv, words, tmp_path, capsys):
    base = ["simulate", "--t-final", "0.01", "--dt", "1e-3", "--out", str(tmp_path / "x.npz")]
    rc, _, err = _run(base + argv, capsys)
    assert rc == 2
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"
    assert "Traceback" not in err


def test_simulate_requires_out(capsys):
    rc, _, err = _run(["simulate"], capsys)
    assert rc == 2 and "--out" in err


def test_reproduce_command_writes_figures_and_summary(tmp_path, capsys):
    out = tmp_path / "paper"
    rc, stdout, err = _run(["reproduce", "--out", str(out), "--dt", "1e-3", "--t-final", "2", "--no-lyapunov",
                            "--open-loop-t-final", "20", "--open-loop-periods", "20", "--switch", "boundary",
                            "--rho", "0.02"], capsys)
    assert rc == 0, err
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["lyapunov_exponent_open_loop"] is None
    assert summary["switch"] == "boundary" and summary["rho"] == 0.02 and summary["t_final"] == 2.0
    assert "settle time" in stdout and "[1/3]" in err


def test_reproduce_cvodes_with_sign_law_is_a_clean_error(tmp_path, capsys):
    rc, _, err = _run(["reproduce", "--out", str(tmp_path), "--method", "cvodes", "--no-lyapunov"], capsys)
    assert rc == 2
    assert "boundary" in err and "Traceback" not in err
    assert not (tmp_path / "summary.json").exists()
