"""Shared fixtures: independent numpy re-implementations of the paper's equations.

Nothing here calls the expressions of ``aftc_sym``: the equations are written
again from the paper (Eq. 6, 14, 16, 29-31, 50, Remark 2) so that the tests can
compare the symbolic model against a second, independent implementation.
Expensive simulations shared by several tests are session-scoped fixtures.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

# -- the paper's example, Section 4 -------------------------------------------
HPS = dict(a=4 / 3, b=3.776, q=4.6e-6, h=34 / 3, w=1.8)     # Eq. (50)
SURFACE = dict(k1=5.0, k2=10.0, k3=10.0, k4=5.0, a1=0.5, a2=2 / 3)
LAW = dict(eta=15.0, kappa0=1.0, kappa1=0.05)
TRUE_BOUNDS = (0.1, 0.2)                                     # |d| <= b0 + b1 ||x||
X0 = (-2.0, 1.0)

PENDULUM = dict(g0=9.81, l=0.5, m=0.8, c=0.1, d_0=0.3, d_w=2.0, d_x2=0.1)


def sp(x, a):
    """Signed power of Eq. (6), ``sign(x)|x|^a``, in numpy."""
    return np.sign(x) * np.abs(x) ** a


def hps_f(t, x1, x2, p=HPS):
    """Known dynamics of Eq. (50)."""
    return -p["a"] * x2 - p["b"] * np.sin(x1) + p["q"] * np.cos(x1) * np.sin(x1) + p["h"] * np.cos(p["w"] * t)


def hps_d(t, x1, x2):
    """The paper's disturbance, unknown to the controller."""
    return 0.2 * np.sin(3 * t) * x2 + 0.1 * np.cos(2 * t)


def pendulum_fgd(t, x1, x2, p=PENDULUM):
    """``f, g, d`` of the damped pendulum ``ml^2 x2' = -m g0 l sin x1 - c m l^2 x2 + u``."""
    f = -(p["g0"] / p["l"]) * np.sin(x1) - p["c"] * x2
    g = 1.0 / (p["m"] * p["l"] ** 2)
    d = p["d_0"] * np.sin(p["d_w"] * t) + p["d_x2"] * x2 * np.cos(t)
    return f, g, d


def make_closed_loop_rhs(plant="hps", switch="sign", rho=0.01, surface=SURFACE, law=LAW):
    """Closed-loop ODE over ``(x1, x2, z, b0_hat, b1_hat)``, written from the paper.

    Eq. (14) plant, Eq. (16) surface with ``z' = `` its integrand, Eq. (29) control
    with ``||x||`` restored, Eqs. (30)-(31) adaptation, Remark 2 boundary layer.
    Returns ``rhs(t, xa)`` and ``control(t, xa) -> (u, s)``.
    """
    k1, k2, k3, k4, a1, a2 = (surface[k] for k in ("k1", "k2", "k3", "k4", "a1", "a2"))
    eta, kappa0, kappa1 = law["eta"], law["kappa0"], law["kappa1"]

    def fgd(t, x1, x2):
        if plant == "hps":
            return hps_f(t, x1, x2), 1.0, hps_d(t, x1, x2)
        return pendulum_fgd(t, x1, x2)

    def parts(t, xa):
        x1, x2, z, b0h, b1h = xa
        f, g, d = fgd(t, x1, x2)
        eq = k1 * sp(x1, a1) + k2 * sp(x2, a2) + k3 * x1 + k4 * x1**3   # Eq. (16) integrand
        s = x2 + z                                                      # Eq. (16)
        xn = np.hypot(x1, x2)
        sw = np.sign(s) if switch == "sign" else s / (abs(s) + rho)     # Remark 2
        u = -(f + eq + eta * s + (b0h + b1h * xn) * sw) / g              # Eq. (29)
        return f, g, d, eq, s, xn, u

    def rhs(t, xa):
        f, g, d, eq, s, xn, u = parts(t, xa)
        return np.array([xa[1], f + d + g * u, eq, kappa0 * abs(s), kappa1 * abs(s) * xn])

    def control(t, xa):
        out = parts(t, xa)
        return out[6], out[4]

    return rhs, control


def rk4_numpy(rhs, xa0, dt, n_steps):
    """Classical RK4 with ``t_k = k dt``, the same grid as ``simulate``."""
    xa = np.empty((n_steps + 1, len(xa0)))
    xa[0] = xa0
    for k in range(n_steps):
        t = k * dt
        y = xa[k]
        s1 = rhs(t, y)
        s2 = rhs(t + dt / 2, y + dt / 2 * s1)
        s3 = rhs(t + dt / 2, y + dt / 2 * s2)
        s4 = rhs(t + dt, y + dt * s3)
        xa[k + 1] = y + dt / 6 * (s1 + 2 * s2 + 2 * s3 + s4)
    return xa


@pytest.fixture(scope="session")
def paper():
    """The paper's constants and the numpy reference equations."""
    return SimpleNamespace(hps=HPS, surface=SURFACE, law=LAW, true_bounds=TRUE_BOUNDS, x0=X0,
                           pendulum=PENDULUM, sp=sp, hps_f=hps_f, hps_d=hps_d, pendulum_fgd=pendulum_fgd,
                           make_closed_loop_rhs=make_closed_loop_rhs, rk4_numpy=rk4_numpy)


@pytest.fixture(scope="session")
def paper_sign_run():
    """The paper's example, exact sign law, RK4 with dt = 1e-4 over 10 s (about 2 s of CPU)."""
    from aftc_sym import paper_closed_loop, simulate

    return simulate(paper_closed_loop(switch="sign"), t_final=10.0, dt=1e-4, method="rk4")


def _rehash_manifest(folder, name: str) -> None:
    """Record an edited file's hash in a model folder's manifest, as a generator that wrote it so would have.

    The folder is then whole, and the check under test (not the manifest's) has to catch the planted fault.
    """
    man_path = Path(folder) / "MANIFEST.json"
    man = json.loads(man_path.read_text())
    man["files"][name]["sha256"] = hashlib.sha256((Path(folder) / name).read_bytes()).hexdigest()
    man_path.write_text(json.dumps(man, indent=2) + "\n")


@pytest.fixture
def rehash_manifest():
    """:func:`_rehash_manifest`: a planted fault in a model folder that its manifest does not give away."""
    return _rehash_manifest
