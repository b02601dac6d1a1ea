"""Every controller on the same scenario, measured side by side: what ``aftc compare`` writes.

One model (plant, its truth ``p_plant`` and the controllers' belief
``p_model``), one initial state, one integrator and step: each controller of
:data:`~aftc_sym.CONTROLLERS` is built for the plant with the model
controller's reaching gain, switch and limits (:func:`make_controller`), run,
and measured with :func:`~aftc_sym.trajectory_metrics`. Two extra entries
address the paper's claims directly:

* ``settle_times``: the time after which ``||x||`` stays below each of
  1e-1 ... 1e-6 (finite-time convergence: the times bunch up; an exponential
  one adds ``ln(10)/rate`` per decade);
* ``singularity``: every controller started on the line ``x1 = 0, x2 != 0``
  (default ``(0, 1)``), where the TSM and FTSM equivalent terms
  ``|x1|^(q/p-1) x2`` are infinite (Remark 1): the control at ``t = 0``, and
  whether the run became non-finite (it is then stopped at that sample).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from ..controllers._baselines import CONTROLLERS, default_controllers
from ..loop._closed_loop import ClosedLoop
from ..core._errors import ModelTypeError, ParameterError
from ..core._files import atomic_write, check_result_folder, result_folder
from ..simulation._metrics import (REACH_TOL, SETTLE_TOL, SINGULAR_U, _json_number, check_dwell, describe_settle_tol,
                                  resolve_settle_tol, settle_time, settle_tol_json, settle_verdicts,
                                  trajectory_metrics)
from ..models._models import replace_controller
from ..simulation._simulate import METHODS, simulate
from ..core._validate import as_vector, check_finite_scalar

__all__ = ["compare", "format_comparison", "DECADES", "FILES"]

#: The tolerances of ``settle_times``.
DECADES = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
#: What :func:`compare` writes into its folder.
FILES = ("comparison.json", "comparison.md", "comparison_states.png", "comparison_control.png",
         "comparison_sliding.png")

_COLORS = {"aftc": "#1f77b4", "aftc_fixed": "#17becf", "smc": "#ff7f0e", "tsm": "#d62728", "ftsm": "#9467bd",
           "ntsm": "#2ca02c", "lqr": "#7f7f7f"}
# LQR has the linear sliding mode's poles (-2, -15): its states lie on SMC's, so it is drawn dashed
_STYLES = {"lqr": "--"}
#: window of the upper envelope on the log panels (s): the sign law's chattering would hide the curves
_ENVELOPE_S = 0.01


def _envelope(t, y, window: float):
    """``(t_k, max of y over window k)``: the upper envelope of a chattering signal on a log scale."""
    dt = (t[-1] - t[0]) / max(t.size - 1, 1)
    w = max(1, int(round(window / dt))) if dt > 0 else 1
    m = (y.size // w) * w
    if m == 0:
        return t, y
    env = y[:m].reshape(-1, w).max(axis=1)
    return t[:m].reshape(-1, w)[:, 0], env


def _num(v):
    """JSON value of a number: None for NaN, "inf"/"-inf" for infinities."""
    return _json_number(float(v))


def _vec(v):
    return [_num(e) for e in np.ravel(v)]


def _stopped(tr):
    """``(trajectory up to the first non-finite sample, its time)``; the time is None for a finite run."""
    table = np.column_stack([tr.x, tr.u] + list(tr.xc.values()))
    bad = ~np.all(np.isfinite(table), axis=1)
    if not bad.any():
        return tr, None
    k = int(np.argmax(bad))
    keep = slice(0, max(k, 1))
    cut = type(tr)(t=tr.t[keep], x=tr.x[keep], u=tr.u[keep], s=tr.s[keep], xc={b: v[keep] for b, v in tr.xc.items()},
                   info=dict(tr.info, stopped_at=float(tr.t[k])), ref=None if tr.ref is None else tr.ref[keep])
    return cut, float(tr.t[k])


def _singular_start(n: int, x0_line) -> np.ndarray:
    x = np.asarray(x0_line, dtype=float)
    if x.shape == (2,):
        x = np.concatenate([np.full(n, x[0]), np.full(n, x[1])])
    x = as_vector("singular_x0", x, 2 * n)
    if not np.all(x[:n] == 0) or np.all(x[n:] == 0):
        raise ParameterError(f"singular_x0 must lie on the line x1 = 0, x2 != 0, got {x.tolist()}")
    return x


def _u_at_t0(cl: ClosedLoop, x0) -> np.ndarray:
    xa0 = cl.initial_state(x0)
    u, _ = cl.output_function()(0.0, xa0, cl.p_plant, cl.p_model)
    return np.asarray(u, dtype=float).ravel()


def compare(base: ClosedLoop, *, controllers=None, gains=None, x0=None, t_final: float = 10.0, dt: float = 1e-4,
            method: str = "rk4", singular_x0=(0.0, 1.0), singular_u: float = SINGULAR_U, out_dir=None,
            verbose: bool = True, settle_tol=None, dwell=None) -> dict:
    """Run every controller on the scenario of ``base`` and measure it; write the results to ``out_dir``.

    Parameters
    ----------
    base : ClosedLoop
        The model: its plant, ``p_plant``/``p_model`` and controller options
        (eta, switch, rho, limits, and the AFTC gains) that every controller starts from.
    controllers : sequence of str, optional
        Names of :data:`~aftc_sym.CONTROLLERS` (default: all seven, in that
        order; ``aftc_fixed`` left out, with a note, on a plant without
        ``d_bound`` unless ``gains`` give its ``bounds``).
    gains : dict, optional
        ``{controller name: {option: value}}`` on top of each controller's defaults.
    x0 : sequence of float, optional
        Initial plant state (default: the plant's, ``(-2, 1)`` for hps).
    t_final, dt, method
        Horizon, RK4 step (or CVODES output spacing) and integrator (``"rk4"``
        with the exact sign law, ``"cvodes"`` with a continuous law).
    singular_x0 : sequence of float
        The start on the line ``x1 = 0, x2 != 0`` of the singularity entry
        (two numbers, repeated per axis for n > 1, or ``2n``).
    singular_u : float
        ``|u|`` above this counts as singular (default 1e6).
    settle_tol : float or (float, float), optional
        The settle tolerance on ``||x||`` (the tracking error for a
        reference) or on ``||x1||`` and ``||x2||`` (default: the plant's,
        else :data:`~aftc_sym.SETTLE_TOL`).
    dwell : float, optional
        Minimum time below it of a settled run (default:
        :func:`~aftc_sym.default_dwell` of ``t_final``).
    out_dir : path, optional
        Folder for :data:`FILES`; nothing is written without it.

    Returns
    -------
    dict
        The content of ``comparison.json``.
    """
    if not isinstance(base, ClosedLoop):
        raise ModelTypeError(f"base must be a ClosedLoop, got {type(base).__name__}")
    notes = []
    if controllers is None:
        names, notes = default_controllers(base.controller, base.plant, gains)
        if verbose:
            for note in notes:
                print(f"note: {note}", file=sys.stderr)
    else:
        names = list(controllers)
    if not names:
        raise ParameterError("controllers must name at least one controller")
    for name in names:
        if name not in CONTROLLERS:
            raise ParameterError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    if len(set(names)) != len(names):
        raise ParameterError(f"controllers must not repeat a name, got {names}")
    gains = dict(gains or {})
    for name in gains:
        if name not in names:
            raise ParameterError(f"gains for {name!r}, which is not among the controllers {names}")
    if method not in METHODS:
        raise ParameterError(f"method must be one of {METHODS}, got {method!r}")
    t_final = check_finite_scalar("t_final", t_final, low=0)
    dt = check_finite_scalar("dt", dt, low=0)
    singular_u = check_finite_scalar("singular_u", singular_u, low=0)
    tol = resolve_settle_tol(settle_tol, base.plant)
    dwell = check_dwell(dwell, t_final)
    xs = _singular_start(base.n, singular_x0)
    x0 = base.initial_state(x0)[base.layout.slice("x")]
    # build every controller first: a bad gain is an error before any run (and before the folder is made)
    loops = {}
    for name in names:
        # the controller's own options go in as it is built (aftc_fixed needs its bounds to be built at all)
        loops[name] = replace_controller(base, name, options=gains.get(name))
    if out_dir is not None:
        out_dir = Path(out_dir)
        check_result_folder(out_dir, files=FILES, what="--out")     # before the runs, not after them

    results, singularity, runs = {}, {"x0": xs.tolist()}, {}
    for name, cl in loops.items():
        t0 = time.perf_counter()
        tr = simulate(cl, x0=x0, t_final=t_final, dt=dt, method=method)
        m = trajectory_metrics(tr, singular_u=singular_u, settle_tol=tol, dwell=dwell)
        verdict = settle_verdicts(tr.t, tr.e, tol, dwell=dwell)
        m["settle_late"] = bool(verdict["late"])
        m["settle_marginal"] = bool(verdict["marginal"])
        norm = np.linalg.norm(tr.e, axis=1)[None, :, None]
        m["settle_times"] = {f"{d:g}": _num(settle_time(tr.t, norm[0], d, dwell=dwell)) for d in DECADES}
        shown, stop = _stopped(tr)
        m["stopped_at"] = stop
        m["x_norm_final"] = _num(np.linalg.norm(tr.e[-1]))
        m["name"] = cl.name
        m["description"] = cl.controller.describe()
        m["options"] = cl.controller.options()
        results[name] = m
        runs[name] = shown

        # the singularity entry: the control at t = 0 on x1 = 0, then the run from there
        u0 = _u_at_t0(cl, xs)
        trs = simulate(cl, x0=xs, t_final=t_final, dt=dt, method=method)
        ms = trajectory_metrics(trs, singular_u=singular_u, settle_tol=tol, dwell=dwell)
        _, stop_s = _stopped(trs)
        finite0 = bool(np.all(np.isfinite(u0)))
        singularity[name] = {
            "u_at_t0": _vec(u0) if u0.size > 1 else _num(u0[0]),
            "singular": bool(not finite0 or np.any(np.abs(u0) > singular_u) or ms["singular"]),
            "finite_at_t0": finite0,
            "nonfinite_at": ms["nonfinite_at"],
            "stopped_at": stop_s,
            "settle_time": ms["settle_time"],
        }
        if verbose:
            s = m["settle_time"]
            print(f"  {name:<11} {cl.controller.describe()[:70]:<70} settle "
                  + (f"{s:.4f} s" if isinstance(s, float) else "never") + f"; u(0) on x1 = 0: "
                  + _fmt_u(singularity[name]["u_at_t0"]) + f"  ({time.perf_counter() - t0:.1f} s)",
                  file=sys.stderr, flush=True)

    from ..core._version import __version__

    settings = {
        "model": base.spec.model if base.spec is not None else base.name,
        "plant": base.plant.name,
        "x0": np.asarray(x0).tolist(),
        "t_final": t_final, "dt": dt, "method": method,
        "switch": base.controller.switch,
        "rho": base.controller.rho,
        "controllers": names,
        "notes": notes,
        "gains": gains,
        "p_plant": dict(zip(base.param_names, base.p_plant.tolist())),
        "p_model": dict(zip(base.param_names, base.p_model.tolist())),
        "fixed_bounds": results["aftc_fixed"]["options"]["bounds"] if "aftc_fixed" in results else None,
        "settle_tol": settle_tol_json(tol), "settle_dwell": dwell, "reach_tol": REACH_TOL, "singular_u": singular_u,
        "aftc_version": __version__,
    }
    data = {"controllers": results, "singularity": singularity, "settings": settings}
    if out_dir is not None:
        with result_folder(out_dir, files=FILES, what="--out") as tmp:      # one result: swapped in whole
            atomic_write(tmp / "comparison.json", (json.dumps(data, indent=2) + "\n").encode())
            atomic_write(tmp / "comparison.md", (format_comparison(data) + "\n").encode())
            _figures(runs, base, settings, tmp)
    return data


def _fmt_u(v) -> str:
    if isinstance(v, list):
        return "(" + ", ".join(_fmt_u(e) for e in v) + ")"
    if v is None:
        return "nan"
    if isinstance(v, str):
        return v
    return f"{v:.4g}"


def _cell(v, fmt=".4g", none="--") -> str:
    if v is None:
        return none
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, str):
        return v
    if isinstance(v, list):
        return ", ".join(_cell(e, fmt, none) for e in v)
    return format(v, fmt)


def format_comparison(data: dict) -> str:
    """``comparison.md``: the metrics, the settle times per decade and the singularity entry as tables."""
    st = data["settings"]
    lines = [f"# Controller comparison: {st['plant']}, x0 = {st['x0']}, {st['method']} dt = {st['dt']:g} s, "
             f"t_final = {st['t_final']:g} s, switch = {st['switch']}", ""]
    lines += ["| controller | settle time (s) | reach time (s) | IAE | ISE | energy | max \\|u\\| | chatter (1/s) | "
              "final estimates | singular | ||x(T)|| |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in data["controllers"].items():
        lines.append("| " + " | ".join([
            f"`{name}`", _cell(m["settle_time"], ".4f", "never"), _cell(m["reach_time"], ".4f", "never"),
            _cell(m["iae"]), _cell(m["ise"]), _cell(m["energy"]), _cell(m["u_max"]), _cell(m["chatter"]),
            _cell(m["b_hat_final"]), _cell(m["singular"]), _cell(m["x_norm_final"], ".2e")]) + " |")
    dwell = st.get("settle_dwell")
    lines += ["", f"Settle time: {describe_settle_tol(st['settle_tol'])} from then to the end, for at least "
              f"{dwell:g} s (late: below at the end for less; marginal: the verdict changes with half or twice "
              f"the tolerance): " + ", ".join(f"`{name}` " + ("late" if m.get("settle_late") else "settled"
                                                              if m["settle_time"] is not None else "not settled")
                                             + (" (marginal)" if m.get("settle_marginal") else "")
                                             for name, m in data["controllers"].items()) + "."]
    lines += ["", f"Settle time (s) to each tolerance: the first time after which ||x|| stays below it, for at least "
              f"{dwell:g} s.", "",
              "| controller | " + " | ".join(f"{t:g}" for t in DECADES) + " |",
              "|---|" + "---|" * len(DECADES)]
    for name, m in data["controllers"].items():
        lines.append(f"| `{name}` | " + " | ".join(_cell(m["settle_times"][f"{t:g}"], ".4f", "never")
                                                for t in DECADES) + " |")
    sg = data["singularity"]
    lines += ["", f"Started on the line x1 = 0: x0 = {sg['x0']}.", "",
              "| controller | u at t = 0 | singular | first non-finite u (s) | settle time (s) |",
              "|---|---|---|---|---|"]
    for name in data["controllers"]:
        e = sg[name]
        lines.append(f"| `{name}` | {_fmt_u(e['u_at_t0'])} | {_cell(e['singular'])} | "
                     f"{_cell(e['nonfinite_at'], '.4g', 'none')} | {_cell(e['settle_time'], '.4f', 'never')} |")
    lines += ["", "Options of every controller: `comparison.json`, `controllers.<name>.options`."]
    return "\n".join(lines)


def _figures(runs: dict, base: ClosedLoop, settings: dict, out_dir: Path) -> None:
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from ..core._text import fit_title
    from ._figures import _save

    units = base.plant.units
    lab = base.plant.state_labels()
    n = base.n
    width = 9.0 if n == 1 else max(9.0, 3.6 * n)
    title = (f"{base.plant.name}: every controller from x0 = {settings['x0']}, {settings['method']} "
             f"dt = {settings['dt']:g} s, {settings['switch']}")
    nominal = dict(zip(base.param_names, base.plant.p_nominal.tolist()))
    for what, key in (("plant", "p_plant"), ("controllers' model", "p_model")):
        changed = {k: v for k, v in settings[key].items() if v != nominal[k]}
        if changed:
            title += f"\n{what}: " + ", ".join(f"{k} = {v:g}" for k, v in changed.items()) + " (nominal: " + \
                ", ".join(f"{nominal[k]:g}" for k in changed) + ")"
    # one key for the whole figure, below the panels: a legend inside would cover the data
    key = [Line2D([], [], lw=1.6, color=_COLORS.get(name), ls=_STYLES.get(name, "-"), label=name) for name in runs]

    def finish(fig, axes, path):
        fig.legend(handles=key, loc="outside lower center", ncol=min(len(key), 7), fontsize=8)
        fig.suptitle(fit_title(title, width, fontsize=10), fontsize=10)
        for ax in axes:
            ax.grid(alpha=0.3)
        _save(fig, path)

    def each(ax, fn, envelope=False):
        for name, tr in runs.items():
            y = fn(tr)
            for i in range(y.shape[1]):
                t, yi = _envelope(tr.t, y[:, i], _ENVELOPE_S) if envelope else (tr.t, y[:, i])
                ax.plot(t, yi, lw=1.2, color=_COLORS.get(name), ls=_STYLES.get(name, "-"))

    def sfx(i):
        return "" if n == 1 else f"_{i}"

    # states: x1, x2 of every axis, and ||x|| on a log scale (finite time against exponential)
    fig = Figure(figsize=(width, 9), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=(2, 1))
    ax_s = top.subplots(2, n, sharex=True, squeeze=False)
    for i in range(n):
        each(ax_s[0, i], lambda tr, i=i: tr.x1[:, i:i + 1])
        ax_s[0, i].set_ylabel(lab[0].replace("x1", f"x1{sfx(i)}", 1))
        each(ax_s[1, i], lambda tr, i=i: tr.x2[:, i:i + 1])
        ax_s[1, i].set_ylabel(lab[1].replace("x2", f"x2{sfx(i)}", 1))
    ax_n = bottom.subplots(1, 1)
    each(ax_n, lambda tr: np.maximum(np.linalg.norm(tr.e, axis=1), 1e-300)[:, None], envelope=True)
    ax_n.set_yscale("log")
    ax_n.set_ylim(1e-8, None)
    if not isinstance(settings["settle_tol"], list):         # one tolerance, on ||x||
        ax_n.axhline(settings["settle_tol"], color="k", lw=0.6, ls=":")
    ax_n.set_ylabel(f"||x||, max over {_ENVELOPE_S * 1e3:g} ms (log)")
    ax_n.set_xlabel("t (s)")
    finish(fig, [*ax_s.ravel(), ax_n], out_dir / "comparison_states.png")

    # control: the whole run, the first second where the controllers differ most, and the last 20 ms where the
    # switching term shows (the chattering band of each law); one column per axis
    # (the colour is the controller's, so each axis gets its own panels; the windows their own time ranges)
    fig = Figure(figsize=(width, 9), layout="constrained")
    axes = fig.subplots(3, n, squeeze=False)
    ulab = f"u ({units[2]})" if units[2] else "u"
    t_end = settings["t_final"]
    windows = ((0.0, min(1.0, t_end), "first second"), (max(0.0, t_end - 0.02), t_end, "last 20 ms"))
    for i in range(n):
        each(axes[0, i], lambda tr, i=i: tr.u[:, i:i + 1])
        axes[0, i].set_ylabel(ulab.replace("u", f"u{sfx(i)}", 1))
        for ax, (lo, hi, what) in zip(axes[1:, i], windows):
            for name, tr in runs.items():
                k = (tr.t >= lo) & (tr.t <= hi)
                if k.any():
                    ax.plot(tr.t[k], tr.u[k, i], lw=1.0, color=_COLORS.get(name), ls=_STYLES.get(name, "-"),
                            drawstyle="steps-post" if what == "last 20 ms" else "default")
            ax.set_ylabel(f"{ulab.replace('u', f'u{sfx(i)}', 1)}, {what}")
        axes[2, i].set_xlabel("t (s)")
    finish(fig, axes.ravel(), out_dir / "comparison_control.png")

    # sliding variables (each controller's own s: their definitions differ), and the adaptive estimates beside
    # the fixed bounds of aftc_fixed
    adaptive = {name: tr for name, tr in runs.items() if tr.b_hat.shape[1]}
    fig = Figure(figsize=(width, 8 if adaptive else 5), layout="constrained")
    axes = fig.subplots(2 if adaptive else 1, 1, sharex=True, squeeze=False)[:, 0]
    ax = axes[0]
    each(ax, lambda tr: np.maximum(np.linalg.norm(tr.s, axis=1), 1e-300)[:, None], envelope=True)
    ax.set_yscale("log")
    ax.set_ylim(1e-8, None)
    ax.axhline(REACH_TOL, color="k", lw=0.6, ls=":")
    ax.set_ylabel(f"||s||, max over {_ENVELOPE_S * 1e3:g} ms\n(each controller's own s, log)")
    if adaptive:
        ax = axes[1]
        styles = ("-", "--", ":", "-.")
        for name, tr in adaptive.items():
            for i in range(tr.b_hat.shape[1]):
                ax.plot(tr.t, tr.b_hat[:, i], lw=1.3, color=_COLORS.get(name), ls=styles[i % 4],
                        label=f"{name}: b{i}_hat")
        fixed = runs.get("aftc_fixed")
        if fixed is not None:
            for i, b in enumerate(settings["fixed_bounds"] or []):
                ax.axhline(b, color=_COLORS["aftc_fixed"], lw=1.0, ls=styles[i % 4], label=f"aftc_fixed: bound {i}")
        true = base.plant.d_bound
        ax.set_ylabel("estimates (adaptive) and fixed bounds")
        # beside the panel, not on it
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        if true:
            ax.set_title(f"the plant's declared bound: {', '.join(f'{b:g}' for b in true)} (nominal parameters)",
                         fontsize=8)
    axes[-1].set_xlabel("t (s)")
    finish(fig, axes, out_dir / "comparison_sliding.png")
