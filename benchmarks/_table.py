"""The results table, as Markdown so that the README can hold the output as printed."""

from __future__ import annotations

import math

__all__ = ["format_table"]


def _num(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    if v >= 100:
        return f"{v:,.0f}"
    if v >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


def _ratio(v, base) -> str:
    if v is None or base is None:
        return "-"
    r = v / base
    return f"{r:,.0f}x" if r >= 100 else (f"{r:.1f}x" if r >= 10 else f"{r:.2f}x")


def format_table(rows: list, baselines: dict, per_row: tuple | None = None) -> str:
    """``rows``: dicts of run.py; ``baselines``: column title -> ns of the row it divides by;
    ``per_row``: ``(title, row -> ns or None)``, a column that divides each row by a row chosen for it."""
    extra = [f"/ {per_row[0]}"] if per_row else []
    head = ["implementation", "threads", "measured on (traj x steps)", "best ns", "median ns",
            *[f"/ {k}" for k in baselines], *extra, "agreement"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        if r["status"] != "ok":
            cells = [r["label"], str(r["threads"]), r["status"], "-", "-", *["-" for _ in baselines],
                     *["-" for _ in extra], "-"]
        else:
            scaled = " (subset, scaled)" if r["subset"] else ""
            cells = [r["label"], str(r["threads"]), f"{r['n_traj']:,} x {r['n_steps']:,}{scaled}",
                     _num(r["ns_best"]), _num(r["ns_median"]),
                     *[_ratio(r["ns_best"], b) for b in baselines.values()],
                     *([_ratio(r["ns_best"], per_row[1](r))] if per_row else []), r["check"]]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)
