"""Measures of a closed-loop trajectory, vectorised over batches: the numbers every report uses.

Every function takes the output grid ``t`` (shape ``(N,)``) and signals whose
last two axes are ``(N, k)`` (time, component); leading axes are
trajectories, so one call measures a whole batch. Results have the leading
shape (a float for one trajectory). A non-finite sample is never counted as
good: a trajectory that diverged has no settle time, its integrals are NaN and
its ``u_max`` is infinite.

Definitions (``||.||`` is the Euclidean norm over the components):

* ``settle_time``: the first grid time ``t_s`` after which the state stays
  below the settle tolerance to the end, provided it stays there for at least
  the minimum dwell (``t_end - t_s >= dwell``); NaN otherwise. The tolerance is
  one number ``TOL`` (``||x|| < TOL``, :data:`SETTLE_TOL` = 1e-3 by default) or
  two, ``(TOL1, TOL2)`` (``||x1|| < TOL1`` and ``||x2|| < TOL2``: positions and
  rates in their own units); the dwell defaults to :data:`SETTLE_DWELL` s or
  :data:`SETTLE_DWELL_FRACTION` of the horizon, whichever is smaller
  (:func:`default_dwell`). A trajectory below the tolerance at the end but for
  less than the dwell is *late*: not settled.
* ``marginal`` (:func:`settle_verdicts`): the settled verdict changes when the
  tolerance is halved or doubled (:data:`MARGINAL_FACTORS`): the verdict then
  says more about the tolerance than about the loop (the sign law keeps the
  state in a band of width ~ gain * dt, which may sit on the tolerance).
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
# the tolerance itself and its checks sit in core: a plant declares its own default
from ..core._settle import SETTLE_TOL, check_settle_tol, describe_settle_tol, settle_tol_json

__all__ = ["SETTLE_TOL", "SETTLE_DWELL", "SETTLE_DWELL_FRACTION", "MARGINAL_FACTORS", "REACH_TOL", "SINGULAR_U",
           "METRICS", "settle_time", "reach_time", "iae", "ise", "energy", "u_max", "chatter", "singular",
           "nonfinite_at", "time_below", "trajectory_metrics", "check_settle_tol", "default_dwell", "settle_ratio",
           "settle_entries", "settle_verdicts", "verdicts_from_entries", "settle_weights", "describe_settle_tol",
           "resolve_settle_tol", "check_dwell", "settle_tol_json"]

#: Longest minimum dwell below the tolerance of a settled trajectory, in s.
SETTLE_DWELL = 0.5
#: The minimum dwell as a fraction of the horizon, where that is shorter than :data:`SETTLE_DWELL`.
SETTLE_DWELL_FRACTION = 0.1
#: A trajectory is marginal when its verdict at ``tol * f`` differs from the one at ``tol`` for one of these f.
MARGINAL_FACTORS = (0.5, 2.0)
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


def resolve_settle_tol(tol=None, plant=None) -> tuple:
    """``tol`` checked, else the plant's declared ``settle_tol``, else ``(SETTLE_TOL,)``."""
    if tol is not None:
        return check_settle_tol(tol)
    declared = getattr(plant, "settle_tol", ()) if plant is not None else ()
    return tuple(declared) if declared else (SETTLE_TOL,)


def default_dwell(horizon: float) -> float:
    """The minimum dwell of a settled trajectory: ``min(SETTLE_DWELL, SETTLE_DWELL_FRACTION * horizon)``.

    Examples
    --------
    >>> default_dwell(10.0), default_dwell(2.0)
    (0.5, 0.2)
    """
    if not (np.isfinite(horizon) and horizon >= 0):
        raise ParameterError(f"horizon must be a finite number >= 0, got {horizon!r}")
    return float(min(SETTLE_DWELL, SETTLE_DWELL_FRACTION * float(horizon)))


def check_dwell(dwell, horizon: float) -> float:
    """``dwell`` checked (a finite number >= 0, in s), or :func:`default_dwell` of ``horizon`` for None."""
    if dwell is None:
        return default_dwell(horizon)
    if isinstance(dwell, (bool, np.bool_)) or not isinstance(dwell, (int, float, np.integer, np.floating)) \
            or not np.isfinite(dwell) or dwell < 0:
        raise ParameterError(f"dwell must be a finite number >= 0 (s), got {dwell!r}")
    return float(dwell)


def settle_weights(tol) -> tuple:
    """The four weights the compiled kernels take for a settle tolerance.

    With ``a = ||x1||^2`` and ``b = ||x2||^2`` the kernels form
    ``q1 = w0 a + w1 b`` and ``q2 = w2 a + w3 b`` and count a sample below
    ``f * tol`` where ``q1 < f^2`` and ``q2 < f^2``: one tolerance gives
    ``q1 = ||x||^2 / TOL^2`` and ``q2 = 0``, two give ``q1 = ||x1||^2 / TOL1^2``
    and ``q2 = ||x2||^2 / TOL2^2``. A NaN or inf state makes ``q1`` or ``q2``
    NaN or inf, never below.
    """
    tol = check_settle_tol(tol)
    if len(tol) == 1:
        w = 1.0 / tol[0] ** 2
        return (w, w, 0.0, 0.0)
    return (1.0 / tol[0] ** 2, 0.0, 0.0, 1.0 / tol[1] ** 2)


