"""aftc_sym: the symbolic AFTC model in CasADi -- the single source of truth.

Adaptive finite-time sliding-mode control of "A Novel Adaptive Finite-Time
Control Method for a Class of Uncertain Nonlinear Systems": the signed power
(Eq. 6), the nonsingular terminal sliding surface with integral term (Eq. 16),
the control law (Eq. 29) with adaptive bound estimates (Eqs. 30-31), the
boundary layer of Remark 2 and the n-dimensional form of Remark 4; the
controllers the paper argues against (linear SMC, TSM, FTSM, NTSM, fixed-bound
AFTC, LQR) in the same framework; trajectory metrics; plants,
closed loops, reference simulations (RK4, CVODES, the sampled-data loop of a
microcontroller), python-control systems of plant and controller, and the
paper's example. A library: no command line here
(the ``aftc`` commands live in ``codegen.cli``).

The modules sit in subpackages by role, each importing only those before it:
``core``, ``plants``, ``controllers``, ``loop``, ``simulation``, ``models``,
``studies`` (each one's docstring says what it holds). The public API is this
package's ``__all__``.
"""

from .models._arm2 import arm2
from .controllers._baselines import (CONTROLLERS, FastTerminalSMC, FixedBoundAFTC, LinearSMC, LQRFeedback,
                                     NonsingularTSM, SlidingModeBaseline, TerminalSMC, lqr_gains, make_controller)
from .loop._closed_loop import ClosedLoop
from .studies._compare import compare
from .controllers._controller import ControlInputs, Controller, SWITCHES
from .loop._controller_step import controller_step_function
from .core._errors import (EXIT_DIVERGED, EXIT_FAILED, EXIT_TOOL, EXIT_USAGE, AftcError, ModelError, ModelTypeError,
                          ParameterError)
from .studies._plot import plot_trajectory
from .core._files import atomic_write
from .controllers._law import AFTCLaw, REGRESSORS, paper_law
from .core._layout import Block, StateLayout
from .studies._lyapunov import LyapunovEstimate, largest_lyapunov_exponent, lyapunov_spectrum, open_loop_trajectory
from .simulation._metrics import (METRICS, REACH_TOL, SETTLE_DWELL, SETTLE_TOL, SINGULAR_U, check_settle_tol,
                                  default_dwell, describe_settle_tol, resolve_settle_tol, settle_verdicts,
                                  trajectory_metrics, verdicts_from_entries)
from .models._models import (MODELS, ModelSpec, build_model, load_model, paper_closed_loop, parse_model, register_model,
                             replace_controller)
from .loop._pycontrol import closed_loop_system, controller_system, plant_system
from .plants._plants import PLANTS, Plant, hps, pendulum
from .controllers._power import safe_norm, signed_power
from .plants._reference import REFERENCES, Quintic, Reference, SetPoint, Sinusoid, make_reference
from .studies._reproduce import reproduce
from .simulation._sampled import discrete_closed_loop
from .simulation._open_loop import simulate_open_loop
from .simulation._simulate import METHODS, IntegrationError, SignLawNotSupported, simulate
from .controllers._surface import NTSMSurface
from .controllers._tunable import RANGE_FACTOR, TunableGain
from .simulation._trajectory import Trajectory, first_time_below
from .core._version import __version__

__all__ = [
    "AftcError",
    "AFTCLaw",
    "arm2",
    "atomic_write",
    "Block",
    "build_model",
    "check_settle_tol",
    "closed_loop_system",
    "ClosedLoop",
    "compare",
    "ControlInputs",
    "Controller",
    "controller_step_function",
    "controller_system",
    "CONTROLLERS",
    "default_dwell",
    "describe_settle_tol",
    "discrete_closed_loop",
    "EXIT_DIVERGED",
    "EXIT_FAILED",
    "EXIT_TOOL",
    "EXIT_USAGE",
    "FastTerminalSMC",
    "first_time_below",
    "FixedBoundAFTC",
    "hps",
    "IntegrationError",
    "largest_lyapunov_exponent",
    "LinearSMC",
    "load_model",
    "lqr_gains",
    "LQRFeedback",
    "lyapunov_spectrum",
    "LyapunovEstimate",
    "make_controller",
    "make_reference",
    "METHODS",
    "METRICS",
    "ModelError",
    "MODELS",
    "ModelSpec",
    "ModelTypeError",
    "NonsingularTSM",
    "NTSMSurface",
    "open_loop_trajectory",
    "paper_closed_loop",
    "paper_law",
    "ParameterError",
    "parse_model",
    "pendulum",
    "Plant",
    "plant_system",
    "PLANTS",
    "plot_trajectory",
    "Quintic",
    "REACH_TOL",
    "Reference",
    "REFERENCES",
    "register_model",
    "replace_controller",
    "REGRESSORS",
    "reproduce",
    "resolve_settle_tol",
    "safe_norm",
    "SetPoint",
    "SETTLE_DWELL",
    "SETTLE_TOL",
    "settle_verdicts",
    "signed_power",
    "SignLawNotSupported",
    "simulate",
    "simulate_open_loop",
    "SINGULAR_U",
    "Sinusoid",
    "SlidingModeBaseline",
    "StateLayout",
    "SWITCHES",
    "TerminalSMC",
    "Trajectory",
    "trajectory_metrics",
    "TunableGain",
    "RANGE_FACTOR",
    "verdicts_from_entries",
]
