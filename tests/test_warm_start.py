"""``aftc batch`` on a warm cache: the kernel found from the model's options, without CasADi or the SX graph.

Every run is a fresh process (as a user starts the command) that reports
whether CasADi and the symbolic closed loop were imported; results are
compared bit for bit with the symbolic path's (a cache without the records,
or an in-process :class:`codegen.SimdBatch` of the closed loop).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from aftc_sym import paper_closed_loop

# The command in a child process; it prints which heavy modules the command imported.
_CHILD = textwrap.dedent("""
    import json, sys
    from codegen.cli import main
    rc = main(sys.argv[1:])
    print(json.dumps({"rc": rc, "casadi": "casadi" in sys.modules,
                      "closed_loop": "aftc_sym.loop._closed_loop" in sys.modules,
                      "generator": "codegen.simd._generate" in sys.modules}))
""")
BATCH = ["batch", "--n", "7", "--seed", "3", "--t-final", "0.05", "--no-progress"]
ARRAYS = ("x0", "x_final", "settle_time", "finite", "late", "marginal", "b_hat_final", "xc_final_z")


def run(cache, args, cwd):
    proc = subprocess.run([sys.executable, "-c", _CHILD, *args], capture_output=True, text=True, cwd=cwd,
                          env={**_env(), "AFTC_CACHE_DIR": str(cache)}, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["rc"] == 0, proc.stdout
    return report, proc.stderr


def _env():
    import os

    return {k: v for k, v in os.environ.items() if k != "AFTC_CACHE_DIR"}


def arrays(path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files if k in ARRAYS or k.startswith("xc_final")}


def assert_same(a: dict, b: dict):
    assert a.keys() == b.keys() and a
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)      # bit for bit, NaN where NaN


def loop_records(cache):
    return sorted((cache / "simd-records").glob("loop-*.json"))


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """A cache after one ``aftc batch`` of the paper's example (the symbolic path, which writes the records)."""
    d = tmp_path_factory.mktemp("warm")
    cache = d / "cache"
    report, err = run(cache, [*BATCH, "--out", str(d / "cold.npz")], d)
    assert report["casadi"] and report["closed_loop"]       # the check sees CasADi where it is imported
    assert len(loop_records(cache)) == 1
    return d, cache, arrays(d / "cold.npz")


def test_a_warm_batch_imports_neither_casadi_nor_the_closed_loop_and_gives_the_same_numbers(warm):
    d, cache, cold = warm
    report, err = run(cache, [*BATCH, "--out", str(d / "warm.npz")], d)
    assert not report["casadi"] and not report["closed_loop"] and not report["generator"]
    assert err == ""
    assert_same(arrays(d / "warm.npz"), cold)
    # and the symbolic path in this process, from the closed loop itself
    sb_res = _symbolic(cold["x0"], 0.05)
    np.testing.assert_array_equal(sb_res.x_final, cold["x_final"])


def _symbolic(x0, t_final, cl=None):
    from codegen import SimdBatch

    return SimdBatch(paper_closed_loop() if cl is None else cl).batch(x0, t_final=t_final, dt=1e-3, progress=False)


_HELP_CHILD = textwrap.dedent("""
    import sys
    from codegen.cli import main
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
    print("casadi" in sys.modules)
""")


def test_help_imports_no_casadi(tmp_path):
    for args in (["--help"], ["batch", "--help"]):
        proc = subprocess.run([sys.executable, "-c", _HELP_CHILD, *args],
                              capture_output=True, text=True, cwd=tmp_path, timeout=120, check=False)
        assert proc.stdout.strip().splitlines()[-1] == "False", (args, proc.stdout[-300:], proc.stderr)


