"""The uncontrolled plant (u = 0, disturbance on): RK4 trajectory and Lyapunov exponents.

The paper calls the uncontrolled HPS of Eq. (50) chaotic (Figs. 1-2). The
quantitative test of that claim is a positive largest Lyapunov exponent. It is
estimated here by the standard method of Benettin et al.: the state equation
``x' = F(t, x)`` is integrated together with its variational equations
``Q' = J(t, x) Q`` (``J = dF/dx``, the exact Jacobian CasADi derives from the
plant), the tangent vectors ``Q`` are re-orthonormalised (Gram-Schmidt) every
``renorm_every`` steps, and the logarithms of the stretch factors are averaged
over time. Renormalising keeps the tangent vectors from overflowing while the
directions keep converging to the most expanding ones.

Everything runs inside CasADi: one fixed-step RK4 step is an SX Function, a
chunk of ``renorm_every`` steps is its ``fold``, the renormalisation is part of
the chunk, and the chunks are chained with ``mapaccum``. The plant is forced
periodically, so the time direction contributes a zero exponent that is not
part of the ``2n`` exponents computed here.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..plants._plants import Plant
from ..core._validate import ParameterError, as_vector, check_finite_scalar, reject_unknown

__all__ = ["LyapunovEstimate", "largest_lyapunov_exponent", "lyapunov_spectrum", "open_loop_trajectory"]


@dataclass(frozen=True, eq=False)
class LyapunovEstimate:
    """Lyapunov exponents of the uncontrolled plant and how they converged.

    Attributes
    ----------
    exponents : (k,) array
        Estimated exponents in 1/s, largest first.
    t : (m,) array
        End times of the averaging chunks after the transient.
    running : (m, k) array
        Running averages up to each time in ``t``; ``running[-1] == exponents``.
    drift : (k,) array
        ``max - min`` of the running averages over the second half of the
        averaging window: a convergence measure (small means converged).
    info : dict
        Options used (dt, renorm_every, transient, t_final, x0, params).
    """

    exponents: np.ndarray
    t: np.ndarray
    running: np.ndarray
    drift: np.ndarray
    info: dict

    @property
    def exponent(self) -> float:
        """The largest exponent, in 1/s."""
        return float(self.exponents[0])

    def __float__(self) -> float:
        return self.exponent


def _n_steps(name: str, span: float, dt: float) -> int:
    n = int(round(span / dt))
    if abs(n * dt - span) > 1e-9 * max(1.0, span):
        raise ParameterError(f"{name} must be a whole multiple of dt = {dt}, got {span}")
    return n


def _rk4_step(fun: ca.Function, m: int, n_p: int) -> ca.Function:
    """One classical RK4 step ``y_next = step(y, t, p, dt)`` of ``y' = fun(t, y, p)``."""
    y, t, p, dt = ca.SX.sym("y", m), ca.SX.sym("t"), ca.SX.sym("p", n_p), ca.SX.sym("dt")
    k1 = fun(t, y, p)
    k2 = fun(t + dt / 2, y + dt / 2 * k1, p)
    k3 = fun(t + dt / 2, y + dt / 2 * k2, p)
    k4 = fun(t + dt, y + dt * k3, p)
    return ca.Function("rk4", [y, t, p, dt], [y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)],
                       ["y", "t", "p", "dt"], ["y_next"])


def _check_common(plant, x0, dt, params):
    if not isinstance(plant, Plant):
        raise TypeError(f"plant must be a Plant, got {type(plant).__name__}")
    dt = check_finite_scalar("dt", dt, low=0)
    x0 = as_vector("x0", plant.x0 if x0 is None else x0, 2 * plant.n)
    p = plant.param_vector(params)
    return x0, dt, p


