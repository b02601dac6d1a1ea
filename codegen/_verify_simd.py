"""The ``aftc verify`` section of the SIMD batch kernel.

Wraps :func:`codegen._simd_kernel.verify_simd` (the kernel against CasADi's
own generated code over a batch of the paper's example) as rows of the
verification table. The kernel verified is the committed one when the model
folder has it, so ``aftc verify`` checks what ``generated/`` ships.
"""

from __future__ import annotations

from ._simd_kernel import SimdBatch, verify_simd
from ._verify import Comparison, VerifyContext

__all__ = ["simd_sections"]

SECTION = "simd kernel vs casadi"


def simd_sections(ctx: VerifyContext) -> list:
    """Rows: each final quantity relative to the trajectory's scale, and the settle times."""
    n_traj = int(ctx.options.get("simd_trajectories", 10000))
    if n_traj == 0:
        return []
    folder = getattr(ctx.model, "folder", None)
    committed = folder is not None and (folder / f"{ctx.model.name}_simd.c").is_file()
    kernel = SimdBatch(ctx.cl, name=ctx.model.name, source=folder if committed else None)
    dt = 1e-3
    rep = verify_simd(n_traj, dt=dt, switch=ctx.cl.law.switch, rtol=1e-12, seed=ctx.seed,
                      reference="compiled-model", kernel=kernel)
    n = ctx.cl.n
    x_abs = max(r["max_abs"] for r in list(rep["quantities"].values())[: 2 * n])
    note = (f"{n_traj} trajectories, 10 s, dt={dt:g}, kernel {rep['kernel_build']} "
            f"({' '.join(rep['kernel_flags'])}); error relative to max(|reference|, ||x0||). "
            f"{rep['n_beyond']} trajectories differ beyond 1e-12 relative to the value itself, by at most "
            f"{x_abs:.1e} absolute in the states: final states in the chattering band at the origin")
    rows = [Comparison(SECTION, f"{ctx.model.name}_simd: {q}", n_traj, r["max_abs"], r["max_scaled"],
                       r["n_beyond_scaled"] == 0, "rel 1e-12 of scale", note)
            for q, r in rep["quantities"].items()]
    # settle times are grid times: any difference is a whole step, so they must be equal
    rows.append(Comparison(SECTION, f"{ctx.model.name}_simd: settle_time", n_traj, rep["settle_max_diff"],
                           rep["settle_max_diff"] / 10.0, rep["settle_equal"] == n_traj and rep["all_finite"],
                           "equal, all finite", note))
    return rows
