"""argparse types and helpers for the ``aftc`` commands: each names what it expected and what it got."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

__all__ = ["finite_float", "positive_float", "nonnegative_float", "positive_int", "nonnegative_int", "thread_count",
           "seed_int", "SEED_MAX", "name_value",
           "name_values",
           "path_with",
           "allow_negative_numbers", "Parser"]

# argparse takes "-1e-3" for an option (its own pattern knows only -1 and -1.5), so that
# "--dt -1e-3" ended in "expected one argument"; this pattern also knows exponents.
_NEGATIVE = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-inf$|^-nan$", re.IGNORECASE)


def allow_negative_numbers(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Let ``parser`` read ``-1e-3`` as a value, so that a bad value gets a message about its range."""
    parser._negative_number_matcher = _NEGATIVE
    parser._has_negative_number_optionals = []
    return parser


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose parsers (and subparsers) read negative numbers in any notation."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        allow_negative_numbers(self)


def finite_float(text: str) -> float:
    """A finite real number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """A finite real number > 0."""
    v = finite_float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def nonnegative_float(text: str) -> float:
    """A finite real number >= 0."""
    v = finite_float(text)
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1 (``1e6`` and ``10_000`` are accepted when they are whole numbers)."""
    try:
        v = int(text.replace("_", ""))
    except ValueError:
        try:
            f = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not (math.isfinite(f) and f.is_integer()):
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        v = int(f)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def thread_count(text: str) -> int:
    """An integer in ``[1, MAX_THREADS]``: the OpenMP threads of a batch (see :mod:`codegen._threads`)."""
    from .._threads import MAX_THREADS

    v = positive_int(text)
    if v > MAX_THREADS:
        raise argparse.ArgumentTypeError(f"must be in [1, {MAX_THREADS}] (the limit MAX_THREADS), got {text!r}")
    return v


#: numpy's generators take seeds of any size, but a seed is also written to JSON and C (uint32 there)
SEED_MAX = 2**32 - 1


def seed_int(text: str) -> int:
    """A random seed: an integer in ``[0, 2**32 - 1]``."""
    try:
        v = int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, {SEED_MAX}], got {text!r}") from None
    if not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {SEED_MAX}], got {text!r}")
    return v


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    if text.strip() in ("0", "0.0", "0e0"):
        return 0
    return positive_int(text)


def name_value(text: str):
    """``NAME=VALUE`` with a finite number for VALUE."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), finite_float(value)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{name.strip()}: {exc}") from None


def name_values(text: str):
    """``NAME=V`` or ``NAME=V1,V2,...`` (one value for every axis, or one per axis), finite numbers."""
    name, sep, values = text.partition("=")
    if not sep or not name.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE or NAME=V1,V2,..., got {text!r}")
    try:
        vals = [finite_float(v) for v in values.split(",")]
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{name.strip()}: {exc}") from None
    return name.strip(), vals[0] if len(vals) == 1 else vals


def path_with(*suffixes):
    """A path whose name ends in one of ``suffixes`` (lower case, as written)."""
    def check(text: str) -> Path:
        p = Path(text)
        if p.suffix not in suffixes:
            raise argparse.ArgumentTypeError(f"file name must end in {' or '.join(suffixes)}, got {text!r}")
        return p
    check.__name__ = "path"
    return check
