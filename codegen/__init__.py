"""codegen: C export of the symbolic AFTC model, building, and the compiled wrapper.

Builds on :mod:`aftc_sym` (never the other way round).
"""

from ._build import BuildError, CompilerNotFound, Library, compile_shared, find_compiler

__all__ = ["BuildError", "CompilerNotFound", "Library", "compile_shared", "find_compiler"]
