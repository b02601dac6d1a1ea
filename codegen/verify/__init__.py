"""Compiled against symbolic, every back end: the comparisons behind ``aftc verify``, as data."""

from ._casadi import casadi_sections, function_points, verify_batch, verify_cvodes, verify_functions, verify_trajectory
from ._common import (ATOL, ATOL_F32, RTOL, RTOL_CVODES, RTOL_F32, Comparison, VerifyContext, VerifyReport,
                      compare_arrays, compare_signals)
from ._run import SECTIONS, VERIFIERS, run_verify
from ._simd import SimdVerifyReport, reference_batch, simd_sections, verify_simd

__all__ = ["ATOL", "ATOL_F32", "Comparison", "RTOL", "RTOL_CVODES", "RTOL_F32", "SECTIONS", "SimdVerifyReport",
           "VERIFIERS", "VerifyContext", "VerifyReport", "casadi_sections", "compare_arrays", "compare_signals", "function_points",
           "reference_batch", "run_verify", "simd_sections", "verify_batch", "verify_cvodes", "verify_functions",
           "verify_simd", "verify_trajectory"]
