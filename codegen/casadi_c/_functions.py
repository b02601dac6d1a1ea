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
* ``<m>_rk4(t, xa, p_plant, p_model, dt) -> xa_next`` and
  ``<m>_out(t, xa, p_plant, p_model) -> (u, s)``;
* ``<m>_sim(xa0, t, p_plant, p_model, dt) -> (xa, u, s)``: ``chunk`` RK4 steps
  in one call (CasADi ``mapaccum``), ``t`` the row of step start times, ``xa``
  the state after each step, ``u, s`` at each step's start;
* ``<m>_rk4_time(t, p_plant, p_model, dt) -> tt`` and ``<m>_rk4_core(t, xa,
  p_plant, p_model, dt, tt) -> xa_next``: the RK4 step cut by
  :func:`codegen.casadi_c._hoist.split_invariant` into its state-free part and
  the rest, for the batch loop;
* ``<m>_plant_step(t, x, u, p_plant, h) -> x_next`` (``<m>_plant.c``, written
  by the firmware generator): the plant with its disturbance over one sample
  with the input held, to close the loop in C.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from aftc_sym import ClosedLoop, ParameterError
from aftc_sym.controllers._implicit import sampled_only

from ._hoist import InvariantSplit, split_invariant

__all__ = ["ModelFunctions", "model_functions", "reference_functions", "renamed"]


def renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under another name, after common-subexpression elimination (values unchanged)."""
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
    plant_step: ca.Function
    chunk: int

    @property
    def rk4_time(self) -> ca.Function:
        return self.split.pre

    @property
    def rk4_core(self) -> ca.Function:
        return self.split.core

    @property
    def sampled_only(self) -> bool:
        """No continuous-time Functions (the implicit law): ``rk4``, ``out``, ``sim``, ``split`` are None."""
        return self.rk4 is None

    def all(self) -> dict:
        """``{function name: Function}`` of the closed-loop files, in generation order."""
        if self.sampled_only:
            return {f.name(): f for f in (self.step, self.step_f32)}
        fs = [self.step, self.step_f32, self.rk4, self.out, self.sim, self.rk4_time, self.rk4_core]
        return {f.name(): f for f in fs}


def reference_functions(cl: ClosedLoop) -> dict:
    """The symbolic layer's own Functions, by role: what the exports must reproduce."""
    if sampled_only(cl):
        return {"step": cl.controller_step_function(), "plant_step": cl.plant_step_function()}
    return {"step": cl.controller_step_function(), "rk4": cl.rk4_step_function(), "out": cl.output_function(),
            "plant_step": cl.plant_step_function()}


def model_functions(cl: ClosedLoop, *, name: str | None = None, chunk: int = 100) -> ModelFunctions:
    """Build the exported Functions of ``cl`` under the prefix ``name`` (default ``cl.name``).

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> mf = model_functions(paper_closed_loop())
    >>> list(mf.all())[:3]
    ['hps_aftc_step', 'hps_aftc_step_f32', 'hps_aftc_rk4']
    >>> mf.sim.name_in(), mf.sim.size_in(1)
    (['xa0', 't', 'p_plant', 'p_model', 'dt'], (1, 100))
    """
    name = cl.name if name is None else name
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ParameterError(f"chunk must be an integer >= 1, got {chunk!r}")
    if sampled_only(cl):
        step, plant = cl.controller_step_function(), cl.plant_step_function()
        return ModelFunctions(name=name, step=renamed(step, f"{name}_step"), step_f32=renamed(step, f"{name}_step_f32"),
                              rk4=None, out=None, sim=None, split=None,
                              plant_step=renamed(plant, f"{name}_plant_step"), chunk=chunk)
    ref = reference_functions(cl)
    step = renamed(ref["step"], f"{name}_step")
    step_f32 = renamed(ref["step"], f"{name}_step_f32")
    rk4 = renamed(ref["rk4"], f"{name}_rk4")
    out = renamed(ref["out"], f"{name}_out")
    plant_step = renamed(ref["plant_step"], f"{name}_plant_step")

    # One step of the simulator: the state after the step, and (u, s) at its start.
    t, xa, dt = ca.SX.sym("t"), ca.SX.sym("xa", cl.nxa), ca.SX.sym("dt")
    pp, pm = ca.SX.sym("p_plant", cl.n_params), ca.SX.sym("p_model", cl.n_params)
    u, s = out(t, xa, pp, pm)
    body = ca.Function(f"{name}_sim_step", [xa, t, pp, pm, dt], ca.cse([rk4(t, xa, pp, pm, dt), u, s]),
                       ["xa", "t", "p_plant", "p_model", "dt"], ["xa_next", "u", "s"])
    acc = body.mapaccum(f"{name}_sim_acc", chunk)
    xa0 = ca.MX.sym("xa0", cl.nxa)
    ts = ca.MX.sym("t", 1, chunk)
    ppm, pmm = ca.MX.sym("p_plant", cl.n_params), ca.MX.sym("p_model", cl.n_params)
    dtm = ca.MX.sym("dt")
    xs, us, ss = acc(xa0, ts, ca.repmat(ppm, 1, chunk), ca.repmat(pmm, 1, chunk), ca.repmat(dtm, 1, chunk))
    sim = ca.Function(f"{name}_sim", [xa0, ts, ppm, pmm, dtm], [xs, us, ss],
                      ["xa0", "t", "p_plant", "p_model", "dt"], ["xa", "u", "s"])

    split = split_invariant(rk4, varying=["xa"], pre_name=f"{name}_rk4_time", core_name=f"{name}_rk4_core")
    return ModelFunctions(name=name, step=step, step_f32=step_f32, rk4=rk4, out=out, sim=sim, split=split,
                          plant_step=plant_step, chunk=chunk)
