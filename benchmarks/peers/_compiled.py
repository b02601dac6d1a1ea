"""The project's compiled batch back ends: ``codegen.CompiledModel`` and ``codegen.SimdBatch``.

Both share the ``.batch(x0, *, t_final, dt, params=None, threads=None,
progress=True) -> codegen.BatchResult`` contract; the time measured is the
whole ``.batch`` call (input checks, the C run and the result arrays), with the
progress bar off.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._base import Peer, RunResult, Unavailable

__all__ = ["CodegenBatch"]


def _describe_flags(model) -> str:
    """The compiler flags the back end reports, wherever it keeps them."""
    for path in (("library", "flags"), ("flags",), ("build", "flags")):
        obj = model
        try:
            for attr in path:
                obj = getattr(obj, attr)
        except AttributeError:
            continue
        if obj:
            return obj if isinstance(obj, str) else " ".join(map(str, obj))
    return ""


@dataclass
class CodegenBatch(Peer):
    """``cls_name`` names the class in :mod:`codegen`; ``options`` go to its constructor (``precision`` too, when
    not double)."""

    cls_name: str = "CompiledModel"
    options: dict = field(default_factory=dict)

    def setup(self, problem) -> None:
        options = dict(self.options)
        if self.precision != "double":
            options["precision"] = self.precision
        try:
            import codegen
        except ImportError as exc:
            raise Unavailable(f"codegen not importable: {exc}") from None
        cls = getattr(codegen, self.cls_name, None)
        if cls is None:
            raise Unavailable(f"codegen.{self.cls_name} not available in this checkout")
        try:
            make = getattr(cls, "for_closed_loop", cls)  # CompiledModel generates into its cache
            self._model = make(problem.cl, **options)
            # Build (or load from cache) and touch every code path once, untimed.
            self._model.batch(problem.x0[:4], t_final=10 * problem.dt, dt=problem.dt, threads=self.threads,
                              progress=False)
        except Exception as exc:  # a back end that fails to build is reported, not fatal
            raise Unavailable(f"{self.cls_name} failed: {type(exc).__name__}: {exc}") from None
        self.flags = _describe_flags(self._model)
        vector = getattr(self._model, "vector", None)
        if vector is not None:
            self.note = (self.note + " " if self.note else "") + vector.describe()

    def bind(self, problem, x0, n_steps):
        x0 = np.ascontiguousarray(x0, dtype=np.float64)
        t_final = problem.t_final(n_steps)

        def work():
            res = self._model.batch(x0, t_final=t_final, dt=problem.dt, threads=self.threads, progress=False)
            xa = np.full((res.n_traj, 5), np.nan)
            xa[:, :2] = res.x_final
            xa[:, 3:5] = res.b_hat_final
            self.info["batch_info"] = {k: v for k, v in res.info.items() if isinstance(v, (str, int, float, bool))}
            return RunResult(xa, np.asarray(res.settle_time))

        return work
