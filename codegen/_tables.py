"""Reading tables of initial states and parameters from ``.csv`` and ``.npy`` files, strictly.

A table either names its columns in a header row (any order, each name once,
every name known) or has none, and then holds every column in the documented
order. Nothing is guessed: a first row that is neither numbers nor known names,
a cell that is not a number, a short or long row, a non-finite value, an empty
or unreadable file -- each is an error that names the file, the line or row,
and what was expected.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aftc_sym import ParameterError

__all__ = ["load_table"]


def _fail(path, msg: str):
    raise ParameterError(f"{path}: {msg}")


def _load_npy(path: Path, what: str) -> np.ndarray:
    if path.stat().st_size == 0:
        _fail(path, f"the {what} file is empty (0 bytes)")
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc):
            _fail(path, "holds Python objects (a pickle), not a numeric array; save it with numpy.save of a "
                        "float array")
        _fail(path, f"is not a valid .npy array file ({exc})")
    except (OSError, EOFError) as exc:
        _fail(path, f"is not a valid .npy array file ({type(exc).__name__}: {exc})")
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        _fail(path, f"must hold a numeric (float or integer) array, got dtype {getattr(arr, 'dtype', type(arr))}")
    return arr.astype(float)


def _parse_csv(path: Path, what: str, known: list):
    try:
        text = path.read_text(encoding="utf-8-sig")        # a byte-order mark is not part of the first name
    except UnicodeDecodeError:
        _fail(path, f"is not a text (UTF-8) file; a {what} table must be .csv text or .npy")
    rows = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        _fail(path, f"holds no rows (the {what} table is empty)")
    header = None
    first_no, first = rows[0]
    cells = [c.strip() for c in first.split(",")]

    def is_number(c):
        try:
            float(c)
            return True
        except ValueError:
            return False

    if not all(is_number(c) for c in cells):
        unknown = [c for c in cells if c not in known]
        if unknown:
            _fail(path, f"line {first_no} is neither a row of numbers nor a header of known column names: "
                        f"unknown name(s) {unknown}; known: {known}")
        dup = sorted({c for c in cells if cells.count(c) > 1})
        if dup:
            _fail(path, f"header on line {first_no} names column(s) {dup} more than once")
        header, rows = cells, rows[1:]
        if not rows:
            _fail(path, f"has a header but no rows of numbers")
    width = len(header) if header is not None else len(known)
    table = np.empty((len(rows), width))
    for r, (no, ln) in enumerate(rows):
        vals = [c.strip() for c in ln.split(",")]
        if len(vals) != width:
            _fail(path, f"line {no} has {len(vals)} values, expected {width}"
                        + (f" ({', '.join(header)})" if header else f" ({', '.join(known)})"))
        for j, c in enumerate(vals):
            try:
                table[r, j] = float(c)
            except ValueError:
                _fail(path, f"line {no}, column {j + 1}: {c!r} is not a number")
    return header, table, [no for no, _ in rows]


def load_table(path, *, columns, what: str, subset: bool = False):
    """``(names, (N, k) array)`` of a ``.csv`` or ``.npy`` table whose columns are ``columns``.

    Parameters
    ----------
    path : path-like
    columns : sequence of str
        The known column names, in the order of a headerless table.
    what : str
        What the table holds, for messages (``"initial-state"``).
    subset : bool
        A header may name only some of the columns (the others keep their
        defaults); without it a header must name every column.

    Returns
    -------
    names : list of str
        The columns the file gives, in the order of ``columns``.
    table : (N, len(names)) array
        Its values, reordered to that order; every value finite.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "x0.csv"
    >>> _ = f.write_text("x2,x1\\n1,-2\\n0,0.5\\n")
    >>> names, rows = load_table(f, columns=["x1", "x2"], what="initial-state")
    >>> names, rows.tolist()
    (['x1', 'x2'], [[-2.0, 1.0], [0.5, 0.0]])
    """
    path = Path(path)
    known = list(columns)
    if not path.exists():
        _fail(path, f"the {what} file does not exist")
    if path.is_dir():
        _fail(path, f"is a folder, not a {what} file")
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npy"):
        _fail(path, f"a {what} file must end in .csv or .npy")
    try:
        if suffix == ".npy":
            arr = _load_npy(path, what)
            if arr.ndim == 1 and arr.size == len(known):
                arr = arr[None, :]
            if arr.ndim != 2 or arr.shape[1] != len(known) or arr.shape[0] < 1:
                _fail(path, f"must be an (N, {len(known)}) array, one row per trajectory with columns "
                            f"{', '.join(known)}; got shape {arr.shape}")
            header, table, line_of = None, arr, None
        else:
            header, table, line_of = _parse_csv(path, what, known)
    except PermissionError:
        _fail(path, f"the {what} file cannot be read (permission denied)")
    bad = ~np.isfinite(table).all(axis=1)
    if bad.any():
        r = int(np.nonzero(bad)[0][0])
        where = f"line {line_of[r]}" if line_of is not None else f"row {r}"
        _fail(path, f"{where} holds a non-finite value ({', '.join(repr(float(v)) for v in table[r])}); "
                    f"{int(bad.sum())} row(s) do")
    if header is None:
        return known, table
    missing = [c for c in known if c not in header]
    if missing and not subset:
        _fail(path, f"header lacks column(s) {missing}; a {what} table needs {known}")
    names = [c for c in known if c in header]
    return names, table[:, [header.index(c) for c in names]]
