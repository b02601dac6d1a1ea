"""The closed loop as python-control systems: the plant and the controller as ``control.nlsys``.

The plant (input ``u``, state and output ``x1, x2``) and the controller
(inputs the measured state, output ``u``, internal states its own blocks --
``z`` and the estimates for AFTC) are ``control.NonlinearIOSystem`` objects
with named signals, evaluated by the same CasADi Functions as every other back
end (``<model>_plant`` and ``<model>_ctrl``), so a user can
``control.interconnect`` them with other blocks, run
``control.input_output_response``, or ``control.linearize`` the plant at an
operating point. Signal names follow the model's layout: ``x1, x2, u`` for
``n = 1``; ``x1_0, x1_1, x2_0, x2_1, u_0, u_1`` for ``n = 2``.

Parameters are python-control ``params`` too: the plant's by name (``{"h":
11.0}``, the truth), the controller's with the prefix ``model_`` (``{"model_h":
11.0}``, what it believes); left out, each keeps the closed loop's default.

python-control integrates with ``scipy.integrate.solve_ivp``: use the boundary
layer (``switch="boundary"``) or a law without a switch; the exact ``sign`` law
makes the right-hand side discontinuous and a variable-step solver stalls on it.
"""

from __future__ import annotations

import numpy as np

from ._closed_loop import ClosedLoop
from ..core._errors import ModelTypeError, ParameterError
from ..core._layout import axis_names

__all__ = ["plant_system", "controller_system", "closed_loop_system"]


def _check(cl):
    if not isinstance(cl, ClosedLoop):
        raise ModelTypeError(f"cl must be a ClosedLoop, got {type(cl).__name__}")


def _param_reader(names, defaults, prefix: str):
    """``params`` dict -> parameter vector: known names override the defaults, others are ignored.

    python-control hands every block the whole parameter dict of the
    interconnection, so a block ignores the names that belong to another.
    """
    index = {prefix + k: i for i, k in enumerate(names)}

    def read(params):
        if not params:
            return defaults
        p = defaults.copy()
        for k, v in params.items():
            i = index.get(k)
            if i is not None:
                v = float(v)
                if not np.isfinite(v):
                    raise ParameterError(f"parameter {k} must be finite, got {v!r}")
                p[i] = v
        return p

    return read


def _names(cl):
    return list(cl.layout.labels("x")), list(axis_names("u", cl.n))


def plant_system(cl: ClosedLoop, *, name: str | None = None):
    """The plant ``X1' = X2, X2' = F + D + G U`` as a ``control.nlsys`` (disturbance included).

    States and outputs are the plant state (named as the model's layout), the
    input is ``u``; ``params`` are the plant's parameters by name.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> sys = plant_system(load_model("hps"))
    >>> sys.input_labels, sys.output_labels, sys.nstates
    (['u'], ['x1', 'x2'], 2)
    """
    import control

    _check(cl)
    f = cl.plant_function()
    xs, us = _names(cl)
    read = _param_reader(cl.param_names, cl.p_plant, "")

    def updfcn(t, x, u, params):
        return np.asarray(f(t, x, u, read(params))).ravel()

    def outfcn(t, x, u, params):
        return np.asarray(x, dtype=float).ravel()

    return control.nlsys(updfcn, outfcn, inputs=us, outputs=xs, states=xs, name=name or cl.plant.name,
                         params=dict(zip(cl.param_names, cl.p_plant.tolist())))


def controller_system(cl: ClosedLoop, *, name: str | None = None):
    """The controller as a ``control.nlsys``: inputs the measured state, output ``u``.

    Its states are the controller's blocks (``z, b0_hat, b1_hat`` for the
    paper's law; none for a static law such as LQR); the initial state a run
    needs is ``cl.controller.initial_state()``. ``params`` are the parameters
    the controller believes, named ``model_<name>``.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> sys = controller_system(load_model("hps"))
    >>> sys.input_labels, sys.output_labels, sys.state_labels
    (['x1', 'x2'], ['u'], ['z', 'b0_hat', 'b1_hat'])
    """
    import control

    _check(cl)
    g = cl.controller_function()
    xs, us = _names(cl)
    read = _param_reader(cl.param_names, cl.p_model, "model_")
    nxc = cl.nxc

    def updfcn(t, xc, x, params):
        return np.asarray(g(t, x, xc, read(params))[2]).ravel()

    def outfcn(t, xc, x, params):
        return np.asarray(g(t, x, xc if nxc else np.zeros(0), read(params))[0]).ravel()

    states = {"states": list(cl.controller.state_layout.names)} if nxc else {}     # none: a static system
    return control.nlsys(updfcn if nxc else None, outfcn, inputs=xs, outputs=us, name=name or f"{cl.name}_controller",
                         params={f"model_{k}": v for k, v in zip(cl.param_names, cl.p_model.tolist())}, **states)


def closed_loop_system(cl: ClosedLoop, *, name: str | None = None):
    """Plant and controller connected by their signal names (``control.interconnect``), no external input.

    Outputs: the plant state and ``u``. States: the plant's, then the
    controller's, so ``cl.initial_state(x0)`` is an initial state of it.

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> sys = closed_loop_system(load_model("hps"))
    >>> sys.nstates, sys.output_labels
    (5, ['x1', 'x2', 'u'])
    """
    import control

    _check(cl)
    xs, us = _names(cl)
    plant = plant_system(cl)
    ctrl = controller_system(cl)
    return control.interconnect([plant, ctrl], inputs=[], outputs=xs + us, name=name or cl.name)
