"""The versions of the toolkit's result files, recorded in each file's ``meta`` and checked on reading.

A version counts changes that break a reader of the documented keys (a key
renamed, removed or given another shape or meaning); adding a key does not
change it. Files written before the version was recorded carry none and read
as version 0, whose keys are those of version 1. The README's "Result files"
section lists the keys of each kind.
"""

from __future__ import annotations

from ._errors import ParameterError

__all__ = ["SCHEMAS", "schema_meta", "check_schema"]

#: Kind of result file -> the version this toolkit writes (and the newest it reads).
SCHEMAS = {"aftc.trajectory": 1, "aftc.batch": 1, "aftc.montecarlo": 1, "aftc.tune": 1}


def schema_meta(kind: str) -> dict:
    """``{"schema": kind, "schema_version": v}`` for a file of ``kind`` written now.

    Examples
    --------
    >>> schema_meta("aftc.batch")
    {'schema': 'aftc.batch', 'schema_version': 1}
    """
    return {"schema": kind, "schema_version": SCHEMAS[kind]}


def check_schema(meta: dict, kind: str, where) -> int:
    """The version of a file's ``meta``; an error if it is another kind or newer than this toolkit reads.

    Examples
    --------
    >>> check_schema({"schema": "aftc.batch", "schema_version": 1}, "aftc.batch", "r.npz")
    1
    >>> check_schema({}, "aftc.batch", "old.npz")      # written before versions were recorded
    0
    >>> check_schema({"schema": "aftc.batch", "schema_version": 9}, "aftc.batch", "r.npz")
    Traceback (most recent call last):
    ...
    aftc_sym.core._errors.ParameterError: r.npz: schema_version of an aftc.batch file must be <= 1 (...), got 9
    """
    got = meta.get("schema", kind)
    if got != kind:
        raise ParameterError(f"{where}: expected an {kind} file, got schema {got!r}")
    version = meta.get("schema_version", 0)
    if not isinstance(version, int) or isinstance(version, bool) or version < 0:
        raise ParameterError(f"{where}: schema_version must be an integer >= 0, got {version!r}")
    if version > SCHEMAS[kind]:
        raise ParameterError(f"{where}: schema_version of an {kind} file must be <= {SCHEMAS[kind]} (what this aftc "
                             f"reads; a newer aftc wrote it), got {version}")
    return version
