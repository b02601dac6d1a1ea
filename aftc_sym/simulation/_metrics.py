"""Measures of a closed-loop trajectory, vectorised over batches: the numbers every report uses.

Every function takes the output grid ``t`` (shape ``(N,)``) and signals whose
last two axes are ``(N, k)`` (time, component); leading axes are
trajectories, so one call measures a whole batch. Results have the leading
shape (a float for one trajectory). A non-finite sample is never counted as
good: a trajectory that diverged has no settle time, its integrals are NaN and
its ``u_max`` is infinite.

Definitions (``||.||`` is the Euclidean norm over the components):

* ``settle_time``: the first grid time after which ``||x|| < tol`` holds to
  the end (:data:`SETTLE_TOL` = 1e-3, as ``summary.json``); NaN if it does not
  hold at the end.
* ``reach_time``: the same for ``||s||`` and :data:`REACH_TOL` = 1e-2.
* ``iae``, ``ise``: trapezoid integrals of ``||x1||_1 = sum |x1_i|`` and of
  ``||x1||^2``.
* ``energy``: trapezoid integral of ``||u||^2``.
* ``u_max``: ``max |u_i|`` over the run.
* ``chatter``: total variation ``sum_k ||u_{k+1} - u_k||_1`` over the run,
  divided by its duration (units of ``u`` per second): 0 for a smooth
  constant, large when the control switches at every step.
* ``singular``: a non-finite ``u`` anywhere, or ``|u|`` above
  :data:`SINGULAR_U` (1e6).
* ``nonfinite_at``: the time of the first non-finite ``u``; NaN if none.
"""

from __future__ import annotations

import numpy as np

from ..core._errors import ParameterError

__all__ = ["SETTLE_TOL", "REACH_TOL", "SINGULAR_U", "METRICS", "settle_time", "reach_time", "iae", "ise", "energy",
           "u_max", "chatter", "singular", "nonfinite_at", "time_below", "trajectory_metrics"]

#: ``||x||`` threshold of the settle time.
SETTLE_TOL = 1e-3
#: ``||s||`` threshold of the reach time (the sign law keeps ``s`` in a band of width ~ gain * dt).
REACH_TOL = 1e-2
#: ``|u|`` above this counts as a singular control (the paper's example needs |u| < 40).
SINGULAR_U = 1e6

#: The names :func:`trajectory_metrics` returns, in report order.
METRICS = ("settle_time", "reach_time", "iae", "ise", "energy", "u_max", "chatter", "b_hat_final", "singular",
           "nonfinite_at")


def _grid(t, a, what: str):
    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    if t.ndim != 1 or t.size < 1:
        raise ParameterError(f"t must be a 1-D grid with at least one point, got shape {t.shape}")
    if a.ndim < 2 or a.shape[-2] != t.size:
        raise ParameterError(f"{what} must have shape (..., {t.size}, k) on the grid t, got {a.shape}")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ParameterError("t must be strictly increasing")
    return t, a


def _norm(a):
    return np.sqrt(np.sum(a * a, axis=-1))


def time_below(t, signal, tol: float):
    """First grid time after which ``signal < tol`` holds to the end, per trajectory; NaN if not at the end.

    ``signal`` has shape ``(..., N)``. NaN and inf are not below any tolerance.

    Examples
    --------
    >>> time_below(np.arange(4.0), np.array([[3, 0.1, 2, 0.5], [0, 0, 0, 0], [1, 1, 0, np.nan]]), 1.0)
    array([ 3.,  0., nan])
    """
    t = np.asarray(t, dtype=float)
    sig = np.asarray(signal, dtype=float)
    if not (isinstance(tol, (int, float, np.floating)) and np.isfinite(tol) and tol > 0):
        raise ParameterError(f"tol must be a finite number > 0, got {tol!r}")
    bad = ~(sig < tol)                                   # NaN is not < tol
    n = sig.shape[-1]
    any_bad = bad.any(axis=-1)
    last_bad = n - 1 - np.argmax(bad[..., ::-1], axis=-1)
    k = np.where(any_bad, last_bad + 1, 0)
    out = np.where(k < n, t[np.minimum(k, n - 1)], np.nan)
    return out if out.ndim else float(out)


def settle_time(t, x, tol: float = SETTLE_TOL):
    """First time after which ``||x|| < tol`` to the end (``x``: ``(..., N, 2n)``).

    Examples
    --------
    >>> t = np.linspace(0, 4, 5)
    >>> settle_time(t, np.array([[1.0, 0], [0.5, 0], [0, 1e-4], [0, 0], [0, 0]]))
    2.0
    """
    t, x = _grid(t, x, "x")
    return time_below(t, _norm(x), tol)


def reach_time(t, s, tol: float = REACH_TOL):
    """First time after which ``||s|| < tol`` to the end (``s``: ``(..., N, n)``)."""
    t, s = _grid(t, s, "s")
    return time_below(t, _norm(s), tol)


