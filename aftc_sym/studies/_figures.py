"""The paper's Figs. 1-5 and a generic trajectory plot, written as PNG files.

Figures are built on :class:`matplotlib.figure.Figure` directly (Agg canvas),
so nothing here touches pyplot's global state or needs a display.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..core._files import atomic_write
from ..core._text import fit_title
from ..simulation._trajectory import Trajectory

__all__ = [
    "fig1_open_loop_phase",
    "fig2_open_loop_states",
    "fig3_states_control",
    "fig4_sliding_surface",
    "fig5_estimates",
    "plot_trajectory",
    "render_trajectory",
]

_DPI = 120


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda fh: fig.savefig(fh, dpi=_DPI, format=fmt))


def _run_label(tr: Trajectory) -> str:
    """`` (sign law, RK4 dt = 0.0001 s)`` from the trajectory's options, or nothing."""
    sw, dt = tr.info.get("switch"), tr.info.get("dt")
    if sw is None:
        return ""
    law = "sign law" if sw == "sign" else f"boundary layer rho = {tr.info.get('rho'):g}"
    if dt is None:
        return f"\n({law})"
    if tr.info.get("method") == "cvodes":
        return f"\n({law}, CVODES, output every {dt:g} s)"
    return f"\n({law}, RK4 dt = {dt:g} s)"


def _check_xy(t, x):
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or x.ndim != 2 or x.shape[0] != t.size or x.shape[1] < 2:
        raise ValueError(f"t must be (N,) and x (N, 2n), got t {t.shape} and x {x.shape}")
    return t, x


