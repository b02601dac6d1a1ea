"""Split a step function into its trajectory-invariant part and the rest.

A batch advances many trajectories through the same time grid. Everything in
the RK4 step that does not depend on the state -- ``h cos(w t)``, the
disturbance's ``sin(3 t)`` and ``cos(2 t)`` at the three stage times, products
of parameters with ``dt`` -- is the same for every trajectory that shares the
parameters it reads. :func:`split_invariant` walks the SX instruction list of a
Function once and cuts it at that frontier:

* ``pre(<inputs without the varying ones>) -> tt``: the maximal state-free
  subexpressions that the rest consumes, evaluated once per step for a whole
  block of trajectories;
* ``core(<all inputs>, tt) -> <outputs>``: the original graph with each of
  those subexpressions replaced by an element of ``tt``.

The rebuild repeats every operation on the same operands in the same order, so
``core(..., pre(...))`` equals the original Function bit for bit. Nothing here
knows the model: it works for any plant the symbolic layer defines.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

__all__ = ["InvariantSplit", "split_invariant"]


@dataclass(frozen=True)
class InvariantSplit:
    """The two Functions of a split and what the invariant part reads.

    Attributes
    ----------
    pre, core : casadi.Function
    n_tt : int
        Number of hoisted subexpressions (length of ``tt``).
    reads : dict
        For every input of ``pre``, the indices of its elements that ``tt``
        depends on (a batch may share ``tt`` across trajectories only where
        those elements agree).
    """

    pre: ca.Function
    core: ca.Function
    n_tt: int
    reads: dict


def split_invariant(f: ca.Function, *, varying, pre_name: str, core_name: str,
                    tt_name: str = "tt") -> InvariantSplit:
    """Cut ``f`` into ``pre`` (free of the ``varying`` inputs) and ``core``.

    Parameters
    ----------
    f : casadi.Function
        An SX Function with named inputs.
    varying : sequence of str
        Names of the inputs that change from one trajectory to the next.
    pre_name, core_name : str
        Names of the two Functions.
    tt_name : str
        Name of the hoisted vector (an output of ``pre``, the last input of ``core``).

    Examples
    --------
    >>> import casadi as ca
    >>> x, t = ca.SX.sym("x"), ca.SX.sym("t")
    >>> f = ca.Function("f", [t, x], [x * ca.cos(t) + ca.sin(2 * t)], ["t", "x"], ["y"])
    >>> sp = split_invariant(f, varying=["x"], pre_name="f_pre", core_name="f_core")
    >>> sp.n_tt, sp.pre.name_in(), sp.core.name_in()
    (2, ['t'], ['t', 'x', 'tt'])
    >>> float(sp.core(0.3, 2.0, sp.pre(0.3))) == float(f(0.3, 2.0))
    True
    """
    names = f.name_in()
    unknown = sorted(set(varying) - set(names))
    if unknown:
        raise ValueError(f"varying names {unknown} are not inputs of {f.name()}; inputs: {names}")
    vary = {names.index(v) for v in varying}
    # One work slot per node, so the instruction list is a plain DAG.
    g = ca.Function("g", f.sx_in(), f.call(f.sx_in()), {"live_variables": False})
    instr = [(g.instruction_id(k), g.instruction_input(k), g.instruction_output(k), g.instruction_constant(k))
             for k in range(g.n_instructions())]

    # Pass 1: which slots depend on a varying input, and which state-free
    # operation slots feed a varying operation or an output (the frontier).
    var, kind, frontier, order = {}, {}, [], []
    for op, ins, outs, _ in instr:
        if op == ca.OP_OUTPUT:
            src = ins[0]
            if not var[src] and kind[src] == "op" and src not in frontier:
                frontier.append(src)
            continue
        slot = outs[0]
        if slot in var:
            raise RuntimeError(f"work slot {slot} written twice in {f.name()}; cannot split")
        if op == ca.OP_INPUT:
            var[slot], kind[slot] = ins[0] in vary, "input"
        elif op == ca.OP_CONST:
            var[slot], kind[slot] = False, "const"
        else:
            var[slot], kind[slot] = any(var[d] for d in ins), "op"
            if var[slot]:
                for d in ins:
                    if not var[d] and kind[d] == "op" and d not in frontier:
                        frontier.append(d)
        order.append(slot)
    frontier.sort()  # instruction order: deterministic and readable

    pre_idx = [i for i in range(f.n_in()) if i not in vary]
    pre_in = {i: ca.SX.sym(names[i], f.sparsity_in(i)) for i in pre_idx}
    core_in = [ca.SX.sym(names[i], f.sparsity_in(i)) for i in range(f.n_in())]
    tt = ca.SX.sym(tt_name, len(frontier))
    tt_of = {slot: tt[j] for j, slot in enumerate(frontier)}

    # Pass 2: rebuild both graphs, operation by operation.
    pre_val, core_val = {}, {}
    outputs = [[ca.SX(0)] * f.nnz_out(i) for i in range(f.n_out())]
    for op, ins, outs, const in instr:
        if op == ca.OP_OUTPUT:
            src = ins[0]
            outputs[outs[0]][outs[1]] = tt_of.get(src, core_val.get(src))
            continue
        slot = outs[0]
        if op == ca.OP_INPUT:
            i, nz = ins
            core_val[slot] = core_in[i].nz[nz]
            if i not in vary:
                pre_val[slot] = pre_in[i].nz[nz]
            continue
        if op == ca.OP_CONST:
            pre_val[slot] = core_val[slot] = ca.SX(const)
            continue
        if not var[slot]:
            pre_val[slot] = _apply(op, [pre_val[d] for d in ins])
            if slot in tt_of:
                core_val[slot] = tt_of[slot]
            continue
        core_val[slot] = _apply(op, [tt_of.get(d, core_val.get(d)) for d in ins])

    tt_expr = ca.vertcat(*[pre_val[s] for s in frontier]) if frontier else ca.SX(0, 1)
    pre = ca.Function(pre_name, [pre_in[i] for i in pre_idx], [tt_expr], [names[i] for i in pre_idx], [tt_name])
    out_expr = [ca.SX(f.sparsity_out(i), ca.vertcat(*outputs[i])) if f.nnz_out(i) else ca.SX(f.sparsity_out(i))
                for i in range(f.n_out())]
    core = ca.Function(core_name, core_in + [tt], out_expr, names + [tt_name], f.name_out())
    reads = {}
    for i in pre_idx:
        sym = pre_in[i]
        reads[names[i]] = [k for k in range(sym.nnz()) if ca.depends_on(tt_expr, sym.nz[k])]
    return InvariantSplit(pre=pre, core=core, n_tt=len(frontier), reads=reads)


def _apply(op: int, args):
    if len(args) == 1:
        return ca.SX.unary(op, args[0])
    return ca.SX.binary(op, args[0], args[1])
