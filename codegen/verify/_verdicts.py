"""The settled-verdict comparison of ``aftc verify``, in one place: which trajectories are clear, and the rows.

A trajectory's verdict (settled or not, by the batch back ends' settle time
at :data:`codegen.SETTLE_TOL`) can only be compared between two correct
implementations where it does not hang on rounding. The reference (CasADi's
code in double) is run with the tolerance halved and doubled as well, and a
trajectory is

* **clearly settled** when it is below half the tolerance from ``t_final -
  window`` (or earlier) to the end;
* **clearly not settled** when it stays at or above twice the tolerance
  over the whole final window (or is not finite);
* **marginal** otherwise: still converging, or chattering across the
  tolerance in the final window.

Clear verdicts must be equal. Where most trajectories are marginal (the sign
law's band at this ``dt`` sits on the tolerance) the per-trajectory
comparison is "not applicable" and the settled fractions are compared
instead, paired (McNemar): with ``b`` trajectories settled only by the
kernel and ``c`` only by the reference, ``|b - c| <= MCNEMAR_Z sqrt(b + c)``,
or the fractions within :data:`FRACTION_TOL` of each other (a float kernel
may chatter a little differently inside the band; one that computes
something else moves the fraction by far more).
"""

from __future__ import annotations

import math

import numpy as np

from .._batch_result import SETTLE_TOL
from ._common import Comparison

__all__ = ["SETTLE_TOLS", "MCNEMAR_Z", "FRACTION_TOL", "final_window", "verdict_classes", "verdict_rows"]

#: The reference's tolerances: halved, the batch's own, doubled.
SETTLE_TOLS = (0.5 * SETTLE_TOL, SETTLE_TOL, 2.0 * SETTLE_TOL)
#: Largest admissible McNemar statistic (about 3 standard deviations).
MCNEMAR_Z = 3.0
#: Or the settled fractions within this of each other (absolute).
FRACTION_TOL = 0.01


def final_window(t_final: float) -> float:
    """The final window: 0.5 s or 10 % of the horizon, whichever is smaller."""
    return min(0.5, 0.1 * float(t_final))


def verdict_classes(ref_settle: np.ndarray, window_min: np.ndarray, t_final: float) -> tuple:
    """``(clearly settled, clearly not, marginal)`` boolean arrays from the reference.

    ``ref_settle`` is ``(N, 3)``: settle times at :data:`SETTLE_TOLS` (NaN: not
    settled); ``window_min`` the smallest ``||x||`` over the final window.

    Examples
    --------
    >>> st = np.array([[1.0, 0.9, 0.8], [np.nan, 9.9, 9.0], [np.nan, np.nan, np.nan]])
    >>> [c.tolist() for c in verdict_classes(st, np.array([1e-5, 8e-4, 3e-3]), 10.0)]
    [[True, False, False], [False, False, True], [False, True, False]]
    """
    half = ref_settle[:, 0]
    with np.errstate(invalid="ignore"):
        clear_settled = np.isfinite(half) & (half <= t_final - final_window(t_final))
        clear_not = ~(window_min < SETTLE_TOLS[2])         # a NaN norm counts as not settled
    return clear_settled, clear_not, ~(clear_settled | clear_not)


def verdict_rows(section: str, name: str, got_settle: np.ndarray, got_finite: np.ndarray, ref_settle: np.ndarray,
                 window_min: np.ndarray, *, t_final: float, note: str, repro: str = "", x0=None) -> list:
    """The verdict rows of a kernel against the reference (settle times ``(N,)`` against ``(N, 3)``)."""
    n = got_settle.size
    clear_s, clear_n, marginal = verdict_classes(ref_settle, window_min, t_final)
    got, ref = np.isfinite(got_settle), np.isfinite(ref_settle[:, 1])
    clear = clear_s | clear_n
    differ = clear & (got != ref)
    w = final_window(t_final)
    counts = (f"{int(clear_s.sum())} clearly settled (below {SETTLE_TOLS[0]:g} over the last {w:g} s), "
              f"{int(clear_n.sum())} clearly not (||x|| >= {SETTLE_TOLS[2]:g} over the last {w:g} s), "
              f"{int(marginal.sum())} marginal; "
              f"settled {int(got.sum())} (reference {int(ref.sum())})")
    worst = None
    if differ.any():
        j = int(np.nonzero(differ)[0][0])
        worst = dict(where=f"trajectory {j}", t=float(t_final), output="settled", value=float(got_settle[j]),
                     reference=float(ref_settle[j, 1]))
        if x0 is not None:
            worst["x"] = [float(v) for v in x0[j]]
    finite = bool(got_finite.all())
    rows = []
    if marginal.sum() > 0.5 * n:
        rows.append(Comparison(section, f"{name}: settled (clear verdicts)", int(clear.sum()), float(differ.sum()),
                               float(differ.sum()) / max(int(clear.sum()), 1), finite, "not applicable",
                               f"{note}; most trajectories marginal, per-trajectory verdicts not compared: {counts}",
                               worst=worst, repro=repro))
        b, c = int(np.sum(got & ~ref)), int(np.sum(ref & ~got))
        z = abs(b - c) / math.sqrt(b + c) if b + c else 0.0
        rows.append(Comparison(section, f"{name}: settled fraction", n, float(abs(b - c)), abs(b - c) / max(n, 1),
                               finite and (z <= MCNEMAR_Z or abs(b - c) <= FRACTION_TOL * n),
                               f"z <= {MCNEMAR_Z:g} or {FRACTION_TOL:g}",
                               f"{note}; settled {got.mean():.4f} against {ref.mean():.4f}: {b} settled by the kernel "
                               f"alone, {c} by the reference alone, z = {z:.2f}", repro=repro))
    else:
        rows.append(Comparison(section, f"{name}: settled (clear verdicts)", int(clear.sum()), float(differ.sum()),
                               float(differ.sum()) / max(int(clear.sum()), 1), finite and not differ.any(),
                               "equal, all finite",
                               f"{note}; {counts}; marginal verdicts changed: {int(np.sum(marginal & (got != ref)))}",
                               worst=worst, repro=repro))
    return rows
