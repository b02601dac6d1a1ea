"""The CasADi Functions a model folder exports, built from the symbolic closed loop.

Every Function here is the symbolic layer's own expression graph, renamed to
carry the model's prefix and passed through common-subexpression elimination
(``casadi.cse``). The symbolic layer builds the surface term of Eq. (16) once
for the control of Eq. (29) and again for ``Z'``, and RK4's two mid-stage
evaluations each rebuild ``t + dt/2``; CSE merges structurally identical nodes
only, so every merged value is the one that would have been computed anyway
and results are unchanged to the bit.

Exported (``<m>`` the model name):

* ``<m>_step``, ``<m>_step_f32`` -- the discrete controller of
  ``aftc_sym.controller_step_function`` in double and single precision;
* ``<m>_rk4(t, xa, p, dt) -> xa_next`` and ``<m>_out(t, xa, p) -> (u, s)``;
* ``<m>_sim(xa0, t, p, dt) -> (xa, u, s)``: ``chunk`` RK4 steps in one call
  (CasADi ``mapaccum``), ``t`` the row of step start times, ``xa`` the state
  after each step, ``u, s`` at each step's start;
* ``<m>_rk4_time(t, p, dt) -> tt`` and ``<m>_rk4_core(t, xa, p, dt, tt) ->
  xa_next``: the RK4 step cut by :func:`codegen._hoist.split_invariant` into
  its state-free part and the rest, for the batch loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from aftc_sym import ClosedLoop, controller_step_function

from ._hoist import InvariantSplit, split_invariant

__all__ = ["CHUNK", "ModelFunctions", "default_model_name", "model_functions", "reference_functions"]

#: Steps per call of ``<m>_sim``. mapaccum unrolls in nested groups of 10,
#: so 100 steps cost two levels of ten calls each in the C code.
CHUNK = 100


def default_model_name(cl: ClosedLoop) -> str:
    """``cl.name``, with ``_sat`` appended when actuator limits are set.

    The limits are compiled into the code, so a saturated controller is a
    different model: its own folder and its own symbol prefix
    (``hps_aftc_sat_step``) let it sit beside the unlimited one.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> default_model_name(paper_closed_loop()), default_model_name(paper_closed_loop(u_max=50))
    ('hps_aftc', 'hps_aftc_sat')
    """
    limited = cl.law.u_min is not None or cl.law.u_max is not None
    return cl.name + ("_sat" if limited else "")


def _renamed(f: ca.Function, name: str) -> ca.Function:
    ins = f.sx_in()
    return ca.Function(name, ins, ca.cse(f.call(ins)), f.name_in(), f.name_out())


@dataclass(frozen=True)
class ModelFunctions:
    """The exported Functions of one model, by role."""

    name: str
    step: ca.Function
    step_f32: ca.Function
    rk4: ca.Function
    out: ca.Function
    sim: ca.Function
    split: InvariantSplit
    chunk: int

    @property
    def rk4_time(self) -> ca.Function:
        return self.split.pre

    @property
    def rk4_core(self) -> ca.Function:
        return self.split.core

    def all(self) -> dict:
        """``{function name: Function}`` in generation order."""
        fs = [self.step, self.step_f32, self.rk4, self.out, self.sim, self.rk4_time, self.rk4_core]
        return {f.name(): f for f in fs}


def reference_functions(cl: ClosedLoop) -> dict:
    """The symbolic layer's own Functions, by role: what the exports must reproduce."""
    return {"step": controller_step_function(cl), "rk4": cl.rk4_step_function(), "out": cl.output_function()}


def model_functions(cl: ClosedLoop, *, name: str | None = None, chunk: int = CHUNK) -> ModelFunctions:
    """Build the exported Functions of ``cl`` under the prefix ``name``.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> mf = model_functions(paper_closed_loop())
    >>> list(mf.all())[:3]
    ['hps_aftc_step', 'hps_aftc_step_f32', 'hps_aftc_rk4']
    >>> mf.sim.name_in(), mf.sim.size_in(1)
    (['xa0', 't', 'p', 'dt'], (1, 100))
    """
    name = default_model_name(cl) if name is None else name
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    ref = reference_functions(cl)
    step = _renamed(ref["step"], f"{name}_step")
    step_f32 = _renamed(ref["step"], f"{name}_step_f32")
    rk4 = _renamed(ref["rk4"], f"{name}_rk4")
    out = _renamed(ref["out"], f"{name}_out")

    # One step of the simulator: the state after the step, and (u, s) at its start.
    t, xa, p, dt = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa), ca.SX.sym("p", cl.plant.n_params), ca.SX.sym("dt")
    u, s = out(t, xa, p)
    body = ca.Function(f"{name}_sim_step", [xa, t, p, dt], ca.cse([rk4(t, xa, p, dt), u, s]),
                       ["xa", "t", "p", "dt"], ["xa_next", "u", "s"])
    acc = body.mapaccum(f"{name}_sim_acc", chunk)
    xa0 = ca.MX.sym("xa0", cl.nxa)
    ts = ca.MX.sym("t", 1, chunk)
    pm = ca.MX.sym("p", cl.plant.n_params)
    dtm = ca.MX.sym("dt")
    xs, us, ss = acc(xa0, ts, ca.repmat(pm, 1, chunk), ca.repmat(dtm, 1, chunk))
    sim = ca.Function(f"{name}_sim", [xa0, ts, pm, dtm], [xs, us, ss], ["xa0", "t", "p", "dt"], ["xa", "u", "s"])

    split = split_invariant(rk4, varying=["xa"], pre_name=f"{name}_rk4_time", core_name=f"{name}_rk4_core")
    return ModelFunctions(name=name, step=step, step_f32=step_f32, rk4=rk4, out=out, sim=sim, split=split,
                          chunk=chunk)
