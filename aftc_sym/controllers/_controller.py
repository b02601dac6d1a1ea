"""The interface every control law implements, so that laws slot into the same closed loop.

A controller of the class of plants of Eq. (14) / (43) sees, at time ``t``:

* the tracking errors ``E1 = X1 - R``, ``E2 = X2 - R'`` (``R = 0`` for
  regulation) and the measured state ``X1, X2`` itself;
* the plant's known dynamics ``F`` and ``G`` evaluated with the parameters the
  controller believes (``p_model``), and the reference's ``R''``;
* its own state ``xc``, in named blocks (the AFTC law: ``z`` of Eq. (16) and
  the estimates ``b_hat`` of Eqs. (30)-(31));
* its run-time gains ``k``, a flat vector in :meth:`Controller.gain_layout` order.

It returns the control ``U`` and the sliding variable ``S`` (a law without
one returns its natural error signal), and the rate of its state. The closed
loop (continuous time) integrates that rate with the plant; the discrete
controller step of the firmware advances it by forward Euler.

Anything that sizes, names or packs a controller's state or gains reads it
from here; nothing else knows that the AFTC law has ``z`` and ``b_hat``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..core._catalog import SWITCHES
from ..core._layout import Block, StateLayout
from ..core._validate import ParameterError, as_vector, reject_unknown
from ._tunable import gain_options, tunable_from_options

__all__ = ["Controller", "ControlInputs", "SWITCHES"]


def sym(v):
    """numpy arrays times SX give object arrays; DM keeps the product in CasADi."""
    return ca.DM(v) if isinstance(v, np.ndarray) else v


@dataclass(frozen=True)
class ControlInputs:
    """What a controller sees at one instant (CasADi expressions)."""

    e1: object          # X1 - R
    e2: object          # X2 - R'
    x1: object          # X1 (for state-dependent bounds)
    x2: object          # X2
    xc: dict            # controller state by block name
    f: object           # F(X, t; p_model), length n
    g: object           # G(X, t; p_model), n x n
    rdd: object         # R'' (0 for regulation)
    gains: dict         # run-time gains by name
    ts: object = None   # the sample period of a discrete controller step; None in continuous time


class Controller:
    """Base class of the control laws (AFTC of Eqs. 29-31, and the baselines).

    Subclasses are frozen dataclasses that set :attr:`kind` and implement
    :meth:`state_blocks`, :meth:`gain_layout`, :meth:`gains`,
    :meth:`initial_state`, :meth:`control` and :meth:`state_rate`. The base
    class packs and unpacks the gain vector, builds the state layout,
    saturates the control and validates replacements.
    """

    #: Short name; the default model name is ``<plant>_<kind>``.
    kind = "controller"
    #: Options :meth:`replace` accepts (a subclass lists its own).
    option_names: tuple = ()

    # -- what a subclass provides -------------------------------------------------
    @property
    def n(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def state_blocks(self) -> tuple:
        """The controller's state as :class:`Block` objects (may be empty)."""
        return ()

    def gain_layout(self) -> tuple:
        """``((name, size), ...)``: the order of the run-time gain vector ``k``."""
        raise NotImplementedError

    def gains(self) -> dict:
        """Numeric gains by name, each an array of its layout size."""
        raise NotImplementedError

    def initial_state(self) -> np.ndarray:
        """``xc(0)``, the blocks of :meth:`state_blocks` concatenated."""
        return np.zeros(0)

    def state_ranges(self, box) -> np.ndarray:
        """``(n_state, 2)``: the range of each controller state element that checks draw from.

        ``box`` is the plant's ``(2n, 2)`` box of ``(X1, X2)``. The default is
        ``[-m, m]`` with ``m`` the box's largest magnitude; a law whose states
        have a meaning (an integral, an estimate) declares its own.
        """
        m = float(np.max(np.abs(np.asarray(box, dtype=float))))
        return np.tile([-m, m], (self.n_state, 1))

    def control(self, ci: ControlInputs):
        """``(U, S)`` at the instant described by ``ci`` (before saturation)."""
        raise NotImplementedError

    def state_rate(self, ci: ControlInputs, s) -> dict:
        """``{block name: d/dt of that block}``; empty for a law without state."""
        return {}

    def options(self) -> dict:
        """The options that define this controller, JSON types (for manifests and specs)."""
        raise NotImplementedError

    def gain_bounds(self) -> dict:
        """``{gain name: (low, strict)}``: run-time gains must exceed ``low`` (``>=`` if not strict).

        Gains not listed need only be finite. The firmware wrapper refuses
        gains outside these bounds at init, as the constructor does here.
        """
        return {}

    def gain_minimum_vector(self) -> tuple:
        """``(low, strict)`` arrays over the packed gain vector (``-inf``/False where unbounded)."""
        lows, strict = [], []
        bounds = self.gain_bounds()
        for name, size in self.gain_layout():
            lo, st = bounds.get(name, (-np.inf, False))
            lows += [lo] * size
            strict += [st] * size
        return np.array(lows, dtype=float), np.array(strict, dtype=bool)

    #: Tolerance of fixed-step RK4 against CVODES that the law admits (``aftc verify``), and why, where
    #: it is wider than the 1e-4 of a Lipschitz law.
    rk4_rtol = 1e-4
    rk4_note = ""
    #: True where the law amplifies rounding near the origin, so that two correct implementations
    #: (scalar and vector ``pow``) give trajectories that part there; ``aftc verify`` then compares
    #: the settled verdicts of the SIMD kernel instead of the exact settle times.
    rounding_sensitive = False
    rounding_note = ""
    #: ``||x||`` below which such a law's runs on two libms are not compared sample by sample.
    rounding_radius = 0.0

    #: ``"sign"``, ``"boundary"``, ``"implicit"`` or None for a law without a switching term.
    switch = None
    rho = 0.0
    u_min = None
    u_max = None

    # -- shared machinery ----------------------------------------------------------
    @property
    def state_layout(self) -> StateLayout:
        return StateLayout(self.state_blocks())

    @property
    def n_state(self) -> int:
        return sum(b.size for b in self.state_blocks())

    @property
    def n_gains(self) -> int:
        return sum(size for _, size in self.gain_layout())

    def gain_labels(self) -> tuple:
        """One label per element of the gain vector (``k1``, or ``kappa0, kappa1``)."""
        out = []
        for name, size in self.gain_layout():
            out += [name] if size == 1 else [f"{name}{i}" for i in range(size)]
        return tuple(out)

    def gain_vector(self) -> np.ndarray:
        """The numeric gains packed in :meth:`gain_layout` order."""
        g = self.gains()
        return np.concatenate([np.atleast_1d(np.asarray(g[name], dtype=float)) for name, _ in self.gain_layout()]
                              or [np.zeros(0)])

    def unpack_gains(self, k) -> dict:
        """``{name: slice of k}`` for a symbolic (or numeric) gain vector ``k``."""
        out, i = {}, 0
        for name, size in self.gain_layout():
            out[name] = k[i:i + size]
            i += size
        if i != (k.numel() if hasattr(k, "numel") else len(k)):
            raise ParameterError(f"gain vector must have {i} elements, got {k.numel() if hasattr(k, 'numel') else len(k)}")
        return out

    def numeric_gains(self) -> dict:
        """The gains as CasADi constants, keyed like :meth:`unpack_gains`."""
        return {k: ca.DM(np.atleast_1d(np.asarray(v, dtype=float))) for k, v in self.gains().items()}

    # -- tunable gains (aftc_sym.controllers._tunable) -------------------------------------
    def tunable_entries(self) -> tuple:
        """``(option, values, kind, strict, target, layout)`` of each tunable option (a subclass lists its own)."""
        return ()

    def tunable_gains(self) -> tuple:
        """The gains a tuner may change at run time, as :class:`~aftc_sym.TunableGain` (names, the model's
        values as defaults, the default tuning ranges); see :mod:`aftc_sym.controllers._tunable`.

        Examples
        --------
        >>> from aftc_sym import paper_law
        >>> [g.name for g in paper_law().tunable_gains()]
        ['k1', 'k2', 'k3', 'k4', 'eta', 'kappa0', 'kappa1', 'b_hat0_0', 'b_hat0_1']
        >>> g = paper_law().tunable_gains()[4]
        >>> g.default, g.low, g.high, g.log
        (15.0, 3.75, 60.0, True)
        """
        return tunable_from_options(self.tunable_entries())

    def tunable_names(self) -> tuple:
        return tuple(g.name for g in self.tunable_gains())

    def option_value(self, option):
        """The current value of option ``option`` (for the tunable gains' options)."""
        return getattr(self, option)

    def option_is_scalar(self, option) -> bool:
        """True for an option that takes one number (``rho``), False for one per axis or regressor."""
        return option in ("rho",)

    def with_gains(self, values: dict) -> "Controller":
        """A copy with the tunable gains ``values`` (``{"k1": 6, "kappa0": 2}``), rebuilt with them as options.

        This is the controller a closed loop compiles with those gains in it:
        the reference the run-time gains (``ClosedLoop(gain_names=...)``) are
        checked against.

        Examples
        --------
        >>> from aftc_sym import paper_law
        >>> law = paper_law().with_gains({"k1": 6.0, "kappa1": 0.1})
        >>> law.surface.k1.tolist(), law.kappa.tolist()
        ([6.0], [1.0, 0.1])
        """
        return self.replace(**dict(values)) if values else self

    def run_time_gains(self, p_gain, names) -> dict:
        """The gains by layout name, with the tunable gains ``names`` taken from the symbol ``p_gain``.

        The others stay the numeric constants of :meth:`numeric_gains`, so a
        loop that reads no gain at run time is the same graph as before.
        """
        known = {g.name: g for g in self.tunable_gains()}
        out = self.numeric_gains()
        for i, nm in enumerate(names):
            g = known[nm]
            if g.target != "gain":
                raise ParameterError(f"gain {nm} sets the initial state {g.layout!r}, not the gain vector: give it "
                                     "in xa(0) (a batch's gains do)")
            cur = out[g.layout]
            elems = [cur[k] for k in range(cur.numel())]
            for k in (range(len(elems)) if g.index is None else (g.index,)):
                elems[k] = p_gain[i]
            out[g.layout] = ca.vertcat(*elems)
        return out

    def saturate(self, u):
        """Clip ``u`` to the actuator limits, element by element (the paper has none)."""
        if self.u_min is not None:
            u = ca.fmax(u, ca.DM(self.u_min))
        if self.u_max is not None:
            u = ca.fmin(u, ca.DM(self.u_max))
        return u

    @property
    def limited(self) -> bool:
        return self.u_min is not None or self.u_max is not None

    def name_suffix(self) -> str:
        """What the default model name adds for options compiled into the code (``_sat`` for limits).

        Such a controller is a different model: its own folder and symbol prefix
        let it sit beside the plain one instead of overwriting it.
        """
        return "_sat" if self.limited else ""

    def replace(self, **options) -> "Controller":
        """A copy with ``options`` changed (validated like the constructor).

        Unknown options are an error naming the ones this controller takes.
        """
        tunable = {g.name: g for g in self.tunable_gains()}
        reject_unknown(f"controller {self.kind!r}", options, set(self.option_names) | set(tunable))
        tuned = {k: options.pop(k) for k in list(options) if k not in self.option_names}
        if tuned:
            # a tunable gain by its own name (kappa0, b_hat0_1, k1): the option it is an element of
            both = sorted({tunable[k].option for k in tuned} & set(options))
            if both:
                raise ParameterError(f"controller {self.kind!r}: option {both[0]!r} given both whole and by its "
                                     f"tunable gains ({', '.join(k for k in tuned if tunable[k].option == both[0])})")
            options.update(gain_options(self, tuned))
        return self._replace(**options)

    def _replace(self, **options):
        return replace(self, **options)

    @staticmethod
    def _limits(obj, n: int) -> None:
        """Validate and normalise ``u_min``/``u_max`` of a frozen dataclass in place."""
        for name in ("u_min", "u_max"):
            v = getattr(obj, name)
            if v is not None:
                object.__setattr__(obj, name, as_vector(name, v, n))
        if obj.u_min is not None and obj.u_max is not None and not np.all(obj.u_min < obj.u_max):
            raise ParameterError(f"u_min must be < u_max, got u_min={obj.u_min.tolist()}, u_max={obj.u_max.tolist()}")

    def describe(self) -> str:
        """One line for help texts and reports."""
        return self.kind


def estimate_block(nb: int) -> Block:
    """The block of adaptive estimates ``b0_hat, b1_hat, ...``."""
    return Block("b_hat", nb, tuple(f"b{i}_hat" for i in range(nb)))
