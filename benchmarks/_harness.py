"""Measuring a peer and checking its result: shared by run.py and ablation.py."""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from _agreement import compare
from peers import Unavailable

__all__ = ["check", "flushes_subnormals", "log", "make_probe", "measure_all"]


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def flushes_subnormals() -> bool:
    """True when this thread flushes subnormal numbers to zero (FTZ/DAZ set in MXCSR).

    GCC links ``crtfastmath.o`` into anything linked with ``-ffast-math``, shared
    libraries included, and its constructor sets FTZ/DAZ for the loading
    process; the check tells which peer did it.
    """
    tiny = np.array([1e-300])
    return bool((tiny * 1e-10)[0] == 0.0)


def make_probe(problem, *, n_traj: int = 200, n_steps: int = 500):
    """A speed probe: the hand-written C, one thread, ``n_traj x n_steps`` (tens of ms); None without a compiler.

    Returns a callable giving ns per trajectory-step, best of two runs.
    """
    from peers import HandwrittenC

    peer = HandwrittenC("probe", "speed probe", cflags=("-std=c99", "-O2"))
    try:
        peer.setup(problem)
    except Unavailable:
        return None
    work = peer.bind(problem, problem.x0[:n_traj], n_steps)

    def probe() -> float:
        best = float("inf")
        for _ in range(2):
            t0 = time.perf_counter()
            work()
            best = min(best, time.perf_counter() - t0)
        return 1e9 * best / (n_traj * n_steps)

    return probe


def _prepare(peer, problem):
    """``(row, work)``: the row's fixed fields, and the bound work (None when the peer cannot run)."""
    n = min(problem.n_traj, peer.max_traj or problem.n_traj)
    steps = min(problem.n_steps, peer.max_steps or problem.n_steps)
    row = {"key": peer.key, "label": peer.label, "threads": peer.threads, "switch": peer.switch,
           "precision": peer.precision,
           "n_traj": n, "n_steps": steps, "subset": (n, steps) != (problem.n_traj, problem.n_steps),
           "runs_s": []}
    try:
        peer.setup(problem)
        work = peer.bind(problem, problem.x0[:n], steps)
    except Unavailable as exc:
        row.update(status=str(exc), flags=peer.flags, note=peer.note)
        return row, None
    except Exception as exc:  # a broken peer is a row in the table, never a crash of the benchmark
        row.update(status=f"failed: {type(exc).__name__}: {exc}", flags=peer.flags, note=peer.note)
        return row, None
    row.update(status="ok", flags=peer.flags, note=peer.note)
    return row, work


def measure_all(peers, problem, repeats: int, *, before_setup=None, probe=None) -> list:
    """Set every peer up, then time them in rounds: each round runs every peer once.

    On a shared machine a burst of other work then slows one run of many peers
    rather than every run of one peer, and the best of the rounds is the least
    disturbed. ``before_setup(peer, rows_so_far)`` may adjust a peer (flags)
    from the rows already set up. ``probe()``, if given, is a small fixed piece
    of work timed (in ns per trajectory-step) right before every run and stored
    with it (``row["probe_ns"]``): how fast the machine was at that moment.
    """
    prepared = []
    for peer in peers:
        if before_setup is not None:
            before_setup(peer, [r for r, _ in prepared])
        log(f"  set up {peer.key} ...")
        ftz_before = flushes_subnormals()
        row, work = _prepare(peer, problem)
        if flushes_subnormals() and not ftz_before:
            row["note"] = ((row.get("note") or "") + " loading it turned on flush-to-zero of subnormals (FTZ/DAZ) "
                           "for the whole process, so every row timed after it ran with FTZ/DAZ on").strip()
        if work is None:
            log(f"  {peer.key}: {row['status']}")
        prepared.append((row, work))
    for rnd in range(max(1, repeats)):
        log(f"round {rnd + 1} of {repeats}")
        for (row, work), peer in zip(prepared, peers):
            if work is None or row["status"] != "ok":
                continue
            try:
                if probe is not None:
                    row.setdefault("probe_ns", []).append(probe())
                t0 = time.perf_counter()
                result = work()
                wall = time.perf_counter() - t0
            except Exception as exc:  # noqa: BLE001 -- reported in the row
                row["status"] = f"failed: {type(exc).__name__}: {exc}"
                continue
            row["runs_s"].append(wall)
            row["_result"] = result
            log(f"  {peer.key}: {1e9 * wall / (row['n_traj'] * row['n_steps']):.2f} ns per trajectory-step")
    for (row, _), peer in zip(prepared, peers):
        if row["status"] != "ok":
            continue
        scale = 1e9 / (row["n_traj"] * row["n_steps"])
        best, median = min(row["runs_s"]), statistics.median(row["runs_s"])
        row.update(best_s=best, median_s=median, ns_best=best * scale, ns_median=median * scale,
                   info=dict(peer.info))
    return [r for r, _ in prepared]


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
        single = r.get("precision") == "single"
        a = compare(res[:m], ref, reference="CasADi VM" + (" boundary-layer RK4" if r["switch"] == "boundary"
                                                           else ""),
                    boundary=r["switch"] == "boundary", settle_tol=problem.settle_tol, single=single)
        r["agreement"] = a.as_dict()
        r["check"] = a.text()
        if compiled_ok and r["key"] != "compiled-1" and not r["subset"] and r["switch"] == "sign":
            b = compare(res, compiled["_result"].xa_final, reference="compiled batch", boundary=False,
                        settle_tol=problem.settle_tol, single=single)
            r["agreement_compiled"] = b.as_dict()
            r["check"] += (f"; vs compiled batch: {b.n_identical}/{b.n} identical, {b.n_beyond} beyond "
                           f"{b.tol:g}" + (f" (max dx {b.max_dx:.0e}, max db/b {b.max_db:.0e})" if b.n_beyond
                                          else ""))
