"""What every verification section shares: the row type, the error measures, the tolerances.

Every comparison evaluates the compiled library and an independent evaluation
of the symbolic model -- CasADi's virtual machine running the symbolic layer's
own Functions (``controller_step_function``, ``rk4_step_function``,
``output_function``, ``aftc_sym.simulate``) -- on the same inputs, and returns
:class:`Comparison` rows. Nothing here prints; the CLI does.

Error measures
--------------
Functions, at points of the plant's own domain (:mod:`codegen.verify._points`):
an element passes when ``|a - b| <= max(rtol |b|, SENS_FACTOR * sens) + atol``
(``rtol = 1e-12``, ``atol = 1e-14`` in double; the ``atol`` floor only
matters for values near zero), ``sens`` the reference's own sensitivity to
a few ulps of its inputs (:mod:`codegen.verify._error_model`). ``max_rel``
is the largest ``|a - b| / |b|`` over elements with ``b != 0``.

A row that fails names its worst element (:attr:`Comparison.worst`: the
point, the output, the value, the reference) and the options of an ``aftc
verify`` command that reproduces it (:attr:`Comparison.repro`).

Trajectories: per signal, ``max_abs`` over the grid and ``max_rel`` =
``max_abs`` over the signal's largest magnitude (trajectories pass through
zero, so a pointwise ratio means nothing); passes at ``rtol``.

The boundary-layer run against CVODES compares two different integrators, so it
is a separate section with its own, looser tolerance.

Sections are pluggable (:data:`codegen.verify.VERIFIERS`); each takes a
:class:`VerifyContext` and returns a list of :class:`Comparison`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aftc_sym import ClosedLoop, ParameterError

__all__ = ["Comparison", "VerifyContext", "VerifyReport", "compare_arrays", "compare_signals",
           "RTOL", "ATOL", "RTOL_F32", "ATOL_F32", "RTOL_CVODES"]

#: Double precision: compiled versus symbolic.
RTOL, ATOL = 1e-12, 1e-14
#: Single precision controller versus the double symbolic one.
RTOL_F32, ATOL_F32 = 1e-4, 1e-4
#: Compiled fixed-step RK4 (boundary layer) versus CVODES, relative to each signal's scale.
#: This measures RK4's truncation error, not the code: where ``x1`` or ``x2``
#: cross zero the signed powers of Eq. (16) have unbounded derivatives and
#: RK4 loses its order. On the paper's example at ``dt = 1e-3`` the two differ
#: by 1.3e-6 of the scale in ``x`` and 9e-6 in ``u`` (``aftc verify``), while
#: CVODES agrees with compiled RK4 at ``dt = 1e-4`` to about 2e-7 absolute in ``x``.
RTOL_CVODES = 1e-4


@dataclass(frozen=True)
class Comparison:
    """One row of the verification table."""

    section: str
    name: str
    n: int
    max_abs: float
    max_rel: float
    passed: bool
    tolerance: str
    note: str = ""
    #: The worst element of a failing (or any) row: what, where, value and reference (JSON types).
    worst: dict | None = None
    #: ``aftc verify`` options (after the model's) that reproduce this row, e.g. ``--only functions``.
    repro: str = ""


@dataclass
class VerifyContext:
    """What a verification section is given."""

    cl: ClosedLoop
    model: object          # codegen.CompiledModel
    points: int
    seed: int
    source: str
    options: dict = field(default_factory=dict)


@dataclass
class VerifyReport:
    rows: list
    source: str
    model: str
    flags: tuple

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)

    def failures(self) -> list:
        return [r for r in self.rows if not r.passed]


def compare_arrays(section: str, name: str, a, b, *, rtol: float = RTOL, atol: float = ATOL,
                   note: str = "", sens=None, factor: float = 4.0) -> Comparison:
    """Elementwise ``|a - b| <= max(rtol |b|, factor sens) + atol``; NaN must meet NaN.

    ``sens`` (same size, default 0) is the reference's sensitivity to rounding
    of its inputs. ``worst`` holds the index of the element furthest beyond
    (or nearest to) its tolerance, its value, reference and tolerance, and
    ``widened``, how many elements the error model widened past ``rtol |b|``.

    Examples
    --------
    >>> compare_arrays("f", "y", [1.0, 0.0], [1.0 + 1e-15, 0.0]).passed
    True
    >>> compare_arrays("f", "y", [1.0], [1.001]).passed
    False
    >>> compare_arrays("f", "y", [np.inf, np.nan], [np.inf, np.nan]).passed, compare_arrays("f", "y", [np.inf], [-np.inf]).passed
    (True, False)
    """
    a = np.asarray(a, dtype=float).ravel()
    b = np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:
        raise ParameterError(f"{section}/{name}: compared arrays differ in size, {a.size} != {b.size}")
    # NaN must meet NaN and an infinity the same infinity (a singular control is reproduced, not hidden)
    same = (np.isnan(a) & np.isnan(b)) | (np.isinf(a) & (a == b))
    with np.errstate(invalid="ignore"):
        diff = np.where(same, 0.0, np.abs(a - b))
    diff = np.where(np.isnan(diff), np.inf, diff)
    nz = (b != 0) & np.isfinite(b)
    max_abs = float(diff.max()) if diff.size else 0.0
    max_rel = float((diff[nz] / np.abs(b[nz])).max()) if nz.any() else 0.0
    fixed = rtol * np.where(np.isfinite(b), np.abs(b), 0)
    if sens is None:
        tol, widened, label = fixed + atol, 0, f"{rtol:g}|b|+{atol:g}"
    else:
        model = factor * np.asarray(sens, dtype=float).ravel()
        tol = np.maximum(fixed, model) + atol
        widened, label = int(np.sum(model > fixed)), f"max({rtol:g}|b|,{factor:g}sens)"
    ok = bool(np.all(diff <= tol))
    worst = None
    if diff.size:
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(diff == 0, 0.0, diff / tol)
        i = int(np.nanargmax(np.where(np.isnan(ratio), np.inf, ratio)))
        worst = dict(index=i, value=float(a[i]), reference=float(b[i]), tolerance=float(tol[i]), widened=widened)
    return Comparison(section, name, int(a.size), max_abs, max_rel, ok, label, note, worst=worst)


def compare_signals(section: str, name: str, a, b, *, rtol: float = RTOL, note: str = "") -> Comparison:
    """``max |a - b|`` relative to ``max |b|`` (the signal's scale).

    Examples
    --------
    >>> compare_signals("t", "x", [0.0, 2.0], [1e-14, 2.0]).max_rel
    5e-15
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ParameterError(f"{section}/{name}: compared signals differ in shape, {a.shape} != {b.shape}")
    diff = np.abs(a - b)
    max_abs = float(np.nanmax(diff)) if not np.isnan(diff).all() else math.inf
    if np.isnan(diff).any():
        max_abs = math.inf
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    max_rel = max_abs / scale if scale > 0 else (0.0 if max_abs == 0 else math.inf)
    worst = None
    if diff.size:
        i = np.unravel_index(int(np.argmax(np.where(np.isnan(diff), np.inf, diff))), diff.shape)
        worst = dict(index=tuple(int(v) for v in i), value=float(a[i]), reference=float(b[i]),
                     tolerance=rtol * scale)
    return Comparison(section, name, int(a.size), max_abs, max_rel, bool(max_rel <= rtol), f"{rtol:g} of max|b|",
                      note, worst=worst)
