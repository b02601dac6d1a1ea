"""The switching term against the sample period: sign, boundary layers and the implicit projection, side by side.

For every law (``sign``; ``boundary`` at each ``rho``; ``implicit``), every
sample period ``Ts``, every disturbance scale and every measurement variant
(none; noise; noise and a one-sample delay), the generated firmware controller
runs in the compiled sampled-data loop (:class:`~codegen.embedded._sampled.SampledLoop`)
with every sample recorded, and the run is measured:

* settle time (``||x|| < 1e-3`` to the end), from the loop;
* the bands: largest ``||x||`` and ``||s||`` over the second half of the run
  (``s`` of the plant's true state and the controller's state, evaluated with
  the symbolic controller step);
* the chattering index (:func:`aftc_sym.simulation._chattering.chattering_index`), the
  largest ``|u|`` and the energy (trapezoid integral of ``||u||^2``).

Writes ``switching.json``, ``switching.md`` (one table per variant and scale,
and the issue's goals on the paper's example checked) and ``switching.png``
(each measure against ``Ts``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import casadi as ca
import numpy as np

from aftc_sym import ClosedLoop, ParameterError
from aftc_sym.simulation._chattering import chattering_index, second_half_max
from aftc_sym.core._files import atomic_write
from aftc_sym.simulation._metrics import energy
from aftc_sym.simulation._simulate import time_grid

from ._sampled import SampledLoop
from ._studies import DEFAULT_TS, study_noise

__all__ = ["switch_study", "switch_tables", "law_label", "DEFAULT_RHOS", "SWITCHING_FILES"]

#: The files the study writes into its folder.
SWITCHING_FILES = ("switching.json", "switching.md", "switching.png")

#: Boundary-layer widths of the study: the issue's 0.01 and a decade either side.
DEFAULT_RHOS = (1e-3, 1e-2, 1e-1)
MEASURES = ("settle_time", "band_x", "band_s", "chatter_index", "u_max", "energy")
_LABELS = {"settle_time": "settle time (s)", "band_x": "max ||x||, 2nd half", "band_s": "max ||s||, 2nd half",
           "chatter_index": "chattering index", "u_max": "max |u|", "energy": "energy (int u^2 dt)"}


def law_label(switch: str, rho: float | None) -> str:
    """``"sign"``, ``"implicit"`` or ``"boundary rho=0.01"``."""
    return f"boundary rho={rho:g}" if switch == "boundary" else switch


def _laws(switches, rhos):
    out = []
    for sw in switches:
        if sw == "boundary":
            out += [(sw, float(r)) for r in rhos]
        else:
            out.append((sw, None))
    return out


def _s_function(cl: ClosedLoop, n: int) -> ca.Function:
    """``s`` at every recorded sample from the true state and the controller state (symbolic step, mapped)."""
    step = cl.controller_step_function()
    args = {"x": ca.SX.sym("x", cl.nx), "t": ca.SX.sym("t"), "xc": ca.SX.sym("xc", cl.nxc), "Ts": ca.SX.sym("Ts"),
            "k": ca.DM(cl.controller.gain_vector()), "p_model": ca.DM(cl.p_model)}
    ins = [args["x"], args["t"], args["xc"], args["Ts"]]
    if cl.tracking:
        args["r"] = ca.vertcat(*cl.reference_terms(args["t"]))
    s = step.call(args)["s"]
    return ca.Function("s_of", ins, [s]).map(n)


def switch_study(cl: ClosedLoop, out_dir, *, switches=("sign", "boundary", "implicit"), rhos=DEFAULT_RHOS,
                 ts_values=DEFAULT_TS, noise=None, d_scales=(1.0,), t_final: float = 10.0, x0=None,
                 seed: int = 0, threads=None, verbose: bool = True) -> dict:
    """Run every law at every ``Ts`` (see the module docstring); return the data written to ``switching.json``.

    Parameters
    ----------
    cl : ClosedLoop
        The model; its controller's switch and ``rho`` are replaced by each law's.
    switches : sequence of {"sign", "boundary", "implicit"}
    rhos : sequence of float
        Boundary-layer widths (> 0), one row each where ``"boundary"`` is listed.
    ts_values : sequence of float
        Sample periods (s), each dividing ``t_final``.
    noise : float or sequence of float, optional
        Measurement noise of the noisy variants: one standard deviation for every plant state or one per
        state (default :func:`~codegen.embedded._studies.study_noise`, 1e-4 on every x1, 1e-3 on every x2).
    d_scales : sequence of float
        Disturbance scales (``d_scale`` of :meth:`aftc_sym.ClosedLoop.with_disturbance_scale`); ``(1,)``
        runs the model as it is.
    """
    from aftc_sym import SWITCHES

    switches = list(switches)
    bad = [s for s in switches if s not in SWITCHES]
    if not switches or bad:
        raise ParameterError(f"switches must be a non-empty list of {SWITCHES}, got {switches}")
    rhos = [float(r) for r in rhos]
    if "boundary" in switches and (not rhos or any(not (np.isfinite(r) and r > 0) for r in rhos)):
        raise ParameterError(f"rho values must be > 0, got {rhos}")
    ts_values = [float(v) for v in ts_values]
    if not ts_values or any(not v > 0 for v in ts_values):
        raise ParameterError(f"ts values must be > 0, got {ts_values}")
    for ts in ts_values:
        time_grid(t_final, ts, dt_name="ts")
    d_scales = [float(v) for v in d_scales]
    if not d_scales or any(not (np.isfinite(v) and v >= 0) for v in d_scales):
        raise ParameterError(f"d_scale values must be >= 0, got {d_scales}")
    noise = study_noise(cl, noise).tolist()
    x0 = cl.initial_state(x0)[cl.layout.slice("x")][None, :]
    variants = [("no noise", None, False), ("noise", noise, False), ("noise, delay", noise, True)]
    scaled = [1.0] != d_scales
    rows = []
    t_wall = time.perf_counter()
    for sw, rho in _laws(switches, rhos):
        opts = {"switch": sw} if rho is None else {"switch": sw, "rho": rho}
        if sw != "implicit" and getattr(cl.controller, "adapt", None) is not None:
            opts["adapt"] = None         # the other laws have the paper's adaptation only
        law = cl.with_options(**opts)
        if scaled:
            law = law.with_disturbance_scale()
        loop = SampledLoop(law)
        for ts in ts_values:
            n = int(round(t_final / ts)) + 1
            s_of = _s_function(law, n)
            for dsc in d_scales:
                params = {"d_scale": dsc} if scaled else None
                for label, nz, delay in variants:
                    res = loop.run(x0, t_final=t_final, ts=ts, noise=nz, seed=seed, delay=delay, params=params,
                                   record_every=1, threads=threads, progress=False)
                    t = res.history["t"]
                    x, u, xc = res.history["x"][0], res.history["u"][0], res.history["xc"][0]
                    finite = bool(res.finite[0]) and bool(np.all(np.isfinite(u)))
                    row = {"law": law_label(sw, rho), "switch": sw, "rho": rho, "ts": ts, "d_scale": dsc,
                           "variant": label, "finite": finite}
                    if finite:
                        s = np.asarray(s_of(x.T, t[None, :], xc.T if xc.size else ca.DM(0, n), ts)).T
                        row.update(settle_time=float(res.settle_time[0]), band_x=second_half_max(t, x),
                                   band_s=second_half_max(t, s), chatter_index=chattering_index(t, u),
                                   u_max=float(np.abs(u).max()), energy=float(energy(t, u)),
                                   b_hat_final=(res.b_hat_final[0].tolist() if res.b_hat_final is not None
                                                and res.b_hat_final.size else None))
                    else:
                        row.update({m: None for m in MEASURES})
                    rows.append(row)
                    if verbose:
                        r = rows[-1]
                        print(f"  {r['law']:<18} Ts = {ts:<7g} d_scale {dsc:g}, {label:<13}: "
                              + ("diverged" if not finite else
                                 f"settle {r['settle_time']:.3f} s, band x {r['band_x']:.2e}, chattering "
                                 f"{r['chatter_index']:.2e}"), flush=True)
    data = {"model": cl.name, "controller": cl.controller.describe(), "t_final": t_final, "x0": x0[0].tolist(),
            "noise": list(noise), "seed": seed, "d_scales": d_scales, "settle_tol": 1e-3,
            "chatter_window_s": 0.021, "laws": [law_label(*lr) for lr in _laws(switches, rhos)],
            "ts_values": ts_values, "rows": rows, "wall_s": round(time.perf_counter() - t_wall, 2)}
    data["goals"] = goals(data)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "switching.json", (json.dumps(data, indent=2) + "\n").encode())
    atomic_write(out / "switching.md", switch_tables(data).encode())
    atomic_write(out / "switching.png", _figure(data))
    return data


def _row(data, law, ts, variant="no noise", d_scale=1.0):
    for r in data["rows"]:
        if r["law"] == law and r["ts"] == ts and r["variant"] == variant and r["d_scale"] == d_scale:
            return r
    return None


def goals(data: dict) -> list:
    """The issue's goals for the implicit law against the sign law, from the rows (no noise, scale 1)."""
    out = []
    sign1, imp1 = _row(data, "sign", 1e-3), _row(data, "implicit", 1e-3)
    imp10, sign10 = _row(data, "implicit", 1e-2), _row(data, "sign", 1e-2)
    if not (sign1 and imp1 and sign1["finite"] and imp1["finite"]):
        return out

    def add(goal, value, met, note=""):
        out.append({"goal": goal, "value": value, "met": bool(met), "note": note})

    add("chattering index at Ts = 1 ms at least 50x lower than sign's",
        sign1["chatter_index"] / imp1["chatter_index"], sign1["chatter_index"] >= 50 * imp1["chatter_index"],
        f"sign {sign1['chatter_index']:.3g}, implicit {imp1['chatter_index']:.3g}")
    add("band of ||x|| at Ts = 1 ms at least 10x smaller", sign1["band_x"] / imp1["band_x"],
        sign1["band_x"] >= 10 * imp1["band_x"], f"sign {sign1['band_x']:.3g}, implicit {imp1['band_x']:.3g}")
    st_ok = np.isfinite(sign1["settle_time"]) and np.isfinite(imp1["settle_time"])
    add("settle time at Ts = 1 ms within 5 % of sign's",
        imp1["settle_time"] / sign1["settle_time"] if st_ok else None,
        st_ok and abs(imp1["settle_time"] / sign1["settle_time"] - 1) <= 0.05,
        f"sign {sign1['settle_time']:.4g} s, implicit {imp1['settle_time']:.4g} s")
    if imp10 and imp10["finite"] and np.isfinite(imp10["settle_time"]) and np.isfinite(imp1["settle_time"]):
        ratio = imp10["settle_time"] / imp1["settle_time"]
        sign_note = (f"; sign {sign10['settle_time'] / sign1['settle_time']:.3g}x"
                     if sign10 and sign10["finite"] and np.isfinite(sign10["settle_time"]) else "")
        add("settle time at Ts = 10 ms at most 1.2x its 1 ms value", ratio, ratio <= 1.2,
            f"implicit {imp10['settle_time']:.4g} s at 10 ms{sign_note}")
    return out


