"""A simulated trajectory: numpy arrays plus the options that produced it."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Trajectory"]

_ARRAYS = ("t", "x", "z", "s", "u", "b_hat")


@dataclass(eq=False)
class Trajectory:
    """Closed-loop trajectory on an output grid.

    Attributes
    ----------
    t : (N,) array
    x : (N, 2n) array
        Plant state ``(X1, X2)``.
    z : (N, n) array
        Integral state of Eq. (16).
    s : (N, n) array
        Sliding variable.
    u : (N, n) array
        Control input of Eq. (29).
    b_hat : (N, nb) array
        Adaptive estimates (paper: ``b0_hat, b1_hat``).
    info : dict
        Integrator, switch, rho, dt and the rest of the options used.

    Examples
    --------
    >>> import numpy as np
    >>> tr = Trajectory(t=np.zeros(1), x=np.zeros((1, 2)), z=np.zeros((1, 1)),
    ...                 s=np.zeros((1, 1)), u=np.zeros((1, 1)), b_hat=np.zeros((1, 2)))
    >>> tr.n, tr.columns()
    (1, ['t', 'x1', 'x2', 'z', 's', 'u', 'b0_hat', 'b1_hat'])
    """

    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    s: np.ndarray
    u: np.ndarray
    b_hat: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.z.shape[1]

    @property
    def x1(self) -> np.ndarray:
        return self.x[:, : self.n]

    @property
    def x2(self) -> np.ndarray:
        return self.x[:, self.n :]

    @property
    def x_norm(self) -> np.ndarray:
        return np.linalg.norm(self.x, axis=1)

    @property
    def s_norm(self) -> np.ndarray:
        return np.linalg.norm(self.s, axis=1)

    def columns(self) -> list:
        n, nb = self.n, self.b_hat.shape[1]
        vec = (lambda b: [b]) if n == 1 else (lambda b: [f"{b}_{i}" for i in range(n)])
        return ["t"] + vec("x1") + vec("x2") + vec("z") + vec("s") + vec("u") + [f"b{i}_hat" for i in range(nb)]

    def as_table(self) -> np.ndarray:
        n = self.n
        return np.column_stack([self.t, self.x[:, :n], self.x[:, n:], self.z, self.s, self.u, self.b_hat])

    def first_time_below(self, signal: np.ndarray, tol: float) -> float:
        """First grid time after which ``signal`` stays below ``tol`` to the end; NaN if never."""
        above = np.nonzero(np.asarray(signal) >= tol)[0]
        if above.size == 0:
            return float(self.t[0])
        k = above[-1] + 1
        return float(self.t[k]) if k < self.t.size else float("nan")

    def save(self, path) -> Path:
        """Write ``.csv`` (a header row of column names) or ``.npz`` (arrays + ``info`` as JSON)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".csv":
            with path.open("w", newline="") as fh:
                fh.write("# " + json.dumps(self.info, sort_keys=True) + "\n")
                w = csv.writer(fh)
                w.writerow(self.columns())
                for row in self.as_table():
                    w.writerow([repr(float(v)) for v in row])
        elif path.suffix == ".npz":
            np.savez(path, info=json.dumps(self.info, sort_keys=True), **{k: getattr(self, k) for k in _ARRAYS})
        else:
            raise ValueError(f"path must end in .csv or .npz, got {path.name!r}")
        return path

    @classmethod
    def load(cls, path) -> "Trajectory":
        """Read a file written by :meth:`save`."""
        path = Path(path)
        if path.suffix == ".npz":
            with np.load(path) as data:
                return cls(**{k: data[k] for k in _ARRAYS}, info=json.loads(str(data["info"])))
        if path.suffix == ".csv":
            with path.open() as fh:
                info = json.loads(fh.readline()[2:])
                header = fh.readline().strip().split(",")
                table = np.loadtxt(fh, delimiter=",", ndmin=2)
            n = sum(1 for h in header if h == "z" or h.startswith("z_"))
            i = 1
            parts = {}
            for key, width in (("x", 2 * n), ("z", n), ("s", n), ("u", n)):
                parts[key] = table[:, i : i + width]
                i += width
            return cls(t=table[:, 0], b_hat=table[:, i:], info=info, **parts)
        raise ValueError(f"path must end in .csv or .npz, got {path.name!r}")
