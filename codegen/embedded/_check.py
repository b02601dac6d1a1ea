"""The embedded proof for one model: host and Cortex-M4F runs of its C loop against the symbolic model.

Comparisons and the bounds they must meet (over the model's run, its
``horizon`` at ``Ts = 1 ms`` from its ``x0``; "relative" = max |difference| /
max |reference| per column):

* host, double  vs  the Python sampled-data loop (CasADi, :func:`aftc_sym.discrete_closed_loop`):
  relative <= :data:`DOUBLE_RTOL` in every column;
* Cortex-M4F, double  vs  host, double: relative <= :data:`M4_DOUBLE_RTOL`
  (newlib's ``sin``/``cos``/``pow`` are not glibc's; both are correct to
  about an ulp, and the loop carries such differences along);
* single precision (host and M4F)  vs  double: :data:`F32_BOUNDS`, see
  :func:`f32_violations`;
* replay: the single-precision controller fed the double run's measurements.

The Cortex-M4F run also measures instructions per controller step (SysTick
under ``qemu -icount shift=0``, see ``main_m4.c``), and the controller's flash
and static RAM (``arm-none-eabi-size`` of its objects).
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from aftc_sym import ClosedLoop, discrete_closed_loop
from aftc_sym.core._layout import axis_names
from aftc_sym.controllers._implicit import sampled_only

from .._generation import StaleGenerated, check_folder, model_hash
from ._compare import parse_output, sign_disagreements, trajectory_errors
from ._toolchain import (build_host, build_m4, object_sizes, run_host, run_qemu, stack_usage,
                         undefined_symbols)

__all__ = ["DOUBLE_RTOL", "F32_BOUNDS", "HEAP_SYMBOLS", "M4_DOUBLE_RTOL", "EmbeddedReport", "check_embedded",
           "f32_violations", "instructions_per_step"]

#: host double against the CasADi loop, per column, relative to the column's largest magnitude
DOUBLE_RTOL = 1e-12
#: the same for the implicit switching law: near the origin its closed loop amplifies rounding (x settles
#: to ~1e-6, where |x1|^(1/2) of Eq. (16) has a derivative of ~500, and inside the band u is the high-gain
#: s/Ts): a 1e-19 change of the measurement at t = 4 s moves x by 2.4e-12 and u by 1.6e-10 of its scale at
#: 10 s in the symbolic loop itself (adaptation on the predicted |s|; the sign law: 4e-16 and 2e-14), so the
#: generated step's cbrt (CasADi's pow in the reference) shows as 4.5e-12 in x and 3.0e-10 in u on the
#: paper's example (7e-11 with the measured |s|); the bound leaves a factor 30 for another libm (the M4F)
IMPLICIT_DOUBLE_RTOL = 1e-8
#: M4F double against host double (different libm), same measure
M4_DOUBLE_RTOL = 1e-10
#: single precision against double, per column family, relative to the double column's largest
#: magnitude (s: the largest of s, x2 and z of its axis). u is split: "u" where both see the same
#: sign(s); where the signs differ the switching term flips (bounded separately, n = 1 with
#: estimates). At most "flips" of the (sample, axis) pairs may disagree on sign(s).
F32_BOUNDS = {"x1": 1e-5, "x2": 1e-3, "z": 5e-4, "s": 2e-3, "u": 2e-3, "b_hat": 1e-4, "flips": 0.01}
#: symbols the controller objects must not reference
HEAP_SYMBOLS = ("malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign")
_MATH = {f + sfx for f in ("sin", "cos", "sincos", "tan", "exp", "log", "pow", "sqrt", "cbrt", "fabs", "atan2")
         for sfx in ("", "f")}


def _family(col: str) -> str:
    if re.fullmatch(r"b\d+_hat", col):
        return "b_hat"
    return re.sub(r"_\d+$", "", col)


def _switch_jump(cl: ClosedLoop, ref) -> np.ndarray | None:
    """``2 (b_hat . phi) / |g|`` per sample: how far ``u`` moves when ``sign(s)`` flips (n = 1, AFTC only)."""
    ctrl = cl.controller
    if cl.n != 1 or "b_hat" not in ref.xc or not hasattr(ctrl, "regressor"):
        return None
    x1, x2, t, p = ca.SX.sym("x1"), ca.SX.sym("x2"), ca.SX.sym("t"), ca.SX.sym("p", cl.n_params)
    bh = ca.SX.sym("bh", ref.b_hat.shape[1])
    _, g = cl.plant.known(x1, x2, t, p)
    f = ca.Function("jump", [x1, x2, t, p, bh], [2 * ca.dot(bh, ctrl.regressor(x1, x2)) / ca.fabs(g)])
    fm = f.map(ref.t.size)
    out = fm(ca.DM(ref.x[:, 0]).T, ca.DM(ref.x[:, 1]).T, ca.DM(ref.t).T, ca.repmat(ca.DM(cl.p_model), 1, ref.t.size),
             ca.DM(ref.b_hat.T))
    return np.asarray(out).ravel()


def f32_violations(a, ref, cl: ClosedLoop | None = None) -> list:
    """Ways in which the single-precision trajectory ``a`` breaks :data:`F32_BOUNDS` against ``ref``.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop, discrete_closed_loop
    >>> ref = discrete_closed_loop(paper_closed_loop(), t_final=0.01)
    >>> f32_violations(ref, ref)
    []
    """
    out = []
    s_scale = _s_scales(ref)
    for e in trajectory_errors(a, ref):
        fam = _family(e.column)
        if fam == "s":
            # s = x2 + z (e2 + z when tracking) is a difference of terms that float resolves to their own
            # size, not to the size of s: scale its error by the largest of the three columns of its axis
            scaled = e.max_abs / s_scale[e.column]
        else:
            scaled = e.max_scaled
        if fam in F32_BOUNDS and fam != "u" and scaled > F32_BOUNDS[fam]:
            out.append(f"{e.column}: relative error {scaled:.3g} > {F32_BOUNDS[fam]:g} (t = {e.at_t:g})")
    flips = sign_disagreements(a, ref)
    du = np.abs(a.u - ref.u).max(axis=1)
    u_scale = max(float(np.max(np.abs(ref.u))), 1e-300)
    if np.any(du[~flips] > F32_BOUNDS["u"] * u_scale):
        out.append(f"u: relative error {du[~flips].max() / u_scale:.3g} > {F32_BOUNDS['u']:g} where sign(s) agrees")
    jump = _switch_jump(cl, ref) if cl is not None else None
    if jump is not None and np.any(du[flips] > jump[flips] + F32_BOUNDS["u"] * u_scale):
        out.append("u: |error| exceeds the switching jump 2 (b_hat . phi) / |g| where sign(s) differs")
    # the share of (sample, axis) pairs: each axis slides on its own surface, so n axes see n times the
    # chances of a rounding-sized disagreement that one axis does
    elem = np.sign(a.s) != np.sign(ref.s)
    if elem.mean() > F32_BOUNDS["flips"]:
        out.append(f"sign(s) differs at {elem.sum()} of {elem.size} (sample, axis) pairs "
                   f"(> {F32_BOUNDS['flips']:.0%})")
    return out


def _s_scales(ref) -> dict:
    """Per ``s`` column, the largest magnitude among it and the ``x2`` and ``z`` columns of the same axis."""
    n = ref.s.shape[1]
    out = {}
    for i in range(n):
        parts = [ref.s[:, i], ref.x[:, n + i]]
        if "z" in ref.xc and ref.xc["z"].shape[1] == n:
            parts.append(ref.xc["z"][:, i])
        name = axis_names("s", n)[i]
        out[name] = max(max(float(np.max(np.abs(p))) for p in parts), 1e-300)
    return out


def instructions_per_step(count: dict) -> dict:
    """Instructions per controller step from the ``# count`` line of the Cortex-M4F program.

    ``ticks`` over ``steps`` timed controller steps, less the cost of reading
    the clock twice (``read_ticks`` over ``read_n`` empty intervals), times the
    instructions per tick measured on a loop of known length.

    Examples
    --------
    >>> instructions_per_step({"steps": 10, "ticks": 200, "read_ticks": 10, "read_n": 10,
    ...                        "spin_instructions": 4000, "spin_ticks": 100})["instructions_per_step"]
    760.0
    """
    per_tick = count["spin_instructions"] / count["spin_ticks"]
    per_step = (count["ticks"] / count["steps"] - count["read_ticks"] / count["read_n"]) * per_tick
    return {"instructions_per_step": round(per_step, 1), "instructions_per_tick": per_tick,
            "steps_counted": count["steps"]}


@dataclass
class EmbeddedReport:
    """What :func:`check_embedded` measured for one model; ``failures`` empty means every check passed."""

    model: str = ""
    rows: list = field(default_factory=list)        # (label, {column: max_abs}, {column: scaled}, note)
    columns: list = field(default_factory=list)
    sizes: dict = field(default_factory=dict)       # precision -> {object: {text, data, bss}}
    stack: dict = field(default_factory=dict)       # precision -> {function: bytes}
    controller_bytes: dict = field(default_factory=dict)   # target/precision -> sizeof(<m>_controller)
    counts: dict = field(default_factory=dict)      # precision -> instructions_per_step(...)
    qemu_seconds: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    failures: list = field(default_factory=list)

    def summary(self) -> dict:
        """``{"float": {"instructions_per_step", "flash_bytes", "static_ram_bytes", ...}, "double": ...}``."""
        out = {}
        for prec, objs in self.sizes.items():
            entry = {"flash_bytes": sum(s["text"] + s["data"] for s in objs.values()),
                     "static_ram_bytes": sum(s["data"] + s["bss"] for s in objs.values()),
                     "controller_struct_bytes": self.controller_bytes.get(f"cortex-m4f/{prec}")}
            if prec in self.counts:
                entry["instructions_per_step"] = self.counts[prec]["instructions_per_step"]
                entry["steps_counted"] = self.counts[prec]["steps_counted"]
            out[prec] = entry
        return out

    def format(self) -> str:
        cols = [c for c in self.columns if c != "t"]
        w = 36
        lines = [f"{self.model}: max |error| per column (and, below it, relative to the column's largest magnitude)",
                 "", f"{'comparison':<{w}}" + "".join(f"{c:>10}" for c in cols) + "  note"]
        for label, abs_err, scaled, note in self.rows:
            lines.append(f"{label:<{w}}" + "".join(f"{abs_err[c]:>10.2e}" for c in cols) + f"  {note}")
            lines.append(f"{'  relative':<{w}}" + "".join(f"{scaled[c]:>10.2e}" for c in cols))
        if self.sizes:
            lines += ["", "Cortex-M4F controller objects (arm-none-eabi-size, bytes; flash = text + data, "
                          "static RAM = data + bss)"]
            for prec, objs in self.sizes.items():
                for name, s in objs.items():
                    lines.append(f"  {prec:<7} {name:<30} text {s['text']:>6}  data {s['data']:>4}  "
                                 f"bss {s['bss']:>4}")
                total = sum(s["text"] + s["data"] for s in objs.values())
                lines.append(f"  {prec:<7} {'flash total':<30} {total:>11}   sizeof({self.model}_controller) "
                             f"{self.controller_bytes.get('cortex-m4f/' + prec, '?')} (RAM the caller provides)")
                if prec in self.stack:
                    st = ", ".join(f"{k} {v}" for k, v in sorted(self.stack[prec].items()))
                    lines.append(f"  {prec:<7} stack (-fstack-usage, bytes, libm not included): {st}")
                if prec in self.counts:
                    c = self.counts[prec]
                    lines.append(f"  {prec:<7} instructions per controller step: {c['instructions_per_step']:.1f} "
                                 f"(mean of {c['steps_counted']} steps, qemu -icount shift=0, "
                                 f"{c['instructions_per_tick']:g} instructions per SysTick tick)")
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


def _f32_row(report, label, a, ref, cl):
    flips = sign_disagreements(a, ref)
    du = np.abs(a.u - ref.u).max(axis=1)
    agree = du[~flips].max() if (~flips).any() else 0.0
    _row(report, label, a, ref, f"sign(s) differs at {flips.sum()} samples; |du| elsewhere <= {agree:.2e}")
    report.failures += [f"{label}: {v}" for v in f32_violations(a, ref, cl)]


def _pick(tr, idx):
    return type(tr)(t=tr.t[idx], x=tr.x[idx], u=tr.u[idx], s=tr.s[idx], xc={k: v[idx] for k, v in tr.xc.items()},
                    info=tr.info, ref=None if tr.ref is None else tr.ref[idx])


def check_embedded(cl: ClosedLoop, gen_dir, build_dir, *, m4: bool = True, print_every: int = 1,
                   qemu_timeout: float = 120.0, t_final: float | None = None, ts: float = 1e-3) -> EmbeddedReport:
    """Build and run everything for the model folder ``gen_dir`` of ``cl``, compare, and report.

    Raises only for missing tools, build errors and a folder that does not
    belong to ``cl`` (its hash differs: regenerate it).
    """
    report = EmbeddedReport(model=cl.name)
    gen_dir, build_dir = Path(gen_dir), Path(build_dir)
    man = check_folder(gen_dir)
    if man["hash"] != model_hash(cl):
        raise StaleGenerated(f"{gen_dir} was generated from another model or generator version (hash "
                             f"{man['hash'][:16]}, the model gives {model_hash(cl)[:16]}); run `aftc codegen`")
    t_final = cl.plant.horizon if t_final is None else float(t_final)
    t0 = time.perf_counter()
    ref = discrete_closed_loop(cl, t_final=t_final, ts=ts)
    report.columns = ref.columns()
    report.notes.append(f"reference: CasADi sampled-data loop, {ref.t.size} samples, Ts = {ts:g} s "
                        f"({time.perf_counter() - t0:.2f} s)")

    # A law that amplifies rounding near the origin (TSM's |x1|^(q/p-1)) runs apart in float and on another
    # libm (newlib's pow against glibc's) once the state is near 0: those closed-loop runs are compared up to
    # the first sample where ||x|| < the law's radius; the host double run and the float replay (the same
    # measurements in, sample by sample) cover every sample.
    part = None
    ctrl = cl.controller
    if ctrl.rounding_sensitive:
        near = np.nonzero(np.linalg.norm(ref.x, axis=1) < ctrl.rounding_radius)[0]
        if near.size:
            part = float(ref.t[near[0]])
            report.notes.append(f"{ctrl.rounding_note}: float and Cortex-M4F runs compared up to t = {part:g} s, where "
                                f"||x|| first falls below {ctrl.rounding_radius:g}")
    host = {p: build_host(gen_dir, build_dir, model=cl.name, precision=p) for p in ("double", "float")}
    for b in host.values():
        _check_heap(report, b, "nm")
    args = [repr(t_final), repr(ts)]
    run = {p: parse_output(run_host(b, args)) for p, b in host.items()}
    _check_scaled(report, "host double vs Python", run["double"], ref,
                  IMPLICIT_DOUBLE_RTOL if sampled_only(cl) else DOUBLE_RTOL)
    if part is None:
        _f32_row(report, "host float vs Python (double)", run["float"], ref, cl)
    else:
        early = np.nonzero(ref.t < part)[0]
        _f32_row(report, "host float vs Python (double)", _pick(run["float"], early), _pick(ref, early), cl)
    meas = np.column_stack([ref.t, ref.x] + ([ref.ref] if ref.ref is not None else []))
    measured = "".join(",".join(repr(float(v)) for v in row) + "\n" for row in meas)
    replay = parse_output(run_host(host["float"], ["--replay", repr(ts)], stdin=measured))
    _f32_row(report, "host float replay vs Python", replay, ref, cl)
    report.controller_bytes.update({f"host/{p}": r.info["sizeof_controller"] for p, r in run.items()})

    if not m4:
        report.notes.append("Cortex-M4F part skipped (--host-only)")
        return report
    count_n = min(1000, max(1, ref.t.size - 2))
    count_from = min(1000, max(0, ref.t.size - 1 - count_n))
    for prec in ("double", "float"):
        b = build_m4(gen_dir, build_dir, model=cl.name, precision=prec, print_every=print_every, t_final=t_final,
                     ts=ts, count_from=count_from, count_n=count_n)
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
        if "count" in tr.info and tr.info["count"]["steps"] > 0:
            report.counts[prec] = instructions_per_step(tr.info["count"])
        idx = np.searchsorted(ref.t, tr.t)
        if not np.array_equal(ref.t[idx], tr.t):
            report.failures.append(f"cortex-m4f {prec}: printed times are not the reference's samples")
            continue
        if part is not None:
            keep = tr.t < part
            if not np.all(np.isfinite(tr.x)):
                report.failures.append(f"cortex-m4f {prec}: the run has non-finite states")
            tr, idx = _pick(tr, np.nonzero(keep)[0]), idx[keep]
        if prec == "double":
            _check_scaled(report, "cortex-m4f double vs host double", tr, _pick(run["double"], idx),
                          max(M4_DOUBLE_RTOL, IMPLICIT_DOUBLE_RTOL) if sampled_only(cl) else M4_DOUBLE_RTOL)
        else:
            _row(report, "cortex-m4f float vs host float", tr, _pick(run["float"], idx), "information")
            _f32_row(report, "cortex-m4f float vs Python (double)", tr, _pick(ref, idx), cl)
    return report