def _fmt(v, spec=".3g"):
    if v is None:
        return "diverged"
    if isinstance(v, float) and not np.isfinite(v):
        return "not settled"
    return format(v, spec)


def switch_tables(data: dict) -> str:
    """Markdown: one table per variant and disturbance scale (laws as rows, grouped by ``Ts``), then the goals."""
    lines = [f"# {data['model']}: the switching term against the sample period", "",
             f"Base controller {data['controller']} (its switch and rho replaced by each law's); t_final = {data['t_final']:g} s, x0 = {data['x0']}, noise std {data['noise']}, "
             f"chattering index: mean |u - moving average over {data['chatter_window_s'] * 1e3:g} ms| over the "
             "second half; bands over the second half.", ""]
    head = ["Ts (s)", "law"] + [_LABELS[m] for m in MEASURES]
    for dsc in data["d_scales"]:
        for variant in ("no noise", "noise", "noise, delay"):
            rs = [r for r in data["rows"] if r["variant"] == variant and r["d_scale"] == dsc]
            if not rs:
                continue
            lines += [f"## {variant}" + (f", disturbance x{dsc:g}" if data["d_scales"] != [1.0] else ""), "",
                      "| " + " | ".join(h.replace("||", "\\|\\|").replace("|u|", "\\|u\\|") for h in head) + " |",
                      "|" + "---|" * len(head)]
            for r in sorted(rs, key=lambda r: (r["ts"], data["laws"].index(r["law"]))):
                vals = [_fmt(r[m], ".3f" if m == "settle_time" else ".3g") for m in MEASURES]
                lines.append(f"| {r['ts']:g} | {r['law']} | " + " | ".join(vals) + " |")
            lines.append("")
    if data.get("goals"):
        lines += ["## Goals (no noise, disturbance as in the model)", "", "| goal | measured | met |", "|---|---|---|"]
        for g in data["goals"]:
            v = "n/a" if g["value"] is None else f"{g['value']:.3g}"
            goal = g["goal"].replace("|", "\\|")
            lines.append(f"| {goal} | {v} ({g['note']}) | {'yes' if g['met'] else 'no'} |")
        lines.append("")
    return "\n".join(lines)


