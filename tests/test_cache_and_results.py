"""The build cache under concurrent builders, broken entries and hostile folders; results written whole or not at all.

Each test sets up the failure it guards against for real: builders started at
once on a cold cache, a library truncated in the cache, a group-writable cache
folder, a write killed with SIGKILL, an interrupt during the writing of a
result folder.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import multiprocessing as mp
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from aftc_sym import paper_closed_loop
from aftc_sym.core._files import atomic_write
from codegen import compile_shared, generate
from codegen._cache import UntrustedCache, cache_root
from codegen.cli import main

REPO = Path(__file__).resolve().parents[1]

# k_value returns 1 + 2 + ... + 20 = 210 (summed by the C code): a library that loads but computes something
# else, or lacks the symbol, is caught.
_SOURCE = "".join(f"double k_f{i}(double x) {{ return x + {i}.0; }}\n" for i in range(1, 21)) + \
    "double k_value(void) { double s = 0; " + "".join(f"s = k_f{i}(s); " for i in range(1, 21)) + "return s; }\n"

# A compiler that behaves as one does under load, each builder at its own pace: the assembler opens
# (truncates) its output file early and writes it late, and the link starts a while after. Builders that
# share an object file then link one that another builder has just truncated.
_SLOW_CC = """#!/bin/sh
out=""
prev=""
for a in "$@"; do
  if [ "$prev" = "-o" ]; then out="$a"; fi
  prev="$a"
done
case " $* " in
  *" -c "*) sleep "$SLOW_CC_DELAY"; : > "$out"; sleep 0.5 ;;
  *" -shared "*) sleep 0.5 ;;
