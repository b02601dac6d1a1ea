"""Named blocks of a state vector: the one place that knows where ``x1``, ``z`` or ``b_hat`` sit.

The closed loop integrates one augmented state ``xa = (X1, X2, <controller
blocks>)``; for the paper's example ``(x1, x2, z, b0_hat, b1_hat)``. The
controller decides its own blocks (the AFTC law has ``z`` and ``b_hat``, a
linear sliding-mode controller none), so no code outside this module slices
``xa`` by arithmetic such as ``2*n`` or ``3*n``: it asks the layout.

Two groups are always defined: ``"x"`` (the plant state ``X1, X2``) and
``"xc"`` (all controller blocks, in order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._errors import ParameterError

__all__ = ["Block", "StateLayout", "axis_names"]


def axis_names(base: str, n: int) -> tuple:
    """``(base,)`` for one axis, else ``(base_0, ..., base_{n-1})``.

    Examples
    --------
    >>> axis_names("x1", 1), axis_names("x1", 2)
    (('x1',), ('x1_0', 'x1_1'))
    """
    return (base,) if n == 1 else tuple(f"{base}_{i}" for i in range(n))


@dataclass(frozen=True)
class Block:
    """One named block of a state vector: ``size`` elements called ``labels``."""

    name: str
    size: int
    labels: tuple

    def __post_init__(self):
        if len(self.labels) != self.size:
            raise ParameterError(f"block {self.name!r} has size {self.size} but {len(self.labels)} labels")


class StateLayout:
    """An ordered set of :class:`Block`, with slices by name.

    Parameters
    ----------
    blocks : sequence of Block
    groups : mapping of str to sequence of str, optional
        Names for runs of consecutive blocks (``"x"`` for ``("x1", "x2")``).

    Examples
    --------
    >>> lay = StateLayout([Block("x1", 1, ("x1",)), Block("x2", 1, ("x2",)), Block("z", 1, ("z",))],
    ...                   groups={"x": ("x1", "x2")})
    >>> lay.size, lay.slice("x"), lay.names
    (3, slice(0, 2, None), ('x1', 'x2', 'z'))
    >>> import numpy as np
    >>> {k: v.tolist() for k, v in lay.split(np.array([1.0, 2.0, 3.0])).items()}
    {'x1': [1.0], 'x2': [2.0], 'z': [3.0]}
    """

    def __init__(self, blocks, *, groups=None):
        self.blocks = tuple(blocks)
        self._slices = {}
        i = 0
        for b in self.blocks:
            if b.name in self._slices:
                raise ParameterError(f"block name {b.name!r} used twice")
            self._slices[b.name] = slice(i, i + b.size)
            i += b.size
        self.size = i
        for g, members in (groups or {}).items():
            members = tuple(members)
            if g in self._slices:
                raise ParameterError(f"group name {g!r} is also a block name")
            if not members:
                self._slices[g] = slice(i, i)
                continue
            idx = [self.block_names.index(m) for m in members]
            if idx != list(range(idx[0], idx[0] + len(idx))):
                raise ParameterError(f"group {g!r} must list consecutive blocks in order, got {members}")
            self._slices[g] = slice(self._slices[members[0]].start, self._slices[members[-1]].stop)
        self._groups = {g: tuple(m) for g, m in (groups or {}).items()}

    @property
    def block_names(self) -> tuple:
        return tuple(b.name for b in self.blocks)

    @property
    def names(self) -> tuple:
        """Every element's label, in order."""
        return tuple(lab for b in self.blocks for lab in b.labels)

    def __contains__(self, name) -> bool:
        return name in self._slices

    def block(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(name)

    def slice(self, name: str) -> slice:
        """The slice of block or group ``name``."""
        try:
            return self._slices[name]
        except KeyError:
            raise ParameterError(f"no block or group {name!r}; known: {list(self._slices)}") from None

    def size_of(self, name: str) -> int:
        s = self.slice(name)
        return s.stop - s.start

    def labels(self, name: str) -> tuple:
        return self.names[self.slice(name)]

    def get(self, v, name: str):
        """Block or group ``name`` of ``v`` (numpy: along the last axis; CasADi: rows)."""
        s = self.slice(name)
        if isinstance(v, np.ndarray):
            return v[..., s]
        return v[s.start:s.stop]

    def split(self, v) -> dict:
        """``{block name: part of v}`` for every block, in order."""
        return {b.name: self.get(v, b.name) for b in self.blocks}

    def sub(self, names) -> "StateLayout":
        """The layout of the listed blocks alone (in their order here)."""
        return StateLayout([b for b in self.blocks if b.name in set(names)])

    def describe(self) -> list:
        """``[[name, size, [labels]], ...]``: a JSON-ready description."""
        return [[b.name, b.size, list(b.labels)] for b in self.blocks]

    def __repr__(self) -> str:
        return "StateLayout(" + ", ".join(f"{b.name}[{b.size}]" for b in self.blocks) + ")"
