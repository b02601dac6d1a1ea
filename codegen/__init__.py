"""codegen: C export of the symbolic model, building, the compiled back ends, firmware and the command line.

Builds on :mod:`aftc_sym` (never the other way round). Layout, one floor per folder:

* ground (this folder): building (``_build``), the generation framework
  (``_generation``: registry of generators, manifest, check), batch results,
  progress;
* ``casadi_c/``: CasADi's generator with the toolkit's passes, the batch entry,
  :class:`CompiledModel`;
* ``simd/``: the SIMD kernel generated from the SX graph and :class:`SimdBatch`;
* ``embedded/``: the firmware generator, cross toolchain and QEMU runs;
* ``verify/``: compiled against symbolic, every back end;
* ``cli/``: the ``aftc`` command line.
"""

from ._batch_result import SETTLE_TOL, BatchResult
from ._build import BuildError, CompilerNotFound, Library, compile_shared, find_compiler, openmp_flags
from ._generation import (GENERATORS, Difference, GeneratedFile, GenerationContext, StaleGenerated, check_generated,
                          generate, model_folders, model_hash, read_manifest, spec_of_folder)
from .casadi_c import CompiledModel, ShapeError, model_functions
from .simd import (NATIVE_FLAGS, PORTABLE_FLAGS, SIMD_GENERATOR_VERSION, SimdBatch, SimdSource, StaleKernel,
                   UnsupportedOperation, generate_simd, simd_generator)

__all__ = [
    "BatchResult",
    "BuildError",
    "CompiledModel",
    "CompilerNotFound",
    "Difference",
    "GENERATORS",
    "GeneratedFile",
    "GenerationContext",
    "Library",
    "NATIVE_FLAGS",
    "PORTABLE_FLAGS",
    "SETTLE_TOL",
    "SIMD_GENERATOR_VERSION",
    "ShapeError",
    "SimdBatch",
    "SimdSource",
    "StaleGenerated",
    "StaleKernel",
    "UnsupportedOperation",
    "check_generated",
    "compile_shared",
    "find_compiler",
    "generate",
    "generate_simd",
    "model_folders",
    "model_functions",
    "model_hash",
    "openmp_flags",
    "read_manifest",
    "simd_generator",
    "spec_of_folder",
]