def open_loop_trajectory(plant: Plant, *, x0=None, t_final: float = 200.0, dt: float = 1e-3,
                         params=None, every: int = 1):
    """Integrate the uncontrolled plant (u = 0, disturbance on) with fixed-step RK4.

    Parameters
    ----------
    plant : Plant
    x0 : sequence of float, optional
        Initial state ``(X1(0), X2(0))``; the plant's default if omitted.
    t_final : float
        Horizon in s, a whole multiple of ``dt * every``.
    dt : float
        RK4 step in s.
    params : mapping of str to float, optional
        Plant parameter overrides.
    every : int
        Keep every ``every``-th step (the integration step stays ``dt``).

    Returns
    -------
    t : (N,) array
        Sample times in s, from 0 to ``t_final``.
    x : (N, 2n) array
        States ``(X1, X2)``.

    Examples
    --------
    >>> from aftc_sym import hps
    >>> t, x = open_loop_trajectory(hps(), t_final=1.0, dt=1e-2, every=10)
    >>> t.shape, x.shape, x[0].tolist()
    ((11,), (11, 2), [-2.0, 1.0])
    """
    x0, dt, p = _check_common(plant, x0, dt, params)
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ParameterError(f"every must be an integer >= 1, got {every!r}")
    t_final = check_finite_scalar("t_final", t_final, low=0)
    n_out = _n_steps("t_final", t_final, dt * every)
    m = 2 * plant.n
    t_s, x_s, p_s = ca.SX.sym("t"), ca.SX.sym("x", m), ca.SX.sym("p", plant.n_params)
    ol = ca.Function("ol", [t_s, x_s, p_s], [plant.open_loop_rhs(x_s, t_s, p_s)])
    step = _rk4_step(ol, m, plant.n_params)
    # A chunk of `every` steps (fold keeps only the last), chained by mapaccum.
    y, t0, pp, h = ca.MX.sym("y", m), ca.MX.sym("t0"), ca.MX.sym("p", plant.n_params), ca.MX.sym("dt")
    tk = t0 + h * ca.DM(np.arange(every)).T
    chunk = ca.Function("chunk", [y, t0, pp, h], [step.fold(every)(y, tk, pp, h)])
    t = np.arange(n_out + 1) * (dt * every)
    xs = chunk.mapaccum(n_out)(ca.DM(x0), ca.DM(t[:-1]).T, ca.DM(p), dt)
    return t, np.vstack([x0, np.asarray(xs).T])


def _gram_schmidt(q, k: int):
    """Orthonormalise the columns of ``q`` (MX, m x k); return ``(Q, log of the norms)``."""
    cols, logs = [], []
    for j in range(k):
        v = q[:, j]
        for c in cols:
            v = v - ca.dot(c, v) * c
        r = ca.norm_2(v)
        cols.append(v / r)
        logs.append(ca.log(r))
    return ca.horzcat(*cols), ca.vertcat(*logs)


