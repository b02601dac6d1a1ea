"""The benchmark problem: the paper's closed loop over many random initial states."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

from aftc_sym import paper_closed_loop  # noqa: E402

__all__ = ["Problem", "SETTLE_TOL", "paper_gains"]

#: ``||x||`` threshold of the settle time, the one of the compiled batch.
SETTLE_TOL = 1e-3


def paper_gains(cl) -> dict:
    """Scalar gains of a closed loop with ``n = 1`` (what the hand-written peers hard-code)."""
    g = cl.law.gains()
    return {
        "k1": float(g["k1"][0]), "k2": float(g["k2"][0]), "k3": float(g["k3"][0]), "k4": float(g["k4"][0]),
        "alpha1": float(cl.law.surface.alpha1[0]), "alpha2": float(cl.law.surface.alpha2[0]),
        "eta": float(g["eta"][0]), "kappa0": float(g["kappa"][0]), "kappa1": float(g["kappa"][1]),
        "rho": float(g["rho"][0]),
    }


@dataclass
class Problem:
    """``n_traj`` initial states drawn uniformly from ``box^2`` with ``seed``; RK4 at ``dt``.

    The exact sign law is the paper's; ``rho`` is the boundary-layer width of the
    peers that need a continuous right-hand side (adaptive solvers).
    """

    n_traj: int = 10_000
    n_steps: int = 10_000
    dt: float = 1e-3
    box: tuple = (-3.0, 3.0)
    seed: int = 20240601
    rho: float = 0.01
    settle_tol: float = SETTLE_TOL

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        self.x0 = rng.uniform(self.box[0], self.box[1], size=(self.n_traj, 2))
        self.cl = paper_closed_loop(switch="sign")
        self.cl_boundary = paper_closed_loop(switch="boundary", rho=self.rho)
        self.p = self.cl.plant.p_nominal
        self.param_names = self.cl.plant.param_names
        self.gains = paper_gains(self.cl)

    def closed_loop(self, switch: str):
        return self.cl if switch == "sign" else self.cl_boundary

    def t_final(self, n_steps: int) -> float:
        return n_steps * self.dt
