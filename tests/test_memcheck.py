"""The memory checks run clean on the committed generated C, and catch what they are there to catch.

Each check is also shown to fail on a deliberately broken copy of the model
folder: an out-of-bounds write (AddressSanitizer), and a wrapper that puts a
non-finite value on the actuator (the fuzzer's contract checks).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import aftc_sym as A
from codegen.embedded._memcheck import memcheck

REPO = Path(__file__).resolve().parents[1]
GEN = REPO / "generated" / "hps_aftc"
CL = A.paper_closed_loop()
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler on PATH")


def test_the_committed_code_passes_every_check_that_can_run_here(tmp_path):
    rep = memcheck(CL, GEN, tmp_path, fuzz_seconds=3)
    ran = {k: v for k, v in rep.results.items() if v["status"] != "skipped"}
    assert rep.failures == [], rep.format()
    assert any(k.startswith("sanitizers: check_batch") for k in ran)
    assert sum(k.startswith("sanitizers") for k in ran) == 4
    for k, v in ran.items():
        if k.startswith("fuzzing"):
            assert v["executions"] > 1000 and v["coverage_edges"] > 50
        if k.startswith("sanitizers: main_host (replay"):
            assert v["refused"] == 8               # the NaN, inf and overflowing samples of EDGE_SAMPLES
        if k.startswith("cppcheck"):
            assert v["findings"] == 0


def _broken_copy(tmp_path, rehash_manifest, old: str, new: str) -> Path:
    folder = tmp_path / "hps_aftc"
    shutil.copytree(GEN, folder)
    wrapper = folder / "hps_aftc_controller.c"
    text = wrapper.read_text()
    assert text.count(old) == 1
    wrapper.write_text(text.replace(old, new))
    rehash_manifest(folder, "hps_aftc_controller.c")
    return folder


def test_the_sanitizers_catch_an_out_of_bounds_write(tmp_path, rehash_manifest):
    folder = _broken_copy(tmp_path, rehash_manifest, "    memcpy(c->u_held, c->u_new, sizeof c->u_held);",
                          "    memcpy(c->u_held, c->u_new, sizeof c->u_held);\n"
                          "    { volatile int n = HPS_AFTC_NXC + 64; ((hps_aftc_real *)c)[n * 64] = 0; }")
    rep = memcheck(CL, folder, tmp_path / "build", fuzz=False, valgrind=False, cppcheck=False)
    failed = [k for k in rep.results if rep.results[k]["status"] == "FAIL"]
    assert any(k.startswith("sanitizers") for k in failed), rep.format()
    assert any("AddressSanitizer" in rep.results[k].get("detail", "") for k in failed)


@pytest.mark.skipif(shutil.which("clang") is None, reason="clang (libFuzzer) not installed")
def test_the_fuzzer_catches_a_non_finite_command(tmp_path, rehash_manifest):
    # a wrapper that outputs NaN on a refused sample instead of holding the last command
    folder = _broken_copy(tmp_path, rehash_manifest, "    for (i = 0; i < HPS_AFTC_NU; ++i) u[i] = c->u_held[i];",
                          "    for (i = 0; i < HPS_AFTC_NU; ++i) u[i] = (hps_aftc_real)NAN;")
    corpus = tmp_path / "build" / "corpus_double"
    corpus.mkdir(parents=True)
    # one seed input: a good sample, then a NaN measurement (so the check fires at once, deterministically)
    import struct
    (corpus / "seed").write_bytes(bytes([0]) + struct.pack("<d", 1e-3) + struct.pack("<3d", 0.0, 0.5, -0.25) +
                                  struct.pack("<3d", 0.001, float("nan"), 0.0))
    rep = memcheck(CL, folder, tmp_path / "build", fuzz_seconds=5, valgrind=False, cppcheck=False, sanitizers=False)
    r = rep.results["fuzzing (double)"]
    if r["status"] == "skipped":
        pytest.skip(r["detail"])
    assert r["status"] == "FAIL", rep.format()
