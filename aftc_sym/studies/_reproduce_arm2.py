"""The manipulator of Remark 4 as a worked example: one regulation and one tracking scenario.

Both scenarios run the built-in model ``arm2`` (:mod:`aftc_sym.models._arm2`: the
two-link planar arm under the AFTC law of Eqs. (44)-(49) with the exact
``sign`` switch) against a plant whose links are heavier than the
controller believes -- link 1 by 10 %, link 2 by 30 %, masses and inertias
alike (:data:`ARM2_PLANT_PARAMS`) -- with the disturbance torque on:

* ``regulation``: no reference (``R = 0``, the arm held straight out along
  the ``x`` axis against gravity) from rest at ``q = (-0.5, 0.8)`` rad, 6 s;
* ``tracking``: a sinusoid per joint, ``q1`` by 0.5 rad at 0.2 Hz about 0 and
  ``q2`` by 0.4 rad at 0.4 Hz about 0.8 rad, both starting at a turning point
  (phase pi/2, so ``R'(0) = 0``), from rest 0.2 rad below the reference on
  both joints, 10 s.

:func:`reproduce_arm2` writes one figure per scenario (joint angles against
their references, ``||E1||``, torques, sliding variables, estimates, the tip's
path) and ``summary.json`` with a ``regulation`` and a ``tracking`` entry,
each also holding (``sampled_data``) the same scenario run as the firmware
runs it: the controller step every 1 ms, its torque held over the sample.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..loop._closed_loop import ClosedLoop
from ..core._files import atomic_write, result_folder
from ..simulation._metrics import check_dwell, check_settle_tol, describe_settle_tol, settle_time, settle_tol_json
from ..models._models import build_model
from ..plants._reference import reference_from_json
from ..simulation._sampled import discrete_closed_loop
from ..simulation._simulate import simulate, time_grid, trajectory_row_bytes
from ..simulation._trajectory import Trajectory
from ..core._validate import ParameterError, reject_unknown

__all__ = ["ARM2_PLANT_PARAMS", "ARM2_SCENARIOS", "SETTLE_TOL", "arm2_scenario", "reproduce_arm2",
           "scenario_summary"]

#: The plant's truth in both scenarios: link 1 10 % and link 2 30 % heavier than the controller's model
#: (nominal m = 1 kg, i = m l^2 / 12), masses and inertias scaled together.
ARM2_PLANT_PARAMS = {"m1": 1.1, "m2": 1.3, "i1": 1.1 / 12, "i2": 1.3 / 12}

#: name -> reference record (None: regulation), initial state (q1, q2, q1', q2'), horizon in s.
ARM2_SCENARIOS = {
    "regulation": {"reference": None, "x0": (-0.5, 0.8, 0.0, 0.0), "t_final": 6.0},
    "tracking": {"reference": {"kind": "sine", "params": {"amplitude": [0.5, 0.4], "frequency": [0.2, 0.4],
                                                          "offset": [0.0, 0.8], "phase": [math.pi / 2] * 2}},
                 "x0": (0.3, 1.0, 0.0, 0.0), "t_final": 10.0},
}
SETTLE_TOL = 1e-3     # ||E1|| stays below this after settle_time
#: What ``reproduce_arm2`` writes into its folder.
RESULT_FILES = tuple(f"arm2_{name}.png" for name in ARM2_SCENARIOS) + ("summary.json",)
#: sample period of the sampled-data loop (the firmware's: controller step, torque held, plant RK4)
SAMPLE_PERIOD = 1e-3


def arm2_scenario(name: str, cl: ClosedLoop | None = None) -> tuple:
    """``(closed loop, x0, t_final)`` of scenario ``name``: ``cl`` (default ``arm2``) with its reference and plant.

    Examples
    --------
    >>> cl, x0, t_final = arm2_scenario("tracking")
    >>> cl.name, cl.tracking, x0, t_final, cl.plant_params["m2"]
    ('arm2_aftc_track', True, (0.3, 1.0, 0.0, 0.0), 10.0, 1.3)
    """
    if name not in ARM2_SCENARIOS:
        raise ParameterError(f"scenario must be one of {sorted(ARM2_SCENARIOS)}, got {name!r}")
    sc = ARM2_SCENARIOS[name]
    cl = build_model("arm2") if cl is None else cl
    if cl.plant.name != "arm2":
        raise ParameterError(f"the arm2 example runs the two-link manipulator; model {cl.name!r} has plant "
                             f"{cl.plant.name!r}")
    ref = None if sc["reference"] is None else reference_from_json(sc["reference"], n=cl.n)
    cl = cl.with_reference(ref).with_params(plant=ARM2_PLANT_PARAMS)
    return cl, sc["x0"], sc["t_final"]


def _tip(tr: Trajectory, p: dict, q=None):
    """Tip position ``(x, y)`` of the arm with link lengths ``l1, l2`` (forward kinematics)."""
    q = tr.x1 if q is None else q
    x = p["l1"] * np.cos(q[:, 0]) + p["l2"] * np.cos(q[:, 0] + q[:, 1])
    y = p["l1"] * np.sin(q[:, 0]) + p["l2"] * np.sin(q[:, 0] + q[:, 1])
    return x, y


def _settle(tr: Trajectory, settle_tol, dwell) -> tuple:
    """``(settle time, what it measures, tolerance, dwell)``: the example's ``||E1|| < SETTLE_TOL``, or ``settle_tol``.

    The example has always reported the joint-angle error ``||E1||`` alone;
    a tolerance given (one number on ``||E||``, two on ``||E1||`` and
    ``||E2||``) measures the whole tracking error as every other command does.
    Either way a settled run stays below for at least the dwell.
    """
    dwell = check_dwell(dwell, float(tr.t[-1] - tr.t[0]))
    if settle_tol is None:
        t = settle_time(tr.t, tr.e1_norm[:, None], SETTLE_TOL, dwell=dwell)
        return round(float(t), 12), f"||E1|| < {SETTLE_TOL:g}", SETTLE_TOL, dwell
    tol = check_settle_tol(settle_tol)
    what = describe_settle_tol(tol).replace("||x1||", "||E1||").replace("||x2||", "||E2||").replace("||x||", "||E||")
    return round(float(settle_time(tr.t, tr.e, tol, dwell=dwell)), 12), what, settle_tol_json(tol), dwell


def scenario_summary(cl: ClosedLoop, tr: Trajectory, *, reference=None, settle_tol=None, dwell=None) -> dict:
    """The numbers of one scenario: settle time, errors, torques, estimates, options, parameters."""
    e = tr.e1_norm
    t_end = float(tr.t[-1])
    last = tr.t >= t_end - 1.0 - 1e-12
    settle, measure, tol, dwell = _settle(tr, settle_tol, dwell)
    u_abs = np.abs(tr.u)
    return {
        "model": cl.name,
        "reference": reference,
        "x0": list(tr.info["x0"]),
        "settle_time": None if not math.isfinite(settle) else settle,
        "settle_tol": tol,
        "settle_dwell": dwell,
        "settle_measure": measure,
        "e_max_last_1s": float(np.max(e[last])),
        "e_final": float(e[-1]),
        "e_max": float(np.max(e)),
        "u_max": float(np.max(u_abs)),
        "u_max_per_joint": np.max(u_abs, axis=0).tolist(),
        "s_max_last_1s": float(np.max(tr.s_norm[last])),
        "b_hat_final": tr.b_hat[-1].tolist(),
        "b_hat_nondecreasing": bool(np.all(np.diff(tr.b_hat, axis=0) >= 0)),
        "regressors": list(cl.controller.regressor_labels),
        "disturbance_bound_true": list(cl.plant.d_bound),
        "t_final": float(tr.info["t_final"]),
        "dt": float(tr.info["dt"]),
        "method": tr.info["method"],
        "integrator": tr.info["integrator"],
        "switch": cl.controller.switch,
        "rho": float(cl.controller.rho),
        "gains": {lab: float(v) for lab, v in zip(cl.controller.gain_labels(), cl.controller.gain_vector())},
        "plant_params": dict(tr.info["params"]),
        "model_params": dict(tr.info["model_params"]),
    }


def _sampled_summary(cl: ClosedLoop, x0, t_final: float, settle_tol=None, dwell=None) -> dict:
    """The same scenario as the firmware runs it: controller step every 1 ms, torque held, plant RK4."""
    ts = SAMPLE_PERIOD
    if abs(round(t_final / ts) * ts - t_final) > 1e-9:
        return {"ts": ts, "note": f"horizon {t_final:g} s is not a whole number of samples"}
    tr = discrete_closed_loop(cl, x0=x0, t_final=t_final, ts=ts)
    e = tr.e1_norm
    settle = _settle(tr, settle_tol, dwell)[0]
    last = tr.t >= tr.t[-1] - 1.0 - 1e-12
    return {"ts": ts, "settle_time": None if not math.isfinite(settle) else settle,
            "e_max_last_1s": float(np.max(e[last])), "u_max": float(np.max(np.abs(tr.u))),
            "u_max_per_joint": np.max(np.abs(tr.u), axis=0).tolist(), "b_hat_final": tr.b_hat[-1].tolist()}


def _figure(cl: ClosedLoop, tr: Trajectory, summary: dict, name: str, path) -> Path:
    from matplotlib.figure import Figure

    from ._figures import _save

    p = summary["plant_params"]
    fig = Figure(figsize=(11.0, 11.0))
    axes = fig.subplots(3, 2)
    (a, b), (c, d), (e, f) = axes
    colors = ("tab:blue", "tab:orange")
    ref = tr.ref if tr.ref is not None else np.zeros((tr.t.size, 3 * cl.n))
    for i in range(cl.n):
        a.plot(tr.t, tr.x1[:, i], lw=1.3, color=colors[i], label=f"q{i + 1}")
        a.plot(tr.t, ref[:, i], lw=1.0, ls="--", color="black" if i == 0 else "dimgray",
               label=f"R{i + 1}" + (" = 0" if tr.ref is None else ""))
    a.set_ylabel("joint angle (rad)")
    a.set_title(f"(a) joint angles and references ({name})")
    settle = summary["settle_time"]
    b.semilogy(tr.t, np.maximum(tr.e1_norm, 1e-16), lw=0.8, color="black", label="||E1|| = ||q - R||")
    b.axhline(SETTLE_TOL, color="tab:red", lw=0.8, ls="--", label=f"{SETTLE_TOL:g}")
    if settle is not None:
        b.axvline(settle, color="gray", lw=0.8, ls=":", label=f"{summary['settle_measure']} from t = {settle:.3g} s")
    b.set_ylabel("rad, log scale")
    b.set_title("(b) tracking error ||E1||")
    for i in range(cl.n):
        c.plot(tr.t, tr.u[:, i], lw=0.4, color=colors[i], label=f"tau{i + 1}")
    c.set_ylabel("torque (N m)")
    c.set_title("(c) joint torques, Eq. (46); the band: the switching term")
    for i in range(cl.n):
        d.semilogy(tr.t, np.maximum(np.abs(tr.s[:, i]), 1e-16), lw=0.5, color=colors[i], label=f"|S{i + 1}|")
    d.set_ylabel("rad/s, log scale")
    d.set_ylim(bottom=1e-9)
    d.set_title("(d) sliding variables S = E2 + Z, Eq. (44)")
    labels = summary["regressors"]
    for i in range(tr.b_hat.shape[1]):
        e.plot(tr.t, tr.b_hat[:, i], lw=1.3, label=f"b{i}_hat (regressor {labels[i]})")
    e.set_ylabel("estimate")
    e.set_xlabel("t (s)")
    e.set_title("(e) adaptive estimates, Eqs. (47)-(49)")
    xt, yt = _tip(tr, p)
    xr, yr = _tip(tr, p, ref[:, : cl.n])
    f.plot(xr, yr, lw=1.0, ls="--", color="black", label="reference")
    f.plot(xt, yt, lw=1.0, color="tab:green", label="tip")
    f.plot([0, p["l1"] * math.cos(tr.x1[0, 0]), xt[0]], [0, p["l1"] * math.sin(tr.x1[0, 0]), yt[0]], "o-",
           color="gray", lw=1.5, ms=4, label="arm at t = 0")
    f.plot(xt[-1], yt[-1], "s", color="tab:green", ms=5, label=f"tip at t = {tr.t[-1]:g} s")
    f.set_aspect("equal", adjustable="datalim")
    f.set_xlabel("x (m)")
    f.set_ylabel("y (m)")
    f.set_title("(f) tip path (gravity along -y)")
    for ax in (a, b, c, d, e):
        ax.set_xlim(tr.t[0], tr.t[-1])
        if ax is not e:
            ax.set_xlabel("t (s)")
    for ax in axes.ravel():
        ax.grid(True, lw=0.3)
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    pm = summary["model_params"]
    fig.suptitle(f"Two-link manipulator under the AFTC law of Remark 4, {name}: plant m1 = {p['m1']:g}, "
                 f"m2 = {p['m2']:g} kg, controller's model {pm['m1']:g}, {pm['m2']:g} kg; "
                 f"RK4 dt = {summary['dt']:g} s", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def reproduce_arm2(out_dir="out/arm2", *, dt: float = 1e-4, method: str = "rk4", t_final=None,
                   verbose: bool = True, cl: ClosedLoop | None = None, settle_tol=None, dwell=None,
                   **options) -> dict:
    """Run both scenarios; write ``arm2_regulation.png``, ``arm2_tracking.png`` and ``summary.json``.

    Parameters
    ----------
    out_dir : path-like
        Output folder (created).
    dt : float
        RK4 step (or CVODES output spacing) in s.
    method : {"rk4", "cvodes"}
        CVODES needs the boundary layer (``cl`` built with ``switch="boundary"``).
    t_final : float, optional
        One horizon for both scenarios (default: 6 s and 10 s).
    verbose : bool
        One line per scenario on stderr and a table on stdout.
    cl : ClosedLoop, optional
        The manipulator's closed loop with other controller options
        (default: the built-in ``arm2``).
    settle_tol : float or (float, float), optional
        Measure the settle time on the tracking error ``||E||`` (one number)
        or on ``||E1||`` and ``||E2||`` (two); default the example's own
        ``||E1|| < 1e-3``.
    dwell : float, optional
        Minimum time below it of a settled run (default
        :func:`~aftc_sym.default_dwell` of the horizon).

    Returns
    -------
    dict
        The content of ``summary.json``.

    Examples
    --------
    >>> import tempfile
    >>> s = reproduce_arm2(tempfile.mkdtemp(), dt=1e-3, t_final=1.0, verbose=False)
    >>> sorted(s["scenarios"]), s["regulation"]["t_final"], len(s["tracking"]["b_hat_final"])
    (['regulation', 'tracking'], 1.0, 3)
    """
    reject_unknown("reproduce_arm2", options, ())
    for name in ARM2_SCENARIOS:                  # every horizon checked before the first run
        cl_s, _, horizon = arm2_scenario(name, cl)
        time_grid(horizon if t_final is None else t_final, dt, row_bytes=trajectory_row_bytes(cl_s))
    out = Path(out_dir)
    summary = {"example": "arm2", "scenarios": list(ARM2_SCENARIOS),
               "plant_mismatch": "plant links 10 % (link 1) and 30 % (link 2) heavier than the controller's "
                                 "model, masses and inertias alike", "figures": []}
    runs = []
    for name in ARM2_SCENARIOS:
        cl_s, x0, horizon = arm2_scenario(name, cl)
        horizon = horizon if t_final is None else float(t_final)
        t0 = time.perf_counter()
        if verbose:
            print(f"[{name}] {cl_s.describe()}, {method} dt = {dt:g} s over {horizon:g} s ...", end="",
                  file=sys.stderr, flush=True)
        try:
            tr = simulate(cl_s, x0=x0, t_final=horizon, dt=dt, method=method)
        except BaseException:
            if verbose:
                print(" failed", file=sys.stderr, flush=True)
            raise
        if verbose:
            print(f" {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        s = scenario_summary(cl_s, tr, reference=ARM2_SCENARIOS[name]["reference"], settle_tol=settle_tol,
                             dwell=dwell)
        s["sampled_data"] = _sampled_summary(cl_s, x0, horizon, settle_tol, dwell)
        fig = f"arm2_{name}.png"
        runs.append((cl_s, tr, s, name, fig))
        summary["figures"].append(fig)
        summary[name] = s
    # One result: the figures and summary.json are written beside out_dir and swapped in whole.
    with result_folder(out, files=RESULT_FILES, what="--out") as tmp:
        for cl_s, tr, s, name, fig in runs:
            _figure(cl_s, tr, s, name, tmp / fig)
        atomic_write(tmp / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    if verbose:
        print(format_arm2_summary(summary))
    return summary


def format_arm2_summary(summary: dict) -> str:
    """A fixed-width table of both scenarios of a :func:`reproduce_arm2` summary."""
    rows = [("", "regulation", "tracking")]

    def both(fn):
        return tuple(fn(summary[k]) for k in ("regulation", "tracking"))

    rows += [
        (f"settle time ({summary['regulation'].get('settle_measure', 'n/a')})",
         *both(lambda s: "n/a" if s["settle_time"] is None else f"{s['settle_time']:.3f} s")),
        ("max ||E1|| over the last 1 s", *both(lambda s: f"{s['e_max_last_1s']:.2e} rad")),
        ("max |tau| (joint 1, joint 2)", *both(lambda s: ", ".join(f"{v:.1f}" for v in s["u_max_per_joint"])
                                               + " N m")),
        ("1 kHz sampled loop: settle time", *both(lambda s: "n/a" if s["sampled_data"].get("settle_time") is None
                                                   else f"{s['sampled_data']['settle_time']:.3f} s")),
        ("1 kHz sampled loop: max ||E1|| last 1 s", *both(lambda s: f"{s['sampled_data']['e_max_last_1s']:.2e} rad"
                                                           if "e_max_last_1s" in s["sampled_data"] else "n/a")),
        ("1 kHz sampled loop: max |tau|", *both(lambda s: ", ".join(f"{v:.1f}" for v in
                                                                    s["sampled_data"]["u_max_per_joint"]) + " N m"
                                                if "u_max_per_joint" in s["sampled_data"] else "n/a")),
        ("b_hat final", *both(lambda s: ", ".join(f"{v:.3f}" for v in s["b_hat_final"]))),
        ("horizon, step", *both(lambda s: f"{s['t_final']:g} s, {s['dt']:g} s")),
    ]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"{r[0]:<{w0}}  {r[1]:<{w1}}  {r[2]}" for r in rows)
