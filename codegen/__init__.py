"""codegen: C export of the symbolic AFTC model, building, and the compiled wrapper.

Builds on :mod:`aftc_sym` (never the other way round).
"""

from ._batch_result import SETTLE_TOL, BatchResult
from ._build import BuildError, CompilerNotFound, Library, compile_shared, find_compiler, openmp_flags
from ._functions import default_model_name, model_functions
from ._generate import GENERATORS, Difference, GeneratedFile, GenerationContext, check_generated, generate, model_hash
from ._simd_generate import SIMD_GENERATOR_VERSION, SimdSource, UnsupportedOperation, generate_simd, simd_generator
from ._simd_kernel import NATIVE_FLAGS, PORTABLE_FLAGS, SimdBatch, SimdVerifyReport, StaleKernel, verify_simd
from ._wrapper import CompiledModel, ShapeError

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
    "SimdVerifyReport",
    "StaleKernel",
    "UnsupportedOperation",
    "check_generated",
    "compile_shared",
    "default_model_name",
    "find_compiler",
    "generate",
    "generate_simd",
    "model_functions",
    "model_hash",
    "openmp_flags",
    "simd_generator",
    "verify_simd",
]
