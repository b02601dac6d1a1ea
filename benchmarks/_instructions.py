"""Instructions per trajectory-step of a SIMD kernel, counted by callgrind: a measure that load does not move.

Wall time on a shared machine varies with what else runs; the number of instructions a kernel executes does
not. :func:`count_generated` writes a generated kernel (:func:`codegen.simd.plan_simd`) and a small C driver
into a folder, builds them with the kernel's native flags, runs the driver under ``valgrind --tool=callgrind``
with collection on inside the kernel's batch function only (its OpenMP body and the vector-math calls
included), at ``n_steps`` and ``2 n_steps``, and returns the difference over ``n_traj * n_steps``: the cost of
one trajectory-step without the set-up. With ``mix=True`` the instructions of the program's own code (the
kernel, not the vector-math library) are also split into classes (divisions, spills, selects, ...) from
callgrind's per-instruction counts and the disassembly. :func:`count_handwritten_arm2` does the same for
``peers/handwritten_arm2_simd.c``.

Valgrind 3.19 cannot execute AVX-512 instructions, so the builds here add ``-mno-avx512f``: where the CPU has
AVX-512 the counts are those of the AVX2 build (256-bit vectors, 4 doubles a lane group), not of the default
native build (512-bit). Instructions are not time (a vector division costs more than an addition, a cache miss
costs no instruction); they compare two implementations of the same work built the same way.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

__all__ = ["HANDWRITTEN", "VALGRIND_FLAGS", "count_generated", "count_handwritten", "count_handwritten_arm2",
           "have_valgrind"]

#: The kernel's native flags, AVX-512 off (valgrind cannot run it), one thread.
VALGRIND_FLAGS = ("-std=c99", "-O3", "-march=native", "-mno-avx512f", "-ffast-math", "-fopenmp")

_DRIVER = r"""#include <stdio.h>
#include <stdlib.h>
{include}
/* argv: n_traj n_steps data-file; the file holds xa (nxa x n_traj, component-major) then the parameters. */
int main(int argc, char **argv)
{{
  long long n, steps, j;
  double *xa, *p, *settle, sum = 0;
  FILE *f;
  if (argc != 4) return 2;
  n = atoll(argv[1]);
  steps = atoll(argv[2]);
  xa = malloc(sizeof(double) * {nxa} * n);
  p = malloc(sizeof(double) * ({np} + 1));
  settle = malloc(sizeof(double) * 3 * n);  /* the kernel's three settle rows (the hand-written C uses one) */
  f = fopen(argv[3], "rb");
  if (!f || fread(xa, sizeof(double), {nxa} * n, f) != (size_t)({nxa} * n)
      || fread(p, sizeof(double), {np}, f) != (size_t){np}) return 3;
  fclose(f);
  {call}
  for (j = 0; j < {nxa} * n; ++j) sum += xa[j];
  printf("%.17g\n", sum);
  return 0;
}}
"""


def have_valgrind() -> bool:
    return shutil.which("valgrind") is not None


def _callgrind(exe: Path, args: list, toggle: str, folder: Path, mix: bool = False) -> tuple:
    """(instructions collected inside ``toggle``, the mix of the program's own code or None)."""
    out = folder / f"callgrind.{os.getpid()}.{args[1]}.out"
    cmd = ["valgrind", "--tool=callgrind", f"--toggle-collect={toggle}", f"--callgrind-out-file={out}",
           *(["--dump-instr=yes", "--dump-line=no"] if mix else []), str(exe), *map(str, args)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"callgrind failed ({proc.returncode}): {proc.stderr[-2000:]}")
    m = re.search(r"^summary:\s*(\d+)", out.read_text(), re.M) or re.search(r"^totals:\s*(\d+)", out.read_text(),
                                                                               re.M)
    if not m:
        raise RuntimeError(f"no instruction count in {out}")
    return int(m.group(1)), (_mix(exe, out) if mix else None)


#: Classes of the instruction mix, first match wins: (name, test on mnemonic and operands).
_CLASSES = (
    ("division", lambda m, o: "div" in m),
    ("square root", lambda m, o: "sqrt" in m),
    ("call (vector math, scalar sincos)", lambda m, o: m.startswith("call")),
    ("load/store on the stack (spills)", lambda m, o: ("rsp" in o or "rbp" in o) and m.startswith(("vmov", "mov"))),
    ("arithmetic with a stack operand", lambda m, o: "rsp" in o or "rbp" in o),
    ("load/store of the state arrays", lambda m, o: "(" in o and m.startswith("vmov")),
    ("arithmetic with a memory operand (constants)", lambda m, o: "(" in o),
    ("compare, select, mask", lambda m, o: "cmp" in m or "blend" in m or m.startswith(("vand", "vor", "vxor"))),
    ("fused multiply-add", lambda m, o: any(k in m for k in ("fmadd", "fmsub", "fnmadd", "fnmsub"))),
    ("multiply, add, subtract", lambda m, o: m.startswith(("vmul", "vadd", "vsub"))),
    ("other (moves between registers, shuffles, loop control)", lambda m, o: True),
)


def _mix(exe: Path, out: Path) -> dict:
    """Executed instructions of ``exe``'s own code (not the libraries') by class, from callgrind's per-instruction
    counts (``--dump-instr=yes --dump-line=no``) and ``objdump -d``."""
    costs: dict = {}
    pos, skip = 0, False
    for line in out.read_text().splitlines():
        if not line or line[0].isalpha():
            skip = skip or line.startswith("calls=")
            continue
        parts = line.split()
        p = parts[0]
        if p.startswith("0x"):
            pos = int(p, 16)
        elif p[0] in "+-":
            pos += int(p)
        elif p != "*":
            continue
        if skip:                       # the line after calls= is the call's inclusive cost
            skip = False
            continue
        if len(parts) > 1:
            costs[pos] = costs.get(pos, 0) + int(parts[1])
    dis = subprocess.run(["objdump", "-d", "--no-show-raw-insn", str(exe)], capture_output=True, text=True,
                         check=True).stdout
    ins = {}
    for ln in dis.splitlines():
        m = re.match(r"\s+([0-9a-f]+):\s+(\S+)\s*(.*)", ln)
        if m:
            ins[int(m.group(1), 16)] = (m.group(2), m.group(3))
    mix = {name: 0 for name, _ in _CLASSES}
    for a, c in costs.items():
        if a in ins:
            mn, ops = ins[a]
            mix[next(name for name, test in _CLASSES if test(mn, ops))] += c
    return mix


def _per_traj_step(folder: Path, sources: list, include: str, call: str, toggle: str, xa0: np.ndarray,
                   p: np.ndarray, n_steps: int, flags=VALGRIND_FLAGS, mix: bool = False) -> dict:
    n, nxa = xa0.shape
    (folder / "driver.c").write_text(_DRIVER.format(include=include, call=call, nxa=nxa, np=len(p)))
    data = folder / "data.bin"
    with open(data, "wb") as fh:
        fh.write(np.ascontiguousarray(xa0.T, dtype=np.float64).tobytes())
        fh.write(np.ascontiguousarray(p, dtype=np.float64).tobytes())
    exe = folder / "driver"
    cmd = ["cc", *flags, "-g", "-I", str(folder), *map(str, sources), str(folder / "driver.c"), "-o", str(exe),
           "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    counts = [_callgrind(exe, [n, s, data], toggle, folder, mix) for s in (n_steps, 2 * n_steps)]
    out = {"instructions": [c for c, _ in counts], "per_traj_step": (counts[1][0] - counts[0][0]) / (n * n_steps),
           "n_traj": n, "n_steps": n_steps, "flags": " ".join(flags)}
    if mix:
        out["mix"] = {k: (counts[1][1][k] - counts[0][1][k]) / (n * n_steps) for k in counts[0][1]}
    return out


def count_generated(cl, x0: np.ndarray, n_steps: int = 20, *, tied: bool = True, folder: Path | None = None,
                    mix: bool = False, gains: str | None = None, **options) -> dict:
    """Instructions per trajectory-step of the SIMD kernel of ``cl`` (``plan_simd(cl, tied=..., **options)``).

    ``x0``: ``(n_traj, nx)`` initial states (``n_traj`` a multiple of 16); one thread, one block.
    ``gains``: None (compiled in), ``"shared"`` (every tunable gain of the gain vector read at run time, one
    value for the batch) or ``"traj"`` (read per trajectory, each trajectory its own, 1 % apart).
    """
    from codegen.simd import plan_simd

    n_traj = x0.shape[0]
    pg = np.zeros(0)
    if gains is not None:
        if gains not in ("shared", "traj"):
            raise ValueError(f"gains must be None, 'shared' or 'traj', got {gains!r}")
        cl = cl.with_gain_inputs()
        row = cl.gain_vector()
        if gains == "traj":
            options["varying_gains"] = cl.gain_names
            scale = 1.0 + 0.01 * (np.arange(n_traj) % 3)            # different gains per trajectory
            pg = (row[:, None] * scale[None, :]).ravel()           # component-major (gain, trajectory)
        else:
            pg = row
    src = plan_simd(cl, tied=tied, **options).source()
    folder = Path(folder or tempfile.mkdtemp(prefix="aftc-instr-"))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / src.c_name).write_text(src.c)
    (folder / src.h_name).write_text(src.h)
    xa0 = np.stack([cl.initial_state(x) for x in x0])
    p = np.concatenate([np.asarray(cl.p_plant, float), np.asarray(cl.p_model, float), pg])
    n_p = len(cl.p_plant)
    fn = src.c_name[:-2] + "_batch"
    g_args = ""
    if gains == "traj":
        g_args = f"p + {2 * n_p}, NULL, "
    elif gains == "shared":
        g_args = f"NULL, p + {2 * n_p}, "
    # the settle test of the whole state at tolerance 1e-3 (weights 1/TOL^2, 1/TOL^2, 0, 0)
    call = (f"{{ const double w[4] = {{1e6, 1e6, 0., 0.}}; {fn}(n, steps, 1e-3, xa, NULL, p, NULL, p + {n_p}, "
            f"{g_args}w, settle, 0, 0, NULL, NULL, 1, n, NULL, NULL); }}")
    out = _per_traj_step(folder, [folder / src.c_name], f'#include "{src.h_name}"', call, fn, xa0, p, n_steps,
                         mix=mix)
    out["counts"] = dict(src.counts)
    out["source"] = src.c
    return out


#: The hand-written SIMD C of each model that has one: source, batch symbol.
HANDWRITTEN = {"hps": ("handwritten_simd.c", "hwsimd_f64_batch"), "arm2": ("handwritten_arm2_simd.c", "hwarm2_batch")}


def count_handwritten(cl, x0: np.ndarray, n_steps: int = 20, *, folder: Path | None = None, mix: bool = False) -> dict:
    """The same count for the hand-written SIMD C of ``cl``'s plant (:data:`HANDWRITTEN`; double precision)."""
    if cl.plant.name not in HANDWRITTEN:
        raise KeyError(f"no hand-written SIMD C for plant {cl.plant.name!r}; there is one for {sorted(HANDWRITTEN)}")
    source, symbol = HANDWRITTEN[cl.plant.name]
    folder = Path(folder or tempfile.mkdtemp(prefix="aftc-instr-"))
    folder.mkdir(parents=True, exist_ok=True)
    xa0 = np.stack([cl.initial_state(x) for x in x0])
    include = (f"void {symbol}(long n_traj, long n_steps, double dt, double *xa, const double *p, "
               "double settle_tol, double *settle, int n_threads, long block_size);")
    call = f"{symbol}(n, steps, 1e-3, xa, p, 1e-3, settle, 1, n);"
    return _per_traj_step(folder, [HERE / "peers" / source], include, call, symbol, xa0,
                          np.asarray(cl.p_plant, float), n_steps, mix=mix)


def count_handwritten_arm2(cl, x0: np.ndarray, n_steps: int = 20, *, folder: Path | None = None) -> dict:
    """:func:`count_handwritten` of the built-in ``arm2``."""
    return count_handwritten(cl, x0, n_steps, folder=folder)