esac
exec gcc "$@"
"""


def _build_and_call(src, cc, cache, barrier, results, delay):
    os.environ["SLOW_CC_DELAY"] = str(delay)      # builder i truncates the object 0.8 i s after the start
    barrier.wait()
    try:
        lib = compile_shared([src], name="k", flags=("-O2", "-ffast-math"), cc=cc, cache_dir=cache)
        fn = getattr(ctypes.CDLL(str(lib.path)), "k_value")
        fn.restype = ctypes.c_double
        results.put(fn())
    except Exception as exc:  # reported to the test, which names it
        results.put(f"{type(exc).__name__}: {exc}")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_concurrent_builders_on_a_cold_cache_wait_for_one_build(tmp_path):
    src = tmp_path / "k.c"
    src.write_text(_SOURCE)
    cc = tmp_path / "slowcc"
    cc.write_text(_SLOW_CC)
    cc.chmod(0o755)
    ctx = mp.get_context("fork")
    for rnd in range(3):
        cache = tmp_path / f"cache{rnd}"
        barrier, results = ctx.Barrier(4), ctx.Queue()
        procs = [ctx.Process(target=_build_and_call, args=(src, str(cc), cache, barrier, results, 0.8 * i))
                 for i in range(4)]
        for p in procs:
            p.start()
        got = [results.get(timeout=300) for _ in procs]
        for p in procs:
            p.join()
        assert got == [210.0] * 4, (rnd, got)
        # one entry, whole; no private build folder left behind
        assert sorted(p.name for p in cache.iterdir() if not p.name.startswith(".locks")) == \
            [next(cache.glob("k-*")).name]
        assert sorted(p.name for p in next(cache.glob("k-*")).iterdir()) == ["build.json", "libk.so"]


@pytest.mark.parametrize("damage", ["truncated", "empty library", "other library"])
def test_a_broken_cache_entry_is_rebuilt_and_said_once(damage, tmp_path, capfd):
    src = tmp_path / "k.c"
    src.write_text(_SOURCE)
    cache = tmp_path / "cache"
    # a library lacking a symbol is broken only for a caller that names it; the others need no names
    exports = {"exports": ["k_value"]} if damage == "other library" else {}
    lib = compile_shared([src], name="k", cache_dir=cache, **exports)
    good = lib.path.read_bytes()
    if damage == "truncated":
        lib.path.write_bytes(good[: len(good) // 3])
    else:
        other = tmp_path / "o.c"
        other.write_text("" if damage == "empty library" else "int k_other(void) { return 1; }\n")
        subprocess.run(["gcc", "-shared", "-fPIC", str(other), "-o", str(lib.path)], check=True)
    capfd.readouterr()
    again = compile_shared([src], name="k", cache_dir=cache, **exports)
    assert again.path == lib.path and not again.cached
    fn = ctypes.CDLL(str(again.path)).k_value
    fn.restype = ctypes.c_double
    assert fn() == 210.0
    third = compile_shared([src], name="k", cache_dir=cache, **exports)
    assert third.cached
    err = capfd.readouterr().err
    assert err.count("rebuilding it") == 1 and str(lib.path) in err, err


def test_an_empty_xdg_cache_home_means_unset(monkeypatch, tmp_path):
    monkeypatch.delenv("AFTC_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    assert cache_root() == tmp_path / ".cache" / "aftc"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")     # the XDG rule: a relative path is ignored
    assert cache_root() == tmp_path / ".cache" / "aftc"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path / "xdg" / "aftc"


def test_the_cache_is_private_and_a_writable_one_is_refused(tmp_path):
    src = tmp_path / "k.c"
    src.write_text(_SOURCE)
    cache = tmp_path / "new" / "cache"
    lib = compile_shared([src], name="k", cache_dir=cache, exports=["k_value"])
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700
    os.chmod(cache, 0o777)                                   # anyone could plant a library here now
    with pytest.raises(UntrustedCache, match="writable by others"):
        compile_shared([src], name="k", cache_dir=cache, exports=["k_value"])
    os.chmod(cache, 0o700)
    os.chmod(lib.path.parent, 0o775)                         # the entry's own folder, group-writable
    with pytest.raises(UntrustedCache, match="writable by others"):
        compile_shared([src], name="k", cache_dir=cache, exports=["k_value"])
    os.chmod(lib.path.parent, 0o700)
    assert compile_shared([src], name="k", cache_dir=cache, exports=["k_value"]).cached
    if os.getuid() == 0:                                     # only root can give a folder away
        os.chown(cache, 4242, -1)
        with pytest.raises(UntrustedCache, match="owned by user id 4242"):
            compile_shared([src], name="k", cache_dir=cache, exports=["k_value"])


# -- whole results ------------------------------------------------------------------------------

def _snapshot(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_an_interrupted_codegen_over_a_folder_leaves_the_old_folder_whole(tmp_path, monkeypatch):
    import codegen._generation as gen

    generate(paper_closed_loop(eta=14), tmp_path)            # the old folder: another model, the same name
    folder = tmp_path / "hps_aftc"
    before = _snapshot(folder)
    calls = []
    real = gen.atomic_write

    def full_disk(path, data):
        calls.append(path)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(gen, "atomic_write", full_disk)
    with pytest.raises(OSError):
        generate(paper_closed_loop(), tmp_path)
    assert _snapshot(folder) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hps_aftc"]       # no new folder left beside it
    monkeypatch.setattr(gen, "atomic_write", real)
    man = generate(paper_closed_loop(), tmp_path)                           # and a whole run swaps it in
    assert json.loads((folder / "MANIFEST.json").read_text())["hash"] == man["hash"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hps_aftc"]
    for name, info in man["files"].items():                                 # every file listed with its hash
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == info["sha256"]
    assert set(man["files"]) | {"MANIFEST.json"} == set(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def edited_folder(tmp_path_factory):
    """A copy of the committed paper folder whose step has one comment more (it compiles as before)."""
    root = tmp_path_factory.mktemp("gen")
    shutil.copytree(REPO / "generated" / "hps_aftc", root / "hps_aftc")
    step = root / "hps_aftc" / "hps_aftc_step.c"
    step.write_text(step.read_text() + "/* edited */\n")
    return root


@pytest.mark.parametrize("command", [["verify", "--no-cvodes", "--points", "2", "--simd-trajectories", "0"],
                                     ["embedded", "--host-only", "--model", "hps"],
                                     ["memcheck", "--model", "hps", "--fuzz-seconds", "0", "--no-valgrind",
                                      "--no-cppcheck", "--no-sanitizers"]],
                         ids=["verify", "embedded", "memcheck"])
def test_a_folder_whose_files_do_not_match_its_manifest_is_refused(command, edited_folder, tmp_path, capsys):
    report = ["--report", str(tmp_path / "r.json")] if command[0] != "verify" else []
    assert main([*command, "--generated", str(edited_folder), *report]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "hps_aftc_step.c does not match its hash" in err, err


def test_a_half_written_fresh_folder_is_an_error_not_a_fresh_generation(tmp_path, capsys):
    (tmp_path / "hps_aftc").mkdir()
    shutil.copy(REPO / "generated" / "hps_aftc" / "hps_aftc_step.c", tmp_path / "hps_aftc")
    assert main(["verify", "--no-cvodes", "--points", "2", "--simd-trajectories", "0", "--generated",
                 str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "holds no MANIFEST.json" in err and len(err.splitlines()) == 1, err


def test_an_interrupted_compare_leaves_the_earlier_result_whole(tmp_path, monkeypatch):
    import aftc_sym.studies._compare as cmp

    out = tmp_path / "cmp"
    args = ["compare", "--controllers", "aftc,smc", "--t-final", "0.2", "--dt", "1e-3", "--out", str(out), "--quiet"]
    assert main(args) == 0
    before = _snapshot(out)

    def interrupted(*a, **k):
        raise KeyboardInterrupt           # Ctrl-C while the figures are drawn, after the JSON was written

    monkeypatch.setattr(cmp, "_figures", interrupted)
    assert main([*args[:-3], "--t-final", "0.3", "--out", str(out), "--quiet"]) == 130
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp"]


def test_a_result_folder_is_one_result_and_a_foreign_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "mc"
    base = ["montecarlo", "--controllers", "aftc", "--n", "16", "--t-final", "0.05", "--no-progress", "--quiet",
            "--out", str(out)]
    assert main(base) == 0
    assert {"settle_map.png", "montecarlo.json"} <= set(p.name for p in out.iterdir())
    assert main([*base, "--no-figures"]) == 0             # the figures of the first run do not survive beside it
    assert sorted(p.name for p in out.iterdir()) == ["montecarlo.json", "trajectories.npz"]
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert main([*base, "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "notes.txt" in err and "--out" in err
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("command", [["sampling", "--ts", "1e-3", "--t-final", "0.1"], ["drift", "--hours", "0.01"],
                                     ["reproduce", "--no-lyapunov"], ["compare", "--t-final", "0.1"]])
def test_a_refused_run_leaves_no_empty_folder(command, tmp_path, capsys):
    out = tmp_path / "new" / "out"
    assert main([*command, "--eta", "-1", "--out", str(out)]) == 2
    assert "eta" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["batch", "--n", "4", "--t-final", "0.01", "--out", "{dir}.npz"],
                                     ["simulate", "--t-final", "0.01", "--out", "{dir}.csv"],
                                     ["montecarlo", "--controllers", "aftc", "--n", "16", "--out", "{file}"]],
                         ids=["batch", "simulate", "montecarlo"])
def test_out_of_the_wrong_kind_is_refused_before_any_computation(command, tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    monkeypatch.setenv("AFTC_CACHE_DIR", str(cache))        # nothing may be built: the cache stays absent
    (tmp_path / "d.npz").mkdir()
    (tmp_path / "d.csv").mkdir()
    (tmp_path / "f").write_text("a file")
    argv = [a.format(dir=tmp_path / "d", file=tmp_path / "f") for a in command]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("existing folder" in err or "existing file" in err), err
    assert not cache.exists()


# -- temporaries --------------------------------------------------------------------------------

_KILLED_WRITE = textwrap.dedent("""
    import os, signal, sys
    from aftc_sym.core._files import atomic_write
    def write(fh):
        fh.write(b"x" * 1_000_000)
        fh.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    atomic_write(sys.argv[1], write)
