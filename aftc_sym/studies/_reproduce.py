"""The paper's worked example (Section 4), reproduced end to end.

Closed loop: the HPS of Eq. (50) under the AFTC law of Eqs. (29)-(31) with the
paper's gains, from ``x(0) = (-2, 1)``. Open loop: the same plant with
``u = 0`` and the disturbance on, integrated long enough to show its chaotic
attractor, and its largest Lyapunov exponent. Writes Figs. 1-5 and
``summary.json``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from ..simulation._metrics import (REACH_TOL, SETTLE_TOL, check_dwell, describe_settle_tol, resolve_settle_tol,
                                  settle_time, settle_tol_json)
from ..core._files import atomic_write, result_folder
from ..models._models import paper_closed_loop
from ._lyapunov import largest_lyapunov_exponent, open_loop_trajectory
from ..simulation._simulate import simulate, time_grid, trajectory_row_bytes
from ..simulation._trajectory import Trajectory
from ..core._validate import ParameterError, check_finite_scalar, reject_unknown

__all__ = ["reproduce", "FIGURES", "SETTLE_TOL", "REACH_TOL"]

FIGURES = (
    "fig1_open_loop_phase.png",
    "fig2_open_loop_states.png",
    "fig3_states_control.png",
    "fig4_sliding_surface.png",
    "fig5_estimates.png",
)
#: What ``reproduce`` writes into its folder.
RESULT_FILES = FIGURES + ("summary.json",)

# Open-loop integration for Figs. 1-2: RK4 steps per forcing period 2 pi / w,
# so that the stroboscopic samples fall exactly on the grid.
_STEPS_PER_PERIOD = 500


def _nan_to_none(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _disturbance_ratio(cl, tr: Trajectory, p: np.ndarray) -> float:
    """``max |d| / (b0 + b1 ||x||)`` along the run, with the plant's true bounds (Assumption 1, Eq. 15)."""
    plant = cl.plant
    t, x1, x2, ps = ca.SX.sym("t"), ca.SX.sym("x1", plant.n), ca.SX.sym("x2", plant.n), ca.SX.sym("p", plant.n_params)
    _, _, d = plant.expressions(x1, x2, t, ps)
    fd = ca.Function("d", [t, x1, x2, ps], [ca.norm_2(d)]).map(tr.t.size)
    d_abs = np.asarray(fd(ca.DM(tr.t).T, ca.DM(tr.x1.T), ca.DM(tr.x2.T), ca.repmat(ca.DM(p), 1, tr.t.size))).ravel()
    b0, b1 = plant.d_bound[:2]
    return float(np.max(d_abs / (b0 + b1 * tr.x_norm)))


