"""Text passes over CasADi's generated C that make it faster or safer to embed.

CasADi's code generator writes straight-line code, one assignment per SX node
(``a3=pow(a1,a2);``), which makes these passes simple and checkable:

* :func:`make_helpers_static` -- CasADi defines its helpers (``casadi_sq``,
  ``casadi_sign``, ``casadi_fabs``, ``casadi_copy``, ...) with external linkage.
  In a shared library built with ``-fPIC`` the compiler must then assume they
  can be interposed and calls them through the PLT instead of inlining them in
  the hot loop. Internal linkage restores inlining and leaves only the
  model-prefixed entry points exported.
* :func:`silence_unused_parameters` -- CasADi's functions all take
  ``(arg, res, iw, w, mem)`` whether they use them or not, which
  ``-Wall -Wextra`` reports; a ``(void)`` cast marks each unused one.
* :func:`rewrite_third_powers` -- CasADi has no cube root, so ``|x|^(2/3)``
  (the paper's ``alpha2``) becomes ``pow``. Powers ``m/3`` of a positive base
  can be rewritten with ``cbrt`` (``cbrt(x)^2`` for 2/3); any other base keeps
  ``pow``, so the result differs from ``pow`` only by rounding and special
  values behave the same. Opt-in (``generate(..., cube_roots=True)``): with
  glibc 2.36 ``cbrt`` costs as much as ``pow`` (it goes through ``frexp`` and
  ``scalbn``; in the batch loop it took a third of the time, more than ``pow``),
  so it pays only with a C library whose ``pow`` is slow.
* :func:`to_single_precision` -- with ``casadi_real = float`` CasADi still
  calls the double-precision ``sin``, ``sqrt``, ...; a single-precision FPU
  would emulate them in software. They are renamed to ``sinf``, ``sqrtf``, ...
* :func:`harden_header` -- CasADi's headers have no include guard and declare
  their prototypes with the ``casadi_real`` macro, so including a double and a
  float header in one file silently gives both the first one's type. The
  prototypes are spelled with the concrete type and the header is guarded.
"""

from __future__ import annotations

import re
from fractions import Fraction

__all__ = ["make_helpers_static", "silence_unused_parameters", "rewrite_third_powers", "to_single_precision",
           "harden_header"]

_HELPER_DEF = re.compile(r"^(casadi_real|casadi_int|void|int) (casadi_\w+)\(", re.MULTILINE)


def make_helpers_static(code: str) -> str:
    """Give CasADi's ``casadi_*`` helper definitions internal linkage.

    Examples
    --------
    >>> make_helpers_static("casadi_real casadi_sq(casadi_real x) { return x*x;}\\n")
    'static casadi_real casadi_sq(casadi_real x) { return x*x;}\\n'
    """
    return _HELPER_DEF.sub(r"static \1 \2(", code)


_FUNC_DEF = re.compile(r"^(?!#)[A-Za-z_][\w \*]*?\b(\w+)\(([^()]*)\) ?\{\s*$")


def silence_unused_parameters(code: str) -> str:
    """Insert ``(void)name;`` at the top of each function for every parameter its body never names.

    Function definitions are recognised as a line ``<type> name(<params>) {``
    at column 0 whose body ends at the next ``}`` in column 0 -- the layout
    CasADi writes.

    Examples
    --------
    >>> print(silence_unused_parameters("void f_release(int mem) {\\n}\\n"), end="")
    void f_release(int mem) {
      (void)mem;
    }
    """
    lines = code.split("\n")
    out = []
    i = 0
    while i < len(lines):
        line = lines[i]
        out.append(line)
        m = _FUNC_DEF.match(line)
        if not m or m.group(2).strip() in ("", "void"):
            i += 1
            continue
        end = i + 1
        while end < len(lines) and not lines[end].startswith("}"):
            end += 1
        body = "\n".join(lines[i + 1 : end])
        params = [re.findall(r"\w+", p)[-1] for p in m.group(2).split(",")]
        unused = [p for p in params if not re.search(rf"\b{p}\b", body)]
        if unused:
            out.append("  " + " ".join(f"(void){p};" for p in unused))
        i += 1
    return "\n".join(out)


_ASSIGN = re.compile(r"^\s*(a\d+)=(.*);\s*$")
_LITERAL = re.compile(r"^[-+]?(\d+\.\d*|\.\d+|\d+)([eE][-+]?\d+)?$")
_POW = re.compile(r"^pow\((a\d+),(a\d+)\)$")
_THIRDS = {Fraction(1, 3): "c", Fraction(2, 3): "c*c", Fraction(4, 3): "x*c", Fraction(5, 3): "x*c*c"}


