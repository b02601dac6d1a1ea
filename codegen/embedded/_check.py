"""The embedded proof: host and Cortex-M4F runs of the C example against the symbolic model.

Comparisons and the bounds they must meet (all over the paper's run, 10 s at
``Ts = 1 ms`` from ``(-2, 1)``; "scaled" = max |difference| / max |reference|):

* host, double  vs  the Python sampled-data loop (CasADi, :mod:`codegen._discrete_loop`):
  scaled <= :data:`DOUBLE_RTOL` in every column;
* Cortex-M4F, double  vs  host, double: scaled <= :data:`M4_DOUBLE_RTOL`
  (newlib's ``sin``/``cos``/``pow`` are not glibc's; both are correct to
  about an ulp, and the loop carries such differences along);
* single precision (host and M4F)  vs  double: :data:`F32_BOUNDS`, see
  :func:`f32_violations`;
* replay: the single-precision controller fed the double run's measurements.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aftc_sym import ClosedLoop
from .._discrete_loop import discrete_closed_loop
from ._compare import parse_output, sign_disagreements, trajectory_errors
from ._config import config_header, config_path
from ._toolchain import (build_host, build_m4, object_sizes, run_host, run_qemu, stack_usage,
                         undefined_symbols)

__all__ = ["DOUBLE_RTOL", "F32_BOUNDS", "HEAP_SYMBOLS", "M4_DOUBLE_RTOL", "EmbeddedReport", "check_embedded",
           "f32_violations"]

#: host double against the CasADi loop, per column, relative to the column's largest magnitude
DOUBLE_RTOL = 1e-12
#: M4F double against host double (different libm), same measure
M4_DOUBLE_RTOL = 1e-10
#: single precision against double, largest absolute error allowed per column. u is split:
#: "u" where both see the same sign(s); where the signs differ the switching term
#: flips and |du| may reach 2 (b0_hat + b1_hat ||x||) + F32_BOUNDS["u"]. At most
#: F32_BOUNDS["flips"] of the samples may disagree on sign(s).
F32_BOUNDS = {"x1": 1e-5, "x2": 1e-3, "z": 5e-4, "s": 1e-3, "u": 0.05, "b0_hat": 1e-5, "b1_hat": 1e-5,
              "flips": 0.01}
#: symbols the controller objects must not reference
HEAP_SYMBOLS = ("malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign")
_MATH = {f + sfx for f in ("sin", "cos", "sincos", "tan", "exp", "log", "pow", "sqrt", "cbrt", "fabs", "atan2")
         for sfx in ("", "f")}


def f32_violations(a, ref) -> list:
    """Ways in which the single-precision trajectory ``a`` breaks :data:`F32_BOUNDS` against ``ref``.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> from codegen._discrete_loop import discrete_closed_loop
    >>> ref = discrete_closed_loop(paper_closed_loop(), t_final=0.01)
    >>> f32_violations(ref, ref)
    []
    """
    out = []
    for e in trajectory_errors(a, ref):
        if e.column in F32_BOUNDS and e.column != "u" and e.max_abs > F32_BOUNDS[e.column]:
            out.append(f"{e.column}: |error| {e.max_abs:.3g} > {F32_BOUNDS[e.column]:g} (t = {e.at_t:g})")
    flips = sign_disagreements(a, ref)
    du = np.abs(a.u - ref.u).max(axis=1)
    if np.any(du[~flips] > F32_BOUNDS["u"]):
        out.append(f"u: |error| {du[~flips].max():.3g} > {F32_BOUNDS['u']:g} where sign(s) agrees")
    jump = 2 * (ref.b_hat[:, 0] + ref.b_hat[:, 1:].sum(axis=1) * np.linalg.norm(ref.x, axis=1))
    if np.any(du[flips] > jump[flips] + F32_BOUNDS["u"]):
        out.append("u: |error| exceeds the switching jump 2 (b0_hat + b1_hat ||x||) where sign(s) differs")
    if flips.mean() > F32_BOUNDS["flips"]:
        out.append(f"sign(s) differs at {flips.sum()} of {flips.size} samples (> {F32_BOUNDS['flips']:.0%})")
    return out


@dataclass
class EmbeddedReport:
    """What :func:`check_embedded` measured; ``failures`` empty means every check passed."""

    rows: list = field(default_factory=list)        # (label, {column: max_abs}, {column: scaled}, note)
    sizes: dict = field(default_factory=dict)       # precision -> {object: {text, data, bss}}
    stack: dict = field(default_factory=dict)       # precision -> {function: bytes}
    controller_bytes: dict = field(default_factory=dict)   # target/precision -> sizeof(hps_aftc_controller)
    qemu_seconds: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    failures: list = field(default_factory=list)

    def format(self) -> str:
        cols = ["x1", "x2", "z", "s", "u", "b0_hat", "b1_hat"]
        w = 36
        lines = ["max |error| per column (and, below it, relative to the column's largest magnitude)", "",
                 f"{'comparison':<{w}}" + "".join(f"{c:>10}" for c in cols) + "  note"]
        for label, abs_err, scaled, note in self.rows:
            lines.append(f"{label:<{w}}" + "".join(f"{abs_err[c]:>10.2e}" for c in cols) + f"  {note}")
            lines.append(f"{'  relative':<{w}}" + "".join(f"{scaled[c]:>10.2e}" for c in cols))
        if self.sizes:
            lines += ["", "Cortex-M4F controller objects (arm-none-eabi-size, bytes; flash = text + data, "
                          "static RAM = data + bss)"]
            for prec, objs in self.sizes.items():
                for name, s in objs.items():
                    lines.append(f"  {prec:<7} {name:<26} text {s['text']:>6}  data {s['data']:>4}  "
                                 f"bss {s['bss']:>4}")
                total = sum(s["text"] + s["data"] for s in objs.values())
                lines.append(f"  {prec:<7} {'flash total':<26} {total:>11}   sizeof(hps_aftc_controller) "
                             f"{self.controller_bytes.get('cortex-m4f/' + prec, '?')} (RAM the caller provides)")
                if prec in self.stack:
                    st = ", ".join(f"{k} {v}" for k, v in sorted(self.stack[prec].items()))
                    lines.append(f"  {prec:<7} stack (-fstack-usage, bytes, libm not included): {st}")
        if self.qemu_seconds:
            lines += ["", "qemu-system-arm wall time: " +
                      ", ".join(f"{k} {v:.2f} s" for k, v in self.qemu_seconds.items())]
        lines += [""] + self.notes
        lines += ["", "FAILED:" if self.failures else "all checks passed"] + [f"  {f}" for f in self.failures]
        return "\n".join(lines)


def _row(report, label, a, ref, note=""):
    errs = {e.column: e for e in trajectory_errors(a, ref)}
    report.rows.append((label, {k: e.max_abs for k, e in errs.items()}, {k: e.max_scaled for k, e in errs.items()},
                        note))
    return errs


def _check_scaled(report, label, a, ref, rtol):
    errs = _row(report, label, a, ref, f"bound {rtol:g} relative")
    for e in errs.values():
        if e.max_scaled > rtol:
            report.failures.append(f"{label}: {e.column} relative error {e.max_scaled:.3g} > {rtol:g} "
                                   f"(t = {e.at_t:g})")


def _check_heap(report, build, nm):
    for kind, obj in build.controller_objects.items():
        bad = sorted(undefined_symbols(obj, nm=nm) & set(HEAP_SYMBOLS))
        if bad:
            report.failures.append(f"{build.target} {build.precision} {kind} object {obj.name} references {bad}")


def _f32_row(report, label, a, ref):
    flips = sign_disagreements(a, ref)
    du = np.abs(a.u - ref.u).max(axis=1)
    _row(report, label, a, ref, f"sign(s) differs at {flips.sum()} samples; |du| elsewhere <= {du[~flips].max():.2e}")
    report.failures += [f"{label}: {v}" for v in f32_violations(a, ref)]


def check_embedded(cl: ClosedLoop, gen_dir, build_dir, *, m4: bool = True, print_every: int = 1,
                   qemu_timeout: float = 120.0) -> EmbeddedReport:
    """Build and run everything, compare, and report; raises only for missing tools or build errors."""
    report = EmbeddedReport()
    build_dir = Path(build_dir)
    if config_path(cl).read_text() != config_header(cl):
        report.failures.append(f"{config_path(cl).name} is out of date with the model: run "
                               "`python -m codegen.embedded --write-config` and commit it")
        return report
    t0 = time.perf_counter()
    ref = discrete_closed_loop(cl, t_final=10.0, ts=1e-3)
    report.notes.append(f"reference: CasADi sampled-data loop, {ref.t.size} samples, Ts = 1 ms "
                        f"({time.perf_counter() - t0:.2f} s)")

    host = {p: build_host(gen_dir, build_dir, model=cl.name, precision=p) for p in ("double", "float")}
    for b in host.values():
        _check_heap(report, b, "nm")
    run = {p: parse_output(run_host(b)) for p, b in host.items()}
    _check_scaled(report, "host double vs Python", run["double"], ref, DOUBLE_RTOL)
    _f32_row(report, "host float vs Python (double)", run["float"], ref)
    measured = "".join(f"{r[0]},{r[1]},{r[2]}\n" for r in np.column_stack([ref.t, ref.x]))
    replay = parse_output(run_host(host["float"], ["--replay", "0.001"], stdin=measured))
    _f32_row(report, "host float replay vs Python", replay, ref)
    report.controller_bytes.update({f"host/{p}": r.info["sizeof_controller"] for p, r in run.items()})

    if not m4:
        report.notes.append("Cortex-M4F part skipped (--host-only)")
        return report
    for prec in ("double", "float"):
        b = build_m4(gen_dir, build_dir, model=cl.name, precision=prec, print_every=print_every)
        _check_heap(report, b, "arm-none-eabi-nm")
        report.sizes[prec] = object_sizes(b.controller_objects.values())
        # The per-sample call path: the wrapper's step calls the generated function (then libm).
        su = {**stack_usage(b.controller_objects["step"]), **stack_usage(b.controller_objects["wrapper"])}
        gen_fn = f"{cl.name}_step" + ("_f32" if prec == "float" else "")
        report.stack[prec] = {k: su[k] for k in (f"{cl.name}_controller_step", gen_fn) if k in su}
        soft = sorted(s for s in undefined_symbols(b.controller_objects["step"], nm="arm-none-eabi-nm")
                      if s.startswith("__aeabi_") or s in _MATH)
        report.notes.append(f"cortex-m4f {prec}: {b.controller_objects['step'].name} calls "
                            f"{', '.join(soft) if soft else 'no libm or run-time float routine'}")
        text, seconds = run_qemu(b, timeout=qemu_timeout)
        report.qemu_seconds[prec] = seconds
        tr = parse_output(text)
        report.controller_bytes[f"cortex-m4f/{prec}"] = tr.info["sizeof_controller"]
        idx = np.searchsorted(ref.t, tr.t)
        if not np.array_equal(ref.t[idx], tr.t):
            report.failures.append(f"cortex-m4f {prec}: printed times are not the reference's samples")
            continue
        pick = lambda r: type(r)(t=r.t[idx], x=r.x[idx], z=r.z[idx], s=r.s[idx], u=r.u[idx],  # noqa: E731
                                 b_hat=r.b_hat[idx], info=r.info)
        if prec == "double":
            _check_scaled(report, "cortex-m4f double vs host double", tr, pick(run["double"]), M4_DOUBLE_RTOL)
        else:
            _row(report, "cortex-m4f float vs host float", tr, pick(run["float"]), "information")
            _f32_row(report, "cortex-m4f float vs Python (double)", tr, pick(ref))
    return report

