"""aftc_sym: the symbolic AFTC model in CasADi -- the single source of truth.

Adaptive finite-time sliding-mode control of "A Novel Adaptive Finite-Time
Control Method for a Class of Uncertain Nonlinear Systems": the signed power
(Eq. 6), the nonsingular terminal sliding surface with integral term (Eq. 16),
the control law (Eq. 29) with adaptive bound estimates (Eqs. 30-31), the
boundary layer of Remark 2 and the n-dimensional form of Remark 4; plants,
closed loops, reference simulations (RK4, CVODES, the sampled-data loop of a
microcontroller) and the paper's example. A library: no command line here
(the ``aftc`` commands live in ``codegen.cli``).
"""

from ._arm2 import arm2
from ._closed_loop import ClosedLoop
from ._controller import ControlInputs, Controller, SWITCHES
from ._controller_step import controller_step_function
from ._errors import EXIT_FAILED, EXIT_TOOL, EXIT_USAGE, AftcError, ModelError, ModelTypeError, ParameterError
from ._plot import plot_trajectory
from ._files import atomic_write
from ._law import AFTCLaw, REGRESSORS
from ._layout import Block, StateLayout
from ._lyapunov import LyapunovEstimate, largest_lyapunov_exponent, lyapunov_spectrum, open_loop_trajectory
from ._models import MODELS, ModelSpec, build_model, load_model, paper_closed_loop, parse_model, register_model
from ._plants import PLANTS, Plant, hps, pendulum
from ._power import safe_norm, signed_power
from ._reference import REFERENCES, Quintic, Reference, SetPoint, Sinusoid, make_reference
from ._reproduce import reproduce
from ._sampled import discrete_closed_loop
from ._simulate import METHODS, IntegrationError, SignLawNotSupported, simulate
from ._surface import NTSMSurface
from ._trajectory import Trajectory, first_time_below

__version__ = "0.2.0"

__all__ = [
    "AFTCLaw",
    "AftcError",
    "Block",
    "EXIT_FAILED",
    "EXIT_TOOL",
    "EXIT_USAGE",
    "ClosedLoop",
    "ControlInputs",
    "Controller",
    "IntegrationError",
    "LyapunovEstimate",
    "METHODS",
    "MODELS",
    "ModelError",
    "ModelSpec",
    "ModelTypeError",
    "NTSMSurface",
    "PLANTS",
    "ParameterError",
    "Quintic",
    "REFERENCES",
    "Reference",
    "SetPoint",
    "Sinusoid",
    "Plant",
    "REGRESSORS",
    "SWITCHES",
    "SignLawNotSupported",
    "StateLayout",
    "Trajectory",
    "arm2",
    "atomic_write",
    "build_model",
    "controller_step_function",
    "discrete_closed_loop",
    "first_time_below",
    "hps",
    "largest_lyapunov_exponent",
    "make_reference",
    "load_model",
    "lyapunov_spectrum",
    "open_loop_trajectory",
    "paper_closed_loop",
    "parse_model",
    "pendulum",
    "plot_trajectory",
    "register_model",
    "reproduce",
    "safe_norm",
    "signed_power",
    "simulate",
]
