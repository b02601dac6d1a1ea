"""aftc_sym: the symbolic AFTC model in CasADi -- the single source of truth.

Adaptive finite-time sliding-mode control of "A Novel Adaptive Finite-Time
Control Method for a Class of Uncertain Nonlinear Systems": the signed power
(Eq. 6), the nonsingular terminal sliding surface with integral term (Eq. 16),
the control law (Eq. 29) with adaptive bound estimates (Eqs. 30-31), the
boundary layer of Remark 2 and the n-dimensional form of Remark 4.
"""

from ._closed_loop import ClosedLoop, paper_closed_loop
from ._controller_step import controller_step_function
from ._law import AFTCLaw, REGRESSORS, SWITCHES
from ._lyapunov import LyapunovEstimate, largest_lyapunov_exponent, lyapunov_spectrum, open_loop_trajectory
from ._plants import PLANTS, Plant, hps, pendulum
from ._power import safe_norm, signed_power
from ._reproduce import reproduce
from ._simulate import METHODS, SignLawNotSupported, simulate
from ._surface import NTSMSurface
from ._trajectory import Trajectory
from ._validate import ParameterError

__version__ = "0.1.0"

__all__ = [
    "AFTCLaw",
    "ClosedLoop",
    "LyapunovEstimate",
    "METHODS",
    "NTSMSurface",
    "PLANTS",
    "ParameterError",
    "Plant",
    "REGRESSORS",
    "SWITCHES",
    "SignLawNotSupported",
    "Trajectory",
    "controller_step_function",
    "hps",
    "largest_lyapunov_exponent",
    "lyapunov_spectrum",
    "open_loop_trajectory",
    "paper_closed_loop",
    "pendulum",
    "reproduce",
    "safe_norm",
    "signed_power",
    "simulate",
]
