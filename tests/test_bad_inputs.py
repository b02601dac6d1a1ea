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


def wait_until_computing(proc, *, settle: float = 1.0, limit: float = 600.0) -> bool:
    """Wait until ``proc`` has loaded a library of the build cache (its kernel), then ``settle`` seconds more.

    Reads ``/proc/<pid>/maps``; where there is none, waits 8 s. False if the process ended first.
    """
    from codegen._cache import cache_root

    root = str(cache_root().resolve())
    maps = Path(f"/proc/{proc.pid}/maps")
    if not maps.exists():
        time.sleep(8)
        return proc.poll() is None
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < limit:
        try:
            if any(root in ln and ".so" in ln for ln in maps.read_text().splitlines()):
                time.sleep(settle)
                return proc.poll() is None
        except OSError:
            pass
        time.sleep(0.1)
    return False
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
        ("verify box", ["verify", "--box", "1", "2", "3", "--simd-trajectories", "0"],
         ("box", "2 pairs", "[1.0, 2.0, 3.0]")),
        ("verify section", ["verify", "--only", "nothing"], ("only", "functions", "nothing")),
        ("no model folders", ["embedded", "--generated", str(f / "nomodels")], ("nomodels", "no model folders")),
        ("example name", ["reproduce", "--example", "pendulum", "--out", str(tmp / "r")], ("--example", "hps")),
        ("sampled with another back end", ["batch", "--sampled", "1e-3", "--backend", "simd", "--n", "2", "--out",
                                           out], ("--backend simd", "firmware")),
        ("noise without sampling", ["simulate", "--noise", "1e-3", "--out", csv], ("--noise", "--sampled")),
        ("noise negative", ["simulate", "--sampled", "1e-3", "--noise", "-1", "--out", csv], ("--noise", ">= 0")),
        # limits up front: each of these was a traceback, an OOM kill or a crash inside libgomp
        ("montecarlo too large for the memory", ["montecarlo", "--n", "1e12", "--out", str(tmp / "mc")],
         ("1,000,000,000,000", "GiB")),
        ("threads 100000, simd", ["batch", "--n", "2", "--threads", "100000", "--out", out],
         ("--threads", "1024", "100000")),
        ("threads 32768, casadi", ["batch", "--n", "2", "--backend", "casadi", "--threads", "32768", "--out", out],
         ("--threads", "1024", "32768")),
        ("threads, firmware loop", ["batch", "--n", "2", "--sampled", "1e-3", "--threads", "100000", "--out", out],
         ("--threads", "1024")),
        ("threads, montecarlo", ["montecarlo", "--n", "16", "--threads", "100000", "--out", str(tmp / "mc")],
         ("--threads", "1024")),
        ("threads, sampling study", ["sampling", "--threads", "32768", "--out", str(tmp / "s")], ("--threads", "1024")),
        ("t_final 1e308, simulate", ["simulate", "--t-final", "1e308", "--out", csv], ("t_final / dt", "1e+09", "inf")),
        ("dt 5e-324, simulate", ["simulate", "--dt", "5e-324", "--out", csv], ("t_final / dt", "MAX_STEPS")),
        ("t_final 1e308, batch", ["batch", "--n", "2", "--t-final", "1e308", "--out", out], ("t_final / dt", "inf")),
        ("dt 5e-324, batch", ["batch", "--n", "2", "--dt", "5e-324", "--out", out], ("t_final / dt", "MAX_STEPS")),
        ("dt 5e-324, firmware loop", ["batch", "--n", "2", "--sampled", "5e-324", "--out", out],
         ("t_final / ts", "MAX_STEPS")),
        ("t_final 1e308, montecarlo", ["montecarlo", "--n", "16", "--t-final", "1e308", "--out", str(tmp / "mc")],
         ("t_final / dt", "inf")),
        ("dt 5e-324, compare", ["compare", "--dt", "5e-324", "--out", str(tmp / "c")], ("t_final / dt", "MAX_STEPS")),
        ("t_final 1e308, reproduce", ["reproduce", "--t-final", "1e308", "--out", str(tmp / "r")],
         ("t_final / dt", "inf")),
        ("dt 5e-324, reproduce arm2", ["reproduce", "--model", "arm2", "--dt", "5e-324", "--out", str(tmp / "r")],
         ("t_final / dt", "MAX_STEPS")),
        ("hours 1e308, drift", ["drift", "--hours", "1e308", "--out", str(tmp / "d")], ("hours", "finite", "1e+308")),
        ("ts 5e-324, drift", ["drift", "--ts", "5e-324", "--out", str(tmp / "d")], ("t_final / ts", "MAX_STEPS")),
        ("a day of 1e-5 steps, simulate", ["simulate", "--t-final", "1e5", "--dt", "1e-5", "--out", csv],
         ("t_final / dt", "1e+10 steps")),
        ("seed -1, batch", ["batch", "--n", "2", "--seed", "-1", "--out", out], ("--seed", "[0, 4294967295]", "-1")),
        ("seed -1, verify", ["verify", "--seed", "-1"], ("--seed", "[0, 4294967295]", "-1")),
        ("box of 2e308", ["batch", "--n", "2", "--box", "-1e308", "1e308", "--out", out], ("--box", "HI - LO", "1e+308")),
        ("box of 2e308, montecarlo", ["montecarlo", "--n", "16", "--box", "-1e308", "1e308", "--out", str(tmp / "mc")],
         ("--box", "HI - LO")),
        ("rho with the sign law", ["simulate", "--rho", "0.1", "--out", csv], ("--rho", "sign", "--switch boundary")),
        ("rho with the sign law, batch", ["batch", "--n", "2", "--switch", "sign", "--rho", "0.1", "--out", out],
         ("--rho", "sign")),
        ("dt with the sampled loop", ["simulate", "--sampled", "1e-3", "--dt", "1e-4", "--out", csv],
         ("--dt", "--sampled", "--substeps")),
        ("dt with the sampled batch", ["batch", "--n", "2", "--sampled", "1e-3", "--dt", "1e-4", "--out", out],
         ("--dt", "--sampled")),
    ]


