"""``aftc embedded``: build and run the C loop of every generated model on the host and the Cortex-M4F.

For each model folder (``generated/<m>/``, rebuilt from the spec in its
manifest), :func:`check_embedded` compares the host and Cortex-M4F runs with
the symbolic sampled-data loop and measures instructions per controller step,
flash and static RAM. :func:`write_report` writes them to ``report.json``:
``{"<model>": {"float": {"instructions_per_step": N, "flash_bytes": N,
"static_ram_bytes": N, ...}, "double": {...}}}``.
"""

from __future__ import annotations

import json
from pathlib import Path

from aftc_sym.core._files import atomic_write

__all__ = ["write_report"]


def write_report(reports, path) -> Path:
    """Write the per-model, per-precision summary of :class:`EmbeddedReport` objects as JSON."""
    data = {r.model: r.summary() for r in reports}
    return atomic_write(Path(path), (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())
