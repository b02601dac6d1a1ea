"""Monte Carlo success against the sample period, per switching law: a loop of ``aftc montecarlo --sampled TS``.

For every law (the sign law, the boundary layer at each ``--rho``, the
implicit projection), every sample period ``--ts`` and two measurement
variants (none; the sampling study's noise, 1e-4 on x1 and 1e-3 on x2, with the
one-sample delay), the paper's adaptive law runs from ``--n`` initial states
drawn uniformly from the model's box (the same draws for every law, period and
variant) in the generated firmware loop::

    aftc montecarlo --controllers aftc --n N --sampled TS --switch LAW [--rho RHO] \\
        [--noise 1e-4 1e-3 --delay] --no-figures --out DIR/<variant>/<law>/ts_<TS>

Each run's folder is kept; the success rates, settle times and chattering
indices of all of them go into ``DIR/montecarlo_vs_ts.json``, a table per
variant into ``DIR/montecarlo_vs_ts.md`` and the figure into
``DIR/montecarlo_vs_ts.png``. Run it with::

    python docs/examples/montecarlo_vs_ts.py --n 500 --out out/mc_vs_ts

Every option of the loop is a ``montecarlo`` option (``--model``, ``--t-final``,
``--seed``, ``--threads``) passed through unchanged.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

TS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2)
RHOS = (0.01, 0.1)
VARIANTS = {"no noise": [], "noise, delay": ["--noise", "1e-4", "1e-3", "--delay"]}
KEYS = ("success_rate", "success_rate_1s_margin", "settle_median", "settle_p95", "marginal_rate", "late_count",
        "chatter_index_median", "u_max_p95", "energy_median", "refused_count", "diverged_count")


def _label(law, rho):
    return f"boundary rho={rho:g}" if law == "boundary" else law


def _folder(law, rho):
    return f"boundary_rho{rho:g}" if law == "boundary" else law


def run(args) -> dict:
    from codegen.cli import main

    laws = [("sign", None), *(("boundary", r) for r in args.rho), ("implicit", None)]
    rows = []
    t0 = time.perf_counter()
    for variant, extra in VARIANTS.items():
        for law, rho in laws:
            for ts in args.ts:
                out = args.out / variant.replace(", ", "_").replace(" ", "_") / _folder(law, rho) / f"ts_{ts:g}"
                argv = ["montecarlo", "--model", args.model, "--controllers", "aftc", "--n", str(args.n),
                        "--seed", str(args.seed), "--t-final", f"{args.t_final:g}", "--sampled", f"{ts:g}",
                        "--switch", law, *(["--rho", f"{rho:g}"] if rho is not None else []), *extra,
                        *(["--threads", str(args.threads)] if args.threads else []),
                        "--no-figures", "--no-progress", "--quiet", "--out", str(out)]
                print(f"{variant:<13} {_label(law, rho):<20} Ts = {ts:g}", file=sys.stderr, flush=True)
                rc = main(argv)
                if rc != 0:
                    raise SystemExit(f"aftc {' '.join(argv)} returned {rc}")
                doc = json.loads((out / "montecarlo.json").read_text())
                r = doc["results"]["aftc"]["1"]
                settle = {"settle_tol": doc["settings"]["settle_tol"], "settle_dwell": doc["settings"]["settle_dwell"]}
                rows.append({"variant": variant, "law": _label(law, rho), "switch": law, "rho": rho, "ts": ts,
                             **{k: r.get(k) for k in KEYS}})
    return {"settings": {"model": args.model, "controller": "aftc", "n": args.n, "seed": args.seed,
                         "t_final": args.t_final, "ts": list(args.ts), "rho": list(args.rho),
                         "variants": {k: " ".join(v) for k, v in VARIANTS.items()}, **settle,
                         "command": "aftc montecarlo --controllers aftc --sampled TS --switch LAW [--rho RHO] "
                                    "[--noise 1e-4 1e-3 --delay]"},
            "rows": rows, "wall_s": time.perf_counter() - t0}


def table(doc) -> str:
    ts = doc["settings"]["ts"]
    out = []
    for variant in VARIANTS:
        rows = [r for r in doc["rows"] if r["variant"] == variant]
        laws = list(dict.fromkeys(r["law"] for r in rows))

        def grid(title, cell):
            lines = [title, "", "| law | " + " | ".join(f"{t * 1e3:g} ms" for t in ts) + " |",
                     "|---|" + "---|" * len(ts)]
            for law in laws:
                cells = [cell(next(r for r in rows if r["law"] == law and r["ts"] == t)) for t in ts]
                lines.append(f"| {law} | " + " | ".join(cells) + " |")
            return lines

        def success(r):
            med = "--" if r["settle_median"] is None else f"{r['settle_median']:.3f}"
            return f"{100 * r['success_rate']:.1f} % ({med})"

        def marginal(r):
            ci = "--" if r["chatter_index_median"] is None else f"{r['chatter_index_median']:.2e}"
            return f"{100 * r['marginal_rate']:.0f} %, {ci}"

        out += [f"### {variant}", "", *grid("Success (median settle time, s):", success), "",
                *grid("Marginal share and median chattering index:", marginal)]
        out.append("")
    return "\n".join(out)


def figure(doc, path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 9.5), layout="constrained")
    axes = fig.subplots(3, len(VARIANTS), sharex=True, squeeze=False)
    markers = {"sign": "o", "implicit": "s"}
    for c, variant in enumerate(VARIANTS):
        rows = [r for r in doc["rows"] if r["variant"] == variant]
        for k, law in enumerate(dict.fromkeys(r["law"] for r in rows)):
            rs = sorted((r for r in rows if r["law"] == law), key=lambda r: r["ts"])
            ts = [1e3 * r["ts"] for r in rs]
            style = dict(marker=markers.get(law, "^v"[k % 2]), mfc="none", ms=9 - k, lw=1.4 if law in markers else 0.9,
                         ls="-" if law in markers else "--", label=law)
            axes[0, c].plot(ts, [100 * r["success_rate"] for r in rs], **style)
            axes[1, c].plot(ts, [float("nan") if r["settle_median"] is None else r["settle_median"] for r in rs],
                            **style)
            axes[2, c].plot(ts, [100 * r["marginal_rate"] for r in rs], **style)
        axes[0, c].set_title(f"{variant}", fontsize=10)
        axes[0, c].set_ylim(-3, 103)
        axes[0, c].set_ylabel("settled (%)")
        axes[1, c].set_ylabel("median settle time\nof the settled (s)")
        axes[2, c].set_ylim(-3, 103)
        axes[2, c].set_ylabel("marginal (%): the verdict\nchanges at tol/2 or 2 tol")
        axes[2, c].set_xlabel("sample period Ts (ms)")
        for ax in axes[:, c]:
            ax.set_xscale("log")
            ax.set_xticks([1e3 * t for t in doc["settings"]["ts"]], [f"{1e3 * t:g}" for t in doc["settings"]["ts"]])
            ax.minorticks_off()
            ax.grid(alpha=0.3)
    axes[0, -1].legend(fontsize=8, loc="lower left")
    s = doc["settings"]
    fig.suptitle(f"{s['model']}, AFTC in the firmware loop: {s['n']} initial states from the box, "
                 f"{s['t_final']:g} s, settled: ||x|| < {s['settle_tol']} to the end, for at least "
                 f"{s['settle_dwell']:g} s", fontsize=10)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=500, help="initial states per run (default: %(default)s)")
    p.add_argument("--ts", type=float, nargs="+", default=list(TS), help="sample periods in s")
    p.add_argument("--rho", type=float, nargs="+", default=list(RHOS), help="boundary-layer widths")
    p.add_argument("--model", default="hps")
    p.add_argument("--t-final", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("out/mc_vs_ts"))
    p.add_argument("--replot", action="store_true",
                   help="draw the table and the figure again from DIR/montecarlo_vs_ts.json, running nothing")
    args = p.parse_args(argv)
    if args.replot:
        doc = json.loads((args.out / "montecarlo_vs_ts.json").read_text())
    else:
        doc = run(args)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "montecarlo_vs_ts.json").write_text(json.dumps(doc, indent=2) + "\n")
    (args.out / "montecarlo_vs_ts.md").write_text(table(doc) + "\n")
    figure(doc, args.out / "montecarlo_vs_ts.png")
    print(table(doc))
    print(f"wrote {args.out}/montecarlo_vs_ts.json, .md and .png ({doc['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
