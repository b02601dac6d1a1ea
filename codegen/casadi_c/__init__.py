"""CasADi's C path: its code generator with the toolkit's passes, the batch entry, the ctypes wrapper."""

from ._functions import ModelFunctions, model_functions, reference_functions
from ._generator import casadi_files, casadi_generator
from ._hoist import InvariantSplit, split_invariant
from ._wrapper import CompiledFunction, CompiledModel, ShapeError

__all__ = ["CompiledFunction", "CompiledModel", "InvariantSplit", "ModelFunctions", "ShapeError", "casadi_files",
           "casadi_generator", "model_functions", "reference_functions", "split_invariant"]
