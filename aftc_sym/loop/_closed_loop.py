"""The closed loop: a plant (Eq. 14 / 43) under a controller, as named CasADi Functions.

Augmented state ``xa = (X1, X2, <controller blocks>)``: for the paper's example
``(x1, x2, z, b0_hat, b1_hat)``, where ``z`` is the integral of Eq. (16) and
``b_hat`` the adaptive estimates of Eqs. (30)-(31), so the whole loop is one
ODE. Its :class:`~aftc_sym.StateLayout` (``cl.layout``) names every block.

Two parameter vectors enter every Function: ``p_plant``, the truth the
simulated plant is integrated with (its ``F``, ``G`` and disturbance ``D``),
and ``p_model``, what the controller believes and computes ``F`` and ``G``
from. Both have the plant's parameter names and default to its nominal values
(``cl.p_plant``, ``cl.p_model``); a simulation in which they differ shows the
controller working against a plant it does not know exactly.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Mapping

import casadi as ca
import numpy as np

from ..controllers._controller import ControlInputs, Controller
from ..core._errors import ModelTypeError
from ..core._layout import Block, StateLayout, axis_names
from ..plants._plants import Plant
from . import _controller_step
from ..core._validate import ParameterError, as_vector, check_finite_scalar

__all__ = ["ClosedLoop"]

_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


def _overrides(plant: Plant, what: str, values) -> dict:
    out = {}
    for k, v in dict(values or {}).items():
        if k not in plant.params:
            raise ParameterError(f"unknown {what} parameter {k!r} for plant {plant.name!r}; known: "
                                 f"{list(plant.params)}")
        out[k] = check_finite_scalar(f"{what} parameter {k}", v)
        plant.check_values(k, out[k], what=f"{what} parameter")
    return out


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A plant under a controller; builds every Function the toolkit uses.

    Parameters
    ----------
    plant : Plant
    controller : Controller
        The control law (:class:`~aftc_sym.AFTCLaw` for the paper's method);
        its dimension must equal ``plant.n``.
    name : str, optional
        Prefix of everything generated from the model; default
        ``<plant>_<controller kind>`` with a suffix for each option compiled
        into the code: ``_bl`` boundary layer, ``_dz`` dead zone, ``_lk``
        leakage, ``_sat`` actuator limits, and ``_track`` with a reference
        (``hps_aftc``, ``hps_aftc_bl_sat``, ``arm2_aftc_track``).
    plant_params, model_params : mapping of str to float, optional
        Defaults of ``p_plant`` (the simulated truth) and ``p_model`` (what the
        controller believes), as overrides of the plant's nominal values.
    reference : Reference, optional
        The reference ``R(t)`` to track (:mod:`aftc_sym.plants._reference`); None
        (default) is regulation to 0, the paper's case. A tracking model's
        default name ends in ``_track`` (its controller step also takes ``r``).
    spec : ModelSpec, optional
        How to rebuild this closed loop from plain data (set by
        :func:`~aftc_sym.build_model`); needed to ship the model to other
        processes.
    gain_names : tuple of str, optional
        Tunable gains of the controller (:meth:`Controller.tunable_gains`,
        those that enter the gain vector) read at run time: the loop's
        Functions then take ``p_gain`` (these gains, in this order) after
        ``p_model``, and the controller's values are only what
        :meth:`gain_vector` returns by default. Empty (default): every gain
        is a constant of the graph, as the generated C has it.
        :meth:`with_gain_inputs` builds such a loop.
    gain_params : tuple of str, optional
        The same gains read from ``p_model`` instead, as parameters
        ``gain_<name>`` the plant carries (and ignores): for back ends whose
        only per-trajectory inputs are the parameter vectors (CasADi's
        compiled batch). :meth:`with_gain_parameters` builds such a loop.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> cl = paper_closed_loop()
    >>> cl.name, cl.state_names
    ('hps_aftc', ('x1', 'x2', 'z', 'b0_hat', 'b1_hat'))
    >>> rhs = cl.rhs_function()
    >>> rhs.name_in(), rhs.name_out()
    (['t', 'xa', 'p_plant', 'p_model'], ['xa_dot'])
    >>> cl.layout.slice("b_hat")
    slice(3, 5, None)
    """

    plant: Plant
    controller: Controller
    name: str | None = None
    plant_params: Mapping = field(default_factory=dict)
    model_params: Mapping = field(default_factory=dict)
    reference: object = None
    spec: object = field(default=None, compare=False)
    gain_names: tuple = ()
    gain_params: tuple = ()

    def __post_init__(self):
        if not isinstance(self.plant, Plant):
            raise ModelTypeError(f"plant must be a Plant, got {type(self.plant).__name__}")
        if not isinstance(self.controller, Controller):
            raise ModelTypeError(f"controller must be a Controller (e.g. AFTCLaw), got "
                                 f"{type(self.controller).__name__}")
        if self.controller.n != self.plant.n:
            raise ParameterError(f"controller dimension must equal plant.n = {self.plant.n}, got "
                                 f"{self.controller.n}")
        # A default name follows the controller (a limited law is another model: "_sat") and the
        # reference (a tracking step takes r as well: "_track").
        object.__setattr__(self, "_default_name", self.name is None)
        if self.name is None:
            object.__setattr__(self, "name", f"{self.plant.name}_{self.controller.kind}"
                               + self.controller.name_suffix()
                               + ("_track" if self.reference is not None else ""))
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ParameterError(f"name must match {_NAME_RE.pattern} (a C identifier prefix), got {self.name!r}")
        object.__setattr__(self, "plant_params", _overrides(self.plant, "plant", self.plant_params))
        object.__setattr__(self, "model_params", _overrides(self.plant, "model", self.model_params))
        self._check_gain_names()
        if self.reference is not None:
            if not callable(getattr(self.reference, "terms", None)):
                raise ModelTypeError(f"reference must be an aftc_sym reference (SetPoint, Sinusoid, Quintic) or "
                                     f"have terms(t) -> (R, R', R''), got {type(self.reference).__name__}")
            if getattr(self.reference, "n", None) != self.plant.n:
                raise ParameterError(f"reference dimension must equal plant.n = {self.plant.n}, got "
                                     f"{getattr(self.reference, 'n', None)!r}")

    def _check_gain_names(self):
        names = self.gain_names
        if isinstance(names, str) or not all(isinstance(n, str) for n in names):
            raise ModelTypeError(f"gain_names must be a tuple of gain names, got {names!r}")
        names = tuple(names)
        known = {g.name: g for g in self.controller.tunable_gains()}
        for nm in names:
            if nm not in known or known[nm].target != "gain":
                graph = [g.name for g in known.values() if g.target == "gain"]
                raise ParameterError(f"gain_names: {nm!r} is not a run-time gain of controller "
                                     f"{self.controller.kind!r}; those are {', '.join(graph) or 'none'}"
                                     + (" (it sets the initial state, xa(0))" if nm in known else ""))
        if len(set(names)) != len(names):
            raise ParameterError(f"gain_names must not repeat a name, got {list(names)}")
        object.__setattr__(self, "gain_names", names)

    def with_gain_inputs(self, names=None) -> "ClosedLoop":
        """The same loop with the tunable gains ``names`` read at run time (``p_gain``); None: all that enter
        the gain vector (every tunable gain but the initial estimates).

        The loop's Functions give the same numbers as this loop's with
        :meth:`gain_vector` as ``p_gain``. There is no spec: rebuilt from plain
        data, the loop would have its gains compiled in again.

        Examples
        --------
        >>> from aftc_sym import paper_closed_loop
        >>> cl = paper_closed_loop().with_gain_inputs()
        >>> cl.gain_names, cl.rk4_step_function().name_in()
        (('k1', 'k2', 'k3', 'k4', 'eta', 'kappa0', 'kappa1'), ['t', 'xa', 'p_plant', 'p_model', 'p_gain', 'dt'])
        >>> cl.gain_vector().tolist()
        [5.0, 10.0, 10.0, 5.0, 15.0, 1.0, 0.05]
        """
        if names is None:
            names = tuple(g.name for g in self.controller.tunable_gains() if g.target == "gain")
        return replace(self, gain_names=tuple(names), spec=None)

    def with_gain_parameters(self, names=None) -> "ClosedLoop":
        """The same loop with the tunable gains ``names`` (None: all that enter the gain vector) read from
        ``p_model``: the plant gets one parameter ``gain_<name>`` per gain (default the controller's value,
        bounded as the gain is), which only the controller reads. Named ``<name>_g``; no spec.

        Examples
        --------
        >>> from aftc_sym import paper_closed_loop
        >>> cl = paper_closed_loop().with_gain_parameters(("k1", "eta"))
        >>> cl.name, cl.param_names[-2:], cl.p_model[-2:].tolist()
        ('hps_aftc_g', ('gain_k1', 'gain_eta'), [5.0, 15.0])
        """
        known = {g.name: g for g in self.controller.tunable_gains()}
        if names is None:
            names = tuple(n for n, g in known.items() if g.target == "gain")
        names = tuple(names)
        probe = replace(self, gain_names=names, spec=None)        # validates the names as gain_names does
        params = dict(self.plant.params)
        bounds = dict(self.plant.bounds)
        for nm in probe.gain_names:
            key = f"gain_{nm}"
            if key in params:
                raise ParameterError(f"plant {self.plant.name!r} already has a parameter {key}")
            params[key] = known[nm].default
            bounds[key] = (known[nm].minimum, None, known[nm].strict)
        plant = replace(self.plant, params=params, bounds=bounds)
        return replace(self, plant=plant, name=f"{self.name}_g", spec=None, gain_params=probe.gain_names)

    def gain_vector(self, values=None) -> np.ndarray:
        """``p_gain``: the values of :attr:`gain_names`, the controller's own where ``values`` names none."""
        known = {g.name: g.default for g in self.controller.tunable_gains()}
        values = dict(values or {})
        unknown = sorted(set(values) - set(self.gain_names))
        if unknown:
            raise ParameterError(f"unknown run-time gain(s) {unknown} of {self.name}; known: {list(self.gain_names)}")
        return np.array([float(values.get(n, known[n])) for n in self.gain_names], dtype=float)

    # -- the AFTC name of the controller, kept for readers of the paper ---------------
    @property
    def law(self) -> Controller:
        """The controller (for the paper's method, the AFTC law)."""
        return self.controller

    # -- sizes, names and the layout ----------------------------------------------------
    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def nx(self) -> int:
        """Length of the plant state ``(X1, X2)``."""
        return 2 * self.n

    @property
    def layout(self) -> StateLayout:
        """``x1, x2`` and the controller's blocks; groups ``"x"`` and ``"xc"``."""
        n = self.n
        blocks = [Block("x1", n, axis_names("x1", n)), Block("x2", n, axis_names("x2", n)),
                  *self.controller.state_blocks()]
        return StateLayout(blocks, groups={"x": ("x1", "x2"),
                                           "xc": tuple(b.name for b in self.controller.state_blocks())})

    @property
    def nxa(self) -> int:
        return self.layout.size

    @property
    def nxc(self) -> int:
        return self.controller.n_state

    @property
    def state_names(self) -> tuple:
        return self.layout.names

    @property
    def param_names(self) -> tuple:
        return self.plant.param_names

    @property
    def n_params(self) -> int:
        return self.plant.n_params

    @property
    def tracking(self) -> bool:
        return self.reference is not None

    def split(self, xa) -> dict:
        """``{block name: part}`` of an augmented state (numpy along the last axis, or SX)."""
        return self.layout.split(xa)

    def initial_state(self, x0=None) -> np.ndarray:
        """``xa(0) = (x0, xc(0))``; ``x0`` defaults to the plant's, ``xc(0)`` is the controller's."""
        x0 = self.plant.x0 if x0 is None else x0
        x0 = as_vector("x0", x0, self.nx)
        return np.concatenate([x0, self.controller.initial_state()])

    # -- parameters ---------------------------------------------------------------------
    @property
    def p_plant(self) -> np.ndarray:
        """Default ``p_plant``: nominal values with :attr:`plant_params` applied."""
        return self.plant.param_vector(self.plant_params)

    @property
    def p_model(self) -> np.ndarray:
        """Default ``p_model``: nominal values with :attr:`model_params` applied."""
        return self.plant.param_vector(self.model_params)

    def plant_vector(self, overrides=None) -> np.ndarray:
        """``p_plant`` with further ``overrides`` (name -> value); unknown names are an error."""
        return self.plant.param_vector({**self.plant_params, **_overrides(self.plant, "plant", overrides)})

    def model_vector(self, overrides=None) -> np.ndarray:
        """``p_model`` with further ``overrides`` (name -> value); unknown names are an error."""
        return self.plant.param_vector({**self.model_params, **_overrides(self.plant, "model", overrides)})

    # -- variants -----------------------------------------------------------------------
    def _derive(self, spec_change: dict, **changes) -> "ClosedLoop":
        spec = self.spec.with_changes(**spec_change) if self.spec is not None else None
        if "name" not in changes and self._default_name:
            changes["name"] = None
        return replace(self, spec=spec, **changes)

    def with_options(self, **options) -> "ClosedLoop":
        """The same loop with controller options changed (``eta=20``, ``switch="boundary"``, ...)."""
        if not options:
            return self
        return self._derive({"options": options}, controller=self.controller.replace(**options))

    def with_controller(self, controller: Controller) -> "ClosedLoop":
        """The same plant under another :class:`~aftc_sym.Controller` object (no spec: it cannot be
        rebuilt from plain data).

        The closed loop knows no controller by name; for one of
        :data:`~aftc_sym.CONTROLLERS` use :func:`~aftc_sym.replace_controller`
        (``replace_controller(cl, "tsm")``), which keeps the spec.
        """
        if isinstance(controller, str):
            raise ModelTypeError(f"controller must be a Controller, got the name {controller!r}; "
                                 f"aftc_sym.replace_controller(cl, {controller!r}) builds it by name")
        return replace(self, controller=controller, spec=None, **({"name": None} if self._default_name else {}))

    def without_disturbance(self) -> "ClosedLoop":
        """The same loop with the plant's disturbance ``D`` replaced by 0 (and no bound on it).

        A physics check of a plant (an undisturbed, frictionless mechanism
        conserves its energy) and the nominal case of a study. The name stays;
        there is no spec (the loop is not a model by name).

        Examples
        --------
        >>> from aftc_sym import load_model
        >>> cl = load_model("hps")
        >>> full, calm = cl.open_loop_function(), cl.without_disturbance().open_loop_function()
        >>> # hps at t = 0, x2 = 1: D = 0.2 sin(0) x2 + 0.1 cos(0) = 0.1 (Eq. 50's disturbance)
        >>> round(float((full(0.0, [0.0, 1.0], cl.p_plant) - calm(0.0, [0.0, 1.0], cl.p_plant))[1]), 12)
        0.1
        """
        n = self.n
        plant = replace(self.plant, d=lambda x1, x2, t, p: ca.SX.zeros(n, 1), d_bound=())
        return replace(self, plant=plant, spec=None)

    def with_disturbance_scale(self) -> "ClosedLoop":
        """The same loop with one more plant parameter, ``d_scale`` (default 1), multiplying the disturbance.

        A robustness study sets ``d_scale`` per run (``p_plant``) to scale the
        plant's ``D`` without a model of its own for each factor; the
        controller's ``F`` and ``G`` do not read it. The loop is another model
        (its parameter vectors are one longer): named ``<name>_ds``, no spec.

        Examples
        --------
        >>> from aftc_sym import load_model
        >>> cl = load_model("hps").with_disturbance_scale()
        >>> cl.name, cl.param_names[-1], float(cl.p_plant[-1])
        ('hps_aftc_ds', 'd_scale', 1.0)
        """
        if "d_scale" in self.plant.params:
            raise ParameterError(f"plant {self.plant.name!r} already has a parameter d_scale")
        d = self.plant.d

        def scaled(x1, x2, t, p):
            return p["d_scale"] * d(x1, x2, t, p)

        plant = replace(self.plant, params={**self.plant.params, "d_scale": 1.0}, d=scaled)
        return replace(self, plant=plant, name=f"{self.name}_ds", spec=None)

    def with_params(self, *, plant=None, model=None) -> "ClosedLoop":
        """The same loop with other default ``p_plant`` / ``p_model`` overrides (merged)."""
        pp = {**self.plant_params, **_overrides(self.plant, "plant", plant)}
        pm = {**self.model_params, **_overrides(self.plant, "model", model)}
        return self._derive({"plant_params": pp, "model_params": pm}, plant_params=pp, model_params=pm)

    def with_reference(self, reference) -> "ClosedLoop":
        """The same loop tracking ``reference`` (None: regulation to 0).

        Examples
        --------
        >>> from aftc_sym import Sinusoid, paper_closed_loop
        >>> cl = paper_closed_loop().with_reference(Sinusoid(amplitude=0.5, frequency=0.2))
        >>> cl.name, cl.tracking, cl.with_reference(None).name
        ('hps_aftc_track', True, 'hps_aftc')
        """
        if reference is None and self.reference is None:
            return self
        if reference is not None and not hasattr(reference, "to_json"):
            # a reference of the user's own kind has no record a spec could rebuild it from
            return replace(self, reference=reference, spec=None, **({"name": None} if self._default_name else {}))
        record = {"kind": "none"} if reference is None else reference.to_json()
        return self._derive({"reference": record}, reference=reference)

    def renamed(self, name: str | None) -> "ClosedLoop":
        """The same loop under another name (and symbol prefix); None restores the default."""
        return self._derive({"name": name}, name=name)

    # -- symbolic pieces ----------------------------------------------------------------
    def _symbols(self):
        t = ca.SX.sym("t")
        xa = ca.SX.sym("xa", self.nxa)
        pp = ca.SX.sym("p_plant", self.n_params)
        pm = ca.SX.sym("p_model", self.n_params)
        return t, xa, pp, pm

    def _gain_symbol(self):
        """``[p_gain]`` (the run-time gains of :attr:`gain_names`), or ``[]`` for a loop with its gains compiled in."""
        return [ca.SX.sym("p_gain", len(self.gain_names))] if self.gain_names else []

    @property
    def _gain_in(self) -> list:
        return ["p_gain"] if self.gain_names else []

    def reference_terms(self, t):
        """``(R, R', R'')`` at ``t``, or ``(None, None, None)`` for regulation."""
        if self.reference is None:
            return None, None, None
        return self.reference.terms(t)

    def control_inputs(self, t, x1, x2, xc: dict, p_model, gains, ref=None) -> ControlInputs:
        """What the controller sees, for a measured state and (optional) reference values."""
        r, rd, rdd = ref if ref is not None else self.reference_terms(t)
        e1 = x1 if r is None else x1 - r
        e2 = x2 if rd is None else x2 - rd
        f, g = self.plant.known(x1, x2, t, p_model)
        return ControlInputs(e1=e1, e2=e2, x1=x1, x2=x2, xc=xc, f=f, g=g, rdd=rdd, gains=gains)

    def _gains(self, pm, pg=None) -> dict:
        """The controller's gains: constants, or read from ``p_gain`` (:attr:`gain_names`) or ``p_model``
        (:attr:`gain_params`)."""
        if self.gain_params:
            names = self.plant.param_names
            return self.controller.run_time_gains(
                ca.vertcat(*[pm[names.index(f"gain_{n}")] for n in self.gain_params]), self.gain_params)
        return self.controller.numeric_gains() if pg is None else self.controller.run_time_gains(pg, self.gain_names)

    def _loop(self, t, xa, pp, pm, pg=None):
        parts = self.layout.split(xa)
        x1, x2 = parts["x1"], parts["x2"]
        blocks = [b.name for b in self.controller.state_blocks()]
        gains = self._gains(pm, pg)
        ci = self.control_inputs(t, x1, x2, {b: parts[b] for b in blocks}, pm, gains)
        u, s = self.controller.control(ci)
        f, g, d = self.plant.expressions(x1, x2, t, pp)        # the truth, disturbance included
        x2_dot = f + d + ca.mtimes(g, u)                       # Eq. (14) / (43)
        rates = self.controller.state_rate(ci, s)              # Eq. (16) integrand, Eqs. (30)-(31)
        return ca.vertcat(x2, x2_dot, *[rates[b] for b in blocks]), u, s

    def rhs_function(self) -> ca.Function:
        """``xa_dot = rhs(t, xa, p_plant, p_model)``: the closed-loop ODE, disturbance included.

        A loop with :attr:`gain_names` takes ``p_gain`` (those gains, in that order) after ``p_model``,
        here and in every Function of the loop below.
        """
        t, xa, pp, pm = self._symbols()
        pg = self._gain_symbol()
        xdot, _, _ = self._loop(t, xa, pp, pm, *pg)
        return ca.Function(f"{self.name}_rhs", [t, xa, pp, pm, *pg], [xdot],
                           ["t", "xa", "p_plant", "p_model", *self._gain_in], ["xa_dot"])

    def output_function(self) -> ca.Function:
        """``(u, s) = out(t, xa, p_plant, p_model)``: the control input and the sliding variable."""
        t, xa, pp, pm = self._symbols()
        pg = self._gain_symbol()
        _, u, s = self._loop(t, xa, pp, pm, *pg)
        return ca.Function(f"{self.name}_out", [t, xa, pp, pm, *pg], [u, s],
                           ["t", "xa", "p_plant", "p_model", *self._gain_in], ["u", "s"])

    def controller_function(self) -> ca.Function:
        """``(u, s, xc_dot) = ctrl(t, x, xc, p_model)``: the controller alone, in continuous time.

        What the controller computes from a measured plant state ``x`` and its
        own state ``xc`` (the closed loop's Functions compose it with the
        plant); named ``<model>_ctrl``. The python-control export
        (:func:`aftc_sym.controller_system`) evaluates it.
        """
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", self.nx)
        xc = ca.SX.sym("xc", self.nxc)
        pm = ca.SX.sym("p_model", self.n_params)
        ctrl = self.controller
        parts = ctrl.state_layout.split(xc)
        ci = self.control_inputs(t, self.layout.get(x, "x1"), self.layout.get(x, "x2"), parts, pm,
                                 self._gains(pm))
        u, s = ctrl.control(ci)
        rates = ctrl.state_rate(ci, s)
        xc_dot = ca.vertcat(*[rates[b.name] for b in ctrl.state_blocks()]) if ctrl.state_blocks() else ca.SX(0, 1)
        return ca.Function(f"{self.name}_ctrl", [t, x, xc, pm], [u, s, xc_dot], ["t", "x", "xc", "p_model"],
                           ["u", "s", "xc_dot"])

    def plant_function(self) -> ca.Function:
        """``x_dot = plant(t, x, u, p_plant)``: Eq. (14) / (43) with the disturbance; ``<model>_plant``."""
        t = ca.SX.sym("t")
        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.n)
        p = ca.SX.sym("p_plant", self.n_params)
        return ca.Function(f"{self.name}_plant", [t, x, u, p], [self.plant.open_loop_rhs(x, t, p, u)],
                           ["t", "x", "u", "p_plant"], ["x_dot"])

    def rk4_step_function(self) -> ca.Function:
        """``xa_next = rk4(t, xa, p_plant, p_model, dt)``: one classical RK4 step of the closed loop.

        The control is re-evaluated in every stage (the law is a continuous-time
        feedback), which is what the paper's continuous analysis describes.
        With :attr:`gain_names` the inputs are ``(t, xa, p_plant, p_model, p_gain, dt)``.
        """
        t, xa, pp, pm = self._symbols()
        pg = self._gain_symbol()
        dt = ca.SX.sym("dt")
        xdot, _, _ = self._loop(t, xa, pp, pm, *pg)
        f = ca.Function("f", [t, xa, pp, pm, *pg], [xdot])
        k1 = f(t, xa, pp, pm, *pg)
        k2 = f(t + dt / 2, xa + dt / 2 * k1, pp, pm, *pg)
        k3 = f(t + dt / 2, xa + dt / 2 * k2, pp, pm, *pg)
        k4 = f(t + dt, xa + dt * k3, pp, pm, *pg)
        xn = xa + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"{self.name}_rk4", [t, xa, pp, pm, *pg, dt], [xn],
                           ["t", "xa", "p_plant", "p_model", *self._gain_in, "dt"], ["xa_next"])

    def rk4_output_step_function(self) -> ca.Function:
        """``(xa_next, u) = rk4_u(t, xa, p_plant, p_model, dt)``: the RK4 step and the control at ``(t, xa)``.

        ``u`` is the control on the output grid (the first stage's), for
        measures accumulated along a compiled run (energy, chattering, the
        largest ``|u|``); the step itself is that of :meth:`rk4_step_function`.
        """
        step, out = self.rk4_step_function(), self.output_function()
        t, xa, pp, pm = self._symbols()
        pg = self._gain_symbol()
        dt = ca.SX.sym("dt")
        return ca.Function(f"{self.name}_rk4_u", [t, xa, pp, pm, *pg, dt],
                           [step(t, xa, pp, pm, *pg, dt), out(t, xa, pp, pm, *pg)[0]],
                           ["t", "xa", "p_plant", "p_model", *self._gain_in, "dt"], ["xa_next", "u"])

    def open_loop_function(self, *, disturbance: bool = True) -> ca.Function:
        """``x_dot = ol(t, x, p_plant)``: the plant with ``u = 0`` (and its disturbance unless switched off)."""
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", self.nx)
        p = ca.SX.sym("p_plant", self.n_params)
        return ca.Function(f"{self.plant.name}_open_loop", [t, x, p],
                           [self.plant.open_loop_rhs(x, t, p, disturbance=disturbance)],
                           ["t", "x", "p_plant"], ["x_dot"])

    def plant_step_function(self) -> ca.Function:
        """``x_next = step(t, x, u, p_plant, h)``: one RK4 step of the plant with ``u`` held.

        The zero-order hold of a sampled-data loop: within a sample the held
        input makes the right-hand side smooth, so one classical RK4 step per
        sample (or per sub-step) is accurate. Named ``<model>_plant_step``.
        """
        n = self.n
        t, h = ca.SX.sym("t"), ca.SX.sym("h")
        x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
        p = ca.SX.sym("p_plant", self.n_params)
        f = ca.Function("f", [t, x, u, p], [self.plant.open_loop_rhs(x, t, p, u)])   # Eq. (14), d included
        k1 = f(t, x, u, p)
        k2 = f(t + h / 2, x + h / 2 * k1, u, p)
        k3 = f(t + h / 2, x + h / 2 * k2, u, p)
        k4 = f(t + h, x + h * k3, u, p)
        x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function(f"{self.name}_plant_step", [t, x, u, p, h], [x_next],
                           ["t", "x", "u", "p_plant", "h"], ["x_next"])

    def controller_step_function(self) -> ca.Function:
        """The discrete controller of the firmware; see :func:`aftc_sym.controller_step_function`."""
        return _controller_step.controller_step_function(self)

    def describe(self) -> str:
        """One line: model name, plant and controller."""
        return f"{self.name}: {self.plant.description or self.plant.name}; {self.controller.describe()}"
