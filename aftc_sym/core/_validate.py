"""Parameter validation shared by the symbolic layer.

Every check raises a subclass of ``ValueError`` or ``TypeError`` whose message
names the parameter, the allowed range and the value received, e.g.
``"alpha1 must be in (0, 1), got 1.2"``. Nothing is clamped.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from ._errors import ModelTypeError, ParameterError

__all__ = ["ParameterError", "as_vector", "check_bounds", "check_positive", "check_open_unit", "check_nonnegative",
           "check_finite_scalar", "check_int", "reject_unknown"]


def _fmt(value) -> str:
    arr = np.asarray(value, dtype=float)
    # a scalar broadcast to n = 1 is reported as the scalar the caller gave
    if arr.size == 1:
        return repr(float(arr.ravel()[0]))
    # full precision, no column padding: the message shows exactly what was received
    return "[" + ", ".join(repr(float(v)) for v in arr.ravel()) + "]"


def as_vector(name: str, value, n: int) -> np.ndarray:
    """Broadcast a scalar or a length-``n`` sequence to a float vector of length ``n``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelTypeError(f"{name} must be a number or a sequence of {n} numbers, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.ndim != 1 or arr.size != n:
        # a sequence must have all n values; only a plain number is repeated for every entry
        want = "1 value" if n == 1 else f"one number (for all {n}) or {n} values"
        raise ParameterError(
            f"inconsistent information to determine size of {name}; expected {want}, received {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {_fmt(arr)}")
    return arr.copy()


def check_positive(name: str, value) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(arr > 0):
        raise ParameterError(f"{name} must be > 0, got {_fmt(value)}")


def check_nonnegative(name: str, value) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all(arr >= 0):
        raise ParameterError(f"{name} must be >= 0, got {_fmt(value)}")


def check_open_unit(name: str, value) -> None:
    arr = np.asarray(value, dtype=float)
    if not np.all((arr > 0) & (arr < 1)):
        raise ParameterError(f"{name} must be in (0, 1), got {_fmt(value)}")


def check_finite_scalar(name: str, value, *, low=None, high=None, low_open=True) -> float:
    """Return ``value`` as float, checking it is finite and inside (low, high)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelTypeError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        bracket = "(" if low_open else "["
        hi = "inf)" if high is None else f"{high}]"
        raise ParameterError(f"{name} must be in {bracket}{low}, {hi}, got {v!r}")
    if high is not None and v > high:
        raise ParameterError(f"{name} must be <= {high}, got {v!r}")
    return v


def check_int(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as int, checking it is an integer (not a bool) inside ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if low is not None and v < low:
        raise ParameterError(f"{name} must be >= {low}, got {v}")
    if high is not None and v > high:
        raise ParameterError(f"{name} must be <= {high}, got {v}")
    return v


def reject_unknown(where: str, kwargs: dict, allowed: Iterable[str]) -> None:
    """Reject keywords that ``where`` does not know, listing the ones it does."""
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ModelTypeError(f"{where} got unknown keyword(s) {unknown}; allowed: {sorted(allowed)}")


def check_bounds(owner: str, bounds, name: str, values, *, what: str = "parameter") -> None:
    """Refuse values of parameter ``name`` (a number or an array) outside ``bounds = (lo, hi, open)``.

    ``lo`` or ``hi`` may be None (no limit); ``open`` excludes the limits. ``bounds`` None: any value.
    ``owner`` starts the message (``"plant 'pendulum'"``).

    Examples
    --------
    >>> check_bounds("plant 'p'", (0.0, None, True), "m", [0.5, 1.0])
    >>> check_bounds("plant 'p'", (0.0, None, True), "m", -1.0)
    Traceback (most recent call last):
    ...
    aftc_sym.core._errors.ParameterError: plant 'p': parameter m must be > 0, got -1.0
    """
    if bounds is None:
        return
    lo, hi, open_ = bounds
    v = np.asarray(values, dtype=float)
    bad = np.zeros(v.shape, dtype=bool)
    if lo is not None:
        bad |= (v <= lo) if open_ else (v < lo)
    if hi is not None:
        bad |= (v >= hi) if open_ else (v > hi)
    if bad.any():
        rng = (f"> {lo:g}" if open_ else f">= {lo:g}") if hi is None else \
            (f"< {hi:g}" if open_ else f"<= {hi:g}") if lo is None else \
            (f"in ({lo:g}, {hi:g})" if open_ else f"in [{lo:g}, {hi:g}]")
        got = v[bad].ravel()
        where = "" if v.ndim == 0 else f" (rows {np.nonzero(bad.ravel())[0][:10].tolist()})"
        raise ParameterError(f"{owner}: {what} {name} must be {rng}, got {float(got[0])!r}{where}")
