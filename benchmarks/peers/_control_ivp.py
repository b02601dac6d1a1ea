"""python-control: ``input_output_response`` of an ``nlsys`` closed loop, per trajectory.

The closed loop (plant, controller and adaptation in one state vector) is an
``nlsys`` without inputs; python-control integrates it with ``solve_ivp``, so it
uses the boundary-layer law for the same reason as the scipy peer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._base import Peer, RunResult, Unavailable
from ._scalar_model import make_rhs

__all__ = ["ControlIOResponse"]


@dataclass
class ControlIOResponse(Peer):
    method: str = "RK45"
    rtol: float = 1e-8
    atol: float = 1e-10

    def setup(self, problem) -> None:
        try:
            import control
        except ImportError:
            raise Unavailable("python-control not installed") from None
        self._control = control
        self.flags = f"control {control.__version__} solve_ivp {self.method} rtol={self.rtol:g} atol={self.atol:g}"

    def bind(self, problem, x0, n_steps):
        ct = self._control
        rhs = make_rhs(problem.gains, "boundary")
        p = tuple(float(v) for v in problem.p)

        def updfcn(t, x, u, params):
            return np.array(rhs(t, x[0], x[1], x[2], x[3], x[4], p))

        sys = ct.nlsys(updfcn, None, inputs=0, states=list(problem.cl.state_names), name="hps_aftc_boundary")
        timepts = np.array([0.0, problem.t_final(n_steps)])

        def work():
            xa = np.empty((len(x0), 5))
            for j, (a, b) in enumerate(x0):
                resp = ct.input_output_response(sys, timepts, 0, X0=[a, b, 0.0, 0.0, 0.0],
                                                solve_ivp_method=self.method,
                                                solve_ivp_kwargs={"rtol": self.rtol, "atol": self.atol})
                xa[j] = np.asarray(resp.states)[:, -1]
            return RunResult(xa, None)

        return work
