"""The error model behind the function checks: how far rounding alone can move the reference.

A correct compiled function rounds differently from CasADi's virtual machine
at most by what rounding its inputs and intermediate values by a few units
in the last place does. Where the function is well-conditioned that is a few
``eps |value|`` and the fixed relative tolerance (1e-12 in double) is the
binding one; where it is ill-conditioned -- ``sign(S)`` with ``S = X2 + Z``
of two numbers that nearly cancel, ``tan`` near its pole, a signed power at
0 -- a few ulps move the value by much more, and a fixed tolerance would fail
correct code. So each reference value comes with its own sensitivity: the
same symbolic Function evaluated at :data:`PERTURBATIONS` copies of the
inputs, each element multiplied by ``1 + j eps`` with ``j`` a random integer
in ``[-PERTURB_ULPS, PERTURB_ULPS]`` (``eps`` of double, or of float for the
single-precision step); the sensitivity is the largest change seen. An
element passes when

    |value - reference| <= max(rtol |reference|, SENS_FACTOR * sensitivity) + atol

Wrong code (a wrong constant, a wrong operation) changes values by far more
than rounding of the inputs at nearly every point, so it still fails; only
the elements where the reference itself is ill-conditioned are widened, and
the table counts them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["PERTURBATIONS", "PERTURB_ULPS", "SENS_FACTOR", "EPS64", "EPS32", "PerturbedReference"]

#: Perturbed copies of the inputs per point.
PERTURBATIONS = 4
#: Each input element moves by at most this many ulps (of double, or of float for single precision).
PERTURB_ULPS = 4
#: The compiled value may differ from the reference by this many times the largest change seen.
SENS_FACTOR = 4.0
EPS64 = float(np.finfo(np.float64).eps)
EPS32 = float(np.finfo(np.float32).eps)


class PerturbedReference:
    """A symbolic Function evaluated at a point and at perturbed copies of it, in one mapped call.

    Examples
    --------
    >>> x = ca.SX.sym("x")
    >>> f = ca.Function("f", [x], [ca.sign(x - 1), x * 2], ["x"], ["s", "y"])
    >>> ref, sens = PerturbedReference(f)(np.random.default_rng(0), EPS64, x=1.0)
    >>> float(ref["s"][0]), float(sens["s"][0]) > 0.5, float(sens["y"][0]) < 1e-14
    (0.0, True, True)
    """

    def __init__(self, f: ca.Function, copies: int = PERTURBATIONS):
        self.f = f
        self.copies = int(copies)
        self.fm = f.map(self.copies + 1)

    def __call__(self, rng: np.random.Generator, eps: float, **inputs) -> tuple:
        """``(reference, sensitivity)``: dicts of output name to flat (column-major) arrays."""
        f = self.f
        args = {}
        for k, v in inputs.items():
            base = np.atleast_1d(np.asarray(v, dtype=float)).reshape(f.size_in(k), order="F").ravel(order="F")
            j = rng.integers(-PERTURB_ULPS, PERTURB_ULPS + 1, (base.size, self.copies))
            cols = np.hstack([base[:, None], base[:, None] * (1.0 + j * eps)])
            args[k] = ca.DM(cols)
        res = self.fm.call(args)
        ref, sens = {}, {}
        for k in f.name_out():
            m = np.asarray(res[k])
            size = f.size_out(k)[0] * f.size_out(k)[1]
            # a mapped output is the outputs of the copies side by side: (rows, copies * cols)
            r_, c_ = f.size_out(k)
            cols = m.reshape(r_, c_, self.copies + 1, order="F").reshape(size, self.copies + 1, order="F")
            r = cols[:, 0]
            with np.errstate(invalid="ignore"):
                d = np.abs(cols[:, 1:] - r[:, None])
            # a reference that turns non-finite under a few ulps has no tolerance to offer but "anything"
            d = np.where(np.isfinite(r)[:, None] & ~np.isfinite(cols[:, 1:]), np.inf, d)
            d = np.where(np.isnan(d) & ~np.isfinite(r)[:, None], 0.0, d)
            ref[k], sens[k] = r, d.max(axis=1) if self.copies else np.zeros_like(r)
        return ref, sens
