"""CasADi's virtual machine evaluating the symbolic RK4 step, the time loop inside CasADi.

The fastest way found to run many trajectories through the VM: the SX RK4 step
``cl.rk4_step_function()`` is wrapped as an SX body ``(xa, t, p, dt) -> xa_next``
(so it stays one SX instruction list), ``fold``-ed over the time grid (the loop
stays inside CasADi and keeps only the final state, where ``mapaccum`` would
store every step), and the folded function is ``map``-ped over the
trajectories with ``"thread"`` parallelisation, the time grid, parameters and
step broadcast to all. One Python call runs the whole batch; each thread runs
whole trajectories. Calling ``step.map(N)`` once per time step from Python
(``per_step=True``, the ``casadi-vm-steps`` row of run.py) costs a Python
round trip per step and was about 10 % slower with 100 trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ._base import Peer, RunResult

__all__ = ["CasadiVM", "casadi_fold_map"]


def casadi_fold_map(cl, n_traj: int, n_steps: int, threads: int) -> ca.Function:
    """``xa_final (5 x N) = F(xa0 (5 x N), t_grid (1 x n_steps), p, dt)``."""
    step = cl.rk4_step_function()
    xa = ca.SX.sym("xa", step.size1_in("xa"))
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", step.size1_in("p_plant"))
    dt = ca.SX.sym("dt")
    # the benchmark's controller knows the plant exactly: one vector for p_plant and p_model
    body = ca.Function(f"{cl.name}_vm_body", [xa, t, p, dt], [step(t=t, xa=xa, p_plant=p, p_model=p, dt=dt)["xa_next"]],
                       ["xa", "t", "p", "dt"], ["xa_next"])
    folded = body.fold(n_steps)
    # Inputs 1..3 (time grid, p, dt) are shared by every trajectory ("reduced").
    if threads > 1:
        return folded.map(f"{cl.name}_vm", "thread", n_traj, [1, 2, 3], [], {"max_num_threads": threads})
    return folded.map(f"{cl.name}_vm", "serial", n_traj, [1, 2, 3], [])


def initial_states(cl, x0: np.ndarray) -> np.ndarray:
    """``(N, 2)`` plant states to ``(5, N)`` augmented states (z = 0, estimates at b_hat0)."""
    return np.stack([cl.initial_state(row) for row in x0], axis=1)


@dataclass
class CasadiVM(Peer):
    """``per_step=True``: the slower alternative, ``step.map(N)`` called from Python once per step."""

    per_step: bool = False

    def bind(self, problem, x0, n_steps):
        cl = problem.closed_loop(self.switch)
        if self.per_step:
            return self._bind_per_step(problem, cl, x0, n_steps)
        fn = casadi_fold_map(cl, x0.shape[0], n_steps, self.threads)
        xa0 = initial_states(cl, x0)
        t_grid = (np.arange(n_steps) * problem.dt)[None, :]
        p = problem.p

        def work():
            out = fn(xa0, t_grid, p, problem.dt)
            return RunResult(np.asarray(out).T.copy(), None)

        return work

    def _bind_per_step(self, problem, cl, x0, n_steps):
        par = ("thread", self.threads) if self.threads > 1 else ("serial", 1)
        fn = cl.rk4_step_function().map(x0.shape[0], *par)
        xa0 = ca.DM(initial_states(cl, x0))
        p = ca.repmat(ca.DM(problem.p), 1, x0.shape[0])
        dt = problem.dt

        def work():
            xa = xa0
            for k in range(n_steps):
                xa = fn(k * dt, xa, p, p, dt)
            return RunResult(np.asarray(xa).T.copy(), None)

        return work