def settle_ratio(x, tol=SETTLE_TOL):
    """``||x|| / TOL``, or ``max(||x1|| / TOL1, ||x2|| / TOL2)``, per sample (``x``: ``(..., N, 2n)``).

    The state is below ``f`` times the tolerance exactly where this is below
    ``f``. NaN where the state is NaN.
    """
    tol = check_settle_tol(tol)
    x = np.asarray(x, dtype=float)
    if len(tol) == 1:
        return _norm(x) / tol[0]
    k = x.shape[-1]
    if k % 2:
        raise ParameterError(f"two settle tolerances need a state (x1, x2) of even length, got {k} components")
    h = k // 2
    # np.maximum (not fmax) keeps a NaN of either block: a NaN state is never below
    return np.maximum(_norm(x[..., :h]) / tol[0], _norm(x[..., h:]) / tol[1])


def settle_entries(t, x, tol=SETTLE_TOL, factors=(MARGINAL_FACTORS[0], 1.0, MARGINAL_FACTORS[1])):
    """First grid time after which the state stays below ``f * tol`` to the end, per factor; no dwell.

    Returns an array of shape ``(..., len(factors))``; NaN where the state is
    not below at the end.
    """
    t, x = _grid(t, x, "x")
    q = settle_ratio(x, tol)
    return np.stack([np.asarray(time_below(t, q, float(f))) for f in factors], axis=-1)


def verdicts_from_entries(entries, t_end: float, dwell: float, finite=None) -> dict:
    """Settle times, late and marginal flags from entry times at ``tol/2``, ``tol`` and ``2 tol``.

    Parameters
    ----------
    entries : (..., 3) array
        First times after which the state stays below half, one and two times
        the tolerance to the end (NaN: not below at the end), as
        :func:`settle_entries` or the compiled kernels return them.
    t_end : float
        The last grid time.
    dwell : float
        The minimum time below the tolerance before ``t_end``.
    finite : bool array, optional
        False for diverged trajectories: never settled, late or marginal.

    Returns
    -------
    dict
        ``settle_time`` (NaN unless settled), ``settled``, ``late`` (below at
        the end, for less than the dwell) and ``marginal`` (the verdict at
        ``tol/2`` or ``2 tol`` differs from the one at ``tol``).
    """
    e = np.asarray(entries, dtype=float)
    if e.shape[-1] != 3:
        raise ParameterError(f"entries must have shape (..., 3), got {e.shape}")
    # a small slack so that grid times (k*dt, rounded) do not miss a dwell they meet exactly
    slack = 1e-9 * max(abs(float(t_end)), 1.0)
    ok = np.isfinite(e) & (float(t_end) - e >= dwell - slack)
    if finite is not None:
        ok &= np.asarray(finite, dtype=bool)[..., None]
    settled = ok[..., 1]
    below = np.isfinite(e[..., 1]) if finite is None else np.isfinite(e[..., 1]) & np.asarray(finite, dtype=bool)
    return {"settle_time": np.where(settled, e[..., 1], np.nan), "settled": settled,
            "late": below & ~settled, "marginal": (ok[..., 0] != settled) | (ok[..., 2] != settled)}


def settle_verdicts(t, x, tol=SETTLE_TOL, *, dwell=None) -> dict:
    """:func:`verdicts_from_entries` of a sampled trajectory or batch (``x``: ``(..., N, 2n)``).

    Examples
    --------
    >>> t = np.linspace(0, 10, 11)
    >>> x = np.zeros((11, 2)); x[:10, 0] = 1.5e-3    # below 1e-3 only at the last sample
    >>> v = settle_verdicts(t, x)
    >>> bool(v["settled"]), bool(v["late"]), bool(v["marginal"])
    (False, True, True)
    """
    t, x = _grid(t, x, "x")
    d = check_dwell(dwell, t[-1] - t[0])
    out = verdicts_from_entries(settle_entries(t, x, tol), t[-1], d)
    return {k: (v if np.ndim(v) else v[()]) for k, v in out.items()}


def settle_time(t, x, tol=SETTLE_TOL, *, dwell=None):
    """First time ``t_s`` after which the state stays below ``tol`` to the end, for at least ``dwell``.

    ``x``: ``(..., N, 2n)``; ``tol``: one number (on ``||x||``) or two (on
    ``||x1||`` and ``||x2||``); ``dwell`` in s, default :func:`default_dwell`
    of the horizon (0 for the bare first time below). NaN where not settled.

    Examples
    --------
    >>> t = np.linspace(0, 4, 5)
    >>> settle_time(t, np.array([[1.0, 0], [0.5, 0], [0, 1e-4], [0, 0], [0, 0]]))
    2.0
    >>> settle_time(t, np.array([[1.0, 0], [0.5, 0], [0, 1e-4], [0, 0], [0, 0]]), [1e-3, 1e-4])
    3.0
    """
    t, x = _grid(t, x, "x")
    d = check_dwell(dwell, t[-1] - t[0])
    e = time_below(t, settle_ratio(x, tol), 1.0)
    slack = 1e-9 * max(abs(float(t[-1])), 1.0)
    out = np.where(np.isfinite(e) & (t[-1] - np.asarray(e) >= d - slack), e, np.nan)
    return out if out.ndim else float(out)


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


def trajectory_metrics(tr, *, settle_tol=SETTLE_TOL, reach_tol: float = REACH_TOL,
                       singular_u: float = SINGULAR_U, dwell=None) -> dict:
    """Every metric of :data:`METRICS` for one :class:`~aftc_sym.Trajectory`, as JSON-ready values.

    Tracking runs measure the error ``E = X - (R, R')`` where the trajectory
    has a reference. NaN becomes None; ``b_hat_final`` is None for a
    controller without estimates.
    """
    x = tr.e
    n = tr.n
    vals = {
        "settle_time": settle_time(tr.t, x, settle_tol, dwell=dwell),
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