def lyapunov_spectrum(plant: Plant, *, n_exponents: int | None = None, x0=None, t_final: float = 2000.0,
                      dt: float = 2e-3, renorm_every: int = 500, transient: float = 50.0,
                      params=None, **options) -> LyapunovEstimate:
    """The ``n_exponents`` largest Lyapunov exponents of the uncontrolled plant.

    Parameters
    ----------
    plant : Plant
        Integrated with ``u = 0`` and its disturbance ``D`` (the "uncontrolled
        system" of the paper's Figs. 1-2).
    n_exponents : int, optional
        How many exponents, 1 to ``2n``; all ``2n`` if omitted.
    x0 : sequence of float, optional
        Initial state; the plant's default (for the HPS ``(-2, 1)``) if omitted.
    t_final : float
        End of the integration in s; the average runs over ``[transient, t_final]``.
    dt : float
        Fixed RK4 step in s.
    renorm_every : int
        Steps between re-orthonormalisations of the tangent vectors.
    transient : float
        Initial time in s that is integrated (states and tangent vectors) but not
        averaged, so the estimate starts on the attractor with aligned vectors.
        A whole multiple of ``dt * renorm_every``, as is ``t_final``.
    params : mapping of str to float, optional
        Plant parameter overrides, e.g. ``{"h": 0.0}``.

    Returns
    -------
    LyapunovEstimate

    Notes
    -----
    The sum of all ``2n`` exponents equals the time average of ``trace J``,
    which for the HPS is ``-a`` (the disturbance term ``0.2 sin(3t)`` averages
    out): a check that does not depend on the estimate itself.

    Examples
    --------
    A linear, unforced damped oscillator has both exponents equal to ``-a/2``:

    >>> from aftc_sym import hps
    >>> off = {"h": 0.0, "d_x2": 0.0, "d_0": 0.0}
    >>> est = lyapunov_spectrum(hps(), params=off, t_final=100, dt=1e-2, renorm_every=100, transient=10)
    >>> bool(abs(est.exponents.sum() - (-4 / 3)) < 1e-2), est.exponents.shape
    (True, (2,))
    """
    reject_unknown("lyapunov_spectrum", options, ())
    x0, dt, p = _check_common(plant, x0, dt, params)
    m = 2 * plant.n
    if n_exponents is None:
        n_exponents = m
    if isinstance(n_exponents, bool) or not isinstance(n_exponents, (int, np.integer)) \
            or not 1 <= n_exponents <= m:
        raise ParameterError(f"n_exponents must be an integer in [1, {m}], got {n_exponents!r}")
    if isinstance(renorm_every, bool) or not isinstance(renorm_every, (int, np.integer)) or renorm_every < 1:
        raise ParameterError(f"renorm_every must be an integer >= 1, got {renorm_every!r}")
    t_final = check_finite_scalar("t_final", t_final, low=0)
    transient = check_finite_scalar("transient", transient, low=0, low_open=False)
    if transient >= t_final:
        raise ParameterError(f"transient must be in [0, t_final = {t_final}), got {transient}")
    span = dt * renorm_every
    n_chunks = _n_steps("t_final", t_final, span)
    n_skip = _n_steps("transient", transient, span)
    k = int(n_exponents)

    # Variational equations: x' = F(t, x), Q' = J(t, x) Q, with J exact from CasADi.
    t_s, x_s, p_s = ca.SX.sym("t"), ca.SX.sym("x", m), ca.SX.sym("p", plant.n_params)
    q_s = ca.SX.sym("q", m, k)
    f = plant.open_loop_rhs(x_s, t_s, p_s)
    jac = ca.jacobian(f, x_s)
    y_s = ca.vertcat(x_s, ca.vec(q_s))
    var = ca.Function("var", [t_s, y_s, p_s], [ca.vertcat(f, ca.vec(ca.mtimes(jac, q_s)))])
    step = _rk4_step(var, m * (k + 1), plant.n_params)

    y = ca.MX.sym("y", m * (k + 1))
    t0, pp, h = ca.MX.sym("t0"), ca.MX.sym("p", plant.n_params), ca.MX.sym("dt")
    tk = t0 + h * ca.DM(np.arange(renorm_every)).T
    y_end = step.fold(renorm_every)(y, tk, pp, h)
    q_new, logs = _gram_schmidt(ca.reshape(y_end[m:], m, k), k)
    chunk = ca.Function("chunk", [y, t0, pp, h], [ca.vertcat(y_end[:m], ca.vec(q_new)), logs],
                        ["y", "t0", "p", "dt"], ["y_next", "log_stretch"])

    q0 = np.eye(m)[:, :k]
    y0 = np.concatenate([x0, q0.ravel(order="F")])
    t_starts = np.arange(n_chunks) * span
    ys, log_r = chunk.mapaccum(n_chunks)(ca.DM(y0), ca.DM(t_starts).T, ca.DM(p), dt)
    log_r = np.asarray(log_r).T[n_skip:]                     # (chunks averaged, k)
    if not np.all(np.isfinite(log_r)) or not np.all(np.isfinite(np.asarray(ys))):
        raise FloatingPointError("the open-loop trajectory or its tangent vectors became non-finite; "
                                 "reduce dt")
    t_end = (np.arange(n_skip, n_chunks) + 1) * span
    running = np.cumsum(log_r, axis=0) / (t_end - transient)[:, None]
    half = running[running.shape[0] // 2:]
    info = dict(dt=dt, renorm_every=int(renorm_every), transient=transient, t_final=t_final,
                x0=x0.tolist(), params=dict(zip(plant.param_names, p.tolist())), plant=plant.name)
    return LyapunovEstimate(exponents=running[-1].copy(), t=t_end, running=running,
                            drift=half.max(axis=0) - half.min(axis=0), info=info)


def largest_lyapunov_exponent(plant: Plant, *, x0=None, t_final: float = 2000.0, dt: float = 2e-3,
                              renorm_every: int = 500, transient: float = 50.0, params=None,
                              **options) -> LyapunovEstimate:
    """Largest Lyapunov exponent of the uncontrolled plant (u = 0, disturbance on).

    Positive means nearby trajectories separate exponentially: chaos, as the
    paper claims for the HPS of Eq. (50). The parameters are those of
    :func:`lyapunov_spectrum` with ``n_exponents=1`` (one tangent vector,
    renormalised every ``renorm_every`` steps of ``dt``).

    Parameters
    ----------
    plant : Plant
    x0 : sequence of float, optional
        Initial state; the plant's default if omitted.
    t_final : float
        End of the integration in s.
    dt : float
        Fixed RK4 step in s.
    renorm_every : int
        Steps between renormalisations of the tangent vector.
    transient : float
        Initial span in s left out of the average.
    params : mapping of str to float, optional
        Plant parameter overrides.

    Returns
    -------
    LyapunovEstimate
        ``.exponent`` is the estimate in 1/s, ``.drift`` its convergence.

    Examples
    --------
    >>> from aftc_sym import hps
    >>> est = largest_lyapunov_exponent(hps(), t_final=300, dt=1e-2, renorm_every=100, transient=10)
    >>> est.exponent > 0, est.info["renorm_every"]
    (True, 100)
    """
    reject_unknown("largest_lyapunov_exponent", options, ())
    return lyapunov_spectrum(plant, n_exponents=1, x0=x0, t_final=t_final, dt=dt, renorm_every=renorm_every,
                             transient=transient, params=params)
