"""A simulated trajectory: numpy arrays plus the options that produced it, and its files.

The files (schema ``aftc.trajectory``, version in ``meta``; the README's
"Result files" lists the keys):

* ``.npz``: ``t``, ``x``, ``u``, ``s``, one ``xc_<block>`` per controller
  block (``xc_z``, ``xc_b_hat``), ``ref`` when tracking, and ``meta`` (JSON).
* ``.csv``: the header row of column names first, then two ``#`` lines (what
  the file is, and ``meta`` as JSON), then one row per sample. The header comes
  first because ``numpy.genfromtxt(names=True)`` takes the first line for the
  names even when it is a comment; ``pandas.read_csv(comment="#")`` and
  ``numpy.genfromtxt(delimiter=",", comments="#", names=True)`` both read it
  as the header and skip the ``#`` lines.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core._errors import ParameterError
from ..core._files import atomic_write
from ..core._layout import axis_names
from ..core._schema import check_schema, schema_meta

__all__ = ["Trajectory", "first_time_below", "SCHEMA"]

#: The kind of file :meth:`Trajectory.save` writes (:data:`aftc_sym.core._schema.SCHEMAS` has its version).
SCHEMA = "aftc.trajectory"


def block_labels(name: str, size: int, n: int | None = None) -> tuple:
    """Column labels of a controller block: ``b0_hat, b1_hat`` for estimates, else ``name`` or ``name_i``."""
    if name == "b_hat":
        return tuple(f"b{i}_hat" for i in range(size))
    return axis_names(name, size)


def first_time_below(t: np.ndarray, signal: np.ndarray, tol: float) -> float:
    """First grid time after which ``signal < tol`` holds to the end; NaN if it does not hold at the end.

    A non-finite value (NaN, inf) counts as *not* below the tolerance, so a
    trajectory that diverged is never reported as settled.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(5.0)
    >>> first_time_below(t, np.array([3, 2, 0.5, 0.1, 0.0]), 1.0)
    2.0
    >>> first_time_below(t, np.array([0, 0, 0, np.nan, np.nan]), 1.0)
    nan
    """
    sig = np.asarray(signal, dtype=float)
    above = np.nonzero(~(sig < tol))[0]          # NaN is not < tol
    if above.size == 0:
        return float(t[0])
    k = above[-1] + 1
    return float(t[k]) if k < t.size else float("nan")


@dataclass(eq=False)
class Trajectory:
    """Closed-loop trajectory on an output grid.

    Attributes
    ----------
    t : (N,) array
    x : (N, 2n) array
        Plant state ``(X1, X2)``.
    u : (N, n) array
        Control input.
    s : (N, n) array
        Sliding variable.
    xc : dict of str to (N, k) arrays
        The controller's state by block, in order (AFTC: ``z`` of Eq. (16) and
        the estimates ``b_hat`` of Eqs. (30)-(31)).
    info : dict
        Integrator, switch, rho, dt and the rest of the options used.
    ref : (N, 3n) array, optional
        ``R, R', R''`` of a tracking run.

    Examples
    --------
    >>> import numpy as np
    >>> tr = Trajectory(t=np.zeros(1), x=np.zeros((1, 2)), u=np.zeros((1, 1)), s=np.zeros((1, 1)),
    ...                 xc={"z": np.zeros((1, 1)), "b_hat": np.zeros((1, 2))})
    >>> tr.n, tr.columns()
    (1, ['t', 'x1', 'x2', 's', 'u', 'z', 'b0_hat', 'b1_hat'])
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    s: np.ndarray
    xc: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    ref: np.ndarray | None = None

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float)
        n_t = self.t.size
        for name in ("x", "u", "s"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.ndim != 2 or a.shape[0] != n_t:
                raise ParameterError(f"Trajectory.{name} must have shape ({n_t}, k), got {a.shape}")
            setattr(self, name, a)
        self.xc = {k: np.asarray(v, dtype=float).reshape(n_t, -1) for k, v in dict(self.xc).items()}
        if self.ref is not None:
            self.ref = np.asarray(self.ref, dtype=float).reshape(n_t, -1)

    @property
    def n(self) -> int:
        return self.u.shape[1]

    @property
    def x1(self) -> np.ndarray:
        return self.x[:, : self.n]

    @property
    def x2(self) -> np.ndarray:
        return self.x[:, self.n:]

    def block(self, name: str) -> np.ndarray:
        """A controller block, or an ``(N, 0)`` array if this controller has none of that name."""
        return self.xc.get(name, np.zeros((self.t.size, 0)))

    @property
    def z(self) -> np.ndarray:
        return self.block("z")

    @property
    def b_hat(self) -> np.ndarray:
        return self.block("b_hat")

    @property
    def e(self) -> np.ndarray:
        """Tracking error ``(E1, E2) = x - (R, R')``; the state itself for regulation."""
        if self.ref is None:
            return self.x
        return self.x - self.ref[:, : 2 * self.n]

    @property
    def x_norm(self) -> np.ndarray:
        return np.linalg.norm(self.x, axis=1)

    @property
    def e1_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e[:, : self.n], axis=1)

    @property
    def s_norm(self) -> np.ndarray:
        return np.linalg.norm(self.s, axis=1)

    @property
    def finite(self) -> bool:
        """True when every state, input and controller value of the run is finite."""
        return bool(np.isfinite(self.as_table()).all())

    def columns(self) -> list:
        n = self.n
        cols = ["t", *axis_names("x1", n), *axis_names("x2", n), *axis_names("s", n), *axis_names("u", n)]
        for name, a in self.xc.items():
            cols += block_labels(name, a.shape[1], n)
        if self.ref is not None:
            cols += [*axis_names("r", n), *axis_names("rd", n), *axis_names("rdd", n)]
        return cols

    def as_table(self) -> np.ndarray:
        parts = [self.t[:, None], self.x, self.s, self.u, *self.xc.values()]
        if self.ref is not None:
            parts.append(self.ref)
        return np.hstack(parts)

    def first_time_below(self, signal: np.ndarray, tol: float) -> float:
        """First grid time after which ``signal`` stays below ``tol`` to the end; NaN if never."""
        return first_time_below(self.t, signal, tol)

    def _meta(self) -> dict:
        return {**schema_meta(SCHEMA), "info": self.info,
                "blocks": [[k, int(v.shape[1])] for k, v in self.xc.items()],
                "n": self.n, "tracking": self.ref is not None}

    def to_pandas(self):
        """The trajectory as a ``pandas.DataFrame``: one row per sample, the columns of :meth:`columns`.

        The same table as the CSV file (``pandas.read_csv(path, comment="#")``
        reads it back equal); ``df.attrs["meta"]`` holds the metadata (the
        ``info`` of the run, the controller blocks). pandas is optional:
        ``pip install pandas`` (or the ``aftc[pandas]`` extra).

        Examples
        --------
        >>> from aftc_sym import paper_closed_loop, simulate
        >>> df = simulate(paper_closed_loop(), t_final=0.01, dt=1e-3).to_pandas()
        >>> list(df.columns)
        ['t', 'x1', 'x2', 's', 'u', 'z', 'b0_hat', 'b1_hat']
        >>> len(df), df.attrs["meta"]["info"]["method"]
        (11, 'rk4')
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Trajectory.to_pandas needs pandas, which is not installed: pip install pandas "
                              "(or the aftc[pandas] extra)") from None
        df = pd.DataFrame(self.as_table(), columns=self.columns())
        df.attrs["meta"] = json.loads(json.dumps(self._meta(), default=_json_default))
        return df

    def save(self, path) -> Path:
        """Write ``.csv`` (a header row of column names, ``#`` lines with the metadata, the rows) or ``.npz``.

        See the module's docstring for the layout of both. The file is written
        to a temporary name in the same folder and renamed into place, so an
        interrupted or failed save leaves any earlier file of that name as it
        was.
        """
        path = Path(path)
        suffix = path.suffix
        if suffix not in (".csv", ".npz"):
            raise ParameterError(f"path must end in .csv or .npz (lower case), got {path.name!r}")
        if suffix == ".csv":
            buf = io.StringIO(newline="")
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(self.columns())
            buf.write(f"{_CSV_NOTE}\n")
            buf.write("# " + json.dumps(self._meta(), sort_keys=True, default=_json_default) + "\n")
            for row in self.as_table():
                w.writerow([repr(float(v)) for v in row])
            return atomic_write(path, buf.getvalue().encode())
        arrays = {"t": self.t, "x": self.x, "u": self.u, "s": self.s,
                  **{f"xc_{k}": v for k, v in self.xc.items()}}
        if self.ref is not None:
            arrays["ref"] = self.ref
        meta = json.dumps(self._meta(), sort_keys=True, default=_json_default)
        return atomic_write(path, lambda fh: np.savez(fh, meta=meta, **arrays))

    @classmethod
    def load(cls, path) -> "Trajectory":
        """Read a file written by :meth:`save`."""
        path = Path(path)
        if path.suffix == ".npz":
            with np.load(path) as data:
                meta = json.loads(str(data["meta"]))
                check_schema(meta, SCHEMA, path)
                xc = {k: data[f"xc_{k}"] for k, _ in meta["blocks"]}
                ref = data["ref"] if "ref" in data.files else None
                return cls(t=data["t"], x=data["x"], u=data["u"], s=data["s"], xc=xc, info=meta["info"], ref=ref)
        if path.suffix == ".csv":
            meta, header, table = _read_csv(path)
            check_schema(meta, SCHEMA, path)
            n = int(meta["n"])
            if table.shape[1] != len(header):
                raise ParameterError(f"{path}: {len(header)} column names but rows of {table.shape[1]} values")
            col = {h: i for i, h in enumerate(header)}

            def take(names):
                return table[:, [col[c] for c in names]]

            xc = {k: take(block_labels(k, size, n)) for k, size in meta["blocks"]}
            ref = take([*axis_names("r", n), *axis_names("rd", n), *axis_names("rdd", n)]) \
                if meta.get("tracking") else None
            return cls(t=table[:, col["t"]], x=take([*axis_names("x1", n), *axis_names("x2", n)]),
                       u=take(axis_names("u", n)), s=take(axis_names("s", n)), xc=xc, info=meta["info"], ref=ref)
        raise ParameterError(f"path must end in .csv or .npz, got {path.name!r}")


_CSV_NOTE = ("# aftc trajectory: the line above names the columns, the next line is the metadata as JSON; read with "
             "pandas.read_csv(path, comment='#') or numpy.genfromtxt(path, delimiter=',', comments='#', names=True)")


def _read_csv(path: Path) -> tuple:
    """``(meta, header, table)`` of a trajectory CSV: the header first and ``#`` lines after it, or (as
    written before the schema was versioned) the JSON line first and the header after it."""
    with path.open() as fh:
        lines = fh.read().splitlines()
    if lines and lines[0].startswith("# "):          # the earlier layout: JSON line, header, rows
        meta_lines, header_line, rows = [lines[0]], lines[1] if len(lines) > 1 else "", lines[2:]
    else:
        header_line = lines[0] if lines else ""
        rest = lines[1:]
        meta_lines = [ln for ln in rest if ln.startswith("# {")]
        rows = [ln for ln in rest if not ln.startswith("#")]
    if not meta_lines:
        raise ParameterError(f"{path}: not a trajectory written by Trajectory.save (no '# {{...}}' metadata line)")
    meta = json.loads(meta_lines[0][2:])
    header = header_line.strip().split(",")
    table = np.loadtxt(rows, delimiter=",", ndmin=2) if rows else np.zeros((0, len(header)))
    return meta, header, table


def _json_default(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return str(v)
