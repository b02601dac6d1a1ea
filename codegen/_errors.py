"""The errors of codegen's own that modules without CasADi raise too (a kernel loaded from its record)."""

from __future__ import annotations

from aftc_sym import AftcError

__all__ = ["StaleGenerated"]


class StaleGenerated(AftcError):
    """A generated folder does not match the model it is used for (regenerate it)."""