@pytest.mark.parametrize("damage", ["not json", "checksum", "digest", "library gone"])
def test_a_record_that_cannot_be_used_is_said_in_one_line_and_rebuilt(warm, damage, tmp_path):
    _, cache_src, cold = warm
    import shutil

    cache = tmp_path / "cache"
    shutil.copytree(cache_src, cache)
    (rec_path,) = loop_records(cache)
    rec = json.loads(rec_path.read_text())
    if damage == "not json":
        rec_path.write_text(rec_path.read_text()[:100])
    elif damage == "checksum":              # a valid record with another p_plant: caught by its checksum
        rec["loop"]["p_plant"][0] += 1.0
        rec_path.write_text(json.dumps(rec))
    elif damage == "digest":                # a kernel hash no build record has (checksum made to match)
        from codegen.simd import _warm

        rec["plan"]["digest"] = "0" * 16
        rec["sha256"] = _warm._checksum(rec["loop"], rec["plan"])
        rec_path.write_text(json.dumps(rec))
    else:
        for lib in cache.rglob("*.so"):
            if "hps_aftc_simd" in lib.name:
                lib.unlink()
    report, err = run(cache, [*BATCH, "--out", str(tmp_path / "again.npz")], tmp_path)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "warm-start record is not usable" in lines[0], err
    assert report["casadi"]                               # the symbolic path ran
    assert_same(arrays(tmp_path / "again.npz"), cold)
    # ... and wrote a good record again: the next run is warm and silent
    report, err = run(cache, [*BATCH, "--out", str(tmp_path / "next.npz")], tmp_path)
    assert not report["casadi"] and err == ""
    assert_same(arrays(tmp_path / "next.npz"), cold)


MODEL_FILE = textwrap.dedent("""
    from aftc_sym import paper_closed_loop


    def model():
        return paper_closed_loop(){change}
""")


def test_a_model_file_whose_text_changed_does_not_use_the_old_record(tmp_path):
    cache = tmp_path / "cache"
    f = tmp_path / "mine.py"
    f.write_text(MODEL_FILE.format(change=""))
    args = [*BATCH, "--model", f"{f}:model"]
    first, _ = run(cache, [*args, "--out", str(tmp_path / "a.npz")], tmp_path)
    again, err = run(cache, [*args, "--out", str(tmp_path / "b.npz")], tmp_path)
    assert first["casadi"] and not again["casadi"] and err == ""      # the file's own record, used
    a = arrays(tmp_path / "a.npz")
    assert_same(arrays(tmp_path / "b.npz"), a)
    # the same kernel (the initial estimates are its input), other b_hat(0): a stale record would run the
    # old ones without a word
    f.write_text(MODEL_FILE.format(change="").replace("paper_closed_loop()", "paper_closed_loop(b_hat0=[0.5, 0.1])"))
    changed, err = run(cache, [*args, "--out", str(tmp_path / "c.npz")], tmp_path)
    assert changed["casadi"] and err == ""
    c = arrays(tmp_path / "c.npz")
    assert not np.array_equal(c["x_final"], a["x_final"])
    cl = paper_closed_loop(b_hat0=[0.5, 0.1])
    np.testing.assert_array_equal(_symbolic(c["x0"], 0.05, cl).x_final, c["x_final"])
    warm_again, _ = run(cache, [*args, "--out", str(tmp_path / "d.npz")], tmp_path)
    assert not warm_again["casadi"]
    assert_same(arrays(tmp_path / "d.npz"), c)


def test_model_options_are_part_of_the_key(warm, tmp_path):
    """Another option is another record, though the kernel is the same (b_hat(0) is the kernel's input)."""
    _, cache_src, cold = warm
    import shutil

    cache = tmp_path / "cache"
    shutil.copytree(cache_src, cache)
    args = [*BATCH, "--b-hat0", "0.5", "0.1"]
    report, err = run(cache, [*args, "--out", str(tmp_path / "b.npz")], tmp_path)
    assert report["casadi"] and err == ""
    res = _symbolic(cold["x0"], 0.05, paper_closed_loop(b_hat0=[0.5, 0.1]))
    got = arrays(tmp_path / "b.npz")
    np.testing.assert_array_equal(got["x_final"], res.x_final)
    assert not np.array_equal(res.x_final, cold["x_final"])
    report, err = run(cache, [*args, "--out", str(tmp_path / "b2.npz")], tmp_path)
    assert not report["casadi"] and err == ""
    assert_same(arrays(tmp_path / "b2.npz"), got)