def _figure(data: dict) -> bytes:
    import io

    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 8))
    axes = fig.subplots(2, 3).ravel()
    colours = {}
    for variant, style in (("no noise", "-"), ("noise, delay", "--")):
        for law in data["laws"]:
            rs = sorted([r for r in data["rows"] if r["law"] == law and r["variant"] == variant
                         and r["d_scale"] == data["d_scales"][0]], key=lambda r: r["ts"])
            ts = [r["ts"] for r in rs]
            for ax, m in zip(axes, MEASURES):
                y = [np.nan if (r[m] is None or not np.isfinite(r[m])) else r[m] for r in rs]
                kw = {"color": colours[law]} if law in colours else {}
                (line,) = ax.plot(ts, y, style, marker="o", ms=3, label=f"{law}, {variant}", **kw)
                colours.setdefault(law, line.get_color())
    for ax, m in zip(axes, MEASURES):
        ax.set_xscale("log")
        if m != "settle_time":
            ax.set_yscale("log")
        ax.set_xlabel("sample period Ts (s)")
        ax.set_ylabel(_LABELS[m])
        ax.grid(True, which="both", lw=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{data['model']}: sign, boundary layers and the implicit switch against Ts "
                 f"(solid: no noise; dashed: noise std {data['noise']} and a one-sample delay)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    return buf.getvalue()
