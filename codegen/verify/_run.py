"""``run_verify``: every verification section over one model's compiled code.

The model folder verified is the committed one (``generated/<model>``) when it
exists -- so ``aftc verify`` checks what the repository ships -- and must then
match the model exactly (its hash); otherwise the model is generated into the
cache first. The sections are pluggable: :data:`VERIFIERS` lists
``"module:function"`` strings, each taking a :class:`VerifyContext` and
returning :class:`Comparison` rows.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import aftc_sym
from aftc_sym import ClosedLoop

from .._generation import StaleGenerated, check_folder, model_hash
from ..casadi_c._wrapper import CompiledModel
from ._common import VerifyContext, VerifyReport
from ._points import state_box

__all__ = ["VERIFIERS", "SECTIONS", "run_verify"]

#: Section names ``only`` may select: the CasADi code's four, the SIMD double kernels, the single-precision one.
SECTIONS = ("functions", "trajectory", "batch", "cvodes", "simd", "f32")

VERIFIERS = [
    "codegen.verify._casadi:casadi_sections",
    "codegen.verify._simd:simd_sections",
]


def _load(spec):
    if callable(spec):
        return spec
    mod_name, _, fn_name = spec.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as exc:
        if exc.name != mod_name:
            raise
        return None
    return getattr(mod, fn_name)


def run_verify(cl: ClosedLoop | None = None, *, points: int = 100, seed: int = 0, generated="generated",
               sections=None, cvodes: bool = True, simd_trajectories: int = 10000,
               t_final: float | None = None, box=None, only=None, point_index: int | None = None,
               portable: bool = False, vector_width: int | None = None) -> VerifyReport:
    """Compile the model (the committed folder when it exists, else a fresh generation) and verify it.

    Parameters
    ----------
    cl : ClosedLoop, optional
        Default: the paper's example.
    points : int
        Random points per function (the awkward points come on top).
    generated : path or None
        Parent of the committed model folders. Its ``<model>/`` is verified if
        present; a folder whose hash disagrees with the model, without a
        manifest, or with a file that does not match the manifest's hash is
        an error (regenerate it). None, or no folder: generate into the cache.
    sections : sequence, optional
        Override :data:`VERIFIERS`.
    cvodes : bool
        Compare the boundary-layer run with CVODES.
    simd_trajectories : int
        Trajectories of the SIMD kernel's comparison (0 skips it).
    t_final : float, optional
        Horizon of the trajectory comparisons (default: the plant's ``horizon``).
    box : optional
        The box of ``(X1, X2)`` points and initial states are drawn from: one
        ``(lo, hi)`` pair or one per state (default: the plant's ``box``).
    only : iterable of str, optional
        Run only these of :data:`SECTIONS` (default: all).
    point_index : int, optional
        Evaluate the functions at this one point of the point list alone.
    portable, vector_width
        The SIMD kernels' build: :data:`codegen.simd.PORTABLE_FLAGS` instead
        of the native build, or the native build's vector width (bits).
    """
    cl = aftc_sym.paper_closed_loop() if cl is None else cl
    if only is not None:
        only = set(only)
        unknown = sorted(only - set(SECTIONS))
        if unknown:
            raise aftc_sym.ParameterError(f"only must name sections among {', '.join(SECTIONS)}, got "
                                          f"{', '.join(unknown)}")
    if box is not None:
        box = state_box(cl, box)
    folder = Path(generated) / cl.name if generated is not None else None
    if folder is not None and folder.exists():
        # A folder that is there is what is verified: an unfinished or edited one is an error, not a
        # reason to verify a fresh generation instead.
        have = check_folder(folder).get("hash", "")
        want = model_hash(cl)
        if have != want:
            raise StaleGenerated(f"{folder} was generated from a different model or generator (hash "
                                 f"{have[:16]}, expected {want[:16]}); run `aftc codegen --out {generated}` "
                                 "with the same model options")
        model = CompiledModel(folder)
        source = str(folder)
    else:
        model = CompiledModel.for_closed_loop(cl)
        source = f"fresh generation in {model.folder}"
    options = {"cvodes": cvodes, "simd_trajectories": simd_trajectories,
               "t_final": cl.plant.horizon if t_final is None else float(t_final), "box": box, "only": only,
               "point_index": point_index, "portable": bool(portable), "vector_width": vector_width}
    ctx = VerifyContext(cl=cl, model=model, points=points, seed=seed, source=source, options=options)
    rows = []
    for spec in VERIFIERS if sections is None else sections:
        fn = _load(spec)
        if fn is not None:
            rows += fn(ctx)
    return VerifyReport(rows=rows, source=source, model=model.name, flags=model.flags)
