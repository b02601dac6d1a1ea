"""Read the C example's printed trajectory and measure how far it is from another one.

The C programs print a JSON comment line, the column line
``t,x1,x2,z,s,u,b0_hat,b1_hat`` (the order of :meth:`Trajectory.columns`),
one row per sample with ``%.17g`` (exact for double and float) and a closing
``# end N samples`` line, so a truncated run is detected rather than compared.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from aftc_sym import Trajectory

__all__ = ["ColumnError", "parse_output", "sign_disagreements", "trajectory_errors"]


def parse_output(text: str) -> Trajectory:
    """Turn the printed output of ``main_host`` or ``main_m4`` into a :class:`Trajectory`.

    Examples
    --------
    >>> tr = parse_output('# {"source": "demo"}\\nt,x1,x2,z,s,u,b0_hat,b1_hat\\n'
    ...                   '0,-2,1,0,1,28.5,0,0\\n# end 1 samples\\n')
    >>> tr.info["source"], float(tr.u[0, 0]), tr.b_hat.shape
    ('demo', 28.5, (1, 2))
    """
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    comments = [ln for ln in lines if ln.startswith("#")]
    errors = [ln for ln in comments if ln.startswith("# error")]
    if errors:
        raise ValueError(f"the C program reported: {errors[0][2:]}")
    if not comments or not comments[0].startswith("# {"):
        raise ValueError("output does not start with the JSON comment line; is this main_host/main_m4 output?")
    info = json.loads(comments[0][2:])
    header_at = next((i for i, ln in enumerate(lines) if ln.startswith("t,")), None)
    if header_at is None:
        raise ValueError("output has no column line starting with 't,'")
    columns = lines[header_at].split(",")
    rows = [ln for ln in lines[header_at + 1 :] if not ln.startswith("#")]
    end = [ln for ln in comments if ln.startswith("# end ")]
    if not end:
        raise ValueError(f"output is truncated: no '# end' line after {len(rows)} rows")
    table = np.array([[float(v) for v in row.split(",")] for row in rows], dtype=float).reshape(-1, len(columns))
    col = {name: table[:, i] for i, name in enumerate(columns)}
    n = sum(1 for c in columns if c == "z" or c.startswith("z_"))

    def pick(base):
        return np.column_stack([col[c] for c in columns if c == base or c.startswith(base + "_")])

    b_hat = np.column_stack([col[c] for c in columns if c.startswith("b") and c.endswith("_hat")])
    x = np.hstack([pick("x1"), pick("x2")])
    if x.shape[1] != 2 * n:
        raise ValueError(f"columns {columns} do not describe a state of dimension 2n = {2 * n}")
    return Trajectory(t=col["t"], x=x, z=pick("z"), s=pick("s"), u=pick("u"), b_hat=b_hat, info=info)


@dataclass(frozen=True)
class ColumnError:
    """Largest difference in one column: absolute, and relative to the reference column's largest magnitude."""

    column: str
    max_abs: float
    max_scaled: float
    at_t: float


def trajectory_errors(a: Trajectory, ref: Trajectory) -> list:
    """Per column of :meth:`Trajectory.columns` (``t`` included), the :class:`ColumnError` of ``a``.

    The relative figure divides by ``max |ref column|``: the signals cross
    zero (``s``, ``u``, the state), where a pointwise relative error means
    nothing.
    """
    if a.t.shape != ref.t.shape:
        raise ValueError(f"trajectories have {a.t.size} and {ref.t.size} samples")
    A, R = a.as_table(), ref.as_table()
    out = []
    for i, name in enumerate(ref.columns()):
        d = np.abs(A[:, i] - R[:, i])
        k = int(np.argmax(d))
        scale = float(np.max(np.abs(R[:, i])))
        out.append(ColumnError(name, float(d[k]), float(d[k] / scale) if scale > 0 else float(d[k]),
                               float(ref.t[k])))
    return out


def sign_disagreements(a: Trajectory, ref: Trajectory) -> np.ndarray:
    """Boolean mask of the samples where ``sign(s)`` of ``a`` and ``ref`` differ (any element)."""
    return np.any(np.sign(a.s) != np.sign(ref.s), axis=1)
