"""Verification of a model that exists only in discrete time (the implicit switching law).

Such a model (:func:`aftc_sym.controllers._implicit.sampled_only`) has no closed-loop ODE,
so the sections of :mod:`codegen.verify._casadi` and :mod:`codegen.verify._simd`
(RK4, outputs, batch, CVODES, the SIMD kernel) do not exist for it. What it has
is checked here, against the symbolic layer evaluated by CasADi's virtual
machine:

* ``functions``: the generated ``<m>_step`` and ``<m>_step_f32`` at the random
  and awkward points of :func:`codegen.verify.function_points` (with ``Ts``,
  gains and parameters drawn apart), so both branches of the projection and
  ``K = 0`` are met;
* ``sampled loop``: the generated firmware loop (wrapper, step, plant) against
  :func:`aftc_sym.discrete_closed_loop` fed the same measurement noise, with
  the one-sample delay, over the model's horizon.
"""

from __future__ import annotations

import ctypes

import numpy as np

import aftc_sym
from aftc_sym import ClosedLoop

from .._build import compile_shared
from ..casadi_c._functions import reference_functions
from ..casadi_c._wrapper import CompiledFunction
from ._casadi import _reference_input, _vm, function_points
from ._common import ATOL, ATOL_F32, RTOL, RTOL_F32, compare_arrays, compare_signals

__all__ = ["sampled_sections", "step_functions", "step_rows", "LOOP_RTOL"]

#: Firmware loop against the symbolic loop, relative to each signal's scale. The generated step writes
#: |x|^(m/3) with cbrt (a different rounding from CasADi's pow), and the implicit law's closed loop
#: amplifies rounding near the origin (see codegen.embedded._check.IMPLICIT_DOUBLE_RTOL): on the paper's
#: example at Ts = 1 ms over 10 s, 2e-16 / 3e-15 of the scale in x / u with the noise of this check,
#: 9e-13 / 3e-10 without noise, where the state comes closer to the origin.
LOOP_RTOL = 1e-8


def step_functions(folder, m: str, cache_dir=None) -> tuple:
    """``({name: CompiledFunction}, library)``: ``<m>_step`` and ``<m>_step_f32`` of a folder, compiled."""
    lib = compile_shared([folder / f"{m}_step.c", folder / f"{m}_step_f32.c"], name=f"{m}_steps",
                         flags=("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic"), cache_dir=cache_dir)
    dll = ctypes.CDLL(str(lib.path))
    return {f"{m}_step": CompiledFunction(dll, f"{m}_step", f"{m}_step"),
            f"{m}_step_f32": CompiledFunction(dll, f"{m}_step_f32", f"{m}_step_f32")}, lib


def step_rows(cl: ClosedLoop, fns: dict, *, points: int = 100, seed: int = 0) -> list:
    """The compiled steps ``fns`` (``{name: CompiledFunction}``) against ``cl``'s symbolic step."""
    ref = reference_functions(cl)["step"]
    rng = np.random.default_rng(seed + 1)
    p_nom = cl.plant.p_nominal
    k_nom = cl.controller.gain_vector()
    acc: dict = {}
    for label, x, t, xc in function_points(cl, points, seed):
        note = "awkward" if label != "random" else "random"
        pm = p_nom * rng.uniform(0.8, 1.2, p_nom.size)
        k = k_nom * rng.uniform(0.5, 2.0, k_nom.size)
        step_in = dict(x=x, t=t, xc=xc, Ts=float(rng.uniform(1e-4, 1e-2)), k=k, p_model=pm)
        r_in = _reference_input(cl, t)
        if r_in is not None:
            step_in["r"] = r_in
        want = _vm(ref, **step_in)
        for fname, f in fns.items():
            got = f(**step_in)
            for o in ref.name_out():
                a, b = acc.setdefault((fname, o, note), ([], []))
                a.append(np.ravel(got[o]))
                b.append(np.ravel(want[o]))
    rows = []
    for (fname, o, note), (a, b) in acc.items():
        f32 = fname.endswith("_f32")
        rows.append(compare_arrays("functions", f"{fname}: {o}", np.concatenate(a), np.concatenate(b),
                                   rtol=RTOL_F32 if f32 else RTOL, atol=ATOL_F32 if f32 else ATOL,
                                   note=f"{note} points" + (", single precision vs double symbolic" if f32 else "")))
    rows.sort(key=lambda r: r.note)
    return rows


def sampled_sections(cl: ClosedLoop, folder, *, points: int = 100, seed: int = 0, t_final: float | None = None,
                     cache_dir=None) -> tuple:
    """``(rows, flags)``: the comparisons of a discrete-time-only model folder (see the module docstring)."""
    from ..embedded._sampled import SampledLoop

    fns, lib = step_functions(folder, cl.name, cache_dir)
    rows = step_rows(cl, fns, points=points, seed=seed)
    loop = SampledLoop(cl, folder=folder, cache_dir=cache_dir)
    horizon = cl.plant.horizon if t_final is None else float(t_final)
    ts = 1e-3
    n = int(round(horizon / ts))
    noise = np.full(cl.nx, 1e-4)
    x0 = cl.initial_state()[cl.layout.slice("x")]
    res = loop.run(x0[None, :], t_final=n * ts, ts=ts, noise=noise, delay=True, seed=seed, record_every=1,
                   progress=False)
    tr = aftc_sym.discrete_closed_loop(cl, t_final=n * ts, ts=ts, noise_values=loop.noise(seed, 0, n + 1, noise),
                                       delay=True)
    note = f"Ts = {ts:g} s, {n} samples, noise {noise[0]:g}, one-sample delay"
    rows.append(compare_signals("sampled loop", "x (firmware loop vs discrete_closed_loop)", res.history["x"][0],
                                tr.x, rtol=LOOP_RTOL, note=note))
    rows.append(compare_signals("sampled loop", "u", res.history["u"][0], tr.u, rtol=LOOP_RTOL, note=note))
    if cl.nxc:
        xc_ref = np.hstack([tr.xc[b.name] for b in cl.controller.state_blocks()])
        rows.append(compare_signals("sampled loop", "xc", res.history["xc"][0], xc_ref, rtol=LOOP_RTOL, note=note))
    return rows, tuple(lib.flags)
