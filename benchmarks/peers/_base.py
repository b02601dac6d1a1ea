"""What every peer provides: a name, how it runs, and what it returns."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Peer", "RunResult", "Unavailable"]


class Unavailable(Exception):
    """The peer cannot run here (a library is missing, a build failed); the message says why."""


@dataclass
class RunResult:
    """Final augmented states ``(x1, x2, z, b0_hat, b1_hat)`` (n x 5) and settle times (n, or None)."""

    xa_final: np.ndarray
    settle: np.ndarray | None = None


@dataclass
class Peer:
    """One row of the table.

    ``max_traj``/``max_steps`` cap the work for slow peers (None: the full
    problem); the time per trajectory-step is then measured on the subset and
    the table says so. ``switch`` is the law the peer integrates: the exact
    ``"sign"`` law, or the ``"boundary"`` layer for adaptive solvers;
    ``precision`` is ``"double"`` or ``"single"`` (the agreement check then
    allows for float arithmetic).
    """

    key: str
    label: str
    threads: int = 1
    switch: str = "sign"
    precision: str = "double"
    max_traj: int | None = None
    max_steps: int | None = None
    flags: str = ""
    note: str = ""
    info: dict = field(default_factory=dict)

    def setup(self, problem) -> None:
        """Build, compile or import what the peer needs (not timed); raise Unavailable."""

    def build_c(self, sources, name: str, flags, ldflags=None) -> ctypes.CDLL:
        """Compile C ``sources`` with ``flags`` through the toolkit's build cache and load the library.

        ``ldflags`` default: OpenMP's and ``-lm`` where ``flags`` ask for OpenMP, else ``-lm``. Records the
        flags, the library and the compiler command; raises :class:`Unavailable` where codegen does not import or
        the build fails.
        """
        try:
            from codegen import BuildError, compile_shared
        except ImportError as exc:
            raise Unavailable(f"codegen not importable: {exc}") from None
        flags = tuple(flags)
        if ldflags is None:
            ldflags = ("-fopenmp", "-lm") if "-fopenmp" in flags else ("-lm",)
        try:
            lib = compile_shared(list(sources), name=name, flags=flags, ldflags=ldflags)
        except BuildError as exc:
            raise Unavailable(f"build failed: {exc}") from None
        self.flags = " ".join(flags)
        self.info["library"] = str(lib.path)
        self.info["command"] = " ".join(lib.command)
        return ctypes.CDLL(str(lib.path))

    def bind(self, problem, x0: np.ndarray, n_steps: int):
        """Prepare a run over ``x0`` for ``n_steps`` steps (not timed); return a callable
        that does the timed work and returns a :class:`RunResult`."""
        raise NotImplementedError
