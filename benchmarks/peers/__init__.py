"""The implementations the benchmark compares, one module each."""

from ._base import Peer, RunResult, Unavailable
from ._casadi_c import PASSES, CasadiC
from ._casadi_vm import CasadiVM, casadi_fold_map, initial_states
from ._compiled import CodegenBatch
from ._control_ivp import ControlIOResponse
from ._handwritten import HandwrittenC
from ._handwritten_arm2_simd import HandwrittenArmSimd
from ._handwritten_simd import HandwrittenSimd
from ._numba_loop import NumbaPrange
from ._numpy_loop import NumpyBatch
from ._scipy_ivp import ScipyIVP

__all__ = ["PASSES", "CasadiC", "CasadiVM", "CodegenBatch", "ControlIOResponse", "HandwrittenArmSimd", "HandwrittenC",
           "HandwrittenSimd",
           "NumbaPrange", "NumpyBatch", "Peer", "RunResult", "ScipyIVP", "Unavailable", "casadi_fold_map",
           "initial_states"]
