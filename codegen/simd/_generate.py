"""A second C generator beside CasADi's: a SIMD batch kernel walked from the SX graph.

CasADi's generated code evaluates the scalar closed-loop step once per
trajectory through its work arrays; compilers do not vectorise that across
trajectories. This generator reads the instruction list of the SX Function
``cl.rk4_step_function()`` (operation, inputs, outputs, constants) and writes
C99 in the layout that vectorises:

* states as a structure of arrays (one array per state component), the time
  loop outside and the trajectory loop inside under ``#pragma omp simd``;
* every instruction is classified by what it depends on: *once* (constants,
  ``dt`` and batch-shared parameters), *per step* (also the time ``t``) and
  *per trajectory* (the state or per-trajectory parameters). Once-values are
  computed at the start of a block, per-step values once per step for the
  whole block (``h cos(w t)``, the disturbance's time functions, at
  ``t``, ``t + dt/2`` and ``t + dt``), only the rest inside the trajectory loop;
* identical instructions are merged (value numbering: CasADi repeats, e.g.,
  ``sin(x1)`` and the RK4 stage times), which changes no value; CasADi's
  ``if_else`` (``c ? a : 0`` plus ``!c ? b : 0``) becomes one select, and a
  comparison used only as a condition stays a mask instead of a 0/1 double;
* constant exponents with cheaper exact forms become ``sqrt``/``cbrt`` and
  multiplications (``pow(r, 2/3)`` -> ``cbrt(r*r)`` where ``r >= 0`` is known);
* the zero guards that give the signed power and the norm a finite derivative
  at 0 (a safe argument and a select) go where the value provably does not
  need them, and ``sign(x) |x|^a`` becomes ``copysign(|x|^a, x)``;
* trajectories are split into blocks; each OpenMP thread takes whole blocks and
  runs the whole time loop over a block, so there is no barrier per step;
* each trajectory's settle step (the last step with ``||x|| >= tol``) is
  tracked inside the loop; a decimated history of chosen trajectories is
  copied out every k-th step, outside the vector loop;
* non-finite final states are found with integer operations on the bit
  pattern, which ``-ffast-math`` cannot remove;
* ``precision="single"`` writes the trajectory loop in float (``sqrtf``,
  ``2.f``, float arrays) while the once- and per-step values stay double and
  are rounded to float where the loop reads them.

Works for any :class:`aftc_sym.ClosedLoop`: nothing here knows the plant or
the controller. The plant's parameters (``p_plant``) and the controller's
(``p_model``) are separate inputs; each parameter of either is read as one
scalar for the whole batch unless named as varying per trajectory.

The graph walked is the whole RK4 step, not the right-hand side with the
stages written here: the step is the same Function the rest of the toolkit
integrates with, so the kernel repeats CasADi's operations one for one (built
without fast-math and with ``cheap_powers=False`` it reproduces CasADi's
evaluation bit for bit), and the time-only part of all four stages
(``t + dt/2`` shared by stages 2 and 3, ``dt/2``, ``dt/6``) falls out of the
same dependency analysis.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import casadi as ca

from aftc_sym import ModelTypeError, ParameterError

__all__ = ["PRECISIONS", "SIMD_GENERATOR_VERSION", "SimdPlan", "SimdSource", "UnsupportedOperation",
           "check_precision", "generate_simd", "plan_simd", "simd_generator"]

#: Bumped whenever the emitted C changes for the same model and options.
SIMD_GENERATOR_VERSION = "4"

# Dependency levels of a value.
ONCE, STEP, TRAJ = 0, 1, 2
_LEVEL_NAMES = ("once", "step", "traj")


class UnsupportedOperation(ModelTypeError):
    """The SX graph holds an operation the SIMD generator has no C form for."""


def _opname(code: int) -> str:
    for k in dir(ca):
        if k.startswith("OP_") and getattr(ca, k) == code:
            return k
    return f"op {code}"


# C forms of the elementwise operations, as in CasADi's own generated code.
_UNARY = {
    ca.OP_ASSIGN: "{0}", ca.OP_NEG: "(-{0})", ca.OP_TWICE: "(2.*{0})", ca.OP_SQ: "({0}*{0})",
    ca.OP_INV: "(1./{0})", ca.OP_SQRT: "sqrt({0})", ca.OP_EXP: "exp({0})", ca.OP_LOG: "log({0})",
    ca.OP_SIN: "sin({0})", ca.OP_COS: "cos({0})", ca.OP_TAN: "tan({0})", ca.OP_ASIN: "asin({0})",
    ca.OP_ACOS: "acos({0})", ca.OP_ATAN: "atan({0})", ca.OP_SINH: "sinh({0})", ca.OP_COSH: "cosh({0})",
    ca.OP_TANH: "tanh({0})", ca.OP_ASINH: "asinh({0})", ca.OP_ACOSH: "acosh({0})",
    ca.OP_ATANH: "atanh({0})", ca.OP_ERF: "erf({0})", ca.OP_FLOOR: "floor({0})", ca.OP_CEIL: "ceil({0})",
    ca.OP_FABS: "fabs({0})", ca.OP_LOG1P: "log1p({0})", ca.OP_EXPM1: "expm1({0})",
    # casadi_sign: -1, 1, or the argument itself (0, -0, NaN)
    ca.OP_SIGN: "({0}<0 ? -1. : ({0}>0 ? 1. : {0}))",
    ca.OP_NOT: "(double)(!{0})",
}
_BINARY = {
    ca.OP_ADD: "({0}+{1})", ca.OP_SUB: "({0}-{1})", ca.OP_MUL: "({0}*{1})", ca.OP_DIV: "({0}/{1})",
    ca.OP_POW: "pow({0},{1})", ca.OP_CONSTPOW: "pow({0},{1})", ca.OP_ATAN2: "atan2({0},{1})",
    ca.OP_FMOD: "fmod({0},{1})", ca.OP_REMAINDER: "remainder({0},{1})", ca.OP_COPYSIGN: "copysign({0},{1})",
    ca.OP_HYPOT: "hypot({0},{1})", ca.OP_FMIN: "fmin({0},{1})", ca.OP_FMAX: "fmax({0},{1})",
    ca.OP_LT: "(double)({0}<{1})", ca.OP_LE: "(double)({0}<={1})", ca.OP_EQ: "(double)({0}=={1})",
    ca.OP_NE: "(double)({0}!={1})", ca.OP_AND: "(double)({0}&&{1})", ca.OP_OR: "(double)({0}||{1})",
    ca.OP_IF_ELSE_ZERO: "({0} ? {1} : 0.)",
}
_SELECT = -1      # pseudo-operation (c, x, y) -> (c ? x : y) + 0.

# Single precision: the same forms with float functions (sqrtf, ...), float casts and float
# literals (2.f), so that nothing in the trajectory loop is promoted to double.
_MATH_FUNCTIONS = ("sqrt", "exp", "log", "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh",
                   "asinh", "acosh", "atanh", "erf", "floor", "ceil", "fabs", "log1p", "expm1", "pow", "atan2",
                   "fmod", "remainder", "copysign", "hypot", "fmin", "fmax", "cbrt")
_FUNCTION_RE = re.compile(r"\b(" + "|".join(_MATH_FUNCTIONS) + r")\(")
_LITERAL_RE = re.compile(r"(?<![\w.])(\d+\.)(?![\w.])")


def _single(form: str) -> str:
    """The single-precision spelling of a C form of this module (functions, casts, literals)."""
    form = _FUNCTION_RE.sub(lambda m: m.group(1) + "f(", form)
    return _LITERAL_RE.sub(lambda m: m.group(1) + "f", form.replace("(double)", "(float)"))


_UNARY_F = {op: _single(form) for op, form in _UNARY.items()}
_BINARY_F = {op: _single(form) for op, form in _BINARY.items()}

#: ``precision`` -> (C type of the state, the C type of the settle marks, symbol suffix)
PRECISIONS = {"double": ("double", "double", ""), "single": ("float", "int", "_f32")}
_CMP = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "!="}
_LOGIC = {ca.OP_NOT, ca.OP_AND, ca.OP_OR}
# Exactly commutative in IEEE arithmetic, so operand order can be normalised for merging.
_COMMUTATIVE = {ca.OP_ADD, ca.OP_MUL, ca.OP_EQ, ca.OP_NE, ca.OP_AND, ca.OP_OR}
# Operations whose result is >= 0 (or NaN) whatever the argument.
_NONNEG = {ca.OP_FABS, ca.OP_SQRT, ca.OP_SQ, ca.OP_EXP, ca.OP_COSH, ca.OP_HYPOT, ca.OP_NOT, ca.OP_LT,
           ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_AND, ca.OP_OR}


@dataclass
class _Node:
    op: int
    args: tuple
    const: float | None = None
    ref: tuple | None = None      # (role, index) for inputs
    level: int = ONCE
    power: Fraction | None = None  # set where pow(x, e) is emitted in a cheaper exact form


def _c_double(v: float) -> str:
    if v != v:
        return "NAN"
    if v in (float("inf"), float("-inf")):
        return "HUGE_VAL" if v > 0 else "(-HUGE_VAL)"
    s = repr(float(v))
    if "e" not in s and "." not in s:
        s += "."
    return f"({s})" if s.startswith("-") else s


def _int_power(x: str, k: int) -> str:
    """``x**k`` for an integer ``k >= 1`` by repeated squaring (compilers merge the repeats)."""
    if k == 1:
        return x
    half = _int_power(x, k // 2)
    sq = f"({half}*{half})"
    return f"({sq}*{x})" if k % 2 else sq


class _Graph:
    """The SX instruction list in SSA form, merged, leveled and pruned."""

    def __init__(self, f: ca.Function, roles: dict, traj_params: dict, cheap_powers: bool = True):
        if not f.is_a("SXFunction"):
            raise TypeError(f"the SIMD generator needs an SX Function, got {f.class_name()}")
        self.f = f
        self.nodes: list[_Node] = []
        self._key: dict = {}
        self.outputs: dict = {}       # (output index, nz) -> node id
        in_role = {f.index_in(name): role for name, role in roles.items()}
        work: dict = {}
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            ins, outs = f.instruction_input(k), f.instruction_output(k)
            if op == ca.OP_OUTPUT:
                self.outputs[(outs[0], outs[1])] = work[ins[0]]
                continue
            if op == ca.OP_INPUT:
                role = in_role.get(ins[0])
                if role is None:
                    raise TypeError(f"input {f.name_in(ins[0])!r} of {f.name()} has no role")
                if role in traj_params:
                    lvl = TRAJ if ins[1] in traj_params[role] else ONCE
                else:
                    lvl = {"time": STEP, "step": ONCE, "state": TRAJ}[role]
                work[outs[0]] = self._add(_Node(op, (), ref=(role, ins[1]), level=lvl))
            elif op == ca.OP_CONST:
                work[outs[0]] = self._add(_Node(op, (), const=float(f.instruction_constant(k))))
            elif op in _UNARY or op in _BINARY:
                args = tuple(work[i] for i in (ins[:1] if op in _UNARY else ins[:2]))
                if op in _COMMUTATIVE:
                    args = tuple(sorted(args))
                lvl = max(self.nodes[a].level for a in args)
                work[outs[0]] = self._add(_Node(op, args, level=lvl))
            else:
                raise UnsupportedOperation(
                    f"{f.name()}: operation {_opname(op)} (instruction {k}) has no C form in the SIMD "
                    "generator; express the model with elementwise SX operations")
        self.n_pow = 0
        if cheap_powers:
            self._rewrite_powers()
        self._fuse_selects()
        self.n_unguarded = self._drop_safe_arguments() if cheap_powers else 0
        self._prune()

    def _fuse_selects(self):
        """``if_else_zero(c, x) + if_else_zero(!c, y)`` (CasADi's ``if_else``) -> one select.

        ``(c ? x : y) + 0.`` is the same value in every case (the ``+ 0.`` keeps
        ``-0 + 0 = +0`` of the original sum); compilers then emit a single blend.
        """
        nodes = self.nodes
        for n in nodes:
            if n.op != ca.OP_ADD:
                continue
            a, b = (nodes[i] for i in n.args)
            if a.op != ca.OP_IF_ELSE_ZERO or b.op != ca.OP_IF_ELSE_ZERO:
                continue
            ca_, cb = a.args[0], b.args[0]
            if nodes[cb].op == ca.OP_NOT and nodes[cb].args[0] == ca_:
                n.op, n.args = _SELECT, (ca_, a.args[1], b.args[1])
            elif nodes[ca_].op == ca.OP_NOT and nodes[ca_].args[0] == cb:
                n.op, n.args = _SELECT, (cb, b.args[1], a.args[1])

    def _drop_safe_arguments(self) -> int:
        """Undo the *safe argument* of ``signed_power`` and ``safe_norm`` where the value does not need it.

        Both evaluate ``y(g)`` at ``g = (x == 0 ? 1 : x)`` and return ``x == 0 ? 0 : y(g)``, so that the
        *derivative* is finite at 0; the kernel evaluates values only. Where ``y`` provably vanishes at
        ``x = 0`` (products of ``x``, its sign, ``|x|``, square roots and positive powers of them, with
        other factors finite wherever the state is) the guarded value is ``y(x)`` (to the sign of a zero, and
        barring an overflow in those factors, where the trajectory is lost anyway):
        the two selects go, and ``sign(x) * |x|^a`` becomes ``copysign(|x|^a, x)`` (equal for every
        ``x``, NaN and infinities included, since ``|x|^a`` is >= 0, 0 at 0 and NaN at NaN). Nodes are
        changed in place only where every user lies inside the guarded value. Returns how many
        guards went.
        """
        nodes = self.nodes
        live = set(self.outputs.values())
        for i in range(len(nodes) - 1, -1, -1):
            if i in live:
                live.update(nodes[i].args)
        users: dict = {}               # among the live nodes (the selects fused above left dead ones)
        for i in sorted(live):
            for a in nodes[i].args:
                users.setdefault(a, set()).add(i)
        passes = {ca.OP_SIGN, ca.OP_FABS, ca.OP_NEG, ca.OP_SQRT, ca.OP_TWICE, ca.OP_SQ, ca.OP_ASSIGN}

        def is_const(i, v):
            return nodes[i].op == ca.OP_CONST and nodes[i].const == v

        bounded = {ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_SQ, ca.OP_SQRT, ca.OP_FABS, ca.OP_NEG, ca.OP_TWICE,
                   ca.OP_SIGN, ca.OP_COPYSIGN, ca.OP_ASSIGN, ca.OP_SIN, ca.OP_COS}
        # finite wherever the inputs are (no division, log or negative power on the way), barring overflow;
        # in index order, which is topological, so no recursion on deep graphs
        fin = []
        for m in nodes:
            if m.level == ONCE or m.op == ca.OP_INPUT:
                fin.append(True)
            elif m.power is not None:
                fin.append(m.power > 0 and fin[m.args[0]])
            elif m.op in (ca.OP_IF_ELSE_ZERO, _SELECT):
                fin.append(all(fin[a] for a in m.args[1:]))
            else:
                fin.append(m.op in bounded and all(fin[a] for a in m.args))

        by_cond: dict = {}             # x == 0 -> the values guarded by it, (x != 0 ? y : 0)
        for k in sorted(live):
            n = nodes[k]
            if n.op == ca.OP_IF_ELSE_ZERO and nodes[n.args[0]].op == ca.OP_NOT:
                c = nodes[n.args[0]].args[0]
                if nodes[c].op == ca.OP_EQ and any(is_const(a, 0) for a in nodes[c].args):
                    by_cond.setdefault(c, []).append(k)
        done = 0
        for c, guarded in by_cond.items():
            ca_, cb = nodes[c].args
            x = cb if is_const(ca_, 0) else ca_
            safe = {i for i in users.get(c, ()) if nodes[i].op == _SELECT and nodes[i].args[0] == c
                    and is_const(nodes[i].args[1], 1) and nodes[i].args[2] == x}
            if not safe:
                continue
            opaque = set(guarded)      # their values do not change: what depends on x only through them
            ys = [nodes[k].args[1] for k in guarded]
            # True: depends on the safe argument and vanishes at x = 0; None: depends on it, need not vanish
            cone: dict = {i: True for i in safe}
            for i in range(min(safe) + 1, max(ys) + 1):
                m = nodes[i]
                if i in opaque or i in safe or m.level != TRAJ:
                    continue
                deps = [cone.get(a, False) for a in m.args]
                if all(d is False for d in deps):
                    continue
                if None in deps:
                    cone[i] = None
                elif len(m.args) == 1 and (m.op in passes or (m.power is not None and m.power > 0)):
                    cone[i] = True
                elif m.op == ca.OP_MUL and all(d or fin[a] for a, d in zip(m.args, deps)):
                    cone[i] = True
                elif m.op == ca.OP_IF_ELSE_ZERO and deps == [False, True]:
                    cone[i] = True     # another guard's value inside this one: v or 0
                else:
                    cone[i] = None
            reach, todo = set(), [y for y in ys if y in cone]   # what the guarded values are made of
            while todo:
                i = todo.pop()
                if i not in reach and i not in safe:
                    reach.add(i)
                    todo.extend(a for a in nodes[i].args if a in cone)
            ok = all(y in cone for y in ys) and all(cone[i] for i in reach)
            inside = reach
            if not ok or any(not users.get(i, set()) <= inside | set(guarded) for i in inside):
                continue
            for i in inside:
                if any(a in safe for a in nodes[i].args):
                    nodes[i].args = tuple(x if a in safe else a for a in nodes[i].args)
                    users.setdefault(x, set()).add(i)
            for i in inside:           # sign(x) * |x|^a -> copysign(|x|^a, x)
                m = nodes[i]
                for s_, p_ in ((m.args, m.args[::-1]) if m.op == ca.OP_MUL else ()):
                    sn, pn = nodes[s_], nodes[p_]
                    mag = pn.args[0] if pn.op == ca.OP_SQRT or (pn.power is not None and pn.power > 0) else None
                    if sn.op == ca.OP_SIGN and mag is not None and nodes[mag].op == ca.OP_FABS \
                            and nodes[mag].args[0] == sn.args[0]:
                        m.op, m.args = ca.OP_COPYSIGN, (p_, sn.args[0])
                        break
            for k, y in zip(guarded, ys):
                nodes[k].op, nodes[k].args = ca.OP_ASSIGN, (y,)
            done += len(guarded)
        return done

    def _rewrite_powers(self):
        """Constant rational exponents get a cheaper exact form (the exponent node may die)."""
        memo: dict = {}
        for n in self.nodes:
            if n.op in (ca.OP_POW, ca.OP_CONSTPOW) and self.nodes[n.args[1]].op == ca.OP_CONST:
                e = _rational(self.nodes[n.args[1]].const)
                if e is not None and (e.denominator != 3 or self.nonneg(n.args[0], memo)):
                    n.power = e
                    n.args = n.args[:1]
                    self.n_pow += 1

    def _add(self, node: _Node) -> int:
        if node.op == ca.OP_CONST:
            key = (node.op, float(node.const).hex())
        elif node.op == ca.OP_INPUT:
            key = (node.op, node.ref)
        else:
            key = (node.op, node.args)
        hit = self._key.get(key)
        if hit is not None:
            return hit
        self.nodes.append(node)
        self._key[key] = len(self.nodes) - 1
        return len(self.nodes) - 1

    def _prune(self):
        """Keep what the outputs need. A comparison used only as a condition is inlined
        there (a mask for the compiler), not stored as a 0/1 double."""
        nodes = self.nodes
        live = set(self.outputs.values())

        def as_condition(i):
            n = nodes[i]
            if n.op in _CMP:
                live.update(n.args)
            elif n.op in _LOGIC:
                for a in n.args:
                    as_condition(a)
            else:
                live.add(i)

        for i in range(len(nodes) - 1, -1, -1):
            if i in live:
                n = nodes[i]
                for pos, a in enumerate(n.args):
                    if pos == 0 and n.op in (ca.OP_IF_ELSE_ZERO, _SELECT):
                        as_condition(a)
                    else:
                        live.add(a)
        self.live = live

    def condition(self, i: int, var: dict) -> str:
        """C condition for node ``i`` (truth as C's: nonzero), inlining comparisons and logic."""
        n = self.nodes[i]
        if n.op in _CMP:
            return f"({var[n.args[0]]}{_CMP[n.op]}{var[n.args[1]]})"
        if n.op == ca.OP_NOT:
            return f"(!{self.condition(n.args[0], var)})"
        if n.op in (ca.OP_AND, ca.OP_OR):
            j = "&&" if n.op == ca.OP_AND else "||"
            return f"({self.condition(n.args[0], var)}{j}{self.condition(n.args[1], var)})"
        return var[i]

    def nonneg(self, i: int, _memo=None) -> bool:
        """True where the value is provably ``>= 0`` (or NaN), so a cube root may replace ``pow``."""
        memo = {} if _memo is None else _memo
        if i in memo:
            return memo[i]
        n = self.nodes[i]
        if n.op == ca.OP_CONST:
            r = n.const >= 0
        elif n.op in _NONNEG:
            r = True
        elif n.op == ca.OP_MUL and n.args[0] == n.args[1]:
            r = True
        elif n.op in (ca.OP_ADD, ca.OP_MUL, ca.OP_DIV, ca.OP_FMIN):
            r = all(self.nonneg(a, memo) for a in n.args)
        elif n.op == ca.OP_FMAX:
            r = any(self.nonneg(a, memo) for a in n.args)
        elif n.op == ca.OP_IF_ELSE_ZERO:
            r = self.nonneg(n.args[1], memo)
        elif n.op in (ca.OP_TWICE, ca.OP_ASSIGN):
            r = self.nonneg(n.args[0], memo)
        else:
            r = False
        memo[i] = r
        return r


def _rational(v: float) -> Fraction | None:
    frac = Fraction(v).limit_denominator(4)
    return frac if float(frac) == v and frac.denominator in (1, 2, 3, 4) and abs(frac) <= 16 else None


def _pow_form(x: str, e: Fraction, single: bool = False) -> str:
    """A cheaper form of ``pow(x, e)`` for ``e = m/q``, ``q`` in 1..4, exact to about an ulp.

    Halves and quarters use ``sqrt`` (correctly rounded); thirds use ``cbrt``,
    only where ``x >= 0`` is proven by the caller (``cbrt(-8) = -2`` where
    ``pow(-8, 1/3)`` is NaN); integer parts are multiplications.

    ``x^(2/3)`` is ``cbrt(x*x)``: measured against a long-double reference it
    is within 1.9 ulp with libmvec's vector ``cbrt`` (3.3 ulp with glibc's
    scalar one). ``x*x`` leaves the double range for ``x < 1.5e-154`` or
    ``x > 1.3e154``, where the form loses accuracy; ``cbrt(x)*cbrt(x)`` would
    not, but GCC's fast-math folds it back into a scalar ``pow`` (ten times
    slower here).

    ``single``: the same form in float (``cbrtf``, ``1.f``).
    """
    form = _pow_form_double(x, e)
    return _single(form) if single else form


def _pow_form_double(x: str, e: Fraction) -> str:
    m, q = abs(e.numerator), e.denominator
    whole, rem = divmod(m, q)
    parts = [_int_power(x, whole)] if whole else []
    if q == 2 and rem:
        parts.append(f"sqrt({x})")
    elif q == 3 and rem:
        parts.append(f"cbrt({x})" if rem == 1 else f"cbrt({x}*{x})")
    elif q == 4 and rem:
        parts.append({1: f"sqrt(sqrt({x}))", 2: f"sqrt({x})", 3: f"(sqrt({x})*sqrt(sqrt({x})))"}[rem])
    if not parts:
        return "1."
    body = parts[0] if len(parts) == 1 else f"({parts[0]}*{parts[1]})"
    return f"(1./{body})" if e < 0 else body


class _KernelFacts:
    """Names and sizes derived from a kernel's fields (shared by :class:`SimdPlan` and :class:`SimdSource`)."""

    @property
    def shared(self) -> tuple:
        return tuple(p for p in self.param_names if p not in self.varying)

    @property
    def shared_model(self) -> tuple:
        return () if self.tied else tuple(p for p in self.param_names if p not in self.varying_model)

    @property
    def shared_gains(self) -> tuple:
        return tuple(g for g in self.gain_names if g not in self.varying_gains)

    @property
    def dims(self) -> tuple:
        d = (self.nxa, self.n_norm, len(self.varying), len(self.shared), len(self.varying_model),
             len(self.shared_model))
        # a kernel with run-time gains reports their counts too (and takes their arrays)
        return d + (len(self.varying_gains), len(self.shared_gains)) if self.gain_names else d

    @property
    def stem(self) -> str:
        """Prefix of the kernel's symbols and files: ``<name>_simd``, ``<name>_simd_f32``, and ``_m`` added
        for the kernel that also accumulates measures of the control."""
        return f"{self.name}_simd{PRECISIONS[self.precision][2]}" + ("_m" if self.metrics else "")

    @property
    def c_name(self) -> str:
        return f"{self.stem}.c"

    @property
    def h_name(self) -> str:
        return f"{self.stem}.h"


@dataclass(frozen=True)
class SimdPlan(_KernelFacts):
    """A kernel's names, sizes and hash (:func:`plan_simd`); :meth:`source` generates its C."""

    name: str
    nxa: int
    n_norm: int
    state_names: tuple
    param_names: tuple
    varying: tuple
    varying_model: tuple
    digest: str
    tied: bool
    precision: str
    metrics: bool = False
    n_u: int = 0
    gain_names: tuple = ()
    varying_gains: tuple = ()
    _parts: tuple = field(repr=False, compare=False, default=())
    _memo: dict = field(default_factory=dict, repr=False, compare=False)

    def source(self) -> "SimdSource":
        """Walk the SX graph and write the kernel's C (once; later calls return the same object)."""
        if "src" not in self._memo:
            cl, f, roles, traj, cheap_powers = self._parts
            g = _Graph(f, roles, traj, cheap_powers=cheap_powers)
            self._memo["src"] = _emit(cl, f, g, self.varying, self.varying_model, self.digest, self.name,
                                      tied=self.tied, precision=self.precision, metrics=self.metrics,
                                      varying_gains=self.varying_gains)
        return self._memo["src"]


@dataclass(frozen=True)
class SimdSource(_KernelFacts):
    """The generated kernel: C text, header text and what the wrapper needs to call it.

    Attributes
    ----------
    name : str
        Model name, the prefix of every C symbol.
    c, h : str
        Source and header text (``<name>_simd.c``, ``<name>_simd.h``).
    state_names, param_names : tuple of str
        Augmented state order and plant parameter order (the same names for
        ``p_plant`` and ``p_model``).
    varying, varying_model : tuple of str
        Plant (``p_plant``) and controller (``p_model``) parameters read per
        trajectory (arrays); the others are shared scalars.
    tied : bool
        True for a kernel built with ``p_model = p_plant`` (it reads no
        ``p_model`` arrays).
    digest : str
        SHA-256 (16 hex) of the model's instruction list and the options.
    counts : dict
        Live statements per level: ``once``, ``step``, ``traj``; plus ``merged``
        (instructions removed by value numbering), ``pow_rewritten`` and ``unguarded`` (zero guards of
        safe arguments dropped, see ``_Graph._drop_safe_arguments``).
    precision : str
        ``"double"``, or ``"single"``: state, estimates and per-trajectory
        parameters in float (symbols ``<name>_simd_f32_...``, files
        ``<name>_simd_f32.c/.h``).
    metrics : bool
        True for the kernel that also accumulates, per trajectory, the sum of
        ``||u||^2``, the total variation of ``u``, the largest ``|u_i|``, the
        first step with a non-finite ``u``, and the first and last ``u``
        (symbols and files get ``_m``).
    n_u : int
        Length of ``u`` (with ``metrics``).
    gain_names, varying_gains : tuple of str
        The controller's gains the kernel reads at run time (``cl.gain_names``, empty: compiled in), and
        those of them read per trajectory (the others are shared scalars, like shared parameters).
    """

    name: str
    c: str
    h: str
    nxa: int
    n_norm: int
    state_names: tuple
    param_names: tuple
    varying: tuple
    varying_model: tuple
    digest: str
    counts: dict = field(default_factory=dict)
    tied: bool = False
    precision: str = "double"
    metrics: bool = False
    n_u: int = 0
    gain_names: tuple = ()
    varying_gains: tuple = ()


def _digest(f: ca.Function, options: dict) -> str:
    h = hashlib.sha256()
    h.update(f"{SIMD_GENERATOR_VERSION}\0{f.name()}\0{f.name_in()}\0{f.name_out()}".encode())
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        extra = float(f.instruction_constant(k)).hex() if op == ca.OP_CONST else ""
        h.update(f"{op},{f.instruction_input(k)},{f.instruction_output(k)},{extra};".encode())
    h.update(json.dumps(options, sort_keys=True).encode())
    return h.hexdigest()[:16]


def _varying(names, varying, what: str, plant: str) -> tuple:
    if isinstance(varying, str):
        varying = (varying,)
    unknown = [v for v in varying if v not in names]
    if unknown:
        raise ParameterError(f"{what} names unknown parameter(s) {unknown} of plant {plant!r}; known: {list(names)}")
    return tuple(p for p in names if p in set(varying))      # plant order, no repeats


def check_precision(precision) -> str:
    """``precision`` if it is one the kernel has (``"double"``, ``"single"``); else a ParameterError."""
    if not isinstance(precision, str) or precision not in PRECISIONS:
        raise ParameterError(f"precision must be one of {', '.join(repr(p) for p in PRECISIONS)}, "
                             f"got {precision!r}")
    return precision


def generate_simd(cl, *, varying=(), varying_model=(), tied: bool = False, cheap_powers: bool = True,
                  name: str | None = None, precision: str = "double", metrics: bool = False) -> SimdSource:
    """Generate the SIMD batch kernel of a closed loop from its RK4 step's SX graph.

    Parameters
    ----------
    cl : aftc_sym.ClosedLoop
        Any plant under any controller.
    varying : sequence of str
        Plant parameters (``p_plant``) given per trajectory (as arrays). All
        others are shared by the whole batch, so the terms that depend only on
        them and on time are hoisted out of the trajectory loop.
    varying_model : sequence of str
        The same for the controller's parameters (``p_model``).
    tied : bool
        Build the kernel for batches in which the controller's parameters
        equal the plant's (``p_model = p_plant``, the nominal case): the step
        is taken with one parameter vector for both, so that value numbering
        merges the plant's ``F`` and the controller's copy of it, as one would
        write it by hand. The kernel then takes no ``p_model`` arrays.
    cheap_powers : bool
        Emit constant rational exponents as ``sqrt``/``cbrt``/multiplications
        (exact to an ulp, several times cheaper than ``pow``). With False the
        kernel repeats CasADi's operations one for one, so a build without
        fast-math reproduces CasADi's own evaluation bit for bit.
    name : str, optional
        Prefix of every C symbol (default ``cl.name``, e.g. ``hps_aftc``).
    precision : {"double", "single"}
        ``"single"``: the state, the controller's estimates and the
        per-trajectory parameters are float and the trajectory loop computes
        in float (twice the lanes per vector); the time ``t = k dt`` is
        computed from the step index, and the values that depend on time,
        ``dt`` and shared parameters only (once per step for the whole block)
        in double, then rounded to float. Symbols and files get ``_f32``.
    metrics : bool
        Walk ``cl.rk4_output_step_function()`` (the step and the control at
        its start) instead, and accumulate measures of ``u`` per trajectory in
        the loop (see :class:`SimdSource`); symbols and files get ``_m``.

    Returns
    -------
    SimdSource

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> src = generate_simd(paper_closed_loop())
    >>> src.c_name, src.shared[:2], src.counts["step"] > 0
    ('hps_aftc_simd.c', ('a', 'b'), True)
    >>> "int hps_aftc_simd_batch(" in src.h
    True
    """
    return plan_simd(cl, varying=varying, varying_model=varying_model, tied=tied, cheap_powers=cheap_powers,
                     name=name, precision=precision, metrics=metrics).source()


def plan_simd(cl, *, varying=(), varying_model=(), tied: bool = False, cheap_powers: bool = True,
              name: str | None = None, precision: str = "double", metrics: bool = False,
              varying_gains=()) -> "SimdPlan":
    """What :func:`generate_simd` would generate -- names, sizes and the hash -- without writing the C.

    The hash needs only the SX graph of the step; walking it and writing the C
    (:meth:`SimdPlan.source`) is left until a kernel must be built, so a kernel
    already built for the same hash loads without it.

    A loop with run-time gains (``cl.gain_names``, :meth:`aftc_sym.ClosedLoop.with_gain_inputs`) gives a
    kernel that takes them as a third parameter vector (``pg_traj``, ``pg_shared``); ``varying_gains``
    names those read per trajectory.
    """
    name = cl.name if name is None else name
    precision = check_precision(precision)
    if not isinstance(name, str) or not name.isidentifier() or not name.islower():
        raise ParameterError(f"name must be a lower-case C identifier, got {name!r}")
    names = cl.param_names
    varying = _varying(names, varying, "varying", cl.plant.name)
    varying_model = _varying(names, varying_model, "varying_model", cl.plant.name)
    gain_names = tuple(getattr(cl, "gain_names", ()))
    if isinstance(varying_gains, str):
        varying_gains = (varying_gains,)
    unknown = [v for v in varying_gains if v not in gain_names]
    if unknown:
        raise ParameterError(f"varying_gains names {unknown}, which {cl.name} does not read at run time; its "
                             f"run-time gains: {list(gain_names) or 'none (build it with with_gain_inputs)'}")
    varying_gains = tuple(g for g in gain_names if g in set(varying_gains))
    metrics = bool(metrics)
    f = cl.rk4_output_step_function() if metrics else cl.rk4_step_function()
    outs = ["xa_next", "u"] if metrics else ["xa_next"]
    g_in = ["p_gain"] if gain_names else []
    if f.name_in() != ["t", "xa", "p_plant", "p_model", *g_in, "dt"] or f.name_out() != outs:
        raise ModelTypeError(f"{f.name()} must map (t, xa, p_plant, p_model, {''.join(g + ', ' for g in g_in)}dt) "
                             f"to {', '.join(outs)}, got {f.name_in()} -> {f.name_out()}")
    roles = {"t": "time", "xa": "state", "p_plant": "param", "p_model": "param_model", "dt": "step"}
    if gain_names:
        roles["p_gain"] = "param_gain"
    if tied:
        if varying_model:
            raise ParameterError("a tied kernel (p_model = p_plant) has no varying_model parameters of its own")
        keep = ["t", "xa", "p_plant", *g_in, "dt"]
        sy = {nm: ca.SX.sym(nm, f.sparsity_in(nm)) for nm in keep}
        res = f(sy["t"], sy["xa"], sy["p_plant"], sy["p_plant"], *[sy[g] for g in g_in], sy["dt"])
        f = ca.Function(f.name(), [sy[nm] for nm in keep], list(res) if metrics else [res], keep, outs)
        del roles["p_model"]
    if f.sparsity_in("xa").nnz() != cl.nxa or f.sparsity_out("xa_next").nnz() != cl.nxa:
        raise ModelTypeError(f"{f.name()}: xa and xa_next must be dense of length nxa = {cl.nxa}")
    traj = {"param": {names.index(v) for v in varying}, "param_model": {names.index(v) for v in varying_model}}
    if gain_names:
        traj["param_gain"] = {gain_names.index(v) for v in varying_gains}
    n_norm = cl.layout.size_of("x")
    options = {"name": name, "varying": list(varying), "varying_model": list(varying_model), "norm_states": n_norm,
               "cheap_powers": bool(cheap_powers), "tied": bool(tied)}
    if gain_names:                     # (a kernel with its gains compiled in keeps the hash it had)
        options.update(gains=list(gain_names), varying_gains=list(varying_gains))
    if precision != "double":          # (the double kernel's hash is the one before precisions existed)
        options["precision"] = precision
    if metrics:
        options["metrics"] = True
    digest = _digest(f, options)
    return SimdPlan(name=name, nxa=cl.nxa, n_norm=n_norm, state_names=tuple(cl.state_names),
                    param_names=tuple(names), varying=tuple(varying),
                    varying_model=() if tied else tuple(varying_model), digest=digest, tied=bool(tied),
                    precision=precision, metrics=metrics, n_u=cl.n if metrics else 0,
                    gain_names=gain_names, varying_gains=varying_gains,
                    _parts=(cl, f, roles, traj, bool(cheap_powers)))


# -- emission ---------------------------------------------------------------------

def _emit(cl, f, g: _Graph, varying, varying_model, digest, P, *, tied: bool = False,
          precision: str = "double", metrics: bool = False, varying_gains=()) -> SimdSource:
    real, _, suffix = PRECISIONS[precision]
    single = precision == "single"
    S = f"{P}_simd{suffix}" + ("_m" if metrics else "")        # symbol stem
    SU = S.upper()
    nxa, n_norm = cl.nxa, cl.layout.size_of("x")
    names = cl.param_names
    shared = tuple(p for p in names if p not in varying)
    shared_m = () if tied else tuple(p for p in names if p not in varying_model)
    pos = {"param": ({names.index(p): k for k, p in enumerate(varying)},
                     {names.index(p): k for k, p in enumerate(shared)}, "q", "p_shared"),
           "param_model": ({names.index(p): k for k, p in enumerate(varying_model)},
                           {names.index(p): k for k, p in enumerate(shared_m)}, "m", "pm_shared")}
    gain_names = tuple(getattr(cl, "gain_names", ()))
    shared_g = tuple(p for p in gain_names if p not in varying_gains)
    if gain_names:
        pos["param_gain"] = ({gain_names.index(p): k for k, p in enumerate(varying_gains)},
                             {gain_names.index(p): k for k, p in enumerate(shared_g)}, "g", "pg_shared")
    gains = (tuple(varying_gains), shared_g) if gain_names else None
    prefix = {ONCE: "c", STEP: "h", TRAJ: "w"}
    lines = {ONCE: [], STEP: [], TRAJ: []}
    unary, binary = (_UNARY_F, _BINARY_F) if single else (_UNARY, _BINARY)
    lit = "f" if single else ""
    var = {}
    # In single precision the trajectory loop reads float copies of the once- and per-step values
    # (computed in double): ``fc<i>``, ``fh<i>``.
    var_traj = {}
    order = sorted(g.live)
    for i in order:
        n = g.nodes[i]
        v = f"{prefix[n.level]}{i}"
        var[i] = v
        var_traj[i] = f"f{v}" if single and n.level != TRAJ else v
        vv = var_traj if n.level == TRAJ else var
        if n.op == ca.OP_CONST:
            expr = _c_double(n.const)
        elif n.op == ca.OP_INPUT:
            role, k = n.ref
            if role == "time":
                expr = "t"
            elif role == "step":
                expr = "dt"
            elif role == "state":
                expr = f"x_{k}[j]"
            else:
                traj_pos, shared_pos, arr, sh = pos[role]
                expr = f"{arr}_{traj_pos[k]}[j]" if k in traj_pos else f"{sh}[{shared_pos[k]}]"
        else:
            in_traj = n.level == TRAJ
            if n.power is not None:
                expr = _pow_form(vv[n.args[0]], n.power, single and in_traj)
            elif n.op == _SELECT:
                zero = f"0.{lit}" if in_traj else "0."
                expr = f"({g.condition(n.args[0], vv)} ? {vv[n.args[1]]} : {vv[n.args[2]]}) + {zero}"
            elif n.op == ca.OP_IF_ELSE_ZERO:
                zero = f"0.{lit}" if in_traj else "0."
                expr = f"({g.condition(n.args[0], vv)} ? {vv[n.args[1]]} : {zero})"
            elif n.op == ca.OP_COS and in_traj:
                expr = f"{'cosf' if single else 'cos'}({SU}_COSARG({vv[n.args[0]]}))"
            else:
                u, b = (unary, binary) if in_traj else (_UNARY, _BINARY)
                expr = (u.get(n.op) or b[n.op]).format(*(vv[x] for x in n.args))
        lines[n.level].append(f"const {real if n.level == TRAJ else 'double'} {v} = {expr};")
    out = [var[g.outputs[(0, k)]] for k in range(nxa)]
    out_u = [var[g.outputs[(1, k)]] for k in range(cl.n)] if metrics else []
    counts = {_LEVEL_NAMES[lv]: len(lines[lv]) for lv in (ONCE, STEP, TRAJ)}
    counts["merged"] = sum(1 for k in range(f.n_instructions())
                           if f.instruction_id(k) not in (ca.OP_OUTPUT,)) - len(g.nodes)
    counts["pow_rewritten"] = g.n_pow
    counts["unguarded"] = g.n_unguarded
    if single:
        used = set(re.findall(r"\bf([ch]\d+)\b", "\n".join(lines[TRAJ])))
        for lv, pfx in ((ONCE, "c"), (STEP, "h")):
            lines[lv] += [f"const float f{v} = (float){v};" for v in sorted(
                (u for u in used if u[0] == pfx), key=lambda u: int(u[1:]))]
        counts["rounded_to_float"] = len(used)

    head = _header_comment(cl, P, S, digest, varying, shared, varying_model, shared_m, tied, precision, gains)
    h = _emit_h(S, SU, cl, head, nxa, n_norm, varying, shared, varying_model, shared_m, precision, len(out_u),
                gains)
    c = _emit_c(S, SU, head, nxa, n_norm, len(varying), len(varying_model), lines, out, digest, precision, out_u,
                gains)
    return SimdSource(name=P, c=c, h=h, nxa=nxa, n_norm=n_norm, state_names=tuple(cl.state_names),
                      param_names=tuple(names), varying=tuple(varying), varying_model=tuple(varying_model),
                      digest=digest, counts=counts, tied=tied, precision=precision, metrics=metrics,
                      n_u=len(out_u), gain_names=gain_names, varying_gains=tuple(varying_gains))


def _header_comment(cl, P, S, digest, varying, shared, varying_m, shared_m, tied, precision, gains=None) -> str:
    law = cl.controller.describe()
    model = (" * Controller parameters (p_model): the plant's (a kernel for p_model = p_plant)." if tied else
             f" * Controller parameters (p_model), shared: {', '.join(shared_m) or '(none)'};"
             f" per trajectory: {', '.join(varying_m) or '(none)'}.")
    single = ([" * Single precision: state, estimates and per-trajectory parameters in float; t = k dt and the",
               " * values of time, dt and shared parameters alone computed in double, then rounded to float."]
              if precision == "single" else [])
    return "\n".join([
        f"/* {S}: SIMD batch kernel of the closed loop {cl.name} (RK4 step; {law}).",
        f" * Generated by the codegen SIMD generator version {SIMD_GENERATOR_VERSION} from the SX graph of",
        f" * {cl.name}_rk4; model+options hash {digest}. Do not edit: regenerate.",
        f" * State arrays (structure of arrays): {', '.join(cl.state_names)}.",
        f" * Plant parameters (p_plant), shared: {', '.join(shared) or '(none)'};"
        f" per trajectory: {', '.join(varying) or '(none)'}.",
        model,
        *([f" * Controller gains read at run time (p_gain), shared: {', '.join(gains[1]) or '(none)'};"
           f" per trajectory: {', '.join(gains[0]) or '(none)'}."] if gains else []),
        *single,
        " * Meant for -O3 -march=native -ffast-math -fopenmp (vector math from glibc's libmvec);",
        " * also valid strict C99 without them. Non-finite results are detected on the bit pattern. */",
    ])


def _emit_h(S, SU, cl, head, nxa, n_norm, varying, shared, varying_m, shared_m, precision, n_u=0,
            gains=None) -> str:
    R, M, _ = PRECISIONS[precision]
    n_dims = 8 if gains else 6
    g_defs = f"\n#define {SU}_NPG_TRAJ {len(gains[0])}\n#define {SU}_NPG_SHARED {len(gains[1])}" if gains else ""
    g_args = f", const {R} *pg_traj, const double *pg_shared" if gains else ""
    g_doc = (f" *   pg_traj, pg_shared  the same for the controller's run-time gains ({len(gains[0])} and "
             f"{len(gains[1])})\n") if gains else ""
    g_dims = ", then of the run-time gains" if gains else ""
    m_args = ", double *m_e2, double *m_tv, double *m_umax, double *m_nf, double *m_uf, double *m_ul" if n_u else ""
    m_doc = f""" *   m_e2 .. m_ul  (this kernel measures the control u, {n_u} component(s), on the grid t_0 .. t_(n-1)):
 *             m_e2 sum_k ||u_k||^2, m_tv sum_(k>=1) ||u_k - u_(k-1)||_1, m_umax max_k max_i |u_k,i|
 *             (each n_traj), m_nf the first k with a non-finite u_k, tested on the bits (-1 if none),
 *             m_uf u_0 and m_ul u_(n-1) ({n_u} x n_traj, component-major); double throughout
""" if n_u else ""
    if precision == "single":
        settle_doc = """ *   settle_w  4 weights of the settle test: with a = ||x1||^2, b = ||x2||^2 (the first NNORM/2
 *             and the next NNORM/2 states), q1 = w0 a + w1 b and q2 = w2 a + w3 b, a state is
 *             below f times the tolerance where q1 < f^2 and q2 < f^2 (whole-state 1/TOL^2, 1/TOL^2,
 *             0, 0; per block 1/TOL1^2, 0, 0, 1/TOL2^2); a non-finite state is never below
 *   settle    3 x n_traj out, rows f = 1/2, 1, 2: 1 + the last step index k at which x(t_k) is not
 *             below f times the tolerance (0 if none), so the entry time is settle*dt, and
 *             settle = n_steps + 1 means not below at the end; n_steps at most INT_MAX - 2"""
    else:
        settle_doc = """ *   settle_w  4 weights of the settle test: with a = ||x1||^2, b = ||x2||^2 (the first NNORM/2
 *             and the next NNORM/2 states), q1 = w0 a + w1 b and q2 = w2 a + w3 b, a state is
 *             below f times the tolerance where q1 < f^2 and q2 < f^2 (whole-state 1/TOL^2, 1/TOL^2,
 *             0, 0; per block 1/TOL1^2, 0, 0, 1/TOL2^2); a non-finite state is never below
 *   settle    3 x n_traj out, rows f = 1/2, 1, 2: 1 + the last step index k at which x(t_k) is not
 *             below f times the tolerance (0 if none), so the entry time is settle*dt, and
 *             settle = n_steps + 1 means not below at the end"""
    return f"""{head}
#ifndef {SU}_H
#define {SU}_H

#define {SU}_NXA {nxa}
#define {SU}_NNORM {n_norm}
#define {SU}_NP_TRAJ {len(varying)}
#define {SU}_NP_SHARED {len(shared)}
#define {SU}_NPM_TRAJ {len(varying_m)}
#define {SU}_NPM_SHARED {len(shared_m)}{g_defs}

#ifdef __cplusplus
extern "C" {{
#endif

/* Dimensions: nxa, n_norm (leading states in ||x||), per-trajectory and shared counts of the
 * plant's parameters, then of the controller's{g_dims}. */
void {S}_dims(long long dims[{n_dims}]);

/* Model+options hash of this kernel (16 hex digits). */
const char *{S}_digest(void);

/* Integrate n_traj trajectories over n_steps RK4 steps of size dt from t = 0.
 *   xa        {nxa} x n_traj, component-major (xa[c*n_traj + j]); initial state in, final out
 *   p_traj    {len(varying)} x n_traj per-trajectory plant parameters, same layout (NULL if none)
 *   p_shared  {len(shared)} shared plant parameters
 *   pm_traj, pm_shared  the same for the controller's parameters ({len(varying_m)} and {len(shared_m)})
{g_doc}{settle_doc}
{m_doc} *   hist_every, n_hist, hist_idx, hist: every hist_every-th state (step 0 included) of the
 *             trajectories hist_idx[0..n_hist-1] (ascending) into
 *             hist[(h*(n_steps/hist_every + 1) + r)*{nxa} + c]; n_hist = 0 for none
 *   n_threads OpenMP threads (<= 0: the runtime's default); block: trajectories per task
 *   progress  if not NULL, trajectory-steps done are added to *progress while running
 *   cancel    if not NULL and *cancel becomes non-zero, every block stops before its next step
 * Returns 0; 1 for invalid sizes; 2 when cancelled (the states are then partial). */
int {S}_batch(long long n_traj, long long n_steps, double dt, {R} *xa, const {R} *p_traj,
    const double *p_shared, const {R} *pm_traj, const double *pm_shared{g_args}, const double *settle_w, {M} *settle{m_args},
    long long hist_every, long long n_hist, const long long *hist_idx, {R} *hist, int n_threads,
    long long block, long long *progress, const volatile int *cancel);

/* bad[j] = 1 where some component of trajectory j is Inf or NaN (tested on the bits), else 0.
 * Returns the number of such trajectories. */
long long {S}_nonfinite(long long n_traj, long long n_comp, const {R} *xa, unsigned char *bad);

#ifdef __cplusplus
}}
#endif
#endif
"""


def _emit_c(S, SU, head, nxa, n_norm, n_traj_params, n_traj_model, lines, out, digest, precision,
            out_u=(), gains=None) -> str:
    R, M, _ = PRECISIONS[precision]
    n_traj_gains = len(gains[0]) if gains else 0
    g_args = f", const {R} *pg_traj, const double *pg_shared" if gains else ""
    g_pass = ", pg_traj, pg_shared" if gains else ""
    n_dims = 8 if gains else 6
    g_dims = f"\n  dims[6] = {SU}_NPG_TRAJ;\n  dims[7] = {SU}_NPG_SHARED;" if gains else ""
    g_check = (f"\n  if (({n_traj_gains} > 0 && !pg_traj) || ({SU}_NPG_SHARED > 0 && !pg_shared)) return 1;"
               if gains else "")
    single = precision == "single"
    n_u = len(out_u)
    m_args = ", double *m_e2, double *m_tv, double *m_umax, double *m_nf, double *m_uf, double *m_ul" if n_u else ""
    m_pass = ", m_e2, m_tv, m_umax, m_nf, m_uf, m_ul" if n_u else ""
    m_init = m_measure = m_check = ""
    if n_u:
        m_init = "\n    m_e2[j] = 0.; m_tv[j] = 0.; m_umax[j] = 0.; m_nf[j] = -1.;"
        # the control of the step's start (its first stage): accumulated before the state is overwritten
        us = [f"{' ' * 10}const double u_{i} = (double){v};" for i, v in enumerate(out_u)]
        bits = [f"{' ' * 10}uint64_t b_{i};\n{' ' * 10}memcpy(&b_{i}, &u_{i}, sizeof b_{i});" for i in range(n_u)]
        bad = " | ".join(f"((b_{i} & exp_mask_u) == exp_mask_u)" for i in range(n_u))
        e2 = " + ".join(f"u_{i}*u_{i}" for i in range(n_u))
        tv = " + ".join(f"fabs(u_{i} - m_ul[{i}*n_traj + j])" for i in range(n_u))
        umax = f"fabs(u_0)" if n_u == 1 else "fmax(" * (n_u - 1) + "fabs(u_0)" + "".join(
            f", fabs(u_{i}))" for i in range(1, n_u))
        ind = " " * 10
        m_measure = "\n".join([f"{' ' * 8}{{", *us, *bits,
                               f"{ind}const int bad_u = {bad};",
                               f"{ind}m_e2[j] += {e2};",
                               f"{ind}m_tv[j] += k > 0 ? {tv} : 0.;",
                               f"{ind}m_umax[j] = fmax(m_umax[j], {umax});",
                               f"{ind}m_nf[j] = (bad_u && m_nf[j] < 0.) ? (double)k : m_nf[j];",
                               *[f"{ind}m_uf[{i}*n_traj + j] = k == 0 ? u_{i} : m_uf[{i}*n_traj + j];"
                                 for i in range(n_u)],
                               *[f"{ind}m_ul[{i}*n_traj + j] = u_{i};" for i in range(n_u)],
                               f"{' ' * 8}}}"]) + "\n"
        m_check = " || !m_e2 || !m_tv || !m_umax || !m_nf || !m_uf || !m_ul"
    ind3, ind4 = " " * 6, " " * 8
    x_ptrs = "\n".join(f"  {R} *const x_{c} = xa + {c}*n_traj;" for c in range(nxa))
    q_ptrs = "\n".join(f"  const {R} *const q_{k} = p_traj + {k}*n_traj;" for k in range(n_traj_params))
    m_ptrs = "\n".join(f"  const {R} *const m_{k} = pm_traj + {k}*n_traj;" for k in range(n_traj_model))
    g_ptrs = "\n".join(f"  const {R} *const g_{k} = pg_traj + {k}*n_traj;" for k in range(n_traj_gains))
    once = "\n".join("  " + s for s in lines[ONCE])
    step = "\n".join(ind3 + s for s in lines[STEP])
    traj = "\n".join(ind4 + s for s in lines[TRAJ])
    stores = "\n".join(f"{ind4}x_{c}[j] = {out[c]};" for c in range(nxa))
    if n_norm % 2:
        raise ModelTypeError(f"the settle test needs a plant state (x1, x2) of even length, got {n_norm}")
    half = n_norm // 2
    blocks0 = [" + ".join(f"x_{c}[j]*x_{c}[j]" for c in cs) for cs in (range(half), range(half, n_norm))]
    blocks1 = [" + ".join(f"{out[c]}*{out[c]}" for c in cs) for cs in (range(half), range(half, n_norm))]
    hist_copy = "\n".join(f"        row[{c}] = x_{c}[jj];" for c in range(nxa))
    body = once + step + traj
    unused = []
    if n_traj_params == 0:
        unused.append("  (void)p_traj;")
    if n_traj_model == 0:
        unused.append("  (void)pm_traj;")
    if "p_shared" not in body:
        unused.append("  (void)p_shared;")
    if "pm_shared" not in body:
        unused.append("  (void)pm_shared;")
    if gains and n_traj_gains == 0:
        unused.append("  (void)pg_traj;")
    if gains and "pg_shared" not in body:
        unused.append("  (void)pg_shared;")
    if "dt" not in once and "dt" not in step:
        unused.append("  (void)dt;")
    unused = "\n".join(unused)
    ptrs = "\n".join(x for x in (x_ptrs, q_ptrs, m_ptrs, g_ptrs) if x)
    m_mask = "\n  const uint64_t exp_mask_u = (uint64_t)0x7ff << 52;" if n_u else ""
    if single:
        includes = "#include <limits.h>\n#include <math.h>\n#include <stdint.h>\n#include <string.h>\n"
        cosarg = ("#include <float.h>\n"
                  f"#define {SU}_COSARG(x) fmaxf((x), -FLT_MAX)")
        cosarg_doc = "fmaxf(x, -FLT_MAX)"
        tol_type, sw_init = "float", "(float)settle_w[{i}]"
        settle0, mark = "0 : 1", "const int mark = (int)(k + 2);"
        f2 = ("0.25f", "1.f", "4.f")
        size_check = "\n  if (n_steps > INT_MAX - 2) return 1;"
        bits = ("uint32_t", "(uint32_t)0xff << 23")
    else:
        includes = "#include <math.h>\n#include <stdint.h>\n#include <string.h>\n"
        cosarg = ("#include <float.h>\n"
                  f"#define {SU}_COSARG(x) fmax((x), -DBL_MAX)")
        cosarg_doc = "fmax(x, -DBL_MAX)"
        tol_type, sw_init = "double", "settle_w[{i}]"
        settle0, mark = "0. : 1.", "const double mark = (double)(k + 2);"
        f2 = ("0.25", "1.", "4.")
        size_check = ""
        bits = ("uint64_t", "(uint64_t)0x7ff << 52")

    def settle_test(blocks, ind, init):
        # q < f^2 is false for NaN: a non-finite state is never below the tolerance
        lines = [f"{ind}const {R} a = {blocks[0]}, b = {blocks[1]};",
                 f"{ind}const {R} q1 = a*sw[0] + b*sw[1], q2 = a*sw[2] + b*sw[3];"]
        for r, f in enumerate(f2):
            at = f"settle[{r}*n_traj + j]" if r else "settle[j]"
            below = f"(q1 < {f}) & (q2 < {f})"
            lines.append(f"{ind}{at} = {below} ? {settle0};" if init else f"{ind}{at} = {below} ? {at} : mark;")
        return "\n".join(lines)

    settle_init = settle_test(blocks0, "    ", True)
    settle_step = settle_test(blocks1, "          ", False)
    return f"""{head}
{includes}
#include "{S}.h"

#ifdef __FAST_MATH__
/* GCC fuses sin(x) and cos(x) of one argument into sincos, which it does not vectorise;
   {cosarg_doc} is x for every finite x (all that fast-math assumes) and keeps them apart. */
{cosarg}
#else
#define {SU}_COSARG(x) (x)
#endif

#ifdef _OPENMP
#include <omp.h>
#define {SU}_LOOP _Pragma("omp simd")
#define {SU}_ATOMIC _Pragma("omp atomic")
#define {SU}_PARALLEL _Pragma("omp parallel for schedule(dynamic, 1) num_threads(n_threads)")
#else
#define {SU}_LOOP
#define {SU}_ATOMIC
#define {SU}_PARALLEL
#endif

void {S}_dims(long long dims[{n_dims}])
{{
  dims[0] = {nxa};
  dims[1] = {n_norm};
  dims[2] = {SU}_NP_TRAJ;
  dims[3] = {SU}_NP_SHARED;
  dims[4] = {SU}_NPM_TRAJ;
  dims[5] = {SU}_NPM_SHARED;{g_dims}
}}

const char *{S}_digest(void)
{{
  return "{digest}";
}}

/* One block of trajectories [lo, hi) through the whole time loop; returns 1 if cancelled. */
static int {S}_block(long long lo, long long hi, long long n_traj, long long n_steps, double dt,
    {R} *xa, const {R} *p_traj, const double *p_shared, const {R} *pm_traj, const double *pm_shared{g_args},
    const {tol_type} *sw, {M} *settle{m_args}, long long hist_every, long long n_hist, const long long *hist_idx, {R} *hist,
    long long *progress, const volatile int *cancel)
{{
{ptrs}{m_mask}
  long long j, k, h, h_lo = 0, h_hi = 0, r = 0;
  const long long n_rec = hist_every > 0 ? n_steps / hist_every + 1 : 0;
  const long long tick = 64;
{unused}
  /* values that depend only on constants, dt and shared parameters */
{once}
  while (h_lo < n_hist && hist_idx[h_lo] < lo) ++h_lo;
  h_hi = h_lo;
  while (h_hi < n_hist && hist_idx[h_hi] < hi) ++h_hi;
  {SU}_LOOP
  for (j = lo; j < hi; ++j) {{
{settle_init}{m_init}
  }}
  for (k = 0; ; ++k) {{
    if (h_hi > h_lo && k % hist_every == 0) {{
      for (h = h_lo; h < h_hi; ++h) {{
        const long long jj = hist_idx[h];
        {R} *const row = hist + (h*n_rec + r)*{nxa};
{hist_copy}
      }}
      ++r;
    }}
    if (k == n_steps) break;
    /* The flag is read before every step (one load per step of a whole block), so a cancel waits for one
       step of one block -- microseconds -- however slow the machine or heavy the model; a block not yet
       begun stops before its first step. */
    if (cancel && *cancel) return 1;
    if (progress && k > 0 && k % tick == 0) {{
      {SU}_ATOMIC
      *progress += tick*(hi - lo);
    }}
    {{
      const double t = (double)k*dt;
      {mark}
      /* values that depend on time but on no trajectory */
{step}
      {SU}_LOOP
      for (j = lo; j < hi; ++j) {{
{traj}
{m_measure}{stores}
        {{
{settle_step}
        }}
      }}
    }}
  }}
  if (progress) {{
    {SU}_ATOMIC
    *progress += (n_steps - (n_steps > 0 ? (n_steps - 1)/tick*tick : 0))*(hi - lo);
  }}
  return 0;
}}

int {S}_batch(long long n_traj, long long n_steps, double dt, {R} *xa, const {R} *p_traj,
    const double *p_shared, const {R} *pm_traj, const double *pm_shared{g_args}, const double *settle_w, {M} *settle{m_args},
    long long hist_every, long long n_hist, const long long *hist_idx, {R} *hist, int n_threads,
    long long block, long long *progress, const volatile int *cancel)
{{
  long long b, n_blocks;
  int stopped = 0;
  {tol_type} sw[4];
  if (n_traj < 0 || n_steps < 0 || block < 1 || n_hist < 0 || (n_hist > 0 && hist_every < 1)) return 1;{size_check}
  if (!xa || !settle || !settle_w || ({n_traj_params} > 0 && !p_traj) || ({SU}_NP_SHARED > 0 && !p_shared){m_check}) return 1;
  if (({n_traj_model} > 0 && !pm_traj) || ({SU}_NPM_SHARED > 0 && !pm_shared)) return 1;{g_check}
  if (n_hist > 0 && (!hist_idx || !hist)) return 1;
  sw[0] = {sw_init.format(i=0)}; sw[1] = {sw_init.format(i=1)}; sw[2] = {sw_init.format(i=2)}; sw[3] = {sw_init.format(i=3)};
  n_blocks = (n_traj + block - 1)/block;
#ifndef _OPENMP
  (void)n_threads;
#else
  if (n_threads < 1) n_threads = omp_get_max_threads();
#endif
  {SU}_PARALLEL
  for (b = 0; b < n_blocks; ++b) {{
    const long long lo = b*block;
    const long long hi = lo + block < n_traj ? lo + block : n_traj;
    if ({S}_block(lo, hi, n_traj, n_steps, dt, xa, p_traj, p_shared, pm_traj, pm_shared{g_pass}, sw, settle{m_pass},
        hist_every, n_hist, hist_idx, hist, progress, cancel)) {{
      {SU}_ATOMIC
      stopped |= 1;
    }}
  }}
  return stopped ? 2 : 0;
}}

long long {S}_nonfinite(long long n_traj, long long n_comp, const {R} *xa, unsigned char *bad)
{{
  /* Integer operations on the bits: -ffinite-math-only may fold isfinite() to 1, but not this. */
  const {bits[0]} exp_mask = {bits[1]};
  long long j, c, count = 0;
  for (j = 0; j < n_traj; ++j) {{
    unsigned char b = 0;
    for (c = 0; c < n_comp; ++c) {{
      {bits[0]} bits;
      memcpy(&bits, xa + c*n_traj + j, sizeof bits);
      b |= (unsigned char)((bits & exp_mask) == exp_mask);
    }}
    bad[j] = b;
    count += b;
  }}
  return count;
}}
"""


def simd_generator(ctx) -> list:
    """The SIMD batch kernel as a generator of the model folder (``<m>_simd.c``, ``<m>_simd.h``).

    ``ctx`` is the :class:`codegen._generation.GenerationContext` of the folder;
    the kernel reads every parameter as shared (per-trajectory variants are
    generated on demand by :class:`codegen.SimdBatch`). Each file starts with
    the folder's common header, then the kernel's own comment.
    """
    from aftc_sym.controllers._implicit import sampled_only

    from .._generation import GeneratedFile

    if sampled_only(ctx.cl):
        return []                   # the kernel integrates the continuous loop, which the implicit law lacks
    src = generate_simd(ctx.cl, name=ctx.name)
    fn = {f"{ctx.name}_simd_batch": {
        "file": src.c_name, "header": src.h_name, "kind": "c", "casadi_real": "double",
        "digest": src.digest, "shared_params": list(src.shared), "traj_params": list(src.varying),
        "shared_model_params": list(src.shared_model), "traj_model_params": list(src.varying_model),
        "statements": {k: src.counts[k] for k in ("once", "step", "traj")},
    }}
    return [GeneratedFile(src.c_name, ctx.header(src.c_name, generator="simd") + src.c, "simd", fn),
            GeneratedFile(src.h_name, ctx.header(src.h_name, generator="simd") + src.h, "simd")]
