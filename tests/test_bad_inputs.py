"""The catalogue of bad input: every entry is refused with one clear line, a documented status, no traceback.

One parametrised test over the command line (``aftc ...`` in process, the
message read from stderr) and one over the Python API (the exception type and
its message). Each case names words the message must contain: what was wrong
and what was expected. Then the interrupted run: Ctrl-C or SIGTERM during a
batch leaves no half-written output, and an earlier result of the same name
survives.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import aftc_sym as A
from codegen.cli import main

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad-files")
    (d / "empty.csv").write_text("")
    (d / "zero.npy").write_bytes(b"")
    (d / "garbage.npy").write_bytes(b"\x93NUMPY this is not an array at all")
    np.save(d / "objects.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)
    np.save(d / "three.npy", np.zeros((4, 3)))
    np.save(d / "text.npy", np.array(["a", "b"]))
    (d / "header.csv").write_text("x1,y2\n0,1\n")
    (d / "typo.csv").write_text("x1;x2\n0,1\n")
    (d / "nanrow.csv").write_text("x1,x2\n0,1\n0.5,nan\n1,1\n")
    (d / "short.csv").write_text("x1,x2\n0,1\n0.5\n")
    (d / "text.csv").write_text("0,1\n1,abc\n")
    (d / "dup.csv").write_text("h,h\n1,2\n3,4\n")
    (d / "rows.csv").write_text("h\n1\n2\n3\n")
    (d / "bom.csv").write_bytes("\ufeffx1,x2\n0.5,0.25\n".encode("utf-8"))
    (d / "folder.csv").mkdir()
    (d / "stale" / "hps_aftc").mkdir(parents=True)
    (d / "stale" / "hps_aftc" / "MANIFEST.json").write_text(json.dumps({"model": "hps_aftc", "hash": "0" * 64,
                                                                        "layout": {}, "functions": {}}))
    (d / "nomodels").mkdir()
    (d / "blocked").write_text("a file where a folder is wanted")
    return d


def _cli(tmp, f):
    out = str(tmp / "o.npz")
    csv = str(tmp / "o.csv")
    return [
        # gains, exponents and options out of range
        ("k1 negative", ["simulate", "--k1", "-1", "--out", csv], ("k1", "> 0", "-1")),
        ("alpha1 out of (0, 1)", ["simulate", "--alpha1", "1.5", "--out", csv], ("alpha1", "(0, 1)", "1.5")),
        ("eta zero", ["simulate", "--eta", "0", "--out", csv], ("eta", "> 0", "0")),
        ("kappa count", ["simulate", "--kappa", "1", "--out", csv], ("kappa", "2 values", "received 1")),
        ("k1 count", ["simulate", "--k1", "5", "5", "--out", csv], ("k1", "1 value", "received 2")),
        ("switch name", ["simulate", "--switch", "sat", "--out", csv], ("--switch", "'sat'")),
        ("dead zone negative", ["simulate", "--dead-zone", "-1", "--out", csv], ("--dead-zone", "> 0", "-1")),
        # time grid
        ("dt zero", ["simulate", "--dt", "0", "--out", csv], ("--dt", "> 0")),
        ("dt negative", ["simulate", "--dt", "-1e-3", "--out", csv], ("--dt", "> 0", "-1e-3")),
        ("dt above t_final", ["simulate", "--dt", "1", "--t-final", "0.5", "--out", csv], ("dt", "<= t_final")),
        ("t_final not a multiple", ["simulate", "--t-final", "1.0005", "--dt", "1e-3", "--out", csv],
         ("whole multiple", "dt = 0.001", "1.0005")),
        # initial states and parameters on the command line
        ("x0 not finite", ["simulate", "--x0", "nan", "1", "--out", csv], ("--x0", "finite", "nan")),
        ("x0 length", ["simulate", "--x0", "1", "2", "3", "--out", csv], ("x0", "2 values", "received 3")),
        ("unknown model", ["simulate", "--model", "cartpole", "--out", csv], ("cartpole", "hps", "PATH.py")),
        ("missing model file", ["simulate", "--model", str(tmp / "none.py:model"), "--out", csv],
         ("none.py", "does not exist")),
        ("unknown plant parameter", ["simulate", "--param", "zz=1", "--out", csv], ("zz", "plant", "known")),
        ("unknown model parameter", ["simulate", "--model-param", "zz=1", "--out", csv], ("zz", "model", "known")),
        ("parameter without value", ["simulate", "--param", "h", "--out", csv], ("--param", "NAME=VALUE")),
        ("parameter twice", ["simulate", "--param", "h=1", "--param", "h=2", "--out", csv], ("h", "twice")),
        ("cvodes with the sign law", ["simulate", "--method", "cvodes", "--out", csv], ("sign", "boundary")),
        # output paths, checked before the run
        ("output suffix", ["simulate", "--out", str(tmp / "run.txt")], ("--out", ".csv", "run.txt")),
        ("output suffix upper case", ["batch", "--n", "2", "--out", str(tmp / "UP.NPZ")], ("--out", ".npz", "UP.NPZ")),
        ("output folder cannot be created", ["simulate", "--out", str(f / "blocked" / "sub" / "x.csv")],
         ("--out folder", "cannot be created")),
        # initial-state and parameter files
        ("x0 file missing", ["batch", "--x0", str(tmp / "none.csv"), "--out", out], ("none.csv", "does not exist")),
        ("x0 file empty", ["batch", "--x0", str(f / "empty.csv"), "--out", out], ("empty.csv", "no rows")),
        ("x0 .npy of 0 bytes", ["batch", "--x0", str(f / "zero.npy"), "--out", out], ("zero.npy", "empty (0 bytes)")),
        ("x0 .npy garbage", ["batch", "--x0", str(f / "garbage.npy"), "--out", out], ("garbage.npy", "not a valid .npy")),
        ("x0 .npy of objects", ["batch", "--x0", str(f / "objects.npy"), "--out", out], ("objects.npy", "pickle")),
        ("x0 .npy of text", ["batch", "--x0", str(f / "text.npy"), "--out", out], ("text.npy", "numeric")),
        ("x0 .npy columns", ["batch", "--x0", str(f / "three.npy"), "--out", out], ("three.npy", "(N, 2)", "(4, 3)")),
        ("x0 header unknown", ["batch", "--x0", str(f / "header.csv"), "--out", out], ("header.csv", "y2", "known")),
        ("x0 first row a typo", ["batch", "--x0", str(f / "typo.csv"), "--out", out], ("typo.csv", "line 1")),
        ("x0 NaN in a row", ["batch", "--x0", str(f / "nanrow.csv"), "--out", out], ("nanrow.csv", "line 3", "nan")),
        ("x0 short row", ["batch", "--x0", str(f / "short.csv"), "--out", out], ("short.csv", "line 3", "1 values")),
        ("x0 cell not a number", ["batch", "--x0", str(f / "text.csv"), "--out", out], ("text.csv", "line 2", "'abc'")),
        ("x0 path is a folder", ["batch", "--x0", str(f / "folder.csv"), "--out", out], ("folder.csv", "folder")),
        ("params column twice", ["batch", "--n", "2", "--params", str(f / "dup.csv"), "--out", out],
         ("dup.csv", "'h'", "more than once")),
        ("params rows", ["batch", "--n", "2", "--params", str(f / "rows.csv"), "--out", out],
         ("rows.csv", "expected 2 rows", "got 3")),
        # sizes
        ("batch too large for the memory", ["batch", "--n", "1e12", "--out", out], ("1,000,000,000,000", "GiB")),
        ("batch of none", ["batch", "--n", "0", "--out", out], ("--n", ">= 1")),
        ("box reversed", ["batch", "--n", "2", "--box", "1", "-1", "--out", out], ("--box", "LO < HI")),
        ("box count", ["batch", "--n", "2", "--box", "1", "2", "3", "--out", out], ("--box", "3 numbers")),
        ("x0 and n both", ["batch", "--n", "2", "--x0", str(f / "bom.csv"), "--out", out], ("--x0", "--n")),
        # generated code and examples
        ("model name", ["codegen", "--name", "Bad-Name", "--out", str(tmp / "g")], ("name", "Bad-Name")),
        ("stale generated folder", ["verify", "--generated", str(f / "stale"), "--simd-trajectories", "0"],
         ("stale", "hps_aftc", "aftc codegen")),
        ("no model folders", ["embedded", "--generated", str(f / "nomodels")], ("nomodels", "no model folders")),
        ("example name", ["reproduce", "--example", "pendulum", "--out", str(tmp / "r")], ("--example", "hps")),
        ("sampled with another back end", ["batch", "--sampled", "1e-3", "--backend", "simd", "--n", "2", "--out",
                                           out], ("--backend simd", "firmware")),
        ("noise without sampling", ["simulate", "--noise", "1e-3", "--out", csv], ("--noise", "--sampled")),
        ("noise negative", ["simulate", "--sampled", "1e-3", "--noise", "-1", "--out", csv], ("--noise", ">= 0")),
    ]


def test_the_catalogue_is_large_enough(tmp_path, files):
    assert len(_cli(tmp_path, files)) >= 45


@pytest.mark.parametrize("case", range(50))
def test_bad_command_line_input(case, tmp_path, files, capsys):
    cases = _cli(tmp_path, files)
    if case >= len(cases):
        pytest.skip("no such case")
    label, argv, words = cases[case]
    try:
        rc = main(argv)
    except SystemExit as exc:          # argparse's own errors exit through SystemExit
        rc = exc.code
    out, err = capsys.readouterr()
    assert rc == 2, (label, rc, err)
    assert "Traceback" not in err and "Traceback" not in out, label
    lines = [ln for ln in err.splitlines() if ln.startswith("aftc") and "error" in ln]
    assert len(lines) == 1, (label, err)               # one line that says what was wrong
    for w in words:
        assert w in lines[0], (label, w, lines[0])
    assert not (tmp_path / "o.npz").exists() and not (tmp_path / "o.csv").exists(), label


def test_a_csv_with_a_byte_order_mark_and_its_columns_in_another_order_is_read_by_name(files, tmp_path):
    (tmp_path / "swap.csv").write_text("x2,x1\n1,-2\n")
    for name, want in (("bom.csv", [0.5, 0.25]), ("swap.csv", [-2.0, 1.0])):
        path = files / name if name == "bom.csv" else tmp_path / name
        assert main(["batch", "--x0", str(path), "--t-final", "0.01", "--out", str(tmp_path / "r.npz"),
                     "--no-progress"]) == 0
        with np.load(tmp_path / "r.npz") as d:
            assert d["x0"][0].tolist() == want


def _api_cases(tmp):
    from codegen import BatchResult, CompiledModel, SimdBatch

    cl = A.paper_closed_loop()
    model = CompiledModel.for_closed_loop(cl)
    res = BatchResult(x0=np.zeros((1, 2)), x_final=np.zeros((1, 2)), xc_final={}, settle_time=np.zeros(1),
                      finite=np.ones(1, bool))
    tr = A.simulate(cl, t_final=0.01, dt=1e-3)
    return [
        ("controller_step Ts = 0", lambda: model.controller_step([1, 0], 0, [0, 0, 0], 0.0), ("Ts", "> 0")),
        ("controller_step Ts < 0", lambda: model.controller_step([1, 0], 0, [0, 0, 0], -1e-3), ("Ts", "> 0")),
        ("controller_step Ts nan", lambda: model.controller_step([1, 0], 0, [0, 0, 0], math.nan), ("Ts", "finite")),
        ("batch x0 NaN", lambda: SimdBatch(cl).batch(np.array([[0.0, 0.0], [np.nan, 0.0]]), t_final=0.01, dt=1e-3,
                                                     progress=False), ("x0", "finite", "[1]")),
        ("batch dt negative", lambda: model.batch(np.zeros((1, 2)), t_final=0.01, dt=-1e-3), ("dt", "(0, inf)")),
        ("save suffix", lambda: tr.save(tmp / "run.txt"), (".csv or .npz", "run.txt")),
        ("batch save suffix", lambda: res.save(tmp / "UP.NPZ"), (".npz", "UP.NPZ")),
        ("plant parameter in f", lambda: A.Plant(name="p", n=1, params={"a": 1.0}, f=lambda x1, x2, t, p: p["b"] * x1,
                                                 g=lambda *a: 1, d=lambda *a: 0), ("reads parameter 'b'", "['a']")),
        ("controller option", lambda: cl.with_options(gamma=1), ("unknown keyword", "gamma")),
        ("model spec", lambda: A.ModelSpec("cartpole"), ("cartpole", "hps")),
        ("sampled substeps", lambda: A.discrete_closed_loop(cl, t_final=0.01, ts=1e-3, substeps=0),
         ("substeps", ">= 1")),
        ("sampled noise values", lambda: A.discrete_closed_loop(cl, t_final=0.01, ts=1e-3, noise_values=np.zeros(3)),
         ("noise_values", "(11, 2)")),
        ("open-loop method", lambda: A.simulate_open_loop(cl, t_final=0.01, dt=1e-3, method="euler"),
         ("method", "'rk4'", "'euler'")),
        ("controller by name", lambda: A.replace_controller(cl, A.TerminalSMC()), ("str", "TerminalSMC")),
    ]


@pytest.mark.parametrize("case", range(14))
def test_bad_api_input(case, tmp_path):
    label, call, words = _api_cases(tmp_path)[case]
    with pytest.raises(A.AftcError) as err:
        call()
    assert isinstance(err.value, (ValueError, TypeError)), label
    for w in words:
        assert w in str(err.value), (label, w, str(err.value))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_an_interrupted_batch_leaves_the_earlier_result_and_no_half_written_file(sig, tmp_path):
    out = tmp_path / "mc.npz"
    assert main(["batch", "--n", "4", "--t-final", "0.01", "--out", str(out), "--no-progress"]) == 0
    before = out.read_bytes()
    # a batch of about a minute, interrupted after it has started computing
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "batch", "--n", "400000", "--t-final", "20",
                             "--out", str(out), "--no-progress"], cwd=REPO, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    time.sleep(8)
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert out.read_bytes() == before                                   # the earlier result survives
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.npz"]     # and nothing half-written is left
