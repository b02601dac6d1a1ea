"""aftc verify's SIMD section: rows built from the kernel's comparison, and failures seen."""

import numpy as np

from aftc_sym import paper_closed_loop
from codegen.verify import run_verify


def test_simd_section_rows_pass_and_cover_every_final_quantity():
    rep = run_verify(paper_closed_loop(), points=5, cvodes=False, simd_trajectories=64,
                     sections=["codegen.verify._simd:simd_sections"])
    names = [r.name.split(": ")[1] for r in rep.rows]
    # the committed (general) kernel and the kernel for p_model = p_plant, every state and the settle times;
    # then the kernel with per-trajectory gains, every state; then the single-precision kernel step by step and
    # its settled verdicts (all clear on the paper's box)
    assert names == ["x1", "x2", "z", "b0_hat", "b1_hat", "settle_time"] * 2 + ["x1", "x2", "z", "b0_hat", "b1_hat"] \
        + ["steps", "settled (clear verdicts)"]
    assert sum("(gains per trajectory)" in r.name for r in rep.rows) == 5
    assert sum("(tied)" in r.name for r in rep.rows) == 6
    assert sum(r.name.startswith("hps_aftc_simd_f32: ") for r in rep.rows) == 2
    assert rep.passed
    assert all(r.n == 64 for r in rep.rows[:12])


def test_simd_section_can_be_skipped():
    rep = run_verify(paper_closed_loop(), points=5, cvodes=False, simd_trajectories=0,
                     sections=["codegen.verify._simd:simd_sections"])
    assert rep.rows == []


def test_simd_section_fails_when_the_kernel_is_wrong(monkeypatch):
    # A kernel whose final states are off by 1e-9 of their scale must fail the 1e-12 check.
    from codegen.simd import _batch as simd_batch

    real = simd_batch.SimdBatch.batch

    def skewed(self, x0, **kw):
        res = real(self, x0, **kw)
        res.x_final = res.x_final + 1e-9 * np.linalg.norm(x0, axis=1)[:, None]
        return res

    monkeypatch.setattr(simd_batch.SimdBatch, "batch", skewed)
    rep = run_verify(paper_closed_loop(), points=5, cvodes=False, simd_trajectories=32,
                     sections=["codegen.verify._simd:simd_sections"])
    failed = {r.name.split(": ")[1] for r in rep.failures()}
    assert {"x1", "x2"} <= failed


def test_single_precision_rows_fail_when_the_float_kernel_is_wrong(monkeypatch):
    # Every stored float state off by 1e-6 of the trajectory's scale (8 float epsilons, 2 allowed per step),
    # and one trajectory that never settles: the step row and the verdict row must fail; the double rows
    # must not.
    from codegen.simd import _batch as simd_batch

    real = simd_batch.SimdBatch.batch

    def skewed(self, x0, **kw):
        res = real(self, x0, **kw)
        if self.precision == "single":
            if res.history:
                k = np.arange(res.history["x"].shape[1]) % 2     # every other step off: each step is wrong
                res.history["x"] = res.history["x"] + 1e-6 * np.linalg.norm(x0[res.history["index"]], axis=1)[
                    :, None, None] * k[None, :, None]
            res.settle_time[0] = np.nan
        return res

    monkeypatch.setattr(simd_batch.SimdBatch, "batch", skewed)
    rep = run_verify(paper_closed_loop(), points=5, cvodes=False, simd_trajectories=32,
                     sections=["codegen.verify._simd:simd_sections"])
    assert {r.name for r in rep.failures()} == {"hps_aftc_simd_f32: steps",
                                                "hps_aftc_simd_f32: settled (clear verdicts)"}
    steps = next(r for r in rep.failures() if r.name.endswith("steps"))
    assert steps.worst["where"].startswith("trajectory ") and steps.repro == "--only f32"
