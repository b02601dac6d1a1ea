"""The SIMD generator drops the zero guards of ``signed_power`` and ``safe_norm`` only where the value allows it.

Both evaluate at a safe argument (1 where the argument is 0) and select 0, for a finite *derivative*; the kernel
needs values only. The rewritten instruction list is evaluated here by a small numpy interpreter and compared
with CasADi's own evaluation of the same Function, at exactly 0, -0, tiny, ordinary, infinite and NaN
arguments; a guarded value that does not vanish at 0 (``cos`` of the safe argument) must keep its guard.
"""

import math

import casadi as ca
import numpy as np
import pytest

from aftc_sym import paper_closed_loop
from aftc_sym.controllers._power import safe_norm, signed_power
from codegen.simd import SimdBatch
from codegen.simd._generate import _SELECT, _Graph, generate_simd
from codegen.verify import reference_batch

ROLES = {"t": "time", "xa": "state", "p_plant": "param", "dt": "step"}
POINTS = [0.0, -0.0, 5e-324, -1e-300, 0.3, -2.5, math.inf, -math.inf, math.nan]


def _function(outs):
    t, xa, p, dt = ca.SX.sym("t"), ca.SX.sym("xa", 2), ca.SX.sym("p_plant", 1), ca.SX.sym("dt")
    y = outs(xa, p)
    return ca.Function("f", [t, xa, p, dt], [ca.vertcat(*y)], list(ROLES), ["xa_next"])


def _evaluate(g: _Graph, xa, p):
    """The live nodes of ``g`` in IEEE double arithmetic (numpy scalars), as the emitted C computes them."""
    with np.errstate(all="ignore"):
        val = {}
        for i in sorted(g.live):
            n = g.nodes[i]
            a = [val.get(k) for k in n.args]
            if n.op == ca.OP_CONST:
                v = np.float64(n.const)
            elif n.op == ca.OP_INPUT:
                v = np.float64({"state": xa, "param": p}[n.ref[0]][n.ref[1]]) if n.ref[0] in ("state", "param") \
                    else np.float64(0.0)
            elif n.power is not None:
                e = n.power
                v = np.float64(a[0]) ** float(e) if e.denominator != 3 else np.cbrt(a[0] ** e.numerator)
            elif n.op == _SELECT:
                v = (val[n.args[1]] if _truth(g, n.args[0], val) else val[n.args[2]]) + 0.0
            elif n.op == ca.OP_IF_ELSE_ZERO:
                v = val[n.args[1]] if _truth(g, n.args[0], val) else np.float64(0.0)
            else:
                v = {ca.OP_ASSIGN: lambda: a[0], ca.OP_MUL: lambda: a[0] * a[1], ca.OP_ADD: lambda: a[0] + a[1],
                     ca.OP_SQ: lambda: a[0] * a[0], ca.OP_SQRT: lambda: np.sqrt(a[0]), ca.OP_FABS: lambda: abs(a[0]),
                     ca.OP_COS: lambda: np.cos(a[0]), ca.OP_COPYSIGN: lambda: np.copysign(a[0], a[1]),
                     ca.OP_SIGN: lambda: np.float64(-1.0) if a[0] < 0 else (np.float64(1.0) if a[0] > 0 else a[0]),
                     ca.OP_EQ: lambda: np.float64(a[0] == a[1]), ca.OP_NOT: lambda: np.float64(not a[0]),
                     }[n.op]()
            val[i] = np.float64(v)
        return [val[g.outputs[(0, k)]] for k in range(len([k for k in g.outputs if k[0] == 0]))]


def _truth(g, i, val):
    """The truth of condition node ``i`` (comparisons used as conditions are not live values)."""
    n = g.nodes[i]
    if n.op == ca.OP_EQ:
        return val[n.args[0]] == val[n.args[1]]
    if n.op == ca.OP_NOT:
        return not _truth(g, n.args[0], val)
    return bool(val[i])


def _graph(f, cheap=True):
    return _Graph(f, ROLES, {"param": set()}, cheap_powers=cheap)


class _Guarded(_Graph):
    """The generator's graph with the guards kept: the same instruction list before the rewrite."""

    def _drop_safe_arguments(self):
        return 0


def _same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_guards_that_vanish_at_zero_go_and_the_values_stay():
    # the signed powers of Eq. (6) with the two exponents of the paper, a gain outside, and a norm times a state
    f = _function(lambda x, p: [3.0 * signed_power(x[0], 0.5), signed_power(x[1], 2 / 3),
                                p[0] * safe_norm(x), safe_norm(x) * x[1]])
    g = _graph(f)
    assert g.n_unguarded == 4
    ops = {g.nodes[i].op for i in g.live}
    assert ca.OP_COPYSIGN in ops and ca.OP_SIGN not in ops and _SELECT not in ops
    kept = _Guarded(f, ROLES, {"param": set()}, cheap_powers=True)
    assert kept.n_unguarded == 0
    for x0 in POINTS:
        for x1 in POINTS:
            want = [float(v) for v in np.asarray(f(0.0, [x0, x1], [1.5], 1e-3)).ravel()]
            got = _evaluate(g, [x0, x1], [1.5])
            before = _evaluate(kept, [x0, x1], [1.5])
            assert len(got) == 4
            for k, (u, b, w) in enumerate(zip(got, before, want)):
                assert _same(u, b), (x0, x1, k, u, b)          # the rewrite alone changes no value
                # against CasADi: cbrt(r*r) is exact to an ulp against pow(r, 2/3), except where r*r
                # underflows (the cheaper power's own limit, with or without the guards)
                tiny = k == 1 and 0 < abs(x1) < 1e-150
                assert tiny or _same(u, w) or (k == 1 and abs(u - w) <= 4e-16 * abs(w)), (x0, x1, k, u, w)


def test_a_guard_whose_value_does_not_vanish_at_zero_stays():
    # planted: the guarded value is cos(safe argument), 1 at x = 0, so x == 0 ? 0 : cos(x) is not cos(x)
    def outs(x, p):
        zero = x[0] == 0
        return [ca.if_else(zero, 0, ca.cos(ca.if_else(zero, 1, x[0]))), signed_power(x[1], 0.5)]

    f = _function(outs)
    g = _graph(f)
    assert g.n_unguarded == 1                    # the signed power only
    got = _evaluate(g, [0.0, 0.0], [1.0])
    assert got[0] == 0.0 and got[1] == 0.0
    assert _graph(f, cheap=False).n_unguarded == 0   # CasADi's operations one for one: nothing dropped


def test_paper_kernel_without_guards_matches_casadi_from_exact_zeros(tmp_path):
    cl = paper_closed_loop()
    src = generate_simd(cl)
    assert src.counts["unguarded"] > 0 and "copysign(" in src.c
    # portable (strict IEEE) build; initial states with exact zeros in x1, x2 and both
    x0 = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [-0.0, 0.5], [0.7, -0.0], [2.0, -1.5]])
    kern = SimdBatch(cl, portable=True, cache_dir=tmp_path)
    res = kern.batch(x0, t_final=0.2, dt=1e-3, progress=False)
    ref, _ = reference_batch(cl, x0, t_final=0.2, dt=1e-3)
    got = np.hstack([res.x_final, res.b_hat_final])
    want = np.hstack([ref[:, :2], ref[:, 3:]])
    assert np.max(np.abs(got - want)) <= 1e-12, np.max(np.abs(got - want))
