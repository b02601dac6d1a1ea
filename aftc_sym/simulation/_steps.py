"""How many steps a run takes and whether its arrays fit: checks every back end makes before it allocates.

Apart from :mod:`aftc_sym.simulation._simulate` (which re-exports them) so that a
compiled batch checks its horizon and its memory without loading CasADi.
"""

from __future__ import annotations

from ..core._validate import ParameterError, check_finite_scalar

__all__ = ["MAX_STEPS", "check_memory", "step_count"]

#: Most steps (or samples) of one run, every back end: below 2**31, so that no kernel's step counter
#: can overflow, and about a day of compute at 1 us a step. ``t_final = 1e308`` or ``dt = 5e-324``
#: would otherwise overflow the count or ask ``np.arange`` for terabytes.
MAX_STEPS = 10**9


def step_count(t_final, dt, *, dt_name: str = "dt") -> int:
    """``t_final / dt``, checked: a positive whole number of steps, at most :data:`MAX_STEPS`.

    Nothing is allocated, so a kernel that keeps no per-step record can check its horizon
    without building the grid.

    Examples
    --------
    >>> step_count(0.003, 1e-3)
    3
    >>> try:
    ...     step_count(1e308, 1e-3)
    ... except ParameterError as exc:
    ...     print(str(exc).partition(", got")[0])
    t_final / dt must be at most 1e+09 steps (MAX_STEPS)
    """
    dt = check_finite_scalar(dt_name, dt, low=0)
    t_final = check_finite_scalar("t_final", t_final, low=0)
    if dt > t_final:
        raise ParameterError(f"{dt_name} must be <= t_final = {t_final}, got {dt_name} = {dt}")
    ratio = t_final / dt                   # inf for 1e308 / 1e-3 or 1 / 5e-324: refused before int()
    if not ratio <= MAX_STEPS:
        raise ParameterError(f"t_final / {dt_name} must be at most {MAX_STEPS:g} steps (MAX_STEPS), got t_final = "
                             f"{t_final:g} s / {dt_name} = {dt:g} s = {ratio:.4g} steps")
    n_steps = int(round(ratio))
    if n_steps < 1 or abs(n_steps * dt - t_final) > 1e-9 * max(1.0, t_final):
        raise ParameterError(f"t_final must be a positive whole multiple of {dt_name} = {dt}, got t_final = {t_final}")
    return n_steps


def check_memory(need: float, what: str, hint: str) -> None:
    """Refuse work whose arrays need more than 80 % of the memory this machine has free.

    ``what`` says what needs ``need`` bytes ("a batch of 10 trajectories"), ``hint`` what to do instead.
    Where the free memory cannot be read (not Linux), nothing is refused.
    """
    import os

    try:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return
    if need > 0.8 * avail:
        raise ParameterError(f"{what} needs about {need / 2**30:.1f} GiB, more than this machine has free "
                             f"({avail / 2**30:.1f} GiB); {hint}")