def test_the_catalogue_is_large_enough(tmp_path, files):
    assert len(_cli(tmp_path, files)) >= 75


@pytest.mark.parametrize("case", range(80))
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
    from codegen.embedded._sampled import SampledLoop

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
        ("simd threads above the limit", lambda: SimdBatch(cl).batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3,
                                                                     threads=100000, progress=False),
         ("threads", "[1, 1024]", "100000")),
        ("casadi threads above the limit", lambda: model.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, threads=32768),
         ("threads", "MAX_THREADS", "32768")),
        ("firmware loop threads above the limit", lambda: SampledLoop(cl).run(np.zeros((2, 2)), t_final=0.01, ts=1e-3,
                                                                              threads=100000, progress=False),
         ("threads", "MAX_THREADS")),
        ("simulate 1e308 s", lambda: A.simulate(cl, t_final=1e308, dt=1e-3), ("t_final / dt", "inf")),
        ("sampled loop 5e-324 s", lambda: A.discrete_closed_loop(cl, t_final=1.0, ts=5e-324), ("t_final / ts", "inf")),
        ("batch 1e12 steps", lambda: model.batch(np.zeros((1, 2)), t_final=1e9, dt=1e-3), ("1e+12 steps",)),
    ]


@pytest.mark.parametrize("case", range(20))
def test_bad_api_input(case, tmp_path):
    label, call, words = _api_cases(tmp_path)[case]
    with pytest.raises(A.AftcError) as err:
        call()
    assert isinstance(err.value, (ValueError, TypeError)), label
    for w in words:
        assert w in str(err.value), (label, w, str(err.value))


@pytest.mark.parametrize("backend", ["simd", "casadi"])
def test_a_diverged_batch_exits_4_and_says_how_many_trajectories_diverged(backend, tmp_path, capsys):
    # rows 0 and 2 start in the box; row 1 at 1e200 overflows in the first step (its x2' holds x1^2-size terms)
    (tmp_path / "x0.csv").write_text("x1,x2\n0.5,0\n1e200,1e200\n-1,0.5\n")
    out = tmp_path / "r.npz"
    rc = main(["batch", "--x0", str(tmp_path / "x0.csv"), "--backend", backend, "--t-final", "0.05", "--out",
               str(out), "--no-progress"])
    stdout, err = capsys.readouterr()
    assert rc == A.EXIT_DIVERGED == 4
    assert "Warning" not in err and "Traceback" not in err          # no raw RuntimeWarning
    lines = [ln for ln in stdout.splitlines() if "trajectories diverged" in ln]
    assert lines == [f"1 of 3 trajectories diverged (a non-finite state); the result is written to {out} all the same"]
    with np.load(out) as d:                                         # and the file says which one
        assert d["finite"].tolist() == [True, False, True]


