"""Read the C example's printed trajectory and measure how far it is from another one.

The C programs print a JSON comment line, the column line (the order of
:meth:`Trajectory.columns`: ``t``, the state, ``s``, ``u``, the controller's
blocks, the reference), one row per sample with ``%.17g`` (exact for double
and float) and a closing ``# end N samples`` line, so a truncated run is
detected rather than compared. Other comment lines (``# count``) carry extra
measurements and are returned in ``info``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np

from aftc_sym import ParameterError, Trajectory

__all__ = ["ColumnError", "parse_output", "sign_disagreements", "trajectory_errors"]


def _family(col: str) -> str:
    """The block a column belongs to: ``x1_0`` -> ``x1``, ``b1_hat`` -> ``b_hat``, ``z`` -> ``z``."""
    if re.fullmatch(r"b\d+_hat", col):
        return "b_hat"
    m = re.fullmatch(r"([a-z][a-z0-9]*?)(?:_\d+)?", col)
    return m.group(1) if m else col


def parse_output(text: str) -> Trajectory:
    """Turn the printed output of ``main_host`` or ``main_m4`` into a :class:`Trajectory`.

    Examples
    --------
    >>> tr = parse_output('# {"source": "demo"}\\nt,x1,x2,s,u,z,b0_hat,b1_hat\\n'
    ...                   '0,-2,1,1,28.5,0,0,0\\n# end 1 samples\\n')
    >>> tr.info["source"], float(tr.u[0, 0]), tr.b_hat.shape
    ('demo', 28.5, (1, 2))
    """
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    comments = [ln for ln in lines if ln.startswith("#")]
    errors = [ln for ln in comments if ln.startswith("# error")]
    if errors:
        raise ParameterError(f"the C program reported: {errors[0][2:]}")
    if not comments or not comments[0].startswith("# {"):
        raise ParameterError("output does not start with the JSON comment line; is this main_host/main_m4 output?")
    info = json.loads(comments[0][2:])
    for ln in comments[1:]:
        m = re.match(r"# (\w+) (\{.*\})$", ln)
        if m:
            info[m.group(1)] = json.loads(m.group(2))
    header_at = next((i for i, ln in enumerate(lines) if ln.startswith("t,")), None)
    if header_at is None:
        raise ParameterError("output has no column line starting with 't,'")
    columns = lines[header_at].split(",")
    rows = [ln for ln in lines[header_at + 1 :] if not ln.startswith("#")]
    end = [ln for ln in comments if ln.startswith("# end ")]
    if not end:
        raise ParameterError(f"output is truncated: no '# end' line after {len(rows)} rows")
    table = np.array([[float(v) for v in row.split(",")] for row in rows], dtype=float).reshape(-1, len(columns))
    groups: dict = {}
    for i, c in enumerate(columns[1:], start=1):
        groups.setdefault(_family(c), []).append(i)
    pick = {k: table[:, v] for k, v in groups.items()}
    x = np.hstack([pick.pop("x1"), pick.pop("x2")])
    u, s = pick.pop("u"), pick.pop("s")
    ref = None
    if "r" in pick:
        ref = np.hstack([pick.pop("r"), pick.pop("rd"), pick.pop("rdd")])
    return Trajectory(t=table[:, 0], x=x, u=u, s=s, xc=pick, info=info, ref=ref)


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
        raise ParameterError(f"trajectories have {a.t.size} and {ref.t.size} samples")
    if a.columns() != ref.columns():
        raise ParameterError(f"trajectories have different columns: {a.columns()} and {ref.columns()}")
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
