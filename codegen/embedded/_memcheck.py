"""Memory safety of the generated C and its harnesses: sanitizers, valgrind, cppcheck and a fuzzer.

For one model folder (``generated/<m>/``):

* **sanitizers** -- ``check_batch.c`` (CasADi's batch entry, the SIMD kernel
  and the firmware controller in the sampled-data loop, over the model's
  example and edge initial states) and the host firmware loop (``main_host``:
  the model's closed loop, and a replay of edge measurements -- NaN, +-inf,
  1e308, subnormals, huge times) built with
  ``-fsanitize=address,undefined -fno-sanitize-recover=all``;
* **valgrind** -- the same two programs built without sanitizers, under
  ``valgrind --error-exitcode=1 --leak-check=full``;
* **cppcheck** -- the hand-written C (the mains, the start-up code, the
  drivers) and the templates' C as instantiated for the model;
* **fuzzing** -- ``fuzz_controller.c`` under libFuzzer (clang) with
  AddressSanitizer and UndefinedBehaviorSanitizer, for a fixed time budget,
  in double and single precision; the executions and the coverage reached
  are reported.

Each part reports ``ok`` or what failed, with the tool's output; a tool that
is not installed is reported as skipped, never as passed.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from ._toolchain import HERE, model_defines

__all__ = ["MemcheckReport", "memcheck", "edge_samples", "SANITIZE", "EDGE_SAMPLES"]

SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")
_BASE = ("-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-pedantic", "-Werror")
#: measured samples replayed into the firmware controller, as (t, every x1, every x2): the edges of the
#: double range and beyond (:func:`edge_samples` writes them in a model's row layout)
EDGE_SAMPLES = ["0,0,0", "0.001,nan,0", "0.002,0,nan", "0.003,inf,1", "0.004,-inf,1", "nan,1,1", "inf,1,1",
                "0.005,1e308,-1e308", "0.006,1e150,1e150", "0.007,4.9e-324,-4.9e-324", "0.008,1e-300,1e-300",
                "1e300,0.5,0.5", "0.009,-2,1", "0.010,0.5,-0.25"]


def replay_columns(cl) -> tuple:
    """``(n1, n2, nr)``: the sizes of x1, x2 and the reference input of the model's controller step.

    A replay row is ``t`` and these, ``1 + n1 + n2 + nr`` numbers (``1 + 2n`` for regulation).

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> replay_columns(load_model("arm2"))
    (2, 2, 0)
    """
    f = cl.controller_step_function()
    nr = f.size1_in("r") if "r" in f.name_in() else 0
    return cl.layout.size_of("x1"), cl.layout.size_of("x2"), nr


def edge_samples(cl, samples=EDGE_SAMPLES) -> list:
    """The rows of ``samples`` (``t, a, b`` each) in the model's replay layout: ``t``, ``a`` on every x1
    entry, ``b`` on every x2 entry, and the reference (if the step takes one) at 0.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> edge_samples(load_model("arm2"), ["0.001,nan,0"])
    ['0.001,nan,nan,0,0']
    """
    n1, n2, nr = replay_columns(cl)
    rows = []
    for line in samples:
        t, a, b = line.split(",")
        rows.append(",".join([t] + [a] * n1 + [b] * n2 + ["0"] * nr))
    return rows


def _must_refuse(rows) -> int:
    """Rows with a non-finite number: every controller must refuse them (a range check may refuse more)."""
    import math

    return sum(1 for r in rows if not all(math.isfinite(float(v)) for v in r.split(",")))


@dataclass
class MemcheckReport:
    """What :func:`memcheck` ran and found; ``failures`` empty means every check that ran passed."""

    model: str
    results: dict = field(default_factory=dict)    # check -> {"status": ok|FAIL|skipped|n/a, ...}
    failures: list = field(default_factory=list)

    def add(self, name: str, status: str, **info):
        self.results[name] = {"status": status, **info}
        if status == "FAIL":
            self.failures.append(f"{name}: {info.get('detail', '')}".strip())

    def format(self) -> str:
        lines = [f"{self.model}: memory checks"]
        for name, r in self.results.items():
            extra = "; ".join(f"{k} {v}" for k, v in r.items() if k not in ("status", "detail", "output"))
            lines.append(f"  {name:<34} {r['status']:<8} {extra}")
            if r["status"] == "FAIL" and r.get("detail"):
                lines += ["      " + ln for ln in str(r["detail"]).splitlines()[-15:]]
        lines.append("all checks passed" if not self.failures else f"FAILED: {len(self.failures)} check(s)")
        return "\n".join(lines)

    def summary(self) -> dict:
        return {k: {kk: vv for kk, vv in v.items() if kk != "output"} for k, v in self.results.items()}


def _run(cmd, *, timeout=600, stdin=None, env=None):
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, input=stdin,
                          env=env, check=False)


def _sources(folder: Path, m: str, *, precision="double"):
    step = f"{m}_step_f32.c" if precision == "float" else f"{m}_step.c"
    return {"sim": folder / f"{m}_sim.c", "simd": folder / f"{m}_simd.c", "loop": folder / f"{m}_loop.c",
            "plant": folder / f"{m}_plant.c", "wrapper": folder / f"{m}_controller.c", "step": folder / step}


def _build(cc, out: Path, main: Path, src: dict, keys, flags, m, precision="double", native_simd=False):
    """Build ``main`` with the sources ``keys``; with ``native_simd`` the SIMD kernel is compiled apart with
    the flags it ships with (``-O3 -march=native -ffast-math``, sanitizers added): fast-math belongs to the
    kernel alone, whose callers check finiteness on the bits."""
    from ..simd._kernel import NATIVE_FLAGS

    defs = model_defines(m, precision)
    inc = f"-I{src['wrapper'].parent}"
    objs = []
    if native_simd:
        obj = out.with_suffix(".simd.o")
        native = [f for f in NATIVE_FLAGS if f != "-fopenmp"] + ["-g", *[f for f in flags if f.startswith("-f")]]
        cmd = [cc, *native, inc, "-c", str(src["simd"]), "-o", str(obj)]
        proc = _run(cmd)
        if proc.returncode != 0:
            return f"build failed: {' '.join(map(str, cmd))}\n{proc.stderr[-3000:]}"
        objs.append(str(obj))
        keys = [k for k in keys if k != "simd"]
    cmd = [cc, *flags, *defs, inc, str(main), *[str(src[k]) for k in keys], *objs, "-lm", "-o", str(out)]
    proc = _run(cmd)
    if proc.returncode != 0:
        return f"build failed: {' '.join(map(str, cmd))}\n{proc.stderr[-3000:]}"
    return None


def memcheck(cl, folder, build_dir, *, fuzz_seconds: float = 20.0, valgrind: bool = True, fuzz: bool = True,
             cppcheck: bool = True, sanitizers: bool = True, replay_rows=None,
             replay_only: bool = False) -> MemcheckReport:
    """Run the memory checks on a model folder; see the module docstring.

    The replay feeds ``replay_rows`` (default :func:`edge_samples` of the model) to the controller; it
    fails when the program fails (a row of the wrong length stops it), when it does not replay every
    row, or when it refuses fewer rows than hold a non-finite number. ``replay_only`` runs the
    sanitizers and valgrind on the replay program alone.
    """
    from .._generation import check_folder

    m = cl.name
    folder, build_dir = Path(folder).resolve(), Path(build_dir)
    check_folder(folder)              # every file as its manifest says, before anything is built from it
    build_dir.mkdir(parents=True, exist_ok=True)
    rep = MemcheckReport(model=m)
    cc = shutil.which("gcc") or shutil.which("cc")
    src = _sources(folder, m)
    rows = edge_samples(cl) if replay_rows is None else list(replay_rows)
    replay = "".join(ln + "\n" for ln in rows)
    programs = (("check_batch", HERE / "check_batch.c", ("sim", "simd", "loop", "plant", "wrapper", "step"), []),
                ("check_batch, SIMD kernel at its native flags", HERE / "check_batch.c",
                 ("sim", "simd", "loop", "plant", "wrapper", "step"), ["native"]),
                ("main_host (closed loop, 2 s)", HERE / "main_host.c", ("loop", "plant", "wrapper", "step"),
                 ["2", "0.001"]),
                ("main_host (replay of edge samples)", HERE / "main_host.c", ("loop", "plant", "wrapper", "step"),
                 ["--replay", "0.001"]))
    if replay_only:
        programs = programs[-1:]
    # the implicit law exists only in discrete time: no simulator or SIMD kernel to exercise in check_batch
    missing = [nm for nm, _, keys, _ in programs if not all(src[k].is_file() for k in keys)]
    for nm in missing:
        rep.add(f"sanitizers: {nm}", "n/a", detail="the model has no continuous-time code (implicit switch)")
    programs = tuple(p for p in programs if p[0] not in missing)

    if sanitizers:
        for name, main, keys, args in programs:
            native = args == ["native"]
            args = [] if native else args
            exe = build_dir / f"{m}_{main.stem}{'_native' if native else ''}_asan"
            err = _build(cc, exe, main, src, keys, _BASE + SANITIZE, m, native_simd=native)
            if err:
                rep.add(f"sanitizers: {name}", "FAIL", detail=err)
                continue
            t0 = time.perf_counter()
            proc = _run([exe, *args], stdin=replay if "--replay" in args else None)
            out = proc.stdout + proc.stderr
            bad = proc.returncode != 0 or "runtime error" in out or "ERROR: AddressSanitizer" in out
            extra, why = {}, ""
            if "--replay" in args:
                refused = out.count("# refused")
                ended = re.findall(r"# end (\d+) samples", out)
                want = _must_refuse(rows)
                extra = {"rows": len(rows), "refused": refused}
                if not bad and (not ended or int(ended[-1]) != len(rows)):
                    bad, why = True, f"the replay took {ended[-1] if ended else 'no'} of the {len(rows)} rows\n"
                elif not bad and refused < want:
                    bad, why = True, f"the controller refused {refused} rows, but {want} hold a non-finite value\n"
            rep.add(f"sanitizers: {name}", "FAIL" if bad else "ok", seconds=round(time.perf_counter() - t0, 2),
                    **extra, detail=(why + out[-3000:]) if bad else "", output=out[-2000:])

    if valgrind:
        vg = shutil.which("valgrind")
        if vg is None:
            rep.add("valgrind", "skipped", detail="valgrind not installed")
        else:
            for name, main, keys, args in programs:
                if args == ["native"]:
                    continue
                exe = build_dir / f"{m}_{main.stem}_plain"
                err = _build(cc, exe, main, src, keys, _BASE, m)
                if err:
                    rep.add(f"valgrind: {name}", "FAIL", detail=err)
                    continue
                t0 = time.perf_counter()
                proc = _run([vg, "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=definite",
                             "-q", exe, *args], stdin=replay if "--replay" in args else None, timeout=1200)
                errs = re.findall(r"ERROR SUMMARY: (\d+) errors", proc.stderr)
                bad = proc.returncode != 0
                rep.add(f"valgrind: {name}", "FAIL" if bad else "ok", seconds=round(time.perf_counter() - t0, 2),
                        errors=int(errs[-1]) if errs else (1 if bad else 0),
                        detail=proc.stderr[-3000:] if bad else "")

    if cppcheck:
        cp = shutil.which("cppcheck")
        if cp is None:
            rep.add("cppcheck", "skipped", detail="cppcheck not installed")
        else:
            files = [HERE / f for f in ("main_host.c", "main_m4.c", "startup_m4.c", "check_batch.c",
                                        "fuzz_controller.c")] + [src["wrapper"], src["loop"]]
            proc = _run([cp, "--enable=warning,style,performance,portability", "--std=c99", "--error-exitcode=1",
                         "--inline-suppr", "--quiet", "--suppress=missingIncludeSystem", f"-I{folder}",
                         f"-DAFTC_MODEL={m}", f"-DAFTC_MODEL_UPPER={m.upper()}", f'-DAFTC_LOOP_HEADER="{m}_loop.h"',
                         *map(str, files)])
            findings = [ln for ln in proc.stderr.splitlines() if re.search(r"\]: \(|: (error|warning|style|"
                                                                             r"performance|portability)", ln)]
            bad = proc.returncode != 0 or bool(findings)
            rep.add("cppcheck (hand-written C and the instantiated templates)", "FAIL" if bad else "ok",
                    files=len(files), findings=len(findings), detail=proc.stderr[-3000:] if bad else "")

    if fuzz:
        clang = shutil.which("clang")
        if clang is None:
            rep.add("fuzzing", "skipped", detail="clang not installed")
        else:
            for precision in ("double", "float"):
                srcp = _sources(folder, m, precision=precision)
                exe = build_dir / f"{m}_fuzz_{precision}"
                # a tracking model's step also takes the reference r (NR values) of every sample
                nr = re.search(rf"#define {m.upper()}_NR (\d+)", (folder / f"{m}_config.h").read_text())
                flags = ("-std=c99", "-g", "-O1", "-fsanitize=fuzzer,address,undefined",
                         "-fno-sanitize-recover=all", f"-DAFTC_NR={int(nr.group(1)) if nr else 0}",
                         f"-DAFTC_MODEL_UPPER={m.upper()}")
                err = _build(clang, exe, HERE / "fuzz_controller.c", srcp, ("wrapper", "step"), flags, m, precision)
                if err:
                    if "fuzzer" in err and ("cannot find" in err or "unsupported" in err or "not found" in err):
                        rep.add(f"fuzzing ({precision})", "skipped", detail="clang has no libFuzzer here")
                    else:
                        rep.add(f"fuzzing ({precision})", "FAIL", detail=err)
                    continue
                corpus = build_dir / f"corpus_{precision}"
                corpus.mkdir(exist_ok=True)
                # The harness and the wrapper allocate nothing (no heap), so libFuzzer's memory limit
                # guards only its own and ASan's bookkeeping: about 0.3 GB in a run of its own, but
                # runs inside the test suite were seen at 2.3 GB within their first second, over the
                # 2 GB default. 6 GB keeps a bound without failing the contract on that.
                proc = _run([exe, f"-max_total_time={int(fuzz_seconds)}", "-print_final_stats=1",
                             "-timeout=10", "-rss_limit_mb=6144", f"-artifact_prefix={build_dir}/", str(corpus)],
                            timeout=fuzz_seconds + 300)
                out = proc.stderr
                execs = re.findall(r"stat::number_of_executed_units:\s*(\d+)", out)
                cov = re.findall(r"\bcov: (\d+) ft: (\d+)", out)
                bad = proc.returncode != 0
                rep.add(f"fuzzing ({precision})", "FAIL" if bad else "ok", seconds=int(fuzz_seconds),
                        executions=int(execs[-1]) if execs else 0,
                        coverage_edges=int(cov[-1][0]) if cov else 0, features=int(cov[-1][1]) if cov else 0,
                        corpus=len(list(corpus.iterdir())), detail=out[-3000:] if bad else "")
    return rep
