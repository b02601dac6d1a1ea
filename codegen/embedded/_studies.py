"""Two studies of the controller as firmware runs it: the sample period, and a day of operation.

Both run the generated firmware controller in the compiled sampled-data loop
(:class:`~codegen.embedded._sampled.SampledLoop`) and write a JSON file, a
Markdown table and a figure.

* :func:`sampling_study`: settle time, the residual ``||x||`` band, chattering
  and the final estimates against the sample period ``Ts``, without and with
  measurement noise and a one-sample delay.
* :func:`drift_study`: the estimates over many hours with noise. With noise
  or sampling ``|s|`` never reaches 0 and the adaptive laws of Eqs. (30)-(31)
  integrate for ever; the study runs the paper's law beside the remedies
  (dead zone, leakage, both) and records every estimate and the largest
  ``||x||`` once per ``record`` seconds.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from aftc_sym import ClosedLoop, ParameterError
from aftc_sym.core._files import atomic_write, result_folder
from aftc_sym.core._validate import as_vector, check_nonnegative
from aftc_sym.simulation._metrics import describe_settle_tol, settle_tol_json
from aftc_sym.simulation._simulate import step_count

from .._batch_result import settle_options
from ._sampled import SampledLoop

__all__ = ["sampling_study", "drift_study", "study_noise", "DEFAULT_TS", "REALISTIC_NOISE"]

#: What ``sampling_study`` and ``drift_study`` write into their folders.
SAMPLING_FILES = ("sampling.json", "sampling.md", "sampling.png")
DRIFT_FILES = ("drift.json", "drift.md", "drift.png")

#: Sample periods of the sampling study, s.
DEFAULT_TS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
#: Measurement noise of the studies (standard deviations of each x1 and each x2; for the paper's example
#: rad and rad/s): an encoder of about 1e-4 rad resolution and a rate differentiated from it.
REALISTIC_NOISE = (1e-4, 1e-3)


def study_noise(cl: ClosedLoop, noise=None) -> np.ndarray:
    """The measurement noise per plant state: ``noise`` (one number for every state, or one per state), or
    by default :data:`REALISTIC_NOISE` per block (the x1 value on every x1 entry, the x2 value on every x2).

    Examples
    --------
    >>> from aftc_sym import load_model
    >>> study_noise(load_model("arm2")).tolist()
    [0.0001, 0.0001, 0.001, 0.001]
    >>> study_noise(load_model("arm2"), 2e-3).tolist()
    [0.002, 0.002, 0.002, 0.002]
    """
    lay = cl.layout
    if noise is None:
        return np.concatenate([np.full(lay.size_of("x1"), REALISTIC_NOISE[0]),
                               np.full(lay.size_of("x2"), REALISTIC_NOISE[1])])
    std = as_vector("noise", noise, cl.nx)
    check_nonnegative("noise", std)
    return std


def _study_x0(cl: ClosedLoop, x0) -> np.ndarray:
    return cl.initial_state(x0)[cl.layout.slice("x")][None, :]


def _fmt(v, spec=".3g"):
    return "diverged" if v is None else ("not settled" if isinstance(v, float) and not np.isfinite(v) else
                                         format(v, spec))


def sampling_study(cl: ClosedLoop, out_dir, *, ts_values=DEFAULT_TS, noise=None, t_final: float = 10.0,
                   x0=None, seed: int = 0, threads=None, verbose: bool = True, settle_tol=None,
                   dwell=None) -> dict:
    """Run the loop at every ``Ts`` without noise, with noise, and with noise and a one-sample delay.

    Writes ``sampling.json``, ``sampling.md`` and ``sampling.png`` into ``out_dir``. ``noise`` is one
    standard deviation for every plant state or one per state (default :func:`study_noise`).
    ``settle_tol`` (one number on ``||x||``, two on ``||x1||`` and ``||x2||``; default the plant's,
    else 1e-3) and ``dwell`` (default :func:`aftc_sym.default_dwell` of ``t_final``) define the settle
    time. Every argument is checked before the first run.
    """
    out = Path(out_dir)
    ts_values = [float(v) for v in ts_values]
    if not ts_values or any(not v > 0 for v in ts_values):
        raise ParameterError(f"ts values must be > 0, got {ts_values}")
    for ts in ts_values:          # every period must divide the horizon: checked before any run
        step_count(t_final, ts, dt_name="ts")
    noise = study_noise(cl, noise).tolist()
    x0 = _study_x0(cl, x0)
    loop = SampledLoop(cl)
    tol, dwell = settle_options(cl, settle_tol, dwell, t_final)
    variants = [("no noise", None, False), ("noise", noise, False), ("noise, delay", noise, True)]
    rows = []
    t_wall = time.perf_counter()
    for ts in ts_values:
        for label, nz, delay in variants:
            res = loop.run(x0, t_final=t_final, ts=ts, noise=nz, seed=seed, delay=delay, threads=threads,
                           progress=False, settle_tol=tol, dwell=dwell)
            finite = bool(res.finite[0])
            rows.append({"ts": ts, "variant": label, "noise": nz, "delay": delay, "finite": finite,
                         "settle_time": float(res.settle_time[0]) if finite else None,
                         "late": bool(res.late[0]), "marginal": bool(res.marginal[0]),
                         "band": float(res.metrics["band"][0]) if finite else None,
                         "chatter": float(res.metrics["chatter"][0]) if finite else None,
                         "b_hat_final": res.b_hat_final[0].tolist() if finite else None,
                         "refused": int(res.metrics["refused"][0])})
            if verbose:
                r = rows[-1]
                print(f"  Ts = {ts:g} s, {label}: settle {_fmt(r['settle_time'], '.3f')} s, band {_fmt(r['band'])}",
                      flush=True)
    data = {"model": cl.name, "controller": cl.controller.describe(), "t_final": t_final, "x0": x0[0].tolist(),
            "noise": list(noise), "seed": seed, "settle_tol": settle_tol_json(tol), "settle_dwell": dwell,
            "band_window_s": 1.0, "rows": rows,
            "loop": loop.describe(), "wall_s": round(time.perf_counter() - t_wall, 2)}
    with result_folder(out, files=SAMPLING_FILES, what="--out") as tmp:     # one result: swapped in whole
        atomic_write(tmp / "sampling.json", (json.dumps(data, indent=2) + "\n").encode())
        atomic_write(tmp / "sampling.md", sampling_table(data).encode())
        atomic_write(tmp / "sampling.png", _sampling_figure(data))
    return data


def sampling_table(data: dict) -> str:
    nb = max((len(r["b_hat_final"]) for r in data["rows"] if r["b_hat_final"]), default=0)
    head = ["Ts (s)", "measurement", "settle time (s)", "max \\|\\|x\\|\\| over the last 1 s",
            "chattering (sum \\|du\\| / T)"] + [f"b{i}_hat({data['t_final']:g})" for i in range(nb)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in data["rows"]:
        b = r["b_hat_final"] or [None] * nb
        settle = "late" if r.get("late") else _fmt(r["settle_time"], ".3f")     # below at the end, too briefly
        lines.append("| " + " | ".join([f"{r['ts']:g}", r["variant"], settle, _fmt(r["band"]),
                                          _fmt(r["chatter"])] + [_fmt(v, ".4f") for v in b]) + " |")
    return "\n".join(lines) + "\n"


def _noise_text(noise) -> str:
    """The noise of a study in few words: one value, one per block (x1, x2) or every value."""
    v = list(noise)
    n = len(v) // 2
    if len(set(v)) == 1:
        return f"{v[0]:g} on every state"
    if n > 1 and len(set(v[:n])) == 1 and len(set(v[n:])) == 1:
        return f"{v[0]:g} on every x1, {v[n]:g} on every x2"
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


def _sampling_figure(data: dict) -> bytes:
    import io

    from matplotlib.figure import Figure

    from aftc_sym.core._text import fit_title

    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    for label in ("no noise", "noise", "noise, delay"):
        rs = [r for r in data["rows"] if r["variant"] == label and r["finite"]]
        ts = [r["ts"] for r in rs]
        axes[0, 0].loglog(ts, [r["band"] for r in rs], "o-", label=label)
        axes[0, 1].semilogx(ts, [r["settle_time"] if np.isfinite(r["settle_time"]) else np.nan for r in rs], "o-",
                            label=label)
        axes[1, 0].loglog(ts, [r["chatter"] for r in rs], "o-", label=label)
        axes[1, 1].semilogx(ts, [r["b_hat_final"][0] for r in rs], "o-", label=label)
    axes[0, 0].axhline(1e-3, color="k", lw=0.6, ls=":")
    axes[0, 0].set_ylabel("max ||x|| over the last 1 s")
    axes[0, 1].set_ylabel(f"settle time ({describe_settle_tol(data['settle_tol'])} to {data['t_final']:g} s), s")
    axes[1, 0].set_ylabel("chattering: sum |u_k - u_(k-1)| / T")
    axes[1, 1].set_ylabel(f"b0_hat at {data['t_final']:g} s")
    if not any(r["finite"] and np.isfinite(r["settle_time"]) for r in data["rows"]):
        axes[0, 1].text(0.5, 0.5, f"no run settled within {data['t_final']:g} s", transform=axes[0, 1].transAxes,
                        ha="center", va="center", color="dimgray")
    for ax in axes.ravel():
        ax.set_xlabel("sample period Ts (s)")
        ax.grid(True, which="both", lw=0.3)
    # one key for the four panels, below them: inside, it would cover the data
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8)
    fig.suptitle(fit_title(f"{data['model']}: the controller as firmware runs it (measurement noise std "
                           f"{_noise_text(data['noise'])})", 10))
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format="png")
    return buf.getvalue()


def drift_study(cl: ClosedLoop, out_dir, *, hours: float = 24.0, ts: float = 1e-3, noise=None,
                dead_zone: float = 5e-3, leakage: float = 1e-2, record: float = 60.0, x0=None, seed: int = 0,
                threads=None, verbose: bool = True) -> dict:
    """The estimates over ``hours`` of operation with noise: the law as given, with a dead zone, with
    leakage, and with both. Writes ``drift.json``, ``drift.md`` and ``drift.png``. ``noise`` as in
    :func:`sampling_study`; every argument is checked before the first run."""
    out = Path(out_dir)
    t_final = float(hours) * 3600.0
    if not (t_final > 0 and math.isfinite(t_final)):
        raise ParameterError(f"hours must be a finite number > 0, got {hours!r}")
    step_count(t_final, ts, dt_name="ts")       # a horizon of inf or 1e12 samples: refused before any run
    every = int(round(record / ts))
    if every < 1 or abs(every * ts - record) > 1e-9 * record:
        raise ParameterError(f"record must be a whole multiple of ts = {ts}, got {record}")
    noise = study_noise(cl, noise).tolist()
    x0 = _study_x0(cl, x0)
    base = {k: None for k in ("dead_zone", "leakage")}
    variants = [("as given", base), (f"dead zone {dead_zone:g}", {**base, "dead_zone": dead_zone}),
                (f"leakage {leakage:g}", {**base, "leakage": leakage}),
                (f"dead zone {dead_zone:g} + leakage {leakage:g}", {"dead_zone": dead_zone, "leakage": leakage})]
    # every variant built (and its loop compiled) before the first run: a bad option fails at once
    loops = [(label, opts, variant, SampledLoop(variant))
             for label, opts in variants for variant in [cl.with_options(**opts)]]
    results = []
    t_wall = time.perf_counter()
    for label, opts, variant, loop in loops:
        t0 = time.perf_counter()
        res = loop.run(x0, t_final=t_final, ts=ts, noise=noise, seed=seed,
                                       record_every=every, threads=threads, progress=verbose)
        b = res.history["xc"][0][:, variant.controller.state_layout.slice("b_hat")]
        t_rec = res.history["t"]
        xn = np.linalg.norm(res.history["x"][0], axis=1)
        valid = np.isfinite(xn) & np.all(np.isfinite(b), axis=1)
        last = int(np.nonzero(valid)[0][-1])
        stopped = None if bool(res.finite[0]) else float(t_rec[last] / 3600.0)
        hour = int(round(3600 / record))
        n_hours = int(np.ceil(t_final / 3600.0))
        per_hour = []
        for i in range(n_hours):
            win = xn[max(1, i * hour):(i + 1) * hour + 1]
            win = win[np.isfinite(win)]
            per_hour.append(float(win.max()) if win.size else None)
        after = xn[hour:][np.isfinite(xn[hour:])]
        results.append({"variant": label, "options": {k: v for k, v in opts.items() if v is not None},
                        "finite": bool(res.finite[0]), "diverged_after_h": stopped,
                        "b_hat_final": b[last].tolist(), "b_hat_at_1h": b[min(hour, last)].tolist(),
                        "b_hat_max": np.nanmax(b, axis=0).tolist(),
                        "x_norm_max_after_1h": float(after.max()) if after.size else None,
                        "x_norm_max_per_hour": per_hour, "band_last_s": float(res.metrics["band"][0]),
                        "refused": int(res.metrics["refused"][0]), "wall_s": round(time.perf_counter() - t0, 2),
                        "t": t_rec[valid].tolist(), "b_hat": b[valid].tolist()})
        if verbose:
            r = results[-1]
            end = f"diverged after {r['diverged_after_h']:.2f} h" if r["diverged_after_h"] is not None else \
                f"b_hat({hours:g} h) = {', '.join(f'{v:.4g}' for v in r['b_hat_final'])}"
            print(f"  {label}: {end}; largest b_hat {', '.join(f'{v:.4g}' for v in r['b_hat_max'])} "
                  f"({r['wall_s']:.1f} s)", flush=True)
    data = {"model": cl.name, "hours": hours, "ts": ts, "samples": int(round(t_final / ts)), "noise": list(noise),
            "seed": seed, "record_s": record, "x0": x0[0].tolist(), "results": results,
            "wall_s": round(time.perf_counter() - t_wall, 1)}
    with result_folder(out, files=DRIFT_FILES, what="--out") as tmp:
        atomic_write(tmp / "drift.json", (json.dumps(data) + "\n").encode())
        atomic_write(tmp / "drift.md", drift_table(data).encode())
        atomic_write(tmp / "drift.png", _drift_figure(data))
    return data


def drift_table(data: dict) -> str:
    h = data["hours"]
    lines = [f"| adaptation | b_hat after 1 h | b_hat after {h:g} h | largest b_hat | max \\|\\|x\\|\\| in hour 1 | "
             f"max \\|\\|x\\|\\| in the last hour |", "|---|---|---|---|---|---|"]

    def vec(v):
        return ", ".join(f"{x:.4g}" for x in v)

    for r in data["results"]:
        at_end = vec(r["b_hat_final"]) if r["diverged_after_h"] is None else \
            f"diverged after {r['diverged_after_h']:.2f} h"
        ph = [v for v in r["x_norm_max_per_hour"] if v is not None]
        last = f"{ph[-1]:.3g}" + ("" if r["diverged_after_h"] is None else f" (hour {len(ph)})")
        lines.append(f"| {r['variant']} | {vec(r['b_hat_at_1h'])} | {at_end} | {vec(r['b_hat_max'])} | "
                     f"{r['x_norm_max_per_hour'][0]:.3g} | {last} |")
    return "\n".join(lines) + "\n"


def _drift_figure(data: dict) -> bytes:
    import io

    from matplotlib.figure import Figure

    from aftc_sym.core._text import fit_title

    fig = Figure(figsize=(10, 6.5), layout="constrained")
    a, b = fig.subplots(2, 1, sharex=True)
    for r in data["results"]:
        t = np.asarray(r["t"]) / 3600.0
        bh = np.asarray(r["b_hat"])
        a.plot(t, bh[:, 0], lw=1.2, label=r["variant"])
        ph = [np.nan if v is None else v for v in r["x_norm_max_per_hour"]]
        b.semilogy(np.arange(len(ph)) + 1, ph, "o-", ms=3, label=r["variant"])
    a.set_yscale("log")
    a.set_ylabel("b0_hat (log scale)")
    b.set_ylabel("max ||x|| in each hour")
    b.set_xlabel("time (h)")
    for ax in (a, b):
        ax.grid(True, which="both", lw=0.3)
    # one key for both panels, below them: inside, it would cover the data
    handles, labels = a.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, title="adaptation", title_fontsize=8)
    fig.suptitle(fit_title(f"{data['model']}: {data['hours']:g} h at Ts = {data['ts']:g} s with measurement noise "
                           f"std {_noise_text(data['noise'])}", 10))
    buf = io.BytesIO()
    fig.savefig(buf, dpi=110, format="png")
    return buf.getvalue()
