"""The SIMD kernel's vector width and its build records.

The width is checked against what the CPU reports on its own (``/proc/cpuinfo``)
and against the symbol table of the built library (glibc's 8-lane double
``_ZGVeN8v_...`` variants exist only for 512-bit vectors); compilers that
lack the option, cannot be asked, or see a CPU without AVX-512 are stood in by
small wrapper scripts around the real compiler. Whatever the width, the
results must stay within ``aftc verify``'s tolerance of CasADi's symbolic RK4.
"""

import json
import shutil

import numpy as np
import pytest

from aftc_sym import ParameterError, paper_closed_loop
from codegen.simd import NATIVE_FLAGS, SimdBatch
from codegen.simd import _generate, _record
from codegen.simd._kernel import choose_vectors, target_macros
from codegen.verify import reference_batch

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler on PATH")


def _cpu_flags() -> set:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _cc():
    return shutil.which("cc") or shutil.which("gcc")


def _x86(cc) -> bool:
    macros, _ = target_macros(cc, NATIVE_FLAGS)
    return macros is not None and "__x86_64__" in macros


def _wrapper(tmp_path, name, body):
    """A compiler that runs ``body`` (sh) first and otherwise is the real one."""
    script = tmp_path / name
    script.write_text(f"#!/bin/sh\nREAL={_cc()}\n{body}\nexec \"$REAL\" \"$@\"\n")
    script.chmod(0o755)
    return str(script)


REJECT_WIDTH = """for a in "$@"; do
  case "$a" in -mprefer-vector-width=*) echo "cc: error: unrecognized option '$a'" >&2; exit 1;; esac
done"""
CANNOT_ASK = """for a in "$@"; do
  case "$a" in -dM) echo "cc: error: -dM is not supported here" >&2; exit 1;; esac
done"""
NO_AVX512 = """for a in "$@"; do
  case "$a" in -dM) "$REAL" "$@" | grep -v AVX512; exit 0;; esac
done"""


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("simd-vec-cache")


@pytest.fixture(scope="module")
def native(cache):
    return SimdBatch(paper_closed_loop(), cache_dir=cache)


def _scaled_error(res, cl, x0, t_final):
    xa, settle = reference_batch(cl, x0, t_final=t_final, dt=1e-3)
    want = np.hstack([xa[:, :2], xa[:, 3:]])
    got = np.hstack([res.x_final, res.b_hat_final])
    scale = np.maximum(np.abs(want), np.linalg.norm(x0, axis=1)[:, None])
    return float(np.max(np.abs(got - want) / scale)), settle


def test_native_build_uses_the_widest_vectors_the_cpu_has(native):
    k = native.kernel
    assert k.build == "native" and native.describe().count("-bit vectors") == 1
    if "avx512f" in _cpu_flags():
        assert "-mprefer-vector-width=512" in native.flags and k.vector.width == 512 and k.vector.isa == "AVX-512F"
        # glibc's 8-lane double cbrt is called only from 512-bit code
        assert "_ZGVeN8v_cbrt" in k.vector_math
    else:
        assert not any(f.startswith("-mprefer-vector-width") for f in native.flags)
        assert k.vector.flags == ()
    res = native.batch(np.zeros((2, 2)), t_final=0.01, dt=1e-3, progress=False)
    assert res.info["vector_width"] == k.vector.width and res.info["vector_isa"] == k.vector.isa


def test_portable_build_is_left_as_it_is(cache):
    sb = SimdBatch(paper_closed_loop(), portable=True, cache_dir=cache)
    assert not any(f.startswith("-mprefer-vector-width") for f in sb.flags) and sb.kernel.vector.flags == ()
    assert sb.kernel.vector.source == "the portable build, as it is"


@pytest.mark.parametrize("width", [256, 512])
def test_every_width_stays_within_verify_tolerance(width, native, cache):
    cl = paper_closed_loop()
    sb = native if width == 512 else SimdBatch(cl, vector_width=width, cache_dir=cache)
    x0 = np.random.default_rng(width).uniform(-3, 3, size=(48, 2))
    res = sb.batch(x0, t_final=1.5, dt=1e-3, progress=False)
    err, settle = _scaled_error(res, cl, x0, 1.5)
    assert err < 1e-12
    np.testing.assert_array_equal(res.settle_time, settle)


def test_vector_width_option(cache):
    cc = _cc()
    if not _x86(cc):
        pytest.skip("the preferred vector width is an x86 option")
    sb = SimdBatch(paper_closed_loop(), vector_width=256, cache_dir=cache)
    assert "-mprefer-vector-width=256" in sb.flags and sb.kernel.vector.width == 256
    assert not any("N8v_" in s for s in sb.kernel.vector_math)       # no 8-lane double calls at 256 bits
    for bad in (1024, True, "512", 0):
        with pytest.raises(ParameterError, match=r"vector_width must be None .* or one of 128, 256, 512 \(bits\), "
                                                 rf"got {bad!r}"):
            SimdBatch(vector_width=bad, cache_dir=cache)
    with pytest.raises(ParameterError, match=r"vector_width applies to the native build only.*portable=True"):
        SimdBatch(vector_width=256, portable=True, cache_dir=cache)


def test_a_compiler_without_the_width_option_falls_back_and_says_so(tmp_path):
    cc = _cc()
    if not _x86(cc):
        pytest.skip("the preferred vector width is an x86 option")
    fake = _wrapper(tmp_path, "cc-no-width", REJECT_WIDTH)
    sb = SimdBatch(paper_closed_loop(), cc=fake, vector_width=128, cache_dir=tmp_path / "cache")
    assert sb.kernel.build == "native" and "-ffast-math" in sb.flags
    assert not any(f.startswith("-mprefer-vector-width") for f in sb.flags)
    assert any("rejected -mprefer-vector-width=128" in n for n in sb.kernel.notes)
    assert "rejected" in sb.kernel.vector.source
    res = sb.batch(np.array([[-2.0, 1.0]]), t_final=0.05, dt=1e-3, progress=False)
    assert res.finite.all() and any("rejected" in n for n in res.info["notes"])