""")


def test_a_write_killed_with_sigkill_leaves_nothing_after_the_next_write(tmp_path):
    target = tmp_path / "run.npz"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", _KILLED_WRITE, str(target)], env=env)
    assert proc.returncode == -signal.SIGKILL
    left = list(tmp_path.iterdir())
    assert len(left) == 1 and left[0].stat().st_size == 1_000_000       # a full-size temporary, no target
    subprocess.run([sys.executable, "-c", "import sys; from aftc_sym.core._files import atomic_write; "
                    "atomic_write(sys.argv[1], b'done')", str(target)], env=env, check=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]
    assert target.read_bytes() == b"done"


_KILLED_FOLDER = textwrap.dedent("""
    import os, signal, sys
    from aftc_sym.core._files import result_folder
    with result_folder(sys.argv[1], files=["*.json"]) as tmp:
        (tmp / "a.json").write_text("{}")
        os.kill(os.getpid(), signal.SIGKILL)
""")


def test_a_result_folder_killed_with_sigkill_is_swept_at_the_next_write(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    target = tmp_path / "res"
    assert subprocess.run([sys.executable, "-c", _KILLED_FOLDER, str(target)], env=env).returncode == -signal.SIGKILL
    (left,) = tmp_path.iterdir()
    assert left.name.startswith(".aftc-") and (left / "a.json").exists()
    subprocess.run([sys.executable, "-c", "import sys; from aftc_sym.core._files import result_folder\n"
                    "with result_folder(sys.argv[1], files=['*.json']) as t: (t / 'b.json').write_text('1')",
                    str(target)], env=env, check=True)
    assert [p.name for p in tmp_path.iterdir()] == ["res"] and [p.name for p in target.iterdir()] == ["b.json"]


def test_a_temporary_of_a_live_writer_is_not_swept(tmp_path):
    from aftc_sym.core._files import _temp_name, sweep_stale

    live = tmp_path / _temp_name("run.npz")                  # this process's own: alive
    live.write_bytes(b"half")
    os.utime(live, (0, 0))
    assert sweep_stale(tmp_path, "run.npz") == [] and live.exists()


def test_temporary_names_do_not_make_a_long_name_fail(tmp_path):
    name = "r" * 250 + ".npz"                                # 254 bytes: the file system allows 255
    atomic_write(tmp_path / name, b"long")
    assert (tmp_path / name).read_bytes() == b"long"
    folder = tmp_path / ("f" * 255)
    from aftc_sym.core._files import result_folder

    with result_folder(folder, files=["*.json"]) as tmp:
        atomic_write(tmp / "a.json", b"{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, folder.name])
