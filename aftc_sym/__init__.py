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
"""

from ._arm2 import arm2
from ._baselines import (CONTROLLERS, FastTerminalSMC, FixedBoundAFTC, LinearSMC, LQRFeedback, NonsingularTSM,
                         SlidingModeBaseline, TerminalSMC, lqr_gains, make_controller)
from ._closed_loop import ClosedLoop
from ._compare import compare
from ._controller import ControlInputs, Controller, SWITCHES
from ._controller_step import controller_step_function
from ._errors import EXIT_DIVERGED, EXIT_FAILED, EXIT_TOOL, EXIT_USAGE, AftcError, ModelError, ModelTypeError, ParameterError
from ._plot import plot_trajectory
from ._files import atomic_write
from ._law import AFTCLaw, REGRESSORS
from ._layout import Block, StateLayout
from ._lyapunov import LyapunovEstimate, largest_lyapunov_exponent, lyapunov_spectrum, open_loop_trajectory
from ._metrics import (METRICS, REACH_TOL, SETTLE_DWELL, SETTLE_TOL, SINGULAR_U, check_settle_tol, default_dwell,
                       describe_settle_tol, resolve_settle_tol, settle_verdicts, trajectory_metrics,
                       verdicts_from_entries)
from ._models import MODELS, ModelSpec, build_model, load_model, paper_closed_loop, paper_law, parse_model, register_model
from ._pycontrol import closed_loop_system, controller_system, plant_system
from ._plants import PLANTS, Plant, hps, pendulum
from ._power import safe_norm, signed_power
from ._reference import REFERENCES, Quintic, Reference, SetPoint, Sinusoid, make_reference
from ._reproduce import reproduce
from ._sampled import discrete_closed_loop
from ._simulate import METHODS, IntegrationError, SignLawNotSupported, simulate
from ._surface import NTSMSurface
from ._trajectory import Trajectory, first_time_below

__version__ = "0.3.0"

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
    "SINGULAR_U",
    "Sinusoid",
    "SlidingModeBaseline",
    "StateLayout",
    "SWITCHES",
    "TerminalSMC",
    "Trajectory",
    "trajectory_metrics",
    "verdicts_from_entries",
]
