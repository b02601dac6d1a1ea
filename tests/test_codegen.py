"""Code generation: the C compiles cleanly, exports only prefixed symbols, is deterministic and checkable."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import aftc_sym
from aftc_sym import controller_step_function, paper_closed_loop
from codegen import check_generated, generate, model_hash
from codegen.casadi_c._c_rewrite import rewrite_third_powers
from codegen.casadi_c._hoist import split_invariant

REPO = Path(__file__).resolve().parents[1]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
SOURCES = ("hps_aftc_step.c", "hps_aftc_step_f32.c", "hps_aftc_sim.c")


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    manifest = generate(paper_closed_loop(), out)
    return out / "hps_aftc", manifest


@pytest.fixture(scope="module")
def objects(gen, tmp_path_factory):
    folder, _ = gen
    if CC is None:
        pytest.skip("no C compiler on PATH")
    objdir = tmp_path_factory.mktemp("obj")
    objs = {}
    for src in SOURCES:
        obj = objdir / src.replace(".c", ".o")
        proc = subprocess.run([CC, *STRICT, "-O1", "-fopenmp", "-c", str(folder / src), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        objs[src] = obj
    return objs


def _nm(obj, *flags):
    out = subprocess.run(["nm", *flags, str(obj)], capture_output=True, text=True, check=True).stdout
    return [line.split()[-1] for line in out.splitlines() if line.strip()]


@needs_cc
@pytest.mark.parametrize("openmp", [True, False])
def test_generated_c_compiles_warning_free(gen, tmp_path, openmp):
    folder, _ = gen
    for src in SOURCES:
        proc = subprocess.run([CC, *STRICT, "-O2", *(["-fopenmp"] if openmp else []), "-c", str(folder / src),
                               "-o", str(tmp_path / "x.o")], capture_output=True, text=True)
        assert proc.returncode == 0, f"{src}:\n{proc.stderr}"
        assert proc.stderr == ""


@needs_cc
def test_every_exported_symbol_carries_the_model_prefix(objects):
    for src, obj in objects.items():
        exported = _nm(obj, "-g", "--defined-only")
        assert exported, src
        bad = [s for s in exported if not s.startswith("hps_aftc")]
        assert bad == [], f"{src} exports unprefixed symbols {bad}"
    # the float variant's symbols differ from the double ones
    assert set(_nm(objects["hps_aftc_step.c"], "-g", "--defined-only")).isdisjoint(
        _nm(objects["hps_aftc_step_f32.c"], "-g", "--defined-only"))
    assert "hps_aftc_step_f32" in _nm(objects["hps_aftc_step_f32.c"], "-g", "--defined-only")


@needs_cc
def test_generated_objects_use_no_heap(objects):
    for src, obj in objects.items():
        undefined = set(_nm(obj, "-u"))
        assert undefined.isdisjoint({"malloc", "calloc", "realloc", "free"}), (src, undefined)


@needs_cc
def test_saturated_model_has_its_own_prefix(tmp_path):
    cl = paper_closed_loop(u_min=-30.0, u_max=30.0)
    man = generate(cl, tmp_path)
    assert man["model"] == "hps_aftc_sat" and (tmp_path / "hps_aftc_sat" / "hps_aftc_sat_step.c").is_file()
    obj = tmp_path / "s.o"
    subprocess.run([CC, *STRICT, "-c", str(tmp_path / "hps_aftc_sat" / "hps_aftc_sat_step.c"), "-o", str(obj)],
                   check=True)
    assert all(s.startswith("hps_aftc_sat_") or s == "hps_aftc_sat_step" for s in _nm(obj, "-g", "--defined-only"))


@needs_cc
def test_double_and_float_headers_coexist(gen, tmp_path):
    # Both headers in one file: each declares its own real type, whatever the include order.
    folder, _ = gen
    src = tmp_path / "both.c"
    src.write_text(
        '#include "hps_aftc_step_f32.h"\n#include "hps_aftc_step.h"\n#include "hps_aftc_step_f32.h"\n'
        "int main(void) {\n"
        "  double xd[2] = {-2, 1}; float xf[2] = {-2, 1};\n"
        "  const double* ad[6]; const float* af[6]; double* rd[3]; float* rf[3];\n"
        "  (void)ad; (void)af; (void)rd; (void)rf; (void)xd; (void)xf;\n"
        "  return (int)(hps_aftc_step_n_in() + hps_aftc_step_f32_n_in()) - 12;\n}\n")
    exe = tmp_path / "both"
    subprocess.run([CC, *STRICT, f"-I{folder}", str(src), str(folder / "hps_aftc_step.c"),
                    str(folder / "hps_aftc_step_f32.c"), "-o", str(exe), "-lm"], check=True)
    assert subprocess.run([str(exe)]).returncode == 0
    header = (folder / "hps_aftc_step_f32.h").read_text()
    assert "int hps_aftc_step_f32(const float** arg, float** res" in header


def test_every_file_starts_with_generator_and_hash(gen):
    folder, manifest = gen
    h = model_hash(paper_closed_loop())
    assert manifest["hash"] == h and len(h) == 64
    for fname in manifest["files"]:
        head = "\n".join((folder / fname).read_text().splitlines()[:4])
        assert head.startswith(f"/* {fname} -- generated by aftc {aftc_sym.__version__}")
        assert f"CasADi {ca.__version__}" in head and h in head


def test_hash_follows_the_model():
    base = model_hash(paper_closed_loop())
    assert model_hash(paper_closed_loop()) == base
    assert model_hash(paper_closed_loop(k1=6)) != base
    assert model_hash(paper_closed_loop(switch="boundary")) != base
    assert model_hash(paper_closed_loop(), chunk=50) != base


def test_manifest_describes_files_and_functions(gen):
    folder, manifest = gen
    on_disk = {p.name for p in folder.iterdir()} - {"MANIFEST.json"}
    assert set(manifest["files"]) == on_disk
    assert json.loads((folder / "MANIFEST.json").read_text()) == manifest
    # inputs/outputs as the symbolic layer defines them, independently of the generator
    cl = paper_closed_loop()
    for fname, ref in (("hps_aftc_step", controller_step_function(cl)), ("hps_aftc_rk4", cl.rk4_step_function()),
                       ("hps_aftc_out", cl.output_function())):
        info = manifest["functions"][fname]
        assert [i["name"] for i in info["inputs"]] == ref.name_in()
        assert [tuple(i["shape"]) for i in info["inputs"]] == [ref.size_in(i) for i in range(ref.n_in())]
        assert [o["name"] for o in info["outputs"]] == ref.name_out()
    assert manifest["functions"]["hps_aftc_step_f32"]["casadi_real"] == "float"
    # the state-free part of the step reads the plant's time terms and the controller's copy of h cos(w t)
    assert manifest["functions"]["hps_aftc_batch"]["time_params"] == {
        "p_plant": ["h", "w", "d_x2", "d_w1", "d_0", "d_w0"], "p_model": ["h", "w"]}
    assert manifest["layout"]["state_names"] == ["x1", "x2", "z", "b0_hat", "b1_hat"]


def test_generation_is_deterministic_across_processes(gen, tmp_path):
    folder, _ = gen
    code = ("import sys; from aftc_sym import paper_closed_loop; from codegen import generate; "
            "generate(paper_closed_loop(), sys.argv[1])")
    subprocess.run([sys.executable, "-c", code, str(tmp_path)], check=True, cwd=REPO)
    other = tmp_path / "hps_aftc"
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(p.name for p in other.iterdir())
    for name in names:
        assert (folder / name).read_bytes() == (other / name).read_bytes(), name


def test_check_detects_every_kind_of_difference(tmp_path):
    cl = paper_closed_loop()
    generate(cl, tmp_path)
    assert check_generated(cl, tmp_path) == []
    folder = tmp_path / "hps_aftc"
    sim = folder / "hps_aftc_sim.c"
    text = sim.read_text()
    sim.write_text(text.replace("a00", "a0_", 1))
    (folder / "hps_aftc_step.h").unlink()
    (folder / "stray.c").write_text("int x;\n")
    diffs = {d.path: d for d in check_generated(cl, tmp_path)}
    assert diffs["hps_aftc/hps_aftc_sim.c"].kind == "changed"
    assert "2 lines differ" in diffs["hps_aftc/hps_aftc_sim.c"].detail  # one line out, one in
    assert "-  casadi_real a0_" in diffs["hps_aftc/hps_aftc_sim.c"].detail
    assert diffs["hps_aftc/hps_aftc_step.h"].kind == "missing"
    assert diffs["hps_aftc/stray.c"].kind == "extra"
    assert len(diffs) == 3


def test_committed_generated_code_is_current():
    # What `make check-generated` runs: every committed folder equals a fresh generation of the
    # model its manifest records, and the paper's example is among them.
    from codegen import model_folders, spec_of_folder

    folders = model_folders(REPO / "generated")
    assert "hps_aftc" in [f.name for f in folders]
    for folder in folders:
        cl = spec_of_folder(folder).build()
        assert cl.name == folder.name
        diffs = check_generated(cl, REPO / "generated")
        assert diffs == [], "\n".join(map(str, diffs))


def test_registered_generator_files_join_the_folder(tmp_path):
    from codegen import GeneratedFile

    def extra(ctx):
        return [GeneratedFile(f"{ctx.name}_extra.txt", ctx.header(f"{ctx.name}_extra.txt", generator="test"),
                              "test")]

    gens = ["codegen.casadi_c._generator:casadi_generator", extra]
    man = generate(paper_closed_loop(), tmp_path, generators=gens)
    assert man["files"]["hps_aftc_extra.txt"]["generator"] == "test"
    assert check_generated(paper_closed_loop(), tmp_path, generators=gens) == []
    # without it the file is stale (the manifest changes, the file is extra)
    assert [d.kind for d in check_generated(paper_closed_loop(), tmp_path, generators=gens[:1])] == \
        ["changed", "extra"]


def test_split_of_the_rk4_step_is_exact_and_state_free():
    cl = paper_closed_loop()
    rk4 = cl.rk4_step_function()
    sp = split_invariant(rk4, varying=["xa"], pre_name="pre", core_name="core")
    assert sp.pre.name_in() == ["t", "p_plant", "p_model", "dt"]
    # the state-free part reads exactly the parameters of h cos(w t) and the disturbance of Eq. (50)
    # in the plant's truth, and those of h cos(w t) in the controller's model
    names = cl.plant.param_names
    assert sorted(names[i] for i in sp.reads["p_plant"]) == sorted(["h", "w", "d_x2", "d_w1", "d_0", "d_w0"])
    assert sorted(names[i] for i in sp.reads["p_model"]) == ["h", "w"]
    rng = np.random.default_rng(3)
    for _ in range(50):
        t, dt = rng.uniform(0, 10), rng.uniform(1e-4, 1e-2)
        xa = rng.normal(size=5) * 2
        pp = cl.plant.p_nominal * rng.uniform(0.8, 1.2, 9)
        pm = cl.plant.p_nominal * rng.uniform(0.8, 1.2, 9)
        a = np.asarray(rk4(t, xa, pp, pm, dt)).ravel()
        b = np.asarray(sp.core(t, xa, pp, pm, dt, sp.pre(t, pp, pm, dt))).ravel()
        assert np.array_equal(a, b)


@needs_cc
def test_cube_root_helper_matches_pow_including_special_values(tmp_path):
    body = "static int casadi_f0(double* y, double x) {\n  double a0, a1;\n  a0=x;\n  a1=6.6666666666666663e-01;\n" \
           "  a0=pow(a0,a1);\n  *y=a0;\n  return 0;\n}\n"
    code, count = rewrite_third_powers("#include <math.h>\n#define casadi_real double\n" + body, "t")
    assert count == 1
    src = tmp_path / "p.c"
    src.write_text(code + "int t_eval(double* y, double x) { return casadi_f0(y, x); }\n")
    lib = tmp_path / "libp.so"
    subprocess.run([CC, *STRICT, "-O2", "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"], check=True)
    f = ctypes.CDLL(str(lib)).t_eval
    f.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_double]
    y = ctypes.c_double()
    from decimal import Decimal, getcontext

    getcontext().prec = 40
    for x in np.geomspace(1e-300, 1e300, 301):
        f(ctypes.byref(y), float(x))
        exact = float((Decimal(float(x)) ** 2) ** (Decimal(1) / Decimal(3)))
        assert abs(y.value - exact) <= 1e-15 * exact, x  # a few ulp of the exact x^(2/3)
        if 1e-12 <= x <= 1e12:
            # pow with the rounded exponent 0.666...63 differs by |ln x| * 4e-17 relative
            assert y.value == pytest.approx(float(x) ** 0.6666666666666666, rel=1.5e-15), x
    with np.errstate(invalid="ignore"):
        for x in (0.0, -0.0, -1.0, -8.0, np.inf, -np.inf, np.nan):
            f(ctypes.byref(y), float(x))
            want = float(np.power(np.float64(x), 0.6666666666666666))   # pow's special values
            assert (np.isnan(y.value) and np.isnan(want)) or y.value == want, x


@needs_cc
def test_cube_root_option_changes_results_only_by_rounding(tmp_path):
    from codegen import CompiledModel

    cl = paper_closed_loop()
    man = generate(cl, tmp_path, cube_roots=True)
    assert man["hash"] != model_hash(cl) and "cube_roots" in man["options"]["passes"]
    sim_c = (tmp_path / "hps_aftc" / "hps_aftc_sim.c").read_text()
    assert "hps_aftc_sim_pow_2_3(" in sim_c and "cbrt(" in sim_c
    m = CompiledModel(tmp_path / "hps_aftc", cache_dir=tmp_path / "cache")
    rk4 = cl.rk4_step_function()
    rng = np.random.default_rng(2)
    for _ in range(20):
        xa = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(0, 2, 2)])
        t = rng.uniform(0, 10)
        want = np.asarray(rk4(t, xa, cl.plant.p_nominal, cl.plant.p_nominal, 1e-3)).ravel()
        np.testing.assert_allclose(m.rk4_step(t, xa, None, 1e-3), want, rtol=1e-14, atol=1e-15)
