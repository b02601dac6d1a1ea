"""The names (and one-line titles) of the toolkit's registries, without building anything.

A command line lists the built-in models, the controllers, the switching
laws, the regressors, the references and the integrators in its help and its
choices before it knows which one it will build; importing the registries
themselves (:data:`aftc_sym.MODELS`, :data:`aftc_sym.CONTROLLERS`, ...) loads
CasADi and every model. The registries take their names and titles from here,
so there is one list of each.
"""

from __future__ import annotations

__all__ = ["ADAPTATIONS", "CONTROLLER_TITLES", "METHODS", "MODEL_TITLES", "REFERENCE_PARAMS", "REGRESSOR_NAMES",
           "SWITCHES"]

#: Integrators of :func:`aftc_sym.simulate`.
METHODS = ("rk4", "cvodes")

#: ``implicit`` is the backward-Euler projection of :mod:`aftc_sym.controllers._implicit`, defined only where a
#: sample period exists (the discrete controller step).
SWITCHES = ("sign", "boundary", "implicit")

#: The adaptation variants of the implicit law: the estimates of Eqs. (30)-(31) driven by the measured
#: ``||S_k||`` (the paper's law, forward Euler) or by the predicted ``||S_{k+1}||`` of (I), the implicit
#: law's default (``AFTCLaw.adapt``).
ADAPTATIONS = ("measured", "predicted")

#: Regressors of the disturbance bound (:data:`aftc_sym.REGRESSORS`).
REGRESSOR_NAMES = ("state_norm", "split_norm")

#: Reference kind -> its parameters, in order (:data:`aftc_sym.REFERENCES`).
REFERENCE_PARAMS = {"setpoint": ("value",), "sine": ("amplitude", "frequency", "offset", "phase"),
                    "quintic": ("start", "end", "duration", "t0")}

#: Controller name -> one line (:data:`aftc_sym.CONTROLLERS`).
CONTROLLER_TITLES = {
    "aftc": "the proposed law, Eqs. (16), (29)-(31) (the model's own AFTC law)",
    "aftc_fixed": "the AFTC surface and law with the estimates frozen at the plant's true bounds (no adaptation)",
    "smc": "linear sliding surface s = x2 + c x1, c = 2, fixed switching gain K = 1",
    "tsm": "terminal sliding mode s = x2 + beta x1^[q/p], beta = 2, q/p = 3/5 (singular at x1 = 0)",
    "ftsm": "fast terminal sliding mode s = x2 + alpha x1 + beta x1^[q/p], alpha = beta = 2, q/p = 3/5 "
            "(singular at x1 = 0)",
    "ntsm": "nonsingular TSM of Feng, Yu and Man, s = x1 + (1/beta) x2^[p/q], beta = 2, p/q = 5/3",
    "lqr": "LQR on the feedback-linearised plant, Q = diag(900, 229), R = 1 (poles -2, -15)",
}

#: Built-in model name -> one line (:data:`aftc_sym.MODELS`; :func:`aftc_sym.register_model` adds to the
#: registry only).
MODEL_TITLES = {
    "hps": "the paper's example: the chaotic HPS of Eq. (50) under the AFTC law with the gains of Section 4",
    "pendulum": "a damped pendulum with input gain 1/(m l^2) under the AFTC law with the paper's gains",
    "arm2": "a two-link planar manipulator (Remark 4, n = 2) under the AFTC law, regulation to q = 0 unless given "
            "a reference",
}