class _Stages:
    """One short line per stage on stderr, with its run time."""

    def __init__(self, total: int, verbose: bool):
        self.total, self.verbose, self.k, self.times = total, verbose, 0, {}

    def run(self, key: str, label: str, fn):
        self.k += 1
        if self.verbose:
            print(f"[{self.k}/{self.total}] {label} ...", end="", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            out = fn()
        except BaseException:
            if self.verbose:
                print(" failed", file=sys.stderr, flush=True)
            raise
        self.times[key] = time.perf_counter() - t0
        if self.verbose:
            print(f" {self.times[key]:.1f} s", file=sys.stderr, flush=True)
        return out


def reproduce(out_dir="out/paper", *, switch: str = "sign", rho: float = 0.01, method: str = "rk4",
              dt: float = 1e-4, t_final: float = 10.0, lyapunov: bool = True,
              lyapunov_t_final: float = 2000.0, lyapunov_dt: float = 2e-3,
              open_loop_t_final: float = 200.0, open_loop_periods: int = 1000,
              verbose: bool = True, cl=None, settle_tol=None, dwell=None, **options) -> dict:
    """Reproduce the paper's example: Figs. 1-5 and ``summary.json`` in ``out_dir``.

    Parameters
    ----------
    out_dir : path-like
        Folder for the five PNG files and ``summary.json`` (created).
    switch : {"sign", "boundary"}
        ``"sign"``: the paper's exact law; ``"boundary"``: ``s/(|s|+rho)`` (Remark 2).
    rho : float
        Boundary-layer width (used with ``switch="boundary"``).
    method : {"rk4", "cvodes"}
        Closed-loop integrator. CVODES requires ``switch="boundary"``.
    dt : float
        RK4 step, or CVODES output spacing, in s.
    t_final : float
        Closed-loop horizon in s.
    lyapunov : bool
        Estimate the open-loop largest Lyapunov exponent (the summary holds
        ``None`` otherwise).
    lyapunov_t_final, lyapunov_dt : float
        Horizon and RK4 step of that estimate, in s (renormalised every 1 s,
        the first 50 s left out, capped at a tenth of the horizon).
    open_loop_t_final : float
        Length in s of the uncontrolled run drawn in Figs. 1a and 2.
    open_loop_periods : int
        Forcing periods ``2 pi / w`` sampled for the Poincare section of Fig. 1b.
    verbose : bool
        Print one line per stage on stderr and the summary table on stdout.
    cl : ClosedLoop, optional
        The closed loop to run in place of the paper's (the HPS plant under
        other controller options); ``switch`` and ``rho`` are then its own.
    settle_tol : float or (float, float), optional
        The settle tolerance on ``||x||`` or on ``x1`` and ``x2`` (default
        :data:`SETTLE_TOL` = 1e-3 on ``||x||``, the paper's 2.4795 s).
    dwell : float, optional
        Minimum time below it (default :func:`~aftc_sym.default_dwell` of
        ``t_final``: 0.5 s).

    Returns
    -------
    dict
        The content of ``summary.json``.

    Raises
    ------
    SignLawNotSupported
        ``method="cvodes"`` with ``switch="sign"``.

    Examples
    --------
    >>> import tempfile
    >>> s = reproduce(tempfile.mkdtemp(), dt=1e-3, t_final=1.0, lyapunov=False, open_loop_t_final=10,
    ...               open_loop_periods=10, verbose=False)
    >>> s["switch"], s["lyapunov_exponent_open_loop"], len(s["x_final"])
    ('sign', None, 2)
    """
    reject_unknown("reproduce", options, ())
    lyapunov_t_final = check_finite_scalar("lyapunov_t_final", lyapunov_t_final, low=0)
    lyapunov_dt = check_finite_scalar("lyapunov_dt", lyapunov_dt, low=0)
    open_loop_t_final = check_finite_scalar("open_loop_t_final", open_loop_t_final, low=0)
    if isinstance(open_loop_periods, bool) or not isinstance(open_loop_periods, (int, np.integer)) \
            or open_loop_periods < 1:
        raise ParameterError(f"open_loop_periods must be an integer >= 1, got {open_loop_periods!r}")
    renorm = int(round(1.0 / lyapunov_dt)) if lyapunov else 1
    if lyapunov and (renorm < 1 or abs(renorm * lyapunov_dt - 1.0) > 1e-9):
        raise ParameterError(f"lyapunov_dt must divide 1 s exactly (renormalisation every 1 s), got {lyapunov_dt}")
    if lyapunov and (lyapunov_t_final < 2.0 or lyapunov_t_final != math.floor(lyapunov_t_final)):
        raise ParameterError(f"lyapunov_t_final must be a whole number of seconds >= 2, got {lyapunov_t_final}")

    if cl is None:
        cl = paper_closed_loop(switch=switch, rho=rho)
    elif cl.plant.name != "hps":
        raise ParameterError(f"reproduce draws the paper's Figs. 1-5 of the HPS example (Eq. 50); model "
                             f"{cl.name!r} has plant {cl.plant.name!r}")
    switch, rho = cl.controller.switch, cl.controller.rho
    plant = cl.plant
    time_grid(t_final, dt, row_bytes=trajectory_row_bytes(cl))       # refused before the first stage
    p = plant.p_nominal
    out = Path(out_dir)
    stages = _Stages(4 if lyapunov else 3, verbose)

    law = "sign law" if switch == "sign" else f"boundary layer rho = {rho:g}"
    tr = stages.run("closed_loop", f"closed loop: {method}, dt = {dt:g} s, t_final = {t_final:g} s, {law}",
                    lambda: simulate(cl, t_final=t_final, dt=dt, method=method))

    period = 2 * math.pi / plant.params["w"]
    h = period / _STEPS_PER_PERIOD

    def open_loop():
        n_fig = max(1, int(round(open_loop_t_final / h)))
        t_ol, x_ol = open_loop_trajectory(plant, t_final=n_fig * h, dt=h)
        _, x_sec = open_loop_trajectory(plant, t_final=(open_loop_periods + 20) * period, dt=h,
                                        every=_STEPS_PER_PERIOD)
        return t_ol, x_ol, x_sec[21:]                     # leave out 20 periods of transient

    t_ol, x_ol, x_sec = stages.run("open_loop", f"open loop: RK4 over {open_loop_t_final:g} s "
                                   f"and {open_loop_periods} forcing periods", open_loop)

    est = None
    if lyapunov:
        transient = min(50.0, math.floor(lyapunov_t_final / 10))
        est = stages.run("lyapunov", f"open-loop Lyapunov exponent: {lyapunov_t_final:g} s at dt = {lyapunov_dt:g} s",
                         lambda: largest_lyapunov_exponent(plant, t_final=lyapunov_t_final, dt=lyapunov_dt,
                                                           renorm_every=renorm, transient=transient))

    # Grid times are k * dt; rounding drops the last-digit noise of the product.
    tol = resolve_settle_tol(settle_tol, cl.plant)
    dwell = check_dwell(dwell, float(tr.t[-1] - tr.t[0]))
    settle = round(float(settle_time(tr.t, tr.x, tol, dwell=dwell)), 12)
    reach = round(tr.first_time_below(tr.s_norm, REACH_TOL), 12)

    def figures(folder):
        from . import _figures          # matplotlib is imported only when figures are drawn
        _figures.fig1_open_loop_phase(t_ol, x_ol, folder / FIGURES[0], section=x_sec,
                                      section_label="x at t = k 2 pi / w")
        _figures.fig2_open_loop_states(t_ol, x_ol, folder / FIGURES[1])
        _figures.fig3_states_control(tr, folder / FIGURES[2], settle_time=settle)
        _figures.fig4_sliding_surface(tr, folder / FIGURES[3], tol=REACH_TOL, reach_time=reach)
        _figures.fig5_estimates(tr, folder / FIGURES[4], true_bounds=plant.d_bound,
                                labels=cl.law.regressor_labels)


    db = np.diff(tr.b_hat, axis=0)
    # |s| once the state has settled: the width of the band s stays in while sliding.
    after = tr.t >= settle if math.isfinite(settle) else np.zeros(tr.t.size, bool)
    summary = {
        "settle_time": _nan_to_none(settle),
        "settle_tol": settle_tol_json(tol),
        "settle_dwell": dwell,
        "reach_time": _nan_to_none(reach),
        "reach_tol": REACH_TOL,
        "b0_hat_final": float(tr.b_hat[-1, 0]),
        "b1_hat_final": float(tr.b_hat[-1, 1]),
        "u_max": float(np.max(np.abs(tr.u))),
        "x_final": tr.x[-1].tolist(),
        "x_norm_final": float(tr.x_norm[-1]),
        "s_max_after_settle": float(np.max(tr.s_norm[after])) if np.any(after) else None,
        "lyapunov_exponent_open_loop": est.exponent if est is not None else None,
        "lyapunov_drift": float(est.drift[0]) if est is not None else None,
        "lyapunov_t_final": lyapunov_t_final if est is not None else None,
        "lyapunov_dt": lyapunov_dt if est is not None else None,
        "switch": switch,
        "rho": float(rho),
        "dt": float(dt),
        "t_final": float(t_final),
        "method": method,
        "integrator": tr.info["integrator"],
        # Theorem 2: the estimates are non-decreasing (kappa_i |s| phi_i >= 0) and bounded.
        "b_hat_nondecreasing": bool(np.all(db >= 0)),
        "b_hat_bounded": bool(np.all(np.isfinite(tr.b_hat))),
        "disturbance_bound_true": list(plant.d_bound),
        # Assumption 1 along the run: max of |d| / (b0 + b1 ||x||) with the true b0, b1; <= 1.
        "disturbance_bound_ratio_max": _disturbance_ratio(cl, tr, p),
        "open_loop_x_range": [[float(x_ol[:, i].min()), float(x_ol[:, i].max())] for i in range(2)],
        "figures": list(FIGURES),
        "run_time_s": {k: round(v, 3) for k, v in stages.times.items()},
    }
    # One result: the figures and summary.json are written beside --out and swapped in whole.
    with result_folder(out, files=RESULT_FILES, what="--out") as tmp:
        stages.run("figures", f"figures 1-5 into {out}", lambda: figures(tmp))
        summary["run_time_s"] = {k: round(v, 3) for k, v in stages.times.items()}
        atomic_write(tmp / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    if verbose:
        print(format_summary(summary))
    return summary


def format_summary(summary: dict) -> str:
    """A short fixed-width table of the main numbers of a :func:`reproduce` summary."""

    def num(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    rows = [
        ("switching law", f"{summary['switch']}" + (f" (rho = {summary['rho']:g})" if summary["switch"] == "boundary" else "")),
        ("integrator", f"{summary['integrator']}, dt = {summary['dt']:g} s, t_final = {summary['t_final']:g} s"),
        (f"settle time ({describe_settle_tol(summary['settle_tol'])}, {summary.get('settle_dwell', 0):g} s dwell)",
         num(summary["settle_time"], ".4f") + " s"),
        (f"reach time (|s| < {summary['reach_tol']:g})", num(summary["reach_time"], ".4f") + " s"),
        ("b0_hat, b1_hat final", f"{summary['b0_hat_final']:.4f}, {summary['b1_hat_final']:.4f}"
                                  f"  (true bounds {summary['disturbance_bound_true'][0]:g}, "
                                  f"{summary['disturbance_bound_true'][1]:g})"),
        ("max |u|", f"{summary['u_max']:.3f}"),
        ("||x(t_final)||", f"{summary['x_norm_final']:.3e}"),
        ("max |s| after settling", num(summary["s_max_after_settle"], ".3e")),
        ("estimates non-decreasing", str(summary["b_hat_nondecreasing"])),
        ("open-loop Lyapunov exponent", num(summary["lyapunov_exponent_open_loop"], ".4f") + " 1/s"
         + ("" if summary["lyapunov_drift"] is None else f"  (drift {summary['lyapunov_drift']:.3f})")),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