def test_a_scheduler_that_dies_is_one_line(tmp_path, capsys, monkeypatch):
    distributed = pytest.importorskip("distributed")
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
                              str(port), "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(600):                       # until it listens
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.1)
        real_map = distributed.Client.map

        def map_then_kill(self, *a, **kw):
            # the scheduler dies with every chunk submitted and none done (there is no worker)
            futures = real_map(self, *a, **kw)
            sched.kill()
            return futures

        monkeypatch.setattr(distributed.Client, "map", map_then_kill)
        rc = main(["montecarlo", "--n", "32", "--chunk", "16", "--controllers", "aftc", "--t-final", "1",
                   "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(tmp_path / "mc"), "--no-progress"])
    finally:
        sched.kill()
        sched.wait()
    out, err = capsys.readouterr()
    assert rc == 2
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("aftc montecarlo: error: the Dask scheduler at tcp://127.0.0.1:")
    assert "FutureCancelledError" in lines[0] and "0 of 2 chunks" in lines[0]
    assert not (tmp_path / "mc" / "montecarlo.json").exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_an_interrupted_batch_leaves_the_earlier_result_and_no_half_written_file(sig, tmp_path):
    out = tmp_path / "mc.npz"
    assert main(["batch", "--n", "4", "--t-final", "0.01", "--out", str(out), "--no-progress"]) == 0
    before = out.read_bytes()
    # a batch of about a minute, interrupted after it has started computing
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "batch", "--n", "400000", "--t-final", "20",
                             "--out", str(out), "--no-progress"], cwd=REPO, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    # Signalled once it computes, however long the start takes on a loaded machine (a fixed sleep
    # could land in the imports, before the handlers are installed).
    assert wait_until_computing(proc), proc.stderr.read()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert out.read_bytes() == before                                   # the earlier result survives
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.npz"]     # and nothing half-written is left


@pytest.fixture
def loaded_cpu():
    """One busy loop per CPU for the duration of the test: the machine of a user who runs other work."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    try:
        yield
    finally:
        for h in hogs:
            h.kill()
            h.wait()


@pytest.mark.parametrize("backend", ["simd", "casadi"])
def test_ctrl_c_stops_a_large_batch_promptly_on_a_loaded_cpu(backend, loaded_cpu, tmp_path):
    # 400,000 trajectories x 20,000 steps: minutes of work. The interrupt is seen within about 0.1 s of
    # compute on either back end; the bound on the exit is generous (the load slows the exit too).
    out = tmp_path / "big.npz"
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "batch", "--n", "400000", "--t-final", "20",
                             "--backend", backend, "--out", str(out), "--no-progress"], cwd=REPO,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert wait_until_computing(proc, settle=2.0), proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


_PAYLOAD = '''
from pathlib import Path

Path(__file__).with_name("RAN").write_text("the model file ran")     # what an attacker's file would do instead


def model():
    import aftc_sym

    return aftc_sym.paper_closed_loop()
'''


@pytest.fixture
def planted(tmp_path):
    """A model folder whose MANIFEST.json names a model file that leaves a marker when it is imported."""
    (tmp_path / "payload.py").write_text(_PAYLOAD)
    folder = tmp_path / "gen" / "hps_aftc"
    folder.mkdir(parents=True)
    spec = A.ModelSpec(f"{tmp_path / 'payload.py'}:model").to_json()
    (folder / "MANIFEST.json").write_text(json.dumps({"model": "hps_aftc", "hash": "0" * 64, "files": {},
                                                      "layout": {"spec": spec}, "functions": {}}))
    return tmp_path


@pytest.mark.parametrize("argv", [["codegen", "--check", "{gen}", "--all"], ["codegen", "--out", "{gen}", "--all"],
                                  ["embedded", "--generated", "{gen}", "--host-only"],
                                  ["memcheck", "--generated", "{gen}", "--fuzz-seconds", "0"]],
                         ids=["codegen-check-all", "codegen-out-all", "embedded", "memcheck"])
def test_a_model_file_named_by_a_manifest_is_not_run(argv, planted, capsys):
    gen = planted / "gen"
    rc = main([a.format(gen=gen) for a in argv])
    out, err = capsys.readouterr()
    assert not (planted / "RAN").exists()                   # the file was not imported
    assert rc == 2 and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"model file {planted / 'payload.py'}:model" in lines[0], err
    assert ("--model-file" in lines[0]) == (argv[0] == "codegen")


@pytest.mark.parametrize("how", ["named", "trusted"])
def test_codegen_check_all_runs_a_model_file_the_user_names(how, planted, capsys):
    gen = planted / "gen"
    extra = ["--model-file", str(planted / "payload.py")] if how == "named" else ["--trust-model-files"]
    rc = main(["codegen", "--check", str(gen), "--all", *extra])
    out, _ = capsys.readouterr()
    assert (planted / "RAN").exists()                       # the file ran, as asked
    assert rc == 1 and "differ from a fresh generation" in out   # and the planted folder is no generation of it


def test_naming_another_file_does_not_trust_the_planted_one(planted, capsys):
    (planted / "other.py").write_text("")
    assert main(["codegen", "--check", str(planted / "gen"), "--all", "--model-file", str(planted / "other.py")]) == 2
    assert not (planted / "RAN").exists()
