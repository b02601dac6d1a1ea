"""Measuring a peer and checking its result: shared by run.py and ablation.py."""

from __future__ import annotations

import sys

from _agreement import compare
from _timing import repeat
from peers import Unavailable

__all__ = ["check", "log", "measure"]


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def measure(peer, problem, repeats: int) -> dict:
    n = min(problem.n_traj, peer.max_traj or problem.n_traj)
    steps = min(problem.n_steps, peer.max_steps or problem.n_steps)
    row = {"key": peer.key, "label": peer.label, "threads": peer.threads, "switch": peer.switch,
           "n_traj": n, "n_steps": steps, "subset": (n, steps) != (problem.n_traj, problem.n_steps)}
    try:
        peer.setup(problem)
        work = peer.bind(problem, problem.x0[:n], steps)
        result, timing = repeat(work, repeats)
    except Unavailable as exc:
        row.update(status=str(exc), flags=peer.flags, note=peer.note)
        return row
    except Exception as exc:  # a broken peer is a row in the table, never a crash of the benchmark
        row.update(status=f"failed: {type(exc).__name__}: {exc}", flags=peer.flags, note=peer.note)
        return row
    scale = 1e9 / (n * steps)
    row.update(status="ok", runs_s=timing.runs, best_s=timing.best, median_s=timing.median,
               ns_best=timing.best * scale, ns_median=timing.median * scale, flags=peer.flags,
               note=peer.note, info=dict(peer.info))
    row["_result"] = result
    return row


def check(rows, problem, reference, n_check: int) -> None:
    """Fill each row's agreement against the symbolic model (and the compiled batch where both are full)."""
    by_key = {r["key"]: r for r in rows}
    compiled = by_key.get("compiled-1")
    compiled_ok = compiled is not None and compiled["status"] == "ok" and not compiled["subset"]
    for r in rows:
        if r["status"] != "ok":
            continue
        res = r["_result"].xa_final
        if r["key"].startswith("casadi-vm"):
            r["check"] = "is the symbolic reference"
            r["agreement"] = None
            continue
        m = min(r["n_traj"], n_check)
        ref = reference.get(r["switch"], m, r["n_steps"])
        a = compare(res[:m], ref, reference="CasADi VM" + (" boundary-layer RK4" if r["switch"] == "boundary"
                                                           else ""),
                    boundary=r["switch"] == "boundary", settle_tol=problem.settle_tol)
        r["agreement"] = a.as_dict()
        r["check"] = a.text()
        if compiled_ok and r["key"] != "compiled-1" and not r["subset"] and r["switch"] == "sign":
            b = compare(res, compiled["_result"].xa_final, reference="compiled batch", boundary=False,
                        settle_tol=problem.settle_tol)
            r["agreement_compiled"] = b.as_dict()
            r["check"] += (f"; vs compiled batch: {b.n_identical}/{b.n} identical, {b.n_beyond} beyond "
                           f"{b.tol:g}" + (f" (max dx {b.max_dx:.0e}, max db/b {b.max_db:.0e})" if b.n_beyond
                                          else ""))
