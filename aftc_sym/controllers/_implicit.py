"""The implicit (backward Euler) discretisation of the switching term, for the sampled controller.

Every sliding-mode law of the toolkit imposes, per axis ``i``, a reaching law
of one shape on its sliding variable (derived per controller in
``AFTCLaw._threshold``, which covers ``aftc_fixed`` too, and
``SlidingModeBaseline.reaching_factor``; summarised here):

    S_i' = mu_i (-eta_i S_i - K_i sw(S_i) + D_i)                                  (R)

with ``mu_i >= 0`` a known factor of the surface (1 for every surface whose
``S`` contains ``E2`` linearly), ``K_i >= 0`` the switching gain and ``D`` the
unknown disturbance. The explicit sampled law uses ``sw = sign(S_k)``: the input
jumps by ``2 K / |g|`` every sample and ``S`` keeps a band of order ``Ts K``.
Discretising (R) by backward Euler over one sample period ``Ts`` instead
(V. Acary, B. Brogliato, Systems & Control Letters 59 (2010) 284-293), with the
disturbance left out because the controller does not know it:

    (1 + Ts mu eta) S_{k+1} = S_k - Ts mu K sigma_k,   sigma_k in Sgn(S_{k+1})     (I)

``Sgn`` being the set-valued sign (``[-1, 1]`` at 0). Since ``1 + Ts mu eta > 0``,
``S_{k+1}`` has the sign of ``S_k - Ts mu K sigma_k``, and (I) has exactly one
solution:

* ``|S_k| <= Ts mu K``: ``S_{k+1} = 0`` and ``sigma_k = S_k / (Ts mu K)``;
* ``|S_k| > Ts mu K``: ``sigma_k = sign(S_k)`` and ``|S_{k+1}| = (|S_k| - Ts mu K)
  / (1 + Ts mu eta)``;

that is ``sigma_k = clip(S_k / (Ts mu K), -1, 1)``, the projection of
``S_k / (Ts mu K)`` onto ``[-1, 1]`` -- and ``sign(S_k)`` while ``mu K = 0``,
where the band is empty. A law whose switching term is the unit vector
``S/||S||`` (norm-based) has the inclusion ``sigma in d||S_{k+1}||``, whose
solution is the projection onto the unit ball, ``S_k / max(||S_k||, Ts mu K)``.
The control keeps its structure: ``sigma_k`` takes the place of ``sign(S_k)``
and every other term is evaluated at ``t_k`` as before. Inside the band the
switching part of ``u``, ``K sigma_k = S_k / (Ts mu)``, is linear in ``S_k``
(a feedback of gain ``1/(Ts mu)`` whatever ``K`` is, no switching), outside
it is the sign law, and as
``Ts -> 0`` the band vanishes and the law tends to the continuous one.

The control evaluates ``eta S_k`` at ``t_k`` as before, so the closed loop's own
``S_{k+1}`` is ``(1 - Ts mu eta) S_k - Ts mu K sigma_k`` plus the disturbance and
the plant's change over the held sample; (I) treats ``eta`` implicitly too,
which changes nothing in ``sigma_k`` and agrees with it to first order in ``Ts``.
The factor ``(1 + Ts mu eta)`` does not enter ``sigma_k`` (it scales both sides);
it does enter the prediction ``S_{k+1}`` of (I), which the ``"predicted"``
adaptation variant uses (:func:`predicted_surface`).
"""

from __future__ import annotations

import casadi as ca

from ..core._catalog import ADAPTATIONS
from ..core._errors import ParameterError
from ._power import safe_norm

__all__ = ["ADAPTATIONS", "implicit_projection", "predicted_surface", "require_sample_period", "sampled_only"]


