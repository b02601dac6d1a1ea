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

from .core._lazy import lazy_exports

# What each module exports. Imported on first use (PEP 562), so that a command that needs a few names
# (the errors, the settle tolerance) does not load CasADi and every model to get them.
_EXPORTS = {
    ".models._arm2": ("arm2",),
    ".controllers._baselines": ("CONTROLLERS", "FastTerminalSMC", "FixedBoundAFTC", "LinearSMC", "LQRFeedback",
                                "NonsingularTSM", "SlidingModeBaseline", "TerminalSMC", "lqr_gains",
                                "make_controller"),
    ".loop._closed_loop": ("ClosedLoop",),
    ".studies._compare": ("compare",),
    ".controllers._controller": ("ControlInputs", "Controller", "SWITCHES"),
    ".loop._controller_step": ("controller_step_function",),
    ".core._errors": ("EXIT_DIVERGED", "EXIT_FAILED", "EXIT_TOOL", "EXIT_USAGE", "AftcError", "ModelError",
                      "ModelTypeError", "ParameterError"),
    ".studies._plot": ("plot_trajectory",),
    ".core._files": ("atomic_write",),
    ".controllers._law": ("AFTCLaw", "REGRESSORS", "paper_law"),
    ".core._layout": ("Block", "StateLayout"),
    ".studies._lyapunov": ("LyapunovEstimate", "largest_lyapunov_exponent", "lyapunov_spectrum",
                           "open_loop_trajectory"),
    ".simulation._metrics": ("METRICS", "REACH_TOL", "SETTLE_DWELL", "SETTLE_TOL", "SINGULAR_U", "check_settle_tol",
                             "default_dwell", "describe_settle_tol", "resolve_settle_tol", "settle_verdicts",
                             "trajectory_metrics", "verdicts_from_entries"),
    ".models._models": ("MODELS", "ModelSpec", "build_model", "load_model", "paper_closed_loop", "parse_model",
                        "register_model", "replace_controller"),
    ".loop._pycontrol": ("closed_loop_system", "controller_system", "plant_system"),
    ".plants._plants": ("PLANTS", "Plant", "hps", "pendulum"),
    ".controllers._power": ("safe_norm", "signed_power"),
    ".plants._reference": ("REFERENCES", "Quintic", "Reference", "SetPoint", "Sinusoid", "make_reference"),
    ".studies._reproduce": ("reproduce",),
    ".simulation._sampled": ("discrete_closed_loop",),
    ".simulation._open_loop": ("simulate_open_loop",),
    ".simulation._simulate": ("METHODS", "IntegrationError", "SignLawNotSupported", "simulate"),
    ".controllers._surface": ("NTSMSurface",),
    ".controllers._tunable": ("RANGE_FACTOR", "TunableGain"),
    ".simulation._trajectory": ("Trajectory", "first_time_below"),
    ".core._version": ("__version__",),
}
_SUBPACKAGES = ("controllers", "core", "loop", "models", "plants", "simulation", "studies")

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


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, _SUBPACKAGES)