def test_a_compiler_that_cannot_be_asked_keeps_its_own_choice(tmp_path):
    fake = _wrapper(tmp_path, "cc-no-dM", CANNOT_ASK)
    sb = SimdBatch(paper_closed_loop(), cc=fake, cache_dir=tmp_path / "cache")
    v = sb.kernel.vector
    assert v.width is None and v.flags == () and "could not ask the compiler" in v.source
    assert not any(f.startswith("-mprefer-vector-width") for f in sb.flags)
    res = sb.batch(np.array([[-2.0, 1.0]]), t_final=0.05, dt=1e-3, progress=False)
    assert res.finite.all() and res.info["vector_width"] is None


def test_a_cpu_without_avx512_gets_no_width_flag(tmp_path):
    cc = _cc()
    if not _x86(cc):
        pytest.skip("AVX-512 is x86")
    fake = _wrapper(tmp_path, "cc-no-avx512", NO_AVX512)
    v = choose_vectors(fake, "native", NATIVE_FLAGS)
    assert v.flags == () and v.isa != "AVX-512F" and "offers no AVX-512" in v.source
    real = choose_vectors(cc, "native", NATIVE_FLAGS)
    assert (real.width == 512) == ("avx512f" in _cpu_flags())


# -- build records -------------------------------------------------------------------------------

def test_a_second_kernel_loads_from_its_record_without_generating(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    first = SimdBatch(paper_closed_loop(), cache_dir=cache)
    assert first.kernel.from_record is False

    def no_generation(self):
        raise AssertionError("the C was generated although a build record names the library")

    monkeypatch.setattr(_generate.SimdPlan, "source", no_generation)
    second = SimdBatch(paper_closed_loop(), cache_dir=cache)
    k1, k2 = first.kernel, second.kernel
    assert k2.from_record is True and k2.library.path == k1.library.path
    assert (k2.flags, k2.build, k2.notes, k2.vector, k2.vector_math) == (k1.flags, k1.build, k1.notes, k1.vector,
                                                                         k1.vector_math)
    x0 = np.random.default_rng(3).uniform(-3, 3, size=(20, 2))
    a = first.batch(x0, t_final=0.2, dt=1e-3, progress=False)
    b = second.batch(x0, t_final=0.2, dt=1e-3, progress=False)
    np.testing.assert_array_equal(a.x_final, b.x_final)
    # another precision, width or model is another record: built, not loaded
    monkeypatch.undo()
    assert SimdBatch(paper_closed_loop(), precision="single", cache_dir=cache).kernel.from_record is False
    assert SimdBatch(paper_closed_loop(eta=14.0), cache_dir=cache).kernel.from_record is False


def test_a_record_whose_library_is_gone_or_wrong_is_ignored(tmp_path):
    cache = tmp_path / "cache"
    sb = SimdBatch(paper_closed_loop(), cache_dir=cache)
    single = SimdBatch(paper_closed_loop(), precision="single", cache_dir=cache)
    (record,) = [p for p in (cache / "simd-records").glob("*.json")
                 if json.loads(p.read_text())["library"] == str(sb.kernel.library.path)]
    # pointing at another kernel's library: its own hash says it is not this kernel
    rec = json.loads(record.read_text())
    record.write_text(json.dumps({**rec, "library": str(single.kernel.library.path)}))
    again = SimdBatch(paper_closed_loop(), cache_dir=cache)
    assert again.kernel.from_record is False and again.kernel.library.path == sb.kernel.library.path
    # a library deleted from the cache is rebuilt
    sb.kernel.library.path.unlink()
    rebuilt = SimdBatch(paper_closed_loop(), cache_dir=cache)
    assert rebuilt.kernel.from_record is False and rebuilt.kernel.library.path.is_file()
    res = rebuilt.batch(np.array([[-2.0, 1.0]]), t_final=0.05, dt=1e-3, progress=False)
    assert res.finite.all()


def test_the_record_key_covers_compiler_request_and_kernel(tmp_path):
    cl = paper_closed_loop()
    plan = _generate.plan_simd(cl, tied=True)
    cc = _cc()
    base = {"build": "native", "flags": list(NATIVE_FLAGS), "vector_width": None}
    key = _record.record_key(plan, cc, base, None)
    assert key == _record.record_key(_generate.plan_simd(paper_closed_loop(), tied=True), cc, base, None)
    other_cc = _wrapper(tmp_path, "cc-other", "")
    assert key != _record.record_key(plan, other_cc, base, None)
    assert key != _record.record_key(plan, cc, {**base, "vector_width": 256}, None)
    assert key != _record.record_key(_generate.plan_simd(cl, tied=True, precision="single"), cc, base, None)
    assert key != _record.record_key(_generate.plan_simd(cl, tied=False), cc, base, None)


def test_a_record_of_another_format_is_ignored(tmp_path):
    cache = tmp_path / "cache"
    SimdBatch(paper_closed_loop(), cache_dir=cache)
    for record in (cache / "simd-records").glob("*.json"):
        rec = json.loads(record.read_text())
        record.write_text(json.dumps({"key": rec["key"], "library": rec["library"]}))     # fields missing
    again = SimdBatch(paper_closed_loop(), cache_dir=cache)
    assert again.kernel.from_record is False and again.batch(np.zeros((1, 2)), t_final=0.01, dt=1e-3,
                                                             progress=False).finite.all()