def require_sample_period(ts, what: str = "switch='implicit'"):
    """``ts``, or the one-line refusal when the law is asked for in continuous time (``ts`` is None).

    Examples
    --------
    >>> require_sample_period(None)
    Traceback (most recent call last):
    ...
    aftc_sym.core._errors.ParameterError: switch='implicit' needs a sample period Ts (the backward-Euler projection of the sampled controller step): give --sampled TS
    """
    if ts is None:
        raise ParameterError(f"{what} needs a sample period Ts (the backward-Euler projection of the sampled "
                             "controller step): give --sampled TS")
    return ts


def implicit_projection(s, threshold, *, ball: bool = False):
    """``sigma``, the solution of the implicit inclusion (I): ``clip(s / threshold, -1, 1)`` per element.

    Parameters
    ----------
    s : casadi.SX or casadi.DM
        The sliding variable at the sample, a column (``n`` values).
    threshold : casadi.SX or casadi.DM
        ``Ts mu K`` (>= 0): one value for every axis, or one per axis. Where
        it is 0 the band is empty and ``sigma = sign(s)``.
    ball : bool
        Project onto the Euclidean unit ball instead (a norm-based switching
        term ``S/||S||``): ``s / max(||s||, threshold)`` with one threshold.

    Returns
    -------
    casadi.SX or casadi.DM
        ``sigma``, same shape as ``s``, every element in ``[-1, 1]``
        (the ball: ``||sigma|| <= 1``).

    Notes
    -----
    No division by zero is ever evaluated (the generated C may be built with
    fast-math, where a discarded ``inf`` is not harmless): the divisor is
    replaced by 1 where the threshold is 0 and that branch is not selected.

    Examples
    --------
    >>> import casadi as ca
    >>> implicit_projection(ca.DM([0.5, -3.0, 2.0]), ca.DM([1.0, 1.0, 0.0])).T
    DM([[0.5, -1, 1]])
    >>> implicit_projection(ca.DM([3.0, 4.0]), 1.0, ball=True).T
    DM([[0.6, 0.8]])
    """
    if ball:
        if hasattr(threshold, "numel") and threshold.numel() != 1:
            raise ParameterError(f"the unit-ball projection takes one threshold, got {threshold.numel()}")
        # max(||s||, Ts K) is 0 only where s = 0 and Ts K = 0: then s / 1 = 0 = sign(0)
        den = ca.fmax(safe_norm(s), threshold)
        return s / ca.if_else(den > 0, den, 1)
    positive = threshold > 0
    safe = ca.if_else(positive, threshold, 1)
    return ca.if_else(positive, ca.fmin(ca.fmax(s / safe, -1), 1), ca.sign(s))


def predicted_surface(s, threshold, eta_factor, sigma):
    """``S_{k+1}`` of (I): ``(S_k - Ts mu K sigma_k) / (1 + Ts mu eta)``, per element.

    Zero inside the band ``|S_k| <= Ts mu K``; outside it the part of ``|S_k|``
    beyond the band, shrunk by the reaching gain.

    Parameters
    ----------
    s, threshold, sigma : casadi.SX or casadi.DM
        ``S_k``, ``Ts mu K`` and the ``sigma_k`` of :func:`implicit_projection`.
    eta_factor : casadi.SX or casadi.DM
        ``Ts mu eta`` (>= 0), per element.

    Examples
    --------
    >>> import casadi as ca
    >>> s, thr = ca.DM([0.5, 3.0]), ca.DM([1.0, 1.0])
    >>> predicted_surface(s, thr, ca.DM([1.0, 1.0]), implicit_projection(s, thr)).T
    DM([[0, 1]])
    """
    return (s - threshold * sigma) / (1 + eta_factor)


def sampled_only(cl) -> bool:
    """True where a closed loop (or controller) exists only in discrete time: its switch is implicit.

    Its continuous-time Functions (the closed-loop ODE, RK4, the outputs) are
    refused; what it has is the controller step and the plant over a sample.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> sampled_only(paper_closed_loop()), sampled_only(paper_closed_loop(switch="implicit"))
    (False, True)
    """
    ctrl = getattr(cl, "controller", cl)
    return getattr(ctrl, "switch", None) == "implicit"