def fig1_open_loop_phase(t, x, path, *, section=None, section_label="once per forcing period",
                         title_plant="HPS") -> Path:
    """Fig. 1: phase portrait ``x1`` vs ``x2`` of the uncontrolled plant.

    Parameters
    ----------
    t, x : arrays
        Open-loop samples, ``(N,)`` and ``(N, 2)`` (e.g. from
        :func:`open_loop_trajectory`).
    path : path-like
        PNG file to write.
    section : (M, 2) array, optional
        States sampled once per forcing period (a stroboscopic Poincare
        section), drawn in a second panel: a chaotic motion scatters them over
        a folded, layered set, a periodic one collapses them onto a few points.
    section_label : str
        Legend text for ``section``.
    title_plant : str
        Name in the title.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> t = np.linspace(0, 10, 101); x = np.column_stack([np.sin(t), np.cos(t)])
    >>> p = fig1_open_loop_phase(t, x, os.path.join(tempfile.mkdtemp(), "f1.png"))
    >>> p.stat().st_size > 0
    True
    """
    t, x = _check_xy(t, x)
    if section is not None:
        section = np.asarray(section, dtype=float)
        if section.ndim != 2 or section.shape[1] < 2:
            raise ValueError(f"section must be (M, 2), got {section.shape}")
    fig = Figure(figsize=(12.0, 5.2) if section is not None else (6.4, 5.2))
    axes = fig.subplots(1, 2 if section is not None else 1, squeeze=False)[0]
    ax = axes[0]
    ax.plot(x[:, 0], x[:, 1], lw=0.3, color="tab:blue", alpha=0.8, label=f"trajectory, t = 0 to {t[-1]:.4g} s")
    ax.plot(x[0, 0], x[0, 1], "o", color="tab:red", ms=6, label=f"x(0) = ({x[0, 0]:g}, {x[0, 1]:g})")
    ax.set_title(f"Fig. 1. Uncontrolled {title_plant} (u = 0, disturbance on)\n(a) phase portrait")
    if section is not None:
        b = axes[1]
        b.plot(section[:, 0], section[:, 1], ".", color="black", ms=1.5,
               label=f"{section_label} ({section.shape[0]} points)")
        b.set_title("(b) stroboscopic Poincare section (zoomed)")
    for a in axes:
        a.set_xlabel("x1 (rad)")
        a.set_ylabel("x2 (rad/s)")
        a.grid(True, lw=0.3)
        a.legend(loc="upper right", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    return _save(fig, path)


def fig2_open_loop_states(t, x, path, *, t_show=None, title_plant="HPS") -> Path:
    """Fig. 2: the uncontrolled states ``x1(t)`` and ``x2(t)``.

    Parameters
    ----------
    t, x : arrays
        Open-loop samples, ``(N,)`` and ``(N, 2)``.
    path : path-like
        PNG file to write.
    t_show : float, optional
        Plot only ``t <= t_show`` (s); everything if omitted.
    title_plant : str
        Name in the title.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> t = np.linspace(0, 10, 101); x = np.column_stack([np.sin(t), np.cos(t)])
    >>> fig2_open_loop_states(t, x, os.path.join(tempfile.mkdtemp(), "f2.png")).suffix
    '.png'
    """
    t, x = _check_xy(t, x)
    if t_show is not None:
        keep = t <= t_show
        t, x = t[keep], x[keep]
    fig = Figure(figsize=(8.0, 5.2))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(t, x[:, 0], lw=0.7, color="tab:blue", label="x1")
    ax1.set_ylabel("x1 (rad)")
    ax2.plot(t, x[:, 1], lw=0.7, color="tab:orange", label="x2")
    ax2.set_ylabel("x2 (rad/s)")
    ax2.set_xlabel("t (s)")
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax1.set_title(f"Fig. 2. Uncontrolled {title_plant} (u = 0, disturbance on): states")
    fig.tight_layout()
    return _save(fig, path)


def fig3_states_control(tr: Trajectory, path, *, settle_time=None) -> Path:
    """Fig. 3: closed-loop states (a) and control input (b).

    Parameters
    ----------
    tr : Trajectory
    path : path-like
        PNG file to write.
    settle_time : float, optional
        Marked with a vertical line (s).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, os
    >>> from aftc_sym import paper_closed_loop, simulate
    >>> tr = simulate(paper_closed_loop(), t_final=0.1, dt=1e-3)
    >>> fig3_states_control(tr, os.path.join(tempfile.mkdtemp(), "f3.png")).name
    'f3.png'
    """
    n = tr.n
    fig = Figure(figsize=(8.0, 6.0))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for i in range(n):
        sfx = "" if n == 1 else f"_{i}"
        ax1.plot(tr.t, tr.x1[:, i], lw=1.2, label=f"x1{sfx} (rad)")
        ax1.plot(tr.t, tr.x2[:, i], lw=1.2, ls="--", label=f"x2{sfx} (rad/s)")
        ax2.plot(tr.t, tr.u[:, i], lw=0.8, color="tab:green", label=f"u{sfx}")
    if settle_time is not None and np.isfinite(settle_time):
        for ax in (ax1, ax2):
            ax.axvline(settle_time, color="gray", lw=0.8, ls=":")
        ax1.plot([], [], color="gray", lw=0.8, ls=":", label=f"||x|| < 1e-3 from t = {settle_time:.3g} s")
    # Inset: ||x|| on a log scale, where settling below 1e-3 is visible at all.
    ins = ax1.inset_axes([0.3, 0.32, 0.36, 0.55])
    ins.semilogy(tr.t, np.maximum(tr.x_norm, 1e-16), lw=0.6, color="black")
    ins.axhline(1e-3, color="tab:red", lw=0.7, ls="--")
    ins.set_title("||x|| (log scale), dashed: 1e-3", fontsize=7)
    ins.tick_params(labelsize=7)
    ins.set_xlabel("t (s)", fontsize=7, labelpad=1)
    ins.grid(True, lw=0.3)
    ax1.set_ylabel("states (rad, rad/s)")
    ax1.set_title(f"Fig. 3. Closed loop under the AFTC law{_run_label(tr)}: (a) states")
    ax2.set_ylabel("u (rad/s^2)")
    ax2.set_xlabel("t (s)")
    ax2.set_title("(b) control input u, Eq. (29)")
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def fig4_sliding_surface(tr: Trajectory, path, *, tol: float = 1e-2, reach_time=None) -> Path:
    """Fig. 4: sliding variable ``s(t)`` (a), and ``|s|`` on a log scale (b).

    The log panel is the zoom: it shows how close to 0 ``s`` stays after
    reaching, which a linear axis scaled by ``s(0)`` cannot.

    Parameters
    ----------
    tr : Trajectory
    path : path-like
        PNG file to write.
    tol : float
        Neighbourhood of 0 drawn in (b).
    reach_time : float, optional
        Marked with a vertical line (s).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, os
    >>> from aftc_sym import paper_closed_loop, simulate
    >>> tr = simulate(paper_closed_loop(), t_final=0.1, dt=1e-3)
    >>> fig4_sliding_surface(tr, os.path.join(tempfile.mkdtemp(), "f4.png")).name
    'f4.png'
    """
    fig = Figure(figsize=(8.0, 6.0))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    s_abs = tr.s_norm
    ax1.plot(tr.t, tr.s[:, 0] if tr.n == 1 else s_abs, lw=1.0, color="tab:purple",
             label="s = x2 + z, Eq. (16)" if tr.n == 1 else "||S||")
    ax1.axhline(0.0, color="black", lw=0.5)
    ax1.set_ylabel("s (rad/s)")
    ax1.set_title(f"Fig. 4. Sliding variable{_run_label(tr)}: (a) s(t)")
    # Exact zeros (the sign law can land on s = 0) have no logarithm; show them at a floor.
    floor = max(np.min(s_abs[s_abs > 0]) if np.any(s_abs > 0) else 1e-16, 1e-16)
    ax2.semilogy(tr.t, np.maximum(s_abs, floor), lw=0.6, color="tab:purple", label="|s|")
    ax2.axhline(tol, color="tab:red", lw=0.8, ls="--", label=f"|s| = {tol:g}")
    if reach_time is not None and np.isfinite(reach_time):
        for ax in (ax1, ax2):
            ax.axvline(reach_time, color="gray", lw=0.8, ls=":")
        ax2.plot([], [], color="gray", lw=0.8, ls=":", label=f"|s| < {tol:g} from t = {reach_time:.3g} s")
    ax2.set_ylabel("|s| (rad/s, log scale)")
    ax2.set_xlabel("t (s)")
    ax2.set_title("(b) |s| on a log scale: s stays near 0 after reaching")
    ax1.grid(True, lw=0.3)
    ax1.legend(loc="upper right", fontsize=8)
    ax2.grid(True, lw=0.3)
    # Headroom above the data so the legend covers none of it.
    ax2.set_ylim(top=1e3 * max(float(np.max(s_abs)), tol))
    ax2.legend(loc="upper right", fontsize=8, framealpha=0.9, ncol=3)
    fig.tight_layout()
    return _save(fig, path)


def fig5_estimates(tr: Trajectory, path, *, true_bounds=None, labels=None) -> Path:
    """Fig. 5: adaptive estimates ``b0_hat(t)``, ``b1_hat(t)`` (Eqs. 30-31).

    Parameters
    ----------
    tr : Trajectory
    path : path-like
        PNG file to write.
    true_bounds : sequence of float, optional
        The true disturbance bounds (HPS: ``b0 = 0.1``, ``b1 = 0.2``), drawn dashed.
    labels : sequence of str, optional
        Regressor labels for the units, default ``("1", "||x||")``.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, os
    >>> from aftc_sym import paper_closed_loop, simulate
    >>> tr = simulate(paper_closed_loop(), t_final=0.1, dt=1e-3)
    >>> fig5_estimates(tr, os.path.join(tempfile.mkdtemp(), "f5.png"), true_bounds=(0.1, 0.2)).name
    'f5.png'
    """
    nb = tr.b_hat.shape[1]
    labels = tuple(labels) if labels is not None else ("1", "||x||", "||X2||")[:nb]
    units = {"1": "rad/s^2", "||x||": "rad/s^2 per unit of ||x||"}
    fig = Figure(figsize=(8.0, 4.6))
    ax = fig.add_subplot()
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    for i in range(nb):
        unit = units.get(labels[i], "")
        ax.plot(tr.t, tr.b_hat[:, i], lw=1.4, color=colors[i % 4],
                label=f"b{i}_hat, estimate ({unit})" if unit else f"b{i}_hat, estimate")
        if true_bounds is not None and i < len(true_bounds):
            ax.axhline(true_bounds[i], color=colors[i % 4], lw=1.0, ls="--",
                       label=f"true bound b{i} = {true_bounds[i]:g}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("bound estimates (see legend for units)")
    ax.set_title(f"Fig. 5. Adaptive estimates of the disturbance bound, Eqs. (30)-(31){_run_label(tr)}")
    ax.grid(True, lw=0.3)
    top = max(float(np.max(tr.b_hat)), max(true_bounds) if true_bounds is not None else 0.0)
    ax.set_ylim(-0.05 * top, 1.45 * top)
    ax.legend(loc="upper right", fontsize=8, ncol=2, framealpha=0.9)
    if true_bounds is not None:
        ax.text(0.99, 0.5, "b_hat_i' = kappa_i |s| phi_i vanishes as s -> 0: the estimates\n"
                "level off and need not reach the true bounds", transform=ax.transAxes,
                ha="right", va="center", fontsize=8, color="dimgray")
    fig.tight_layout()
    return _save(fig, path)


def render_trajectory(tr: Trajectory, fmt: str = "png", *, title: str = "closed loop", units=None) -> bytes:
    """The figure of :func:`plot_trajectory` as the bytes of a ``png``, ``pdf`` or ``svg`` file.

    Rendering before anything is written lets a command that writes a
    trajectory and its plot fail before writing either.
    """
    import io

    buf = io.BytesIO()
    _trajectory_figure(tr, title=title, units=units).savefig(buf, dpi=_DPI, format=fmt)
    return buf.getvalue()


def plot_trajectory(tr: Trajectory, path, *, title: str = "closed loop", units=None) -> Path:
    """Four panels of one closed-loop run: states, control, sliding variable, controller state.

    Parameters
    ----------
    tr : Trajectory
    path : path-like
        Image file to write (``.png``, ``.pdf`` or ``.svg``).
    title : str
        Figure title.
    units : sequence of 3 str, optional
        Units of ``X1``, ``X2`` and ``U`` for the axis labels; default those
        the simulation recorded (``tr.info["units"]``), else none.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, os
    >>> from aftc_sym import paper_closed_loop, simulate
    >>> tr = simulate(paper_closed_loop(), t_final=0.1, dt=1e-3)
    >>> plot_trajectory(tr, os.path.join(tempfile.mkdtemp(), "run.png")).name
    'run.png'
    """
    return _save(_trajectory_figure(tr, title=title, units=units), path)


#: one colour per axis of an n > 1 plant, the same in every panel and figure
AXIS_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
               "tab:olive", "tab:cyan", "tab:gray")


def axis_color(i: int) -> str:
    """The colour of axis ``i`` (x1_i, x2_i, u_i, s_i) in every figure.

    Examples
    --------
    >>> axis_color(0), axis_color(2)
    ('tab:blue', 'tab:green')
    """
    return AXIS_COLORS[i % len(AXIS_COLORS)]


def _trajectory_figure(tr: Trajectory, *, title: str, units) -> Figure:
    from matplotlib.lines import Line2D

    units = tuple(units if units is not None else tr.info.get("units", ("", "", "")))

    def lab(base, unit):
        return f"{base} ({unit})" if unit else base

    width = 9.0 if tr.n == 1 else 10.0
    fig = Figure(figsize=(width, 7.5 if tr.n == 1 else 8.0), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    (a, b), (c, d) = axes
    floor = 1e-16
    if tr.n == 1:
        a.plot(tr.t, tr.x1[:, 0], lw=1.0, label="x1")
        a.plot(tr.t, tr.x2[:, 0], lw=1.0, ls="--", label="x2")
        if tr.ref is not None:
            a.plot(tr.t, tr.ref[:, 0], lw=0.8, ls=":", color="k", label="r")
        b.plot(tr.t, tr.u[:, 0], lw=0.7, label="u")
        c.semilogy(tr.t, np.maximum(tr.s_norm, floor), lw=0.6, color="tab:purple", label="|s|")
    else:
        # one colour per axis in every panel; x1 solid, x2 dashed, r dotted; the key sits below the panels
        for i in range(tr.n):
            col = axis_color(i)
            a.plot(tr.t, tr.x1[:, i], lw=1.0, color=col)
            a.plot(tr.t, tr.x2[:, i], lw=1.0, ls="--", color=col)
            if tr.ref is not None:
                a.plot(tr.t, tr.ref[:, i], lw=0.8, ls=":", color=col)
            b.plot(tr.t, tr.u[:, i], lw=0.7, color=col)
            c.semilogy(tr.t, np.maximum(np.abs(tr.s[:, i]), floor), lw=0.6, color=col)
        handles = [Line2D([], [], color=axis_color(i), lw=2, label=f"axis {i}: x1_{i}, x2_{i}, u_{i}, s_{i}")
                   for i in range(tr.n)]
        handles += [Line2D([], [], color="k", lw=1, label="x1 (solid)"),
                    Line2D([], [], color="k", lw=1, ls="--", label="x2 (dashed)")]
        if tr.ref is not None:
            handles.append(Line2D([], [], color="k", lw=0.8, ls=":", label="r (dotted)"))
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 3), fontsize=8)
    blocks = [k for k in tr.xc if k == "b_hat"] or list(tr.xc)
    for k in blocks:
        arr = tr.xc[k]
        for i in range(arr.shape[1]):
            d.plot(tr.t, arr[:, i], lw=1.2, label=f"b{i}_hat" if k == "b_hat" else
                   (k if arr.shape[1] == 1 else f"{k}_{i}"))
    a.set_ylabel(f"states: {lab('x1', units[0])}, {lab('x2', units[1])}")
    b.set_ylabel(lab("u", units[2]))
    c.set_ylabel(lab("|s|" if tr.n == 1 else "|s_i|", units[1]) + ", log scale")
    d.set_ylabel("estimates" if blocks == ["b_hat"] else ("controller state" if blocks else "(no controller state)"))
    for ax in (c, d):
        ax.set_xlabel("t (s)")
    for ax in axes.ravel():
        ax.grid(True, lw=0.3)
        if ax.get_legend_handles_labels()[0]:
            # outside the data: above the panel, in one row
            ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=4, fontsize=8, frameon=False,
                      borderaxespad=0.2)
    fig.suptitle(fit_title(title, width))
    return fig