def test_the_parser_says_what_the_registries_say(tmp_path):
    """The names the parser reads without CasADi (aftc_sym.core._catalog) are the registries' own: the help of
    every command is the same text in a process that never loaded the registries as in one that did."""
    from aftc_sym import CONTROLLERS, MODELS, REFERENCES, REGRESSORS
    from aftc_sym.core import _catalog

    assert list(CONTROLLERS) == list(_catalog.CONTROLLER_TITLES)
    assert sorted(REGRESSORS) == sorted(_catalog.REGRESSOR_NAMES)
    assert {k: c.param_names for k, c in REFERENCES.items()} == _catalog.REFERENCE_PARAMS
    assert set(_catalog.MODEL_TITLES) <= set(MODELS)
    script = textwrap.dedent("""
        import sys
        if sys.argv[1] == "loaded":
            import aftc_sym.models._models, aftc_sym.controllers._baselines  # noqa: F401
        from codegen.cli import COMMAND_MODULES, build_parser
        parser = build_parser()
        sub = next(a for a in parser._actions if a.dest == "command")
        print("casadi" in sys.modules)
        print(parser.format_help())
        for name, p in sorted(sub.choices.items()):
            print(p.format_help())
    """)
    out = {}
    for how in ("lean", "loaded"):
        proc = subprocess.run([sys.executable, "-c", script, how], capture_output=True, text=True, cwd=tmp_path,
                              env={**_env(), "COLUMNS": "100"}, timeout=120, check=True)
        out[how] = proc.stdout
    assert out["lean"].startswith("False\n") and out["loaded"].startswith("True\n")
    assert out["lean"].partition("\n")[2] == out["loaded"].partition("\n")[2]


@pytest.mark.parametrize("model, options, controller", [
    ("hps", {}, None), ("hps", {"switch": "boundary", "rho": 0.02}, None), ("hps", {}, "smc"), ("hps", {}, "lqr"),
    ("pendulum", {}, None), ("arm2", {}, None)])
def test_the_recorded_closed_loop_reads_back_what_a_batch_reads(model, options, controller):
    """Every fact a batch takes from the closed loop, written to JSON and read back, against the closed loop."""
    from aftc_sym import ModelSpec
    from codegen._batch_inputs import memory_needed, state_box
    from codegen.simd._warm import RecordedLoop, StaleRecord

    cl = ModelSpec(model, options=options, controller=controller).build()
    rec = RecordedLoop(json.loads(json.dumps(RecordedLoop.facts_of(cl))))
    for attr in ("name", "n", "nx", "nxa", "n_params", "param_names", "state_names"):
        assert getattr(rec, attr) == getattr(cl, attr), attr
    for attr in ("p_plant", "p_model"):
        np.testing.assert_array_equal(getattr(rec, attr), getattr(cl, attr))
    np.testing.assert_array_equal(rec.initial_state(), cl.initial_state())
    np.testing.assert_array_equal(rec.initial_state(np.ones(cl.nx)), cl.initial_state(np.ones(cl.nx)))
    assert [(b.name, b.size, b.labels) for b in rec.layout.blocks] == \
        [(b.name, b.size, b.labels) for b in cl.layout.blocks]
    for group in ("x", "xc"):
        assert rec.layout.slice(group) == cl.layout.slice(group)
        assert rec.layout.labels(group) == cl.layout.labels(group)
    np.testing.assert_array_equal(state_box(rec, None), state_box(cl, None))
    assert memory_needed(rec, 1000) == memory_needed(cl, 1000)
    pl, rpl = cl.plant, rec.plant
    assert (rpl.name, rpl.horizon, rpl.dt, tuple(rpl.settle_tol)) == (pl.name, pl.horizon, pl.dt,
                                                                       tuple(pl.settle_tol))
    ctl, rctl = cl.controller, rec.controller
    assert (rctl.kind, rctl.switch, rctl.rho, rctl.describe()) == (ctl.kind, getattr(ctl, "switch", None),
                                                                  getattr(ctl, "rho", None), ctl.describe())
    assert rctl.state_blocks() == ctl.state_blocks()
    try:
        layout = ctl.gain_layout()
    except NotImplementedError:
        with pytest.raises(NotImplementedError):
            rctl.gain_layout()
    else:
        assert rctl.gain_layout() == layout and rctl.gain_labels() == ctl.gain_labels()
        assert rctl.n_gains == ctl.n_gains
        np.testing.assert_array_equal(rctl.gain_vector(), ctl.gain_vector())
        assert rctl.gains().keys() == ctl.gains().keys()
        for k, v in ctl.gains().items():
            np.testing.assert_array_equal(rctl.gains()[k], np.atleast_1d(v))
        for a, b in zip(rctl.gain_minimum_vector(), ctl.gain_minimum_vector()):
            np.testing.assert_array_equal(a, b)
    try:
        tunable = ctl.tunable_gains()
    except NotImplementedError:
        with pytest.raises(NotImplementedError):
            rctl.tunable_gains()
    else:
        assert rctl.tunable_gains() == tunable
    assert json.dumps(rec.spec.to_json(), sort_keys=True) == json.dumps(cl.spec.to_json(), sort_keys=True)
    # the plant's bounds refuse the same values, with the same message
    for name in cl.param_names:
        for bad in (-1e9, 0.0, 1e300):
            try:
                pl.check_values(name, bad)
                want = None
            except ValueError as exc:
                want = str(exc)
            try:
                rpl.check_values(name, bad)
                got = None
            except ValueError as exc:
                got = str(exc)
            assert got == want, (name, bad)
    # and a record cut short is refused, not half read
    broken = RecordedLoop.facts_of(cl)
    del broken["plant"]["box"]
    with pytest.raises(StaleRecord, match="do not read"):
        RecordedLoop(broken)


