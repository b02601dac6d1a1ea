"""What a batch starts from: initial states from a file or a box, per-trajectory parameter tables, memory.

The command line's ``aftc batch`` and ``aftc montecarlo`` read their inputs
here; tables are read strictly by :func:`codegen._tables.load_table`.
"""

from __future__ import annotations

import numpy as np

from aftc_sym import ParameterError
from aftc_sym.simulation._steps import check_memory as free_memory_check

from ._tables import load_table

__all__ = ["state_box", "memory_needed", "check_memory", "initial_states", "param_table", "named_rows"]

#: Bytes per trajectory a batch holds at once, besides the state: parameters, results, padding.
_BYTES_PER_VALUE = 8


def state_box(cl, box) -> np.ndarray:
    """The ``(2n, 2)`` box ``[lo, hi]`` per state: ``box`` as ``LO HI`` for every state or one pair per state.

    None is the plant's own box. Every ``LO`` must be below its ``HI``, and ``HI - LO`` finite.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> state_box(load_model("hps"), [-1, 2]).tolist()
    [[-1.0, 2.0], [-1.0, 2.0]]
    """
    if box is None:
        return np.asarray(cl.plant.box, dtype=float)
    vals = np.asarray(box, dtype=float)
    if vals.size == 2:
        vals = np.tile(vals, cl.nx)
    if vals.size != 2 * cl.nx:
        raise ParameterError(f"--box takes LO HI for every state, or one LO HI pair per state ({cl.nx} pairs: "
                             f"{', '.join(cl.layout.labels('x'))}), got {vals.size} numbers")
    bx = vals.reshape(cl.nx, 2)
    if not np.all(bx[:, 0] < bx[:, 1]):
        raise ParameterError(f"--box needs LO < HI for every state, got {bx.tolist()}")
    with np.errstate(over="ignore"):
        width = bx[:, 1] - bx[:, 0]
    if not np.all(np.isfinite(width)):
        # uniform draws need HI - LO as a double: -1e308 1e308 spans 2e308, which is not one
        raise ParameterError(f"--box needs HI - LO finite (at most {np.finfo(float).max:.4g}) for every state, got "
                             f"{bx.tolist()}")
    return bx


def memory_needed(cl, n_traj: int) -> int:
    """Bytes a batch of ``n_traj`` trajectories holds (states in and out, parameters, settle times)."""
    per = (3 * cl.nxa + 4 * cl.n_params + 4) * _BYTES_PER_VALUE
    return int(n_traj) * per


def check_memory(cl, n_traj: int) -> None:
    """Refuse a batch that would need more than 80 % of the memory this machine has free."""
    free_memory_check(memory_needed(cl, n_traj), f"a batch of {n_traj:,} trajectories",
                      "run fewer trajectories per call")


def initial_states(cl, *, x0_file=None, n=None, seed=0, box=None):
    """``(x0 (N, 2n), description)`` from a file or drawn uniformly from a box."""
    if x0_file is not None:
        _, x0 = load_table(x0_file, columns=list(cl.layout.labels("x")), what="initial-state")
        return x0, {"x0_file": str(x0_file)}
    bx = state_box(cl, box)
    check_memory(cl, n)
    rng = np.random.default_rng(seed)
    return rng.uniform(bx[:, 0], bx[:, 1], (n, cl.nx)), {"n": n, "seed": seed, "box": bx.tolist()}


def param_table(cl, path, n_traj: int, what: str):
    """Per-trajectory parameters from a file: a full (N, n_params) array or ``{name: (N,) array}``."""
    if path is None:
        return None
    names, rows = load_table(path, columns=list(cl.param_names), what=f"{what}-parameter", subset=True)
    if rows.shape[0] != n_traj:
        raise ParameterError(f"{path}: expected {n_traj} rows (one per trajectory), got {rows.shape[0]}")
    return {h: rows[:, j] for j, h in enumerate(names)}


def named_rows(base, names, values: dict, n_traj: int, *, label: str, unknown) -> np.ndarray:
    """``base`` with the named entries of ``values`` set: one row ``(m,)`` where every value is a number, else
    ``(n_traj, m)`` with the per-trajectory ones (``(n_traj,)`` arrays) in their columns.

    The dict form of a batch's ``params``, ``model_params`` and ``gains`` (a batch of a million trajectories
    with shared values then holds no million-row copies). ``label`` names a value in errors (``gains`` ->
    ``gains['k1']``); ``unknown(bad)`` is the error's text for the sorted names ``bad`` not in ``names``.

    Examples
    --------
    >>> named_rows([1.0, 2.0], ("a", "b"), {"b": [3.0, 4.0]}, 2, label="params", unknown=str).tolist()
    [[1.0, 3.0], [1.0, 4.0]]
    """
    bad = sorted(set(values) - set(names))
    if bad:
        raise ParameterError(unknown(bad))
    row, per = np.array(base, dtype=float), {}
    for k, v in values.items():
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{label}[{k!r}] must be a number or an array of shape ({n_traj},), got "
                                 f"{v!r}") from None
        if arr.ndim == 0:
            row[names.index(k)] = arr
        elif arr.shape == (n_traj,):
            per[names.index(k)] = arr
        else:
            raise ParameterError(f"{label}[{k!r}] must be a number or have shape ({n_traj},), got shape "
                                 f"{arr.shape}")
    if not per:
        return row
    out = np.tile(row, (n_traj, 1))
    for i, arr in per.items():
        out[:, i] = arr
    return out
