"""Rows of several ``aftc drift`` runs in one figure: the estimate ``b0_hat`` and the band of ``||x||`` per hour.

Each argument names a row of a run's ``drift.json`` and its label,
``FOLDER:ROW=LABEL`` (``ROW`` one of the run's variants: ``as given``,
``dead zone 0.005``, ``leakage 0.01``, ...). The figure of
``docs/switching.md`` (the implicit law with both adaptation variants beside
the sign law's rows) is::

    aftc drift --out out/drift
    aftc drift --switch implicit --adapt measured --out out/drift_im_measured
    aftc drift --switch implicit --adapt predicted --out out/drift_im_predicted
    python docs/examples/drift_figure.py --out docs/figures/drift_implicit.png \\
        "out/drift:as given=sign, as given (the paper's law)" "out/drift:leakage 0.01=sign, leakage 0.01" \\
        "out/drift_im_measured:as given=implicit, adaptation on the measured |s_k|" \\
        "out/drift_im_predicted:as given=implicit, adaptation on the predicted |s_k+1|"
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _row(spec: str):
    where, sep, label = spec.partition("=")
    folder, sep2, row = where.rpartition(":")
    if not sep or not sep2 or not folder or not row or not label:
        raise argparse.ArgumentTypeError(f"expected FOLDER:ROW=LABEL, got {spec!r}")
    data = json.loads((Path(folder) / "drift.json").read_text())
    rows = {r["variant"]: r for r in data["results"]}
    if row not in rows:
        raise argparse.ArgumentTypeError(f"{folder}/drift.json has no row {row!r}; it has {', '.join(rows)}")
    return data, rows[row], label


def figure(rows, path) -> None:
    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7.2), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for k, (data, r, label) in enumerate(rows):
        t = np.asarray(r["t"]) / 3600.0
        b = np.asarray(r["b_hat"])
        line, = ax1.plot(t, b[:, 0], lw=1.3, label=label, ls="-" if k % 2 == 0 else "--")
        ph = [np.nan if v is None else v for v in r["x_norm_max_per_hour"]]
        ax2.plot(np.arange(1, len(ph) + 1), ph, marker="o", ms=4, lw=1.3, color=line.get_color(),
                 ls=line.get_linestyle(), label=label)
    ax1.set_yscale("log")
    ax1.set_ylabel("b0_hat (log scale)")
    ax2.set_yscale("log")
    ax2.set_ylabel("max ||x|| in each hour")
    ax2.set_xlabel("time (h)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
    # one legend, where the lower panel has no data (the colours and styles are the same in both panels)
    ax2.legend(fontsize=8, loc="center right")
    d = rows[0][0]
    fig.suptitle(f"{d['hours']:g} h at Ts = {d['ts']:g} s with measurement noise std "
                 f"({', '.join(f'{v:g}' for v in d['noise'])}): the sign and the implicit switching laws", fontsize=11)
    fig.savefig(path, dpi=100)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rows", type=_row, nargs="+", metavar="FOLDER:ROW=LABEL")
    p.add_argument("--out", type=Path, required=True, metavar="PNG")
    args = p.parse_args(argv)
    figure(args.rows, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
