"""Does a peer compute the same thing? Final states against a reference, and the settled fraction.

The exact sign law switches on the last bit of ``s``, so two correct
implementations that round differently can part by more than rounding; the
check therefore reports how far and how many, not only a yes or no.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Agreement", "compare", "SIGN_TOL", "BOUNDARY_TOL", "SINGLE_TOL"]

#: Exact sign law, the same fixed-step RK4: x absolute, estimates relative.
SIGN_TOL = 1e-12
#: Boundary layer, an adaptive solver against fixed-step RK4: x and estimates absolute.
BOUNDARY_TOL = 1e-5
#: Single precision against double, sign law: x absolute, estimates relative. The final states sit in
#: the sliding band at the origin, where float and double chatter differently (by up to the band's
#: size, about 1e-4 in x here), so the check is at the settle tolerance: the same answer, not the same bits.
SINGLE_TOL = 1e-3


@dataclass
class Agreement:
    reference: str
    n: int
    max_dx: float          # max |x - x_ref| over (x1, x2)
    max_db: float          # max |b_hat - b_ref| / |b_ref| (sign) or absolute (boundary)
    n_identical: int       # bit-identical x and b_hat
    n_beyond: int          # trajectories beyond the tolerance
    tol: float
    settled: int           # ||x_final|| < settle_tol
    settled_ref: int
    ok: bool

    def text(self) -> str:
        if self.n_identical == self.n:
            core = f"bit-identical {self.n}/{self.n}"
        else:
            core = f"max dx {self.max_dx:.0e}, max db{'/b' if self.tol != BOUNDARY_TOL else ''} {self.max_db:.0e}"
            if self.tol == SINGLE_TOL:
                core = f"single: {core} (tol {self.tol:g})"
            if self.n_beyond:
                core += f", {self.n_beyond}/{self.n} beyond {self.tol:g}"
        verdict = "ok" if self.ok else "DIFFERS"
        return f"{verdict}: {core}; settled {self.settled}/{self.settled_ref} (vs {self.reference})"

    def as_dict(self) -> dict:
        return asdict(self)


def compare(xa, xa_ref, *, reference: str, boundary: bool, settle_tol: float, single: bool = False) -> Agreement:
    """Compare final ``(x1, x2, ., b0_hat, b1_hat)`` rows (n x 5; column 2, z, is ignored).

    ``single``: the row ran in single precision (sign law): tolerance :data:`SINGLE_TOL`.
    """
    xa = np.asarray(xa, dtype=float)
    ref = np.asarray(xa_ref, dtype=float)
    if xa.shape[0] != ref.shape[0]:
        raise ValueError(f"peer has {xa.shape[0]} trajectories, reference {ref.shape[0]}")
    x, xr = xa[:, :2], ref[:, :2]
    b, br = xa[:, 3:5], ref[:, 3:5]
    dx = np.abs(x - xr).max(axis=1)
    if boundary:
        db = np.abs(b - br).max(axis=1)
        tol = BOUNDARY_TOL
    else:
        db = (np.abs(b - br) / np.maximum(np.abs(br), np.finfo(float).tiny)).max(axis=1)
        tol = SINGLE_TOL if single else SIGN_TOL
    bad = ~((dx <= tol) & (db <= tol))          # NaN counts as beyond
    identical = np.all(x == xr, axis=1) & np.all(b == br, axis=1)
    settled = int(np.sum(np.hypot(x[:, 0], x[:, 1]) < settle_tol))
    settled_ref = int(np.sum(np.hypot(xr[:, 0], xr[:, 1]) < settle_tol))
    return Agreement(reference=reference, n=len(xa), max_dx=float(np.max(dx, initial=0)),
                     max_db=float(np.max(db, initial=0)), n_identical=int(identical.sum()),
                     n_beyond=int(bad.sum()), tol=tol, settled=settled, settled_ref=settled_ref,
                     ok=bool(not bad.any() and settled == settled_ref))