def _trapz(t, y):
    # y (..., N); nan propagates, so a diverged run has no integral
    if t.size < 2:
        return np.zeros(y.shape[:-1]) if y.ndim > 1 else 0.0
    dt = np.diff(t)
    out = np.sum(0.5 * (y[..., 1:] + y[..., :-1]) * dt, axis=-1)
    return out if np.ndim(out) else float(out)


def iae(t, x1):
    """``int ||x1(t)||_1 dt`` (trapezoid): integral of absolute error.

    Examples
    --------
    >>> t = np.linspace(0, 1, 11)
    >>> round(iae(t, -np.ones((11, 1))), 12)
    1.0
    """
    t, x1 = _grid(t, x1, "x1")
    return _trapz(t, np.sum(np.abs(x1), axis=-1))


def ise(t, x1):
    """``int ||x1(t)||^2 dt`` (trapezoid): integral of squared error."""
    t, x1 = _grid(t, x1, "x1")
    return _trapz(t, np.sum(x1 * x1, axis=-1))


def energy(t, u):
    """``int ||u(t)||^2 dt`` (trapezoid, ``u`` sampled on the output grid)."""
    t, u = _grid(t, u, "u")
    return _trapz(t, np.sum(u * u, axis=-1))


def u_max(u):
    """``max |u_i|`` over time and components; inf where any sample is non-finite.

    Examples
    --------
    >>> u_max(np.array([[1.0], [-3.0]])), u_max(np.array([[1.0], [np.nan]]))
    (3.0, inf)
    """
    u = np.asarray(u, dtype=float)
    a = np.where(np.isfinite(u), np.abs(u), np.inf)
    out = a.max(axis=(-2, -1))
    return out if np.ndim(out) else float(out)


def chatter(t, u):
    """Total variation of ``u`` per second: ``sum_k ||u_{k+1} - u_k||_1 / (t_N - t_0)``.

    Examples
    --------
    >>> t = np.linspace(0, 2, 5)
    >>> chatter(t, np.array([[1.0], [-1.0], [1.0], [-1.0], [1.0]]))
    4.0
    """
    t, u = _grid(t, u, "u")
    if t.size < 2:
        return np.zeros(u.shape[:-2]) if u.ndim > 2 else 0.0
    tv = np.sum(np.abs(np.diff(u, axis=-2)), axis=(-2, -1))
    out = tv / (t[-1] - t[0])
    return out if np.ndim(out) else float(out)


def singular(u, threshold: float = SINGULAR_U):
    """True where ``u`` is non-finite anywhere or ``|u| > threshold``.

    Examples
    --------
    >>> singular(np.array([[[1.0], [2e6]], [[1.0], [2.0]]])).tolist()
    [True, False]
    """
    if not (np.isfinite(threshold) and threshold > 0):
        raise ParameterError(f"threshold must be a finite number > 0, got {threshold!r}")
    u = np.asarray(u, dtype=float)
    out = ~np.all(np.isfinite(u) & (np.abs(u) <= threshold), axis=(-2, -1))
    return out if np.ndim(out) else bool(out)


def nonfinite_at(t, u):
    """Time of the first non-finite ``u`` (any component); NaN where ``u`` is finite throughout.

    Examples
    --------
    >>> nonfinite_at(np.arange(3.0), np.array([[0.0], [np.inf], [np.nan]]))
    1.0
    """
    t, u = _grid(t, u, "u")
    bad = ~np.all(np.isfinite(u), axis=-1)
    first = np.argmax(bad, axis=-1)
    out = np.where(bad.any(axis=-1), t[first], np.nan)
    return out if np.ndim(out) else float(out)


def trajectory_metrics(tr, *, settle_tol: float = SETTLE_TOL, reach_tol: float = REACH_TOL,
                       singular_u: float = SINGULAR_U) -> dict:
    """Every metric of :data:`METRICS` for one :class:`~aftc_sym.Trajectory`, as JSON-ready values.

    Tracking runs measure the error ``E = X - (R, R')`` where the trajectory
    has a reference. NaN becomes None; ``b_hat_final`` is None for a
    controller without estimates.
    """
    x = tr.e
    n = tr.n
    vals = {
        "settle_time": settle_time(tr.t, x, settle_tol),
        "reach_time": reach_time(tr.t, tr.s, reach_tol),
        "iae": iae(tr.t, x[:, :n]),
        "ise": ise(tr.t, x[:, :n]),
        "energy": energy(tr.t, tr.u),
        "u_max": u_max(tr.u),
        "chatter": chatter(tr.t, tr.u),
        "b_hat_final": tr.b_hat[-1].tolist() if tr.b_hat.shape[1] else None,
        "singular": singular(tr.u, singular_u),
        "nonfinite_at": nonfinite_at(tr.t, tr.u),
    }
    return {k: _json_number(v) for k, v in vals.items()}


def _json_number(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if v is None:
        return v
    if isinstance(v, list):
        return [_json_number(e) for e in v]
    v = float(v)
    if np.isnan(v):
        return None
    if np.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v
