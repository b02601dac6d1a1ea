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

from aftc_sym.core._lazy import lazy_exports

# What each floor exports. Imported on first use (PEP 562), so that a command loads only the
# floors it runs: ``aftc batch`` needs neither CasADi's generator nor the firmware.
_EXPORTS = {
    "._batch_result": ("SETTLE_TOL", "BatchResult"),
    "._build": ("BuildError", "CompilerNotFound", "Library", "compile_shared", "find_compiler", "openmp_flags"),
    "._generation": ("GENERATORS", "Difference", "GeneratedFile", "GenerationContext", "StaleGenerated",
                     "check_generated", "generate", "model_folders", "model_hash", "read_manifest",
                     "spec_of_folder"),
    ".casadi_c": ("CompiledModel", "ShapeError", "model_functions"),
    ".simd": ("NATIVE_FLAGS", "PORTABLE_FLAGS", "SIMD_GENERATOR_VERSION", "SimdBatch", "SimdSource", "StaleKernel",
              "UnsupportedOperation", "generate_simd", "simd_generator"),
}
__all__ = sorted(name for names in _EXPORTS.values() for name in names)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