def test_the_key_covers_options_precision_build_and_the_files_beside_a_model_file(tmp_path):
    import os

    from codegen.simd._warm import loop_key

    build = {"portable": False, "cc": None, "cpu": "x"}
    base = loop_key({"model": "hps", "ctl_eta": None}, precision="double", build=build)
    assert base == loop_key({"model": "hps", "ctl_eta": None}, precision="double", build=build)
    others = [loop_key({"model": "hps", "ctl_eta": [14.0]}, precision="double", build=build),
              loop_key({"model": "pendulum", "ctl_eta": None}, precision="double", build=build),
              loop_key({"model": "hps", "ctl_eta": None}, precision="single", build=build),
              loop_key({"model": "hps", "ctl_eta": None}, precision="double", build={**build, "portable": True})]
    assert len({base, *others}) == 5
    assert loop_key({"model": "no_such_model"}, precision="double", build=build) is None
    assert loop_key({"model": str(tmp_path / "absent.py:model")}, precision="double", build=build) is None
    f, helper = tmp_path / "mine.py", tmp_path / "helper.py"
    f.write_text(MODEL_FILE.format(change=""))
    helper.write_text("GAIN = 1.0\n")
    opts = {"model": f"{f}:model"}
    k1 = loop_key(opts, precision="double", build=build)
    assert k1 is not None and k1 == loop_key(opts, precision="double", build=build)
    helper.write_text("GAIN = 2.0\n")                          # a file the model may import, changed
    st = helper.stat()
    os.utime(helper, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    k2 = loop_key(opts, precision="double", build=build)
    f.write_text(MODEL_FILE.format(change="") + "\n# edited\n")
    k3 = loop_key(opts, precision="double", build=build)
    assert len({k1, k2, k3}) == 3


def test_one_command_parser_is_the_full_parsers_command():
    """``aftc CMD`` builds CMD's parser alone (COMMANDS): the same help and the same parse as in the full parser,
    and every command of the full parser is in COMMANDS under the module that registers it."""
    from codegen.cli import COMMANDS, build_parser

    full = build_parser()
    sub = next(a for a in full._actions if a.dest == "command")
    assert sorted(sub.choices) == sorted(COMMANDS), "add the command to codegen.cli.COMMANDS"
    for name, module in COMMANDS.items():
        alone = build_parser(name)
        one = next(a for a in alone._actions if a.dest == "command")
        assert list(one.choices) == [n for n, m in COMMANDS.items() if m == module]
        assert one.choices[name].format_help() == sub.choices[name].format_help()
    argv = ["batch", "--n", "5", "--out", "x.npz", "--eta", "14", "--switch", "boundary"]
    assert vars(build_parser("batch").parse_args(argv)) == vars(full.parse_args(argv))
