"""CasADi's code generator for a model folder: controller step, closed-loop simulator, batch entry.

Writes ``<m>_step.c/.h`` (double), ``<m>_step_f32.c/.h`` (float) and
``<m>_sim.c/.h`` (RK4 step, outputs, ``<m>_sim``, the split step and the batch
entry ``<m>_batch``), each with the passes of :mod:`codegen.casadi_c._c_rewrite`.
Registered in :data:`codegen._generation.GENERATORS`; also offers
:func:`casadi_files` to other generators (the firmware's plant file).
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import casadi as ca

from .._generation import CASADI_INT, GeneratedFile, GenerationContext
from ._batch_c import batch_prototypes, batch_source
from ._c_rewrite import (harden_header, make_helpers_static, rewrite_third_powers, silence_unused_parameters,
                         to_single_precision)
from ._functions import ModelFunctions, model_functions

__all__ = ["casadi_generator", "casadi_files", "context_functions", "work_sizes"]


def context_functions(ctx: GenerationContext) -> ModelFunctions:
    """The exported Functions of the context's model, built once per generation."""
    if "casadi_functions" not in ctx.cache:
        ctx.cache["casadi_functions"] = model_functions(ctx.cl, name=ctx.name, chunk=ctx.options["chunk"])
    return ctx.cache["casadi_functions"]


def _io(f: ca.Function, work: dict) -> dict:
    def side(n, names, sp):
        return [{"name": names[i], "shape": [sp(i).size1(), sp(i).size2()], "nnz": sp(i).nnz()} for i in range(n)]
    return {
        "inputs": side(f.n_in(), f.name_in(), f.sparsity_in),
        "outputs": side(f.n_out(), f.name_out(), f.sparsity_out),
        "work": work,
    }


_SZ_MACRO = re.compile(r"^#define (\w+)_SZ_(ARG|RES|IW|W) (\d+)$", re.MULTILINE)


def work_sizes(header: str) -> dict:
    """``{function: {"sz_arg": .., "sz_res": .., "sz_iw": .., "sz_w": ..}}`` as the generated C needs them.

    These are what the C code's ``<f>_work`` reports, not the sizes CasADi's
    virtual machine uses (``Function.sz_w()``): SX code keeps its scalars in
    locals and needs no ``w`` at all.
    """
    sizes: dict = {}
    for fname, kind, value in _SZ_MACRO.findall(header):
        sizes.setdefault(fname, {})[f"sz_{kind.lower()}"] = int(value)
    return sizes


_CLOSE_EXTERN = '#ifdef __cplusplus\n} /* extern "C" */\n#endif\n'


def _before_close(text: str, insert: str) -> str:
    i = text.rfind(_CLOSE_EXTERN)
    if i < 0:
        raise RuntimeError("CasADi output changed: no closing extern \"C\" block")
    return text[:i] + insert + "\n" + text[i:]


def casadi_files(ctx: GenerationContext, base: str, funcs, *, real: str, extra_c=None, extra_h: str = "",
                 extra_functions=None, generator: str = "casadi", cube_roots: bool | None = None) -> list:
    """One CasADi-generated ``.c``/``.h`` pair with the passes of :mod:`codegen._c_rewrite` applied.

    ``extra_c``, if given, is called with the work sizes the generated C
    reports and returns C to append inside the file's ``extern "C"`` block.
    ``cube_roots`` writes ``|x|^(m/3)`` with ``cbrt`` (None: as the generation
    options say).
    """
    with tempfile.TemporaryDirectory(prefix="aftc-cg-") as tmp:
        cg = ca.CodeGenerator(f"{base}.c", {"with_header": True, "casadi_int": CASADI_INT, "casadi_real": real})
        for f in funcs:
            cg.add(f)
        cg.generate(str(Path(tmp)) + "/")
        c_text = (Path(tmp) / f"{base}.c").read_text()
        h_text = (Path(tmp) / f"{base}.h").read_text()
    work = work_sizes(h_text)
    c_text = make_helpers_static(c_text)
    if cube_roots if cube_roots is not None else "cube_roots" in ctx.options["passes"]:
        c_text, _ = rewrite_third_powers(c_text, base)
    if real == "float":
        c_text = to_single_precision(c_text)
    if extra_c is not None:
        c_text = _before_close(c_text, extra_c(work))
    c_text = silence_unused_parameters(c_text)
    if extra_h:
        h_text = _before_close(h_text, extra_h)
    h_text = harden_header(h_text, guard=f"{base.upper()}_H", real=real)
    info = {f.name(): {"file": f"{base}.c", "header": f"{base}.h", "casadi_real": real, **_io(f, work[f.name()])}
            for f in funcs}
    info.update(extra_functions or {})
    return [
        GeneratedFile(f"{base}.c", ctx.header(f"{base}.c", generator=generator) + c_text, generator, info),
        GeneratedFile(f"{base}.h", ctx.header(f"{base}.h", generator=generator) + h_text, generator),
    ]


def casadi_generator(ctx: GenerationContext) -> list:
    """CasADi's code generator: controller (double, float) and closed-loop simulator."""
    mf, m = context_functions(ctx), ctx.name
    files = []
    # The controller step is for microcontrollers: newlib's pow costs what six cbrt do on a
    # Cortex-M4F (powf 250 instructions, cbrtf(x*x) 43; pow 6,980, cbrt 3,710: benchmarks/m4_libm.py),
    # so |x|^(2/3) is always written with cbrt there ("step_cube_roots").
    files += casadi_files(ctx, f"{m}_step", [mf.step], real="double", cube_roots=True)
    files += casadi_files(ctx, f"{m}_step_f32", [mf.step_f32], real="float", cube_roots=True)
    if mf.sampled_only:
        return files                # the implicit law has no continuous-time simulator
    names = ctx.model["param_names"]
    time_params = {"p_plant": [names[i] for i in mf.split.reads.get("p_plant", [])],
                   "p_model": [names[i] for i in mf.split.reads.get("p_model", [])]}
    batch = {f"{m}_batch": {
        "file": f"{m}_sim.c", "header": f"{m}_sim.h", "casadi_real": "double", "kind": "c",
        "uses": [mf.rk4_time.name(), mf.rk4_core.name()],
        "n_tt": mf.split.n_tt, "time_params": time_params,
        "signature": re.sub(r"\s+", " ", " ".join(batch_prototypes(m).split("\n")[2:7])).strip(),
    }}

    def batch_c(work):
        return batch_source(m, time_fn=mf.rk4_time, core_fn=mf.rk4_core, nx=ctx.model["nx"],
                            work=[work[mf.rk4_time.name()], work[mf.rk4_core.name()]])

    files += casadi_files(ctx, f"{m}_sim", [mf.rk4, mf.out, mf.sim, mf.rk4_time, mf.rk4_core], real="double",
                          extra_c=batch_c, extra_h=batch_prototypes(m), extra_functions=batch)
    return files
