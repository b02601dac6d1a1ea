"""Loading the fast-math SIMD kernel must not switch the process to flush-to-zero.

A library linked with -ffast-math carries crtfastmath.o, whose constructor sets
FTZ/DAZ in MXCSR for the whole process: every later numpy operation would then
flush subnormals to 0. Each test runs in a fresh interpreter, since the mode
cannot be undone once set.
"""

import subprocess
import sys
import textwrap

import pytest

from codegen._build import compile_shared

SUBNORMAL_SURVIVES = "import numpy as np; assert (np.array([5e-324]) * 1.0)[0] != 0.0, 'flushed to zero'"


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_a_fast_math_library_built_here_keeps_subnormals(tmp_path):
    src = tmp_path / "fm.c"
    src.write_text("double fm_twice(double x) { return 2.0 * x; }\n")
    lib = compile_shared([src], name="fm", flags=("-O2", "-ffast-math"), cache_dir=tmp_path)
    out = _run(f"import ctypes; ctypes.CDLL({str(lib.path)!r}); {SUBNORMAL_SURVIVES}")
    assert out.returncode == 0, out.stderr


def test_the_control_a_single_step_fast_math_link_does_flush(tmp_path):
    # The hazard is real on this toolchain: linked in one step with -ffast-math, it flushes.
    src = tmp_path / "fm1.c"
    src.write_text("double fm1_twice(double x) { return 2.0 * x; }\n")
    so = tmp_path / "libfm1.so"
    build = subprocess.run(["cc", "-O2", "-ffast-math", "-fPIC", "-shared", str(src), "-o", str(so)],
                           capture_output=True, text=True)
    if build.returncode != 0:
        pytest.skip(f"cc cannot build a shared library: {build.stderr[:200]}")
    out = _run(f"import ctypes; ctypes.CDLL({str(so)!r}); {SUBNORMAL_SURVIVES}")
    if out.returncode == 0:
        pytest.skip("this compiler does not link crtfastmath.o for -ffast-math; nothing to guard against")
    assert "flushed to zero" in out.stderr


def test_running_the_native_simd_kernel_keeps_subnormals():
    code = textwrap.dedent(f"""
        import numpy as np
        from codegen import SimdBatch
        sb = SimdBatch()
        res = sb.batch(np.array([[-2.0, 1.0]]), t_final=0.01, dt=1e-3, progress=False)
        assert res.info["build"] == "native" or "portable" in res.info["build"], res.info
        {SUBNORMAL_SURVIVES}
    """)
    out = _run(code)
    assert out.returncode == 0, out.stderr
