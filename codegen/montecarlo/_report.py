"""What a study writes: ``montecarlo.json`` (statistics), ``trajectories.npz`` (per trajectory), figures."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from aftc_sym.studies._compare import _COLORS    # one colour per controller in every figure
from aftc_sym.core._errors import ParameterError
from aftc_sym.core._files import atomic_write, result_folder
from aftc_sym.core._schema import schema_meta
from aftc_sym.simulation._metrics import SINGULAR_U

from ._study import Study

__all__ = ["statistics", "write_results", "check_map_axes", "FILES", "SCHEMA"]

FILES = ("montecarlo.json", "trajectories.npz", "settle_map.png", "histograms.png", "success_vs_scale.png")
#: The kind of ``trajectories.npz``; its keys are listed in the README's "Result files".
SCHEMA = "aftc.montecarlo"


def _num(v):
    v = float(v)
    return None if not np.isfinite(v) else v


def _quantile(v, q):
    v = v[np.isfinite(v)]
    return _num(np.quantile(v, q)) if v.size else None


def success(study: Study, data: dict) -> tuple:
    """``(success, success with 1 s margin, singular)``, each ``(C, S, N)`` bool.

    Success: a finite settled trajectory (below the settle tolerance from its
    settle time to the end, for at least the study's dwell); with the margin,
    that time is at least 1 s before the end.
    Singular: a non-finite control anywhere, or ``|u| > 1e6``.
    """
    settle = data["settle_time"]
    ok = data["finite"] & np.isfinite(settle)
    margin = ok & (settle <= study.t_final - 1.0 + 1e-9)
    singular = ~np.isnan(data["nonfinite_at"]) | ~(data["u_max"] <= SINGULAR_U)
    return ok, margin, singular


def statistics(study: Study, data: dict) -> dict:
    """``{controller: {scale: {n, success_rate, ...}}}`` as in ``montecarlo.json``.

    In the sampled mode also ``chatter_index_median`` (the chattering index of
    :mod:`aftc_sym.simulation._chattering`, over the finite trajectories) and
    ``refused_count`` (trajectories with a sample the firmware refused).
    """
    ok, margin, singular = success(study, data)
    out = {}
    for i, ctrl in enumerate(study.controllers):
        out[ctrl] = {}
        for j, scale in enumerate(study.disturbance_scales):
            st = data["settle_time"][i, j]
            b = data["b_hat_final"][i, j]
            b = b[:, ~np.all(np.isnan(b), axis=0)] if b.size else b       # this controller's estimates only
            fin = data["finite"][i, j]
            out[ctrl][f"{scale:g}"] = {
                "n": study.n,
                "success_rate": float(ok[i, j].mean()),
                "success_rate_1s_margin": float(margin[i, j].mean()),
                "settle_median": _quantile(st[ok[i, j]], 0.5),
                "settle_p95": _quantile(st[ok[i, j]], 0.95),
                "energy_median": _quantile(data["energy"][i, j][fin], 0.5),
                "chatter_median": _quantile(data["chatter"][i, j][fin], 0.5),
                "u_max_p95": _quantile(np.where(np.isinf(data["u_max"][i, j]), np.nan, data["u_max"][i, j]), 0.95),
                "b_hat_final_max": [_num(v) for v in np.nanmax(np.where(fin[:, None], b, np.nan), axis=0)]
                if b.ndim == 2 and b.shape[1] and fin.any() else [],
                "marginal_rate": float(np.mean(data["marginal"][i, j])),
                "late_count": int(np.sum(data["late"][i, j])),
                "singular_count": int(singular[i, j].sum()),
                "diverged_count": int((~fin).sum()),
            }
            if "chatter_index" in data:         # the sampled mode's own measures
                out[ctrl][f"{scale:g}"].update(
                    chatter_index_median=_quantile(data["chatter_index"][i, j][fin], 0.5),
                    refused_count=int(np.sum(data["refused"][i, j] > 0)))
    return out


def check_map_axes(map_axes, nx: int, *, name: str = "map_axes") -> tuple:
    """``(I, J)``: the state indices of the settle map's horizontal and vertical axes (default x1 and x2 of the
    first axis, ``(0, n)``), each in ``[0, nx)`` and different.

    Examples
    --------
    >>> check_map_axes(None, 6), check_map_axes((1, 4), 6)
    ((0, 3), (1, 4))
    """
    if map_axes is None:
        return 0, nx // 2
    try:
        i, j = (int(v) for v in map_axes)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be two state indices, got {map_axes!r}") from None
    for v in (i, j):
        if not 0 <= v < nx:
            raise ParameterError(f"{name}: a state index must be in [0, {nx - 1}] (the plant has {nx} states), "
                                 f"got {v}")
    if i == j:
        raise ParameterError(f"{name} must be two different states, got {i} {j}")
    return i, j


def write_results(study: Study, data: dict, x0: np.ndarray, spread: dict, info: dict, out_dir, *,
                  figures: bool = True, map_axes=None) -> dict:
    """Write :data:`FILES` into ``out_dir``, as one folder swapped in whole; returns ``montecarlo.json``'s content.

    ``map_axes`` ``(I, J)``: the initial states ``x0[I]``, ``x0[J]`` the settle map is drawn over
    (:func:`check_map_axes`). An existing ``out_dir`` that holds other files than :data:`FILES` is refused
    (:func:`aftc_sym.core._files.result_folder`).
    """
    map_axes = check_map_axes(map_axes, x0.shape[1])
    out_dir = Path(out_dir)
    stats = statistics(study, data)
    settings = study.settings()
    if info.get("settle_tol") is not None:
        settings["settle_tol"] = info["settle_tol"]      # the tolerance the kernels ran with
    doc = {"settings": settings, "results": stats, "run": info}
    with result_folder(out_dir, files=FILES, what="--out") as tmp:
        atomic_write(tmp / "montecarlo.json", (json.dumps(doc, indent=2) + "\n").encode())
        buf = io.BytesIO()
        # meta: the schema (the README's "Result files" lists the keys) and the settings, so that the file says
        # what it holds without montecarlo.json beside it
        meta = json.dumps({**schema_meta(SCHEMA), "settings": study.settings()}, sort_keys=True)
        arrays = {"meta": meta, "x0": x0, "controllers": np.array(study.controllers),
                  "scales": np.array(study.disturbance_scales)}
        arrays.update({f"param_{k}": v for k, v in spread.items()})
        arrays.update({k: v for k, v in data.items()})
        np.savez_compressed(buf, **arrays)
        atomic_write(tmp / "trajectories.npz", buf.getvalue())
        if figures:
            _figures(study, data, x0, stats, tmp, map_axes)
    return doc


def format_statistics(doc: dict) -> str:
    """A table of the statistics (one row per controller and scale)."""
    lines = ["| controller | disturbance scale | success | success (1 s margin) | settle median (s) | settle p95 (s) | "
             "energy median | chatter median | max \\|u\\| p95 | singular | marginal |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]

    sampled = any("chatter_index_median" in r for by in doc["results"].values() for r in by.values())
    if sampled:
        lines[0] += " chattering index median | refused |"
        lines[1] += "---|---|"

    def f(v, fmt):
        return "--" if v is None else format(v, fmt)

    for ctrl, by_scale in doc["results"].items():
        for scale, r in by_scale.items():
            lines.append(f"| `{ctrl}` | {scale} | {100 * r['success_rate']:.1f} % | "
                         f"{100 * r['success_rate_1s_margin']:.1f} % | {f(r['settle_median'], '.3f')} | "
                         f"{f(r['settle_p95'], '.3f')} | {f(r['energy_median'], '.4g')} | "
                         f"{f(r['chatter_median'], '.4g')} | {f(r['u_max_p95'], '.4g')} | {r['singular_count']} | "
                         f"{100 * r['marginal_rate']:.1f} % |"
                         + (f" {f(r.get('chatter_index_median'), '.4g')} | {r.get('refused_count', 0)} |"
                            if sampled else ""))
    return "\n".join(lines)


def _model_label(spec) -> str:
    # a model file by its name, not its absolute path (which would not fit a title)
    path, sep, fn = spec.model.rpartition(":")
    return f"{Path(path).name}:{fn}" if sep and path.endswith(".py") else spec.model


def _figures(study: Study, data: dict, x0: np.ndarray, stats: dict, out_dir: Path, map_axes=(0, 1)) -> None:
    from matplotlib.figure import Figure

    from aftc_sym.core._layout import axis_names
    from aftc_sym.core._text import fit_title
    from aftc_sym.studies._figures import _save

    ok, _, singular = success(study, data)
    C = len(study.controllers)
    j0 = study.disturbance_scales.index(1.0) if 1.0 in study.disturbance_scales else 0
    scale0 = study.disturbance_scales[j0]
    n = x0.shape[1] // 2
    a, b = map_axes
    names = (*axis_names("x1", n), *axis_names("x2", n))
    m = min(study.n, 20000)        # a map of more points is a solid colour
    # the switching law is named in sampled mode, where sign, boundary and implicit runs differ by it alone
    switch = study.spec.options.get("switch", "sign")
    step = (f"sampled at Ts = {study.sampled.ts:g} s, switch {switch}" + (", noise" if study.sampled.noise else "")
            + (", delay" if study.sampled.delay else "")) if study.sampled is not None else f"dt = {study.dt:g} s"
    title = f"{_model_label(study.spec)}: {study.n} trajectories, t_final = {study.t_final:g} s, {step}"

    # settle-time map over the box, one panel per controller
    cols = min(C, 4)
    rows = -(-C // cols)
    width = 3.4 * cols + 1.2
    fig = Figure(figsize=(width, 3.2 * rows + 0.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)).ravel()
    st_all = data["settle_time"][:, j0, :m]
    vmax = np.nanmax(np.where(ok[:, j0, :m], st_all, np.nan)) if ok[:, j0, :m].any() else study.t_final
    sc = None
    for i, ctrl in enumerate(study.controllers):
        ax = axes[i]
        good, sing = ok[i, j0, :m], singular[i, j0, :m]
        bad = ~good & ~sing
        sc = ax.scatter(x0[:m][good, a], x0[:m][good, b], c=st_all[i][good], s=3, cmap="viridis", vmin=0,
                        vmax=vmax, linewidths=0)
        ax.scatter(x0[:m][bad, a], x0[:m][bad, b], s=6, marker="x", color="0.55", linewidths=0.6)
        ax.scatter(x0[:m][sing, a], x0[:m][sing, b], s=10, marker="+", color="red", linewidths=0.8)
        ax.set_title(f"{ctrl}: {100 * ok[i, j0].mean():.1f} % settled\n{int((~ok[i, j0] & ~singular[i, j0]).sum())} "
                     f"not settled, {int(singular[i, j0].sum())} singular", fontsize=8)
        ax.tick_params(labelsize=7)
        if i % cols == 0:
            ax.set_ylabel(f"{names[b]}(0)", fontsize=8)
        if i >= C - cols:
            ax.set_xlabel(f"{names[a]}(0)", fontsize=8)
    for ax in axes[C:]:
        ax.set_visible(False)
    if sc is not None:
        fig.colorbar(sc, ax=list(axes[:C]), shrink=0.8, label="settle time (s)")
    other = "" if x0.shape[1] == 2 else " (the other states drawn too, not shown)"
    fig.suptitle(fit_title(f"{title}, disturbance scale {scale0:g}: settle time by initial state{other} "
                           "(grey x: not settled, red +: singular control)", width, fontsize=9), fontsize=9)
    _save(fig, out_dir / "settle_map.png")

    # histograms of settle time and control energy
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    bins_t = np.linspace(0, study.t_final, 51)
    fin = data["finite"][:, j0]
    e_all = data["energy"][:, j0][fin & np.isfinite(data["energy"][:, j0])]
    bins_e = np.geomspace(max(np.min(e_all), 1e-12), np.max(e_all) * 1.0001, 51) if e_all.size else 10
    for i, ctrl in enumerate(study.controllers):
        color = _COLORS.get(ctrl)
        st = data["settle_time"][i, j0][ok[i, j0]]
        ax1.hist(st, bins=bins_t, histtype="step", color=color, lw=1.3, label=ctrl)
        e = data["energy"][i, j0][fin[i] & np.isfinite(data["energy"][i, j0])]
        ax2.hist(e, bins=bins_e, histtype="step", color=color, lw=1.3, label=ctrl)
    ax1.set_xlabel("settle time (s), settled trajectories")
    ax1.set_ylabel("trajectories")
    ax2.set_xscale("log")
    ax2.set_xlabel("control energy  int u^2 dt")
    ax2.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)   # beside the data
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle(fit_title(f"{title}, disturbance scale {scale0:g}", 11, fontsize=10), fontsize=10)
    _save(fig, out_dir / "histograms.png")

    # success rate against the disturbance scale
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots(1, 1)
    xs = np.array(study.disturbance_scales)
    order = np.argsort(xs)
    markers = "osv^DPX"
    for k, ctrl in enumerate(study.controllers):
        r = stats[ctrl]
        ys = np.array([r[f"{s:g}"]["success_rate"] for s in study.disturbance_scales])
        ym = np.array([r[f"{s:g}"]["success_rate_1s_margin"] for s in study.disturbance_scales])
        color = _COLORS.get(ctrl)
        # lines that coincide (several controllers at 100 %) stay told apart by their markers' shapes and sizes
        ax.plot(xs[order], 100 * ys[order], "-", marker=markers[k % len(markers)], ms=11 - 1.2 * k, mfc="none",
                color=color, label=ctrl)
        ax.plot(xs[order], 100 * ym[order], "--", color=color, lw=0.8)
    ax.set_xlabel("disturbance scale (the plant's D times)")
    ax.set_ylabel("success rate (%)  (dashed: settled 1 s before the end)")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)    # beside the data
    ax.set_title(fit_title(title, 6.5, fontsize=9), fontsize=9)
    _save(fig, out_dir / "success_vs_scale.png")
