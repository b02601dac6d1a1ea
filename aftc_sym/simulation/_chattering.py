"""Measures of the switching part of a sampled control: the chattering index and the residual bands.

The explicit sign law switches its input by ``2 K / |g|`` at every sample once
``s`` is near 0; a smooth control follows the plant's slow dynamics (the
disturbance, the known ``f``). To tell them apart, the chattering index removes
the smooth part with a centred moving average over a fixed time window
(21 ms: longer than the fastest switching, 2 samples, at every period of the
studies, and shorter than the paper's example's slow terms, ``cos(1.8 t)``,
``sin(3 t)``) and averages what is left:

    chattering index = mean_k |u_k - MA_w(u)_k|   over the second half of the run,

``MA_w`` the centred mean over ``2 h + 1`` samples, ``h = round(w / (2 Ts))``,
taken only where the whole window lies inside the run; for ``n > 1`` inputs the
mean runs over samples and inputs. The bands are the largest ``||x||`` and
``||s||`` over the second half of the run (where every law of the studies has
settled at the periods they run at, so the numbers measure the residual
motion, not the transient).
"""

from __future__ import annotations

import numpy as np

from ..core._errors import ParameterError

__all__ = ["CHATTER_WINDOW", "chattering_index", "second_half_max", "window_half_width"]

#: Width of the moving average of the chattering index, s.
CHATTER_WINDOW = 0.021


def window_half_width(ts: float, window: float = CHATTER_WINDOW) -> int:
    """``h``, the moving average spans ``2 h + 1`` samples: ``round(window / (2 Ts))``, at least 1.

    Examples
    --------
    >>> window_half_width(1e-3), window_half_width(1e-4), window_half_width(1e-2)
    (10, 105, 1)
    """
    if not (np.isfinite(ts) and ts > 0):
        raise ParameterError(f"ts must be > 0, got {ts!r}")
    if not (np.isfinite(window) and window > 0):
        raise ParameterError(f"window must be > 0, got {window!r}")
    return max(1, int(round(window / (2.0 * ts))))


def _check(t, a, what):
    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if t.ndim != 1 or a.ndim != 2 or a.shape[0] != t.size or t.size < 2:
        raise ParameterError(f"{what} must have shape ({t.size}, k) on a grid of at least 2 points, got {a.shape}")
    return t, a


def chattering_index(t, u, *, window: float = CHATTER_WINDOW) -> float:
    """Mean ``|u_k - MA(u)_k|`` over the second half of the run (see the module docstring).

    Parameters
    ----------
    t : (N,) array
        Sample times, uniformly spaced (``Ts = t[1] - t[0]``).
    u : (N,) or (N, n) array
        The control at each sample.
    window : float
        Width of the centred moving average, s.

    Examples
    --------
    A constant plus a switching part of amplitude 0.5 (``+0.5, -0.5, ...``):

    >>> import numpy as np
    >>> t = np.arange(2001) * 1e-3
    >>> round(chattering_index(t, 3.0 + 0.5 * (-1.0) ** np.arange(2001)), 3)
    0.476
    """
    t, u = _check(t, u, "u")
    ts = float(t[1] - t[0])
    h = window_half_width(ts, window)
    n = t.size
    if n < 2 * h + 2:
        raise ParameterError(f"the run ({n} samples) is shorter than the moving average window ({2 * h + 1} samples)")
    c = np.cumsum(np.vstack([np.zeros((1, u.shape[1])), u]), axis=0)
    idx = np.arange(h, n - h)                       # samples whose whole window lies inside the run
    ma = (c[idx + h + 1] - c[idx - h]) / (2 * h + 1)
    keep = t[idx] >= t[0] + 0.5 * (t[-1] - t[0])
    dev = np.abs(u[idx] - ma)[keep]
    return float(dev.mean()) if dev.size else float("nan")


def second_half_max(t, a) -> float:
    """``max ||a_k||`` over the second half of the run (``a``: ``(N,)`` or ``(N, k)``).

    Examples
    --------
    >>> import numpy as np
    >>> second_half_max(np.arange(5.0), np.array([[9.0, 0], [1, 0], [3, 4], [0, 1], [0, 2]]))
    5.0
    """
    t, a = _check(t, a, "a")
    keep = t >= t[0] + 0.5 * (t[-1] - t[0])
    return float(np.linalg.norm(a[keep], axis=1).max())