def _third(value: float):
    frac = Fraction(value).limit_denominator(3)
    return frac if frac in _THIRDS and float(frac) == value else None


def rewrite_third_powers(code: str, prefix: str) -> tuple:
    """Replace ``pow(x, m/3)`` by cube-root forms; returns ``(code, count)``.

    A work variable holding a literal is tracked from its assignment to its
    next assignment, so ``a5=6.6666666666666663e-01; ... a3=pow(a3,a5);`` is
    recognised. Each exponent used gets one ``static`` helper named
    ``<prefix>_pow_<m>_3(x, e)``; it is passed the exponent's variable too, so
    that its fallback ``pow`` sees exactly CasADi's constant (and the variable
    stays used).

    Examples
    --------
    >>> src = "static int casadi_f0(void) {\\n  a1=6.6666666666666663e-01;\\n  a0=pow(a0,a1);\\n}\\n"
    >>> out, n = rewrite_third_powers(src, "m")
    >>> n, "a0=m_pow_2_3(a0,a1);" in out
    (1, True)
    """
    literals: dict = {}   # work variable -> value while it holds a literal
    used: dict = {}       # helper name -> exponent
    count = 0
    lines = code.split("\n")
    for i, line in enumerate(lines):
        m = _ASSIGN.match(line)
        if not m:
            if line.startswith("}"):
                literals.clear()  # end of a function body
            continue
        var, rhs = m.groups()
        pm = _POW.match(rhs)
        if pm and pm.group(2) in literals:
            value = literals[pm.group(2)]
            frac = _third(value)
            if frac is not None:
                helper = f"{prefix}_pow_{frac.numerator}_{frac.denominator}"
                used[helper] = frac
                lines[i] = line.replace(rhs, f"{helper}({pm.group(1)},{pm.group(2)})")
                count += 1
        literals.pop(var, None)
        if _LITERAL.match(rhs):
            literals[var] = float(rhs)
    code = "\n".join(lines)
    if not used:
        return code, 0
    helpers = []
    for helper, frac in sorted(used.items()):
        helpers.append(
            f"/* x^({frac.numerator}/{frac.denominator}) by cube root where x > 0; pow, with its special "
            f"values, elsewhere */\n"
            f"static casadi_real {helper}(casadi_real x, casadi_real e) {{\n"
            f"  casadi_real c;\n"
            f"  if (!(x > 0)) return pow(x, e);\n"
            f"  c = cbrt(x);\n"
            f"  return {_THIRDS[frac]};\n"
            f"}}\n"
        )
    # Before the first function body: after casadi_real and math.h are in scope.
    first = re.search(r"^static int casadi_f\d+\(", code, re.MULTILINE)
    if first is None:
        raise RuntimeError("CasADi output changed: no function body to insert the power helpers before")
    return code[: first.start()] + "\n".join(helpers) + "\n" + code[first.start():], count


_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "asinh", "acosh",
         "atanh", "exp", "expm1", "log", "log10", "log1p", "sqrt", "cbrt", "pow", "fabs", "floor", "ceil",
         "fmod", "fmin", "fmax", "erf", "copysign", "hypot", "remainder")
_MATH_CALL = re.compile(r"(?<![\w.])(" + "|".join(_MATH) + r")\(")


def to_single_precision(code: str) -> str:
    """Call the ``float`` versions of the C99 math functions (``sinf``, ...).

    Examples
    --------
    >>> to_single_precision("a1=sqrt(a0); a2=casadi_fabs(a1); a3=pow(a1,a2);")
    'a1=sqrtf(a0); a2=casadi_fabs(a1); a3=powf(a1,a2);'
    """
    return _MATH_CALL.sub(r"\1f(", code)


def harden_header(header: str, *, guard: str, real: str) -> str:
    """Add an include guard and spell ``casadi_real`` in prototypes as ``real``.

    Examples
    --------
    >>> h = "#ifndef casadi_real\\n#define casadi_real float\\n#endif\\n\\ncasadi_real f_default_in(casadi_int i);\\n"
    >>> print(harden_header(h, guard="F_H", real="float"))
    #ifndef F_H
    #define F_H
    #ifndef casadi_real
    #define casadi_real float
    #endif
    <BLANKLINE>
    float f_default_in(casadi_int i);
    #endif /* F_H */
    <BLANKLINE>
    """
    out = []
    for line in header.splitlines():
        if "casadi_real" in line and not line.startswith("#"):
            line = re.sub(r"\bcasadi_real\b", real, line)
        out.append(line)
    return f"#ifndef {guard}\n#define {guard}\n" + "\n".join(out) + f"\n#endif /* {guard} */\n"
