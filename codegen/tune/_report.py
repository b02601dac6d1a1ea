"""What ``aftc tune`` writes: ``tune.json``, the objective against evaluations, and the trade-off figure."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from aftc_sym.core._files import atomic_write, result_folder

__all__ = ["FILES", "write_results", "format_summary"]

FILES = ("tune.json", "objective.png", "tradeoff.png")


def write_results(doc: dict, out_dir, *, figures: bool = True) -> None:
    """Write :data:`FILES` into ``out_dir``, as one folder swapped in whole (the old one stays until then)."""
    with result_folder(Path(out_dir), files=FILES, what="--out") as tmp:
        atomic_write(tmp / "tune.json", (json.dumps(doc, indent=2) + "\n").encode())
        if figures:
            _figures(doc, tmp)


def _f(v, fmt=".4g") -> str:
    return "--" if v is None else format(v, fmt)


def format_summary(doc: dict) -> str:
    """A table of the baseline and the best, on the training and the held-out draws."""
    s = doc["settings"]
    rows = [("success rate", "success_rate", ".1%"), ("settle median (s)", "settle_median", ".4g"),
            ("settle p95 (s)", "settle_p95", ".4g"), ("energy median", "energy_median", ".4g"),
            ("chatter median", "chatter_median", ".4g"), ("max \\|u\\| p95", "u_max_p95", ".4g")]
    lines = [f"| | baseline, train (seed {s['seed']}) | best, train | baseline, held out (seed {s['heldout_seed']}) "
             "| best, held out |", "|---|---|---|---|---|"]
    b, t = doc["baseline"], doc["best"]
    lines.append(f"| objective {s['objective']} | {_f(b['objective'])} | {_f(t['objective'])} | "
                 f"{_f(b['heldout_objective'])} | {_f(t['heldout_objective'])} |")
    for label, key, fmt in rows:
        lines.append(f"| {label} | {_f(b['train'].get(key), fmt)} | {_f(t['train'].get(key), fmt)} | "
                     f"{_f(b['heldout'].get(key), fmt)} | {_f(t['heldout'].get(key), fmt)} |")
    gains = ", ".join(f"{k} = {v:.4g}" for k, v in t["gains"].items())
    return "\n".join(lines) + f"\n\nbest gains (evaluation {t['evaluation']}): {gains}"


def _model_label(model) -> str:
    """The model's name for a title: a built-in name, or a model file by its name (not its absolute path)."""
    name = model.get("model", "") if isinstance(model, dict) else str(model)
    path, sep, fn = name.rpartition(":")
    return f"{Path(path).name}:{fn}" if sep and path.endswith(".py") else name


def _figures(doc: dict, out_dir: Path) -> None:
    from matplotlib.figure import Figure

    from aftc_sym.core._text import fit_title
    from aftc_sym.studies._figures import _save

    s = doc["settings"]
    hist = doc["history"]
    n_eval = len(hist)
    obj = np.array([np.nan if h["objective"] is None else h["objective"] for h in hist])
    feas = np.array([h["feasible"] for h in hist])
    idx = np.arange(n_eval)
    best_so_far, cur = [], math.inf
    for o, ok in zip(obj, feas):
        if ok and o < cur:
            cur = o
        best_so_far.append(cur if math.isfinite(cur) else np.nan)
    title = (f"{s['controller']} on {_model_label(s['model'])}: "
             f"{s['n']} trajectories, disturbance scale {s['disturbance_scale']:g}, seed {s['seed']}")

    # the objective against evaluations: every candidate, and the best feasible so far
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots(1, 1)
    ax.plot(idx[feas], obj[feas], "o", ms=4, color="0.45", mfc="none", label="feasible candidate")
    bad = ~feas & np.isfinite(obj)
    if bad.any():
        ax.plot(idx[bad], obj[bad], "x", ms=5, color="tab:red", label="infeasible candidate (its objective)")
    ax.step(idx, best_so_far, where="post", color="tab:blue", lw=1.8, label="best feasible so far")
    if np.isfinite(obj[0]):
        ax.axhline(obj[0], color="tab:orange", lw=1, ls="--",
                   label=f"baseline (the model's gains) {obj[0]:.4g}" + ("" if feas[0] else ", infeasible"))
    ib = doc["best"]["evaluation"]
    if doc["best"]["feasible"]:
        ax.plot([ib], [obj[ib]], "*", ms=14, color="tab:green", label=f"best {obj[ib]:.4g} (evaluation {ib})")
    ax.set_xlabel("evaluation (0: the baseline)")
    ax.set_ylabel(f"objective  {s['objective']}  (training draws)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    cons = ", ".join(s["constraints"]) or "no constraint"
    ax.set_title(fit_title(f"{title}; CMA-ES, population {s['optimiser']['population']}; {cons}", 5.5,
                           fontsize=9), fontsize=9)
    _save(fig, out_dir / "objective.png")

    # the trade-off: settle p95 against energy median of every feasible candidate
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.subplots(1, 1)

    def point(h):
        m = h["metrics"] if "metrics" in h else h["train"]
        return m.get("energy_median"), m.get("settle_p95")

    pts = np.array([[np.nan if v is None else v for v in point(h)] for h in hist], dtype=float).reshape(-1, 2)
    ok = feas & np.all(np.isfinite(pts), axis=1)
    sc = ax.scatter(pts[ok, 0], pts[ok, 1], c=idx[ok], cmap="viridis", s=22, label="feasible candidate")
    if ok.any():
        fig.colorbar(sc, ax=ax, label="evaluation")
    for key, marker, color, label in (("baseline", "s", "tab:orange", "baseline"), ("best", "*", "tab:red",
                                                                                      "best")):
        e = doc[key]
        tr, ho = e["train"], e["heldout"]
        label += "" if e["feasible"] else " (infeasible)"
        if tr.get("energy_median") is not None and tr.get("settle_p95") is not None:
            ax.plot([tr["energy_median"]], [tr["settle_p95"]], marker, ms=10, color=color, mec="k",
                    label=f"{label}, training draws")
        if ho.get("energy_median") is not None and ho.get("settle_p95") is not None:
            ax.plot([ho["energy_median"]], [ho["settle_p95"]], marker, ms=18, mfc="none", mec=color, mew=1.5,
                    label=f"{label}, held-out draws")
    ax.set_xlabel("energy median  int u^2 dt")
    ax.set_ylabel("settle time p95 (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(fit_title(f"{title}: settle p95 against energy, {int(ok.sum())} feasible of {n_eval} evaluated",
                           7, fontsize=9), fontsize=9)
    _save(fig, out_dir / "tradeoff.png")
