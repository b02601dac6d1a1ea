"""The model option group every ``aftc`` command takes, and the one resolver behind it.

``--model NAME`` (a built-in model) or ``--model PATH.py:FUNCTION`` (a user's
file whose function returns an ``aftc_sym.ClosedLoop``), then controller
options on top of the model's own (gains, switching law, regressors, actuator
limits: left out, each keeps the model's value), the plant's truth
(``--param``) and the controller's belief (``--model-param``), the name, and
the reference to track (``--reference KIND --ref-param NAME=V[,V...]``).
:func:`spec_from_args` turns them into an :class:`aftc_sym.ModelSpec`, so the
same model can be rebuilt anywhere (a batch worker, a manifest).
"""

from __future__ import annotations

import argparse
import sys

# The parser is built by every command, before it knows what it builds: names and titles only (no CasADi).
from aftc_sym import ParameterError
from aftc_sym.core._catalog import ADAPTATIONS, CONTROLLER_TITLES, MODEL_TITLES, REFERENCE_PARAMS, REGRESSOR_NAMES, \
    SWITCHES
from aftc_sym.simulation._metrics import resolve_settle_tol

from ._argtypes import finite_float, name_value, name_values, nonnegative_float, positive_float, positive_int, seed_int

__all__ = ["add_model_options", "add_reference_options", "add_sampled_options", "sampled_from_args", "spec_from_args",
           "closed_loop_from_args", "check_options_used", "CONTROLLER_OPTIONS", "model_option_values",
           "model_options_given",
           "reject_model_options", "add_settle_options", "settle_from_args"]

#: option name -> (argparse kwargs, help); nargs="+" options take one value or one per axis/regressor
CONTROLLER_OPTIONS = {
    "k1": dict(type=finite_float, nargs="+", metavar="K", help="surface gain k1 of Eq. (16), > 0, one value or "
                                                               "one per axis"),
    "k2": dict(type=finite_float, nargs="+", metavar="K", help="surface gain k2 of Eq. (16), > 0"),
    "k3": dict(type=finite_float, nargs="+", metavar="K", help="surface gain k3 of Eq. (16), > 0"),
    "k4": dict(type=finite_float, nargs="+", metavar="K", help="surface gain k4 of Eq. (16), > 0"),
    "alpha1": dict(type=finite_float, nargs="+", metavar="A", help="surface exponent alpha1 of Eq. (16), in (0, 1)"),
    "alpha2": dict(type=finite_float, nargs="+", metavar="A", help="surface exponent alpha2; must equal "
                                                                   "2 alpha1/(1+alpha1) (default: derived)"),
    "eta": dict(type=finite_float, nargs="+", metavar="ETA", help="reaching gain eta of Eq. (29) in 1/s, > 0"),
    "kappa": dict(type=finite_float, nargs="+", metavar="KAPPA", help="adaptation gains kappa_i of Eqs. (30)-(31), "
                                                                      "> 0, one per regressor"),
    "b_hat0": dict(type=finite_float, nargs="+", metavar="B", help="initial estimates b_hat_i(0), >= 0, one per "
                                                                   "regressor"),
    "switch": dict(choices=SWITCHES, help="switching term: 'sign' = the paper's exact sign(s), 'boundary' = "
                                          "s/(|s|+rho) of Remark 2, 'implicit' = the backward-Euler projection "
                                          "clip(s/(Ts K), -1, 1) of the sampled controller (needs --sampled TS)"),
    "rho": dict(type=positive_float, metavar="RHO", help="boundary-layer width rho (units of s), with --switch "
                                                         "boundary"),
    "adapt": dict(choices=ADAPTATIONS, help="with --switch implicit: the estimates driven by the measured |s_k| "
                                            "(the paper's adaptation) or by the predicted |s_k+1|, 0 inside the "
                                            "band |s_k| <= Ts K, which keeps noise below the band from feeding "
                                            "them (predicted with --switch implicit)"),
    "regressors": dict(choices=sorted(REGRESSOR_NAMES), help="disturbance-bound regressors: state_norm = (1, ||x||) as "
                                                        "in the paper, split_norm = (1, ||X1||, ||X2||) as in "
                                                        "Remark 4"),
    "u_min": dict(type=finite_float, nargs="+", metavar="U", help="lower actuator limit, one value or one per "
                                                                  "input (the paper has none)"),
    "u_max": dict(type=finite_float, nargs="+", metavar="U", help="upper actuator limit (the paper has none)"),
    "dead_zone": dict(type=positive_float, metavar="EPS", help="adaptation stops while ||s|| < EPS (a remedy for "
                                                               "estimate drift under noise; off in the paper's law)"),
    "leakage": dict(type=positive_float, nargs="+", metavar="SIGMA", help="sigma-modification b_hat_i' = ... - "
                                                                          "sigma_i b_hat_i, one value or one per "
                                                                          "regressor (off in the paper's law)"),
}


def _model_help(default) -> str:
    titles = dict(MODEL_TITLES)
    registry = sys.modules.get("aftc_sym.models._models")
    if registry is not None:            # loaded: it may hold models added by register_model
        titles.update({k: v.description for k, v in registry.MODELS.items()})
    names = ", ".join(f"{k} ({v})" for k, v in sorted(titles.items()))
    return (f"the model: a built-in name -- {names} -- or PATH.py:FUNCTION, a Python file whose function "
            "returns an aftc_sym.ClosedLoop (default: "
            + ("%(default)s)" if default is not None else "every model folder under --generated)"))


def _reference_help() -> str:
    params = "; ".join(f"{k}: {', '.join(names)}" for k, names in REFERENCE_PARAMS.items())
    return params


def add_reference_options(p: argparse.ArgumentParser) -> None:
    """The reference group: what the closed loop tracks (Remark 4, error coordinates E = X - R)."""
    g = p.add_argument_group("reference", "trajectory tracking: the law of Eq. (46) in E1 = X1 - R, E2 = X2 - R' "
                                          "with the feed-forward R''")
    g.add_argument("--reference", choices=["none", *REFERENCE_PARAMS], default=None,
                   help="what X1 tracks: none = regulation to 0 (the paper's case), setpoint = a constant, sine = "
                        "offset + amplitude sin(2 pi frequency t + phase) per axis (frequency in Hz, phase in rad), "
                        "quintic = a rest-to-rest move from start to end over [t0, t0 + duration] (default: the "
                        "model's own, regulation for the built-in models)")
    g.add_argument("--ref-param", type=name_values, action="append", metavar="NAME=V[,V...]", default=None,
                   help="a parameter of --reference, one value for every axis or one per axis, repeatable, e.g. "
                        "--ref-param amplitude=0.5,0.4; " + _reference_help() + " (default: 0 for amplitude, "
                        "frequency, offset, phase, value, start, end and t0; 1 s for duration)")


_GAIN_HELP = ("any option of the chosen controller by name, one value or one per axis/regressor, repeatable: c, alpha, "
              "beta, k_sw (the fixed switching gain K), q_p, p_q of the baselines; bounds of aftc_fixed; q (two "
              "weights) and r, or kp and kd directly, of lqr; the AFTC options below; and any tunable gain by its "
              "own name (kappa0, b_hat0_1, bounds0; aftc_sym's Controller.tunable_gains) (default: the controller's)")


def add_model_options(p: argparse.ArgumentParser, *, default_model: str = "hps", params: bool = True,
                      gain_help: str = _GAIN_HELP) -> None:
    """Add the model option group (and, with ``params``, the reference group) to a command's parser."""
    g = p.add_argument_group("model", "which closed loop; controller options left out keep the model's own values")
    g.add_argument("--model", default=default_model, metavar="NAME|PATH.py:FUNCTION", help=_model_help(default_model))
    g.add_argument("--name", default=None, metavar="NAME",
                   help="model name and C symbol prefix (default: <plant>_<controller>, _sat added with actuator "
                        "limits, e.g. hps_aftc)")
    g.add_argument("--controller", default=None, choices=list(CONTROLLER_TITLES), metavar="NAME",
                   help="the controller, in place of the model's own: "
                        + "; ".join(f"{k} = {v}" for k, v in CONTROLLER_TITLES.items())
                        + " (default: the model's, AFTC for the built-in models); a baseline takes over the model's "
                          "eta, switch, rho and actuator limits")
    g.add_argument("--gain", type=name_values, action="append", default=None, metavar="NAME=V[,V...]",
                   help=gain_help)
    for key, kw in CONTROLLER_OPTIONS.items():
        kw = dict(kw)
        help_text = kw.pop("help") + " (default: the model's)"
        g.add_argument("--" + key.replace("_", "-"), dest=f"ctl_{key}", default=None, help=help_text, **kw)
    if params:
        g.add_argument("--param", type=name_value, action="append", metavar="NAME=VALUE", default=None,
                       help="a parameter of the simulated plant (its truth), repeatable, e.g. --param h=11 "
                            "(default: nominal)")
        g.add_argument("--model-param", type=name_value, action="append", metavar="NAME=VALUE", default=None,
                       help="a parameter the controller believes (p_model, from which it computes F and G), "
                            "repeatable (default: nominal)")
        add_reference_options(p)


#: options with one value per regressor: a single value is not broadcast (kappa0 and kappa1 differ 20-fold)
_PER_REGRESSOR = ("kappa", "b_hat0")


def _value(key, v):
    if isinstance(v, list):
        return v[0] if len(v) == 1 and key not in _PER_REGRESSOR else list(v)
    return v


def _pairs(items, what: str) -> dict:
    out = {}
    for k, v in items or []:
        if k in out:
            raise ParameterError(f"--{what} {k} given twice ({out[k]:g} and {v:g})")
        out[k] = v
    return out


def _reference(args):
    kind, items = getattr(args, "reference", None), getattr(args, "ref_param", None)
    if kind is None:
        if items:
            raise ParameterError("--ref-param needs --reference (setpoint, sine or quintic)")
        return None
    params = {}
    for k, v in items or []:
        if k in params:
            raise ParameterError(f"--ref-param {k} given twice ({params[k]} and {v})")
        params[k] = v
    return {"kind": kind, "params": params}


#: The options of the model group besides ``ctl_*``: with those, everything :func:`spec_from_args` reads.
_MODEL_KEYS = ("name", "controller", "gain", "param", "model_param", "reference", "ref_param")


def model_option_values(args) -> dict:
    """Every value of the model group as parsed (``--model``, controller options, parameters, reference, name).

    What decides the closed loop: :func:`spec_from_args` reads these and nothing else.
    """
    out = {k: v for k, v in vars(args).items() if k.startswith("ctl_")}
    out.update({k: getattr(args, k, None) for k in ("model", *_MODEL_KEYS)})
    return out


def model_options_given(args) -> list:
    """The model options given on the command line besides ``--model`` (``["--eta", "--reference"]``)."""
    given = [f"--{k[4:].replace('_', '-')}" for k, v in vars(args).items() if k.startswith("ctl_") and v is not None]
    for key in _MODEL_KEYS:
        if getattr(args, key, None) not in (None, [], ()):
            given.append("--" + key.replace("_", "-"))
    return given


def reject_model_options(args, why: str) -> None:
    """A clear error where a command takes its models from elsewhere (manifests) but got model options."""
    given = model_options_given(args)
    if given:
        raise ParameterError(f"{', '.join(given)}: {why}")


def spec_from_args(args) -> ModelSpec:
    """The :class:`~aftc_sym.ModelSpec` of the parsed model options."""
    from aftc_sym import ModelSpec

    options = {key: _value(key, getattr(args, f"ctl_{key}")) for key in CONTROLLER_OPTIONS
               if getattr(args, f"ctl_{key}", None) is not None}
    for key, v in getattr(args, "gain", None) or []:
        if key in options:
            raise ParameterError(f"--gain {key} given twice, or also as --{key.replace('_', '-')}")
        options[key] = v
    return ModelSpec(args.model, options=options, name=args.name,
                     plant_params=_pairs(getattr(args, "param", None), "param"),
                     model_params=_pairs(getattr(args, "model_param", None), "model-param"),
                     controller=getattr(args, "controller", None), reference=_reference(args))


def check_options_used(args, cl) -> None:
    """Refuse an option the built closed loop would ignore: ``--rho`` is the boundary layer's width, and the
    sign law of Eq. (29) has none (a ``--rho`` there changed nothing, silently)."""
    if getattr(args, "ctl_rho", None) is not None and getattr(cl.controller, "switch", None) == "sign":
        raise ParameterError(f"--rho {args.ctl_rho:g}: the boundary-layer width applies to --switch boundary only; "
                             f"the switching law of {cl.name} is sign (give --switch boundary, or leave out --rho)")


def closed_loop_from_args(args):
    """Build the closed loop the model options describe (model errors become clear messages)."""
    cl = spec_from_args(args).build()
    check_options_used(args, cl)
    return cl


def x0_from_args(args, cl):
    """``--x0`` checked against the model's plant state (None: the model's own ``x0``)."""
    x0 = getattr(args, "x0", None)
    if x0 is None:
        return None
    labels = cl.layout.labels("x")
    if len(x0) != len(labels):
        raise ParameterError(f"--x0: expected {len(labels)} values (2n, n = {cl.n}: {' '.join(labels)}), "
                             f"received {len(x0)}")
    return list(x0)


def noise_from_args(args, cl):
    """``--noise``: one value for every state, or one per state (checked against the model)."""
    noise = getattr(args, "noise", None)
    if noise is None:
        return None
    labels = cl.layout.labels("x")
    if len(noise) not in (1, len(labels)):
        raise ParameterError(f"--noise: expected 1 value (for every state) or {len(labels)} (one per state: "
                             f"{' '.join(labels)}), received {len(noise)}")
    return noise[0] if len(noise) == 1 else list(noise)


def add_sampled_options(p: argparse.ArgumentParser, *, required: bool = False) -> None:
    """The options of the controller as firmware runs it: sample period, plant sub-steps, noise, delay."""
    g = p.add_argument_group("sampled-data loop", "the discrete controller at a sample period against the continuous "
                                                  "plant, with a zero-order hold")
    g.add_argument("--sampled", type=positive_float, default=None, required=required, metavar="TS",
                   help="run the controller at sample period TS s, its output held while the plant advances "
                        + ("(required)" if required else "(default: the continuous-time closed loop)"))
    g.add_argument("--substeps", type=positive_int, default=1, metavar="N",
                   help="RK4 steps of the plant per sample (default: %(default)s)")
    g.add_argument("--noise", type=nonnegative_float, nargs="+", default=None, metavar="STD",
                   help="standard deviation of the Gaussian measurement noise, one value or one per state "
                        "(default: none)")
    g.add_argument("--noise-seed", type=seed_int, default=0, metavar="S",
                   help="seed of the noise (default: %(default)s)")
    g.add_argument("--delay", action="store_true",
                   help="one-sample computation delay: the control of a sample is applied from the next one "
                        "(default: none)")


def sampled_from_args(args) -> dict:
    """Keyword arguments of the sampled-data loop from the parsed options (``sampled`` None: off)."""
    if getattr(args, "sampled", None) is None:
        used = [o for o, v in (("--substeps", args.substeps != 1), ("--noise", args.noise is not None),
                               ("--delay", args.delay)) if v]
        if used:
            raise ParameterError(f"{', '.join(used)}: only with the sampled-data loop; give --sampled TS as well")
        return {}
    noise = None if args.noise is None else (args.noise[0] if len(args.noise) == 1 else list(args.noise))
    return {"ts": args.sampled, "substeps": args.substeps, "noise": noise, "seed": args.noise_seed,
            "delay": args.delay}


class _OneOrTwo(argparse.Action):
    """``nargs="+"`` limited to one or two values, refused while parsing (before any folder is made)."""

    def __call__(self, parser, namespace, values, option_string=None):
        if len(values) not in (1, 2):
            raise argparse.ArgumentError(self, f"takes one value (on ||x||) or two (on ||x1|| and ||x2||), got "
                                               f"{len(values)} values {list(values)}")
        setattr(namespace, self.dest, list(values))


def add_settle_options(p: argparse.ArgumentParser) -> None:
    """``--settle-tol`` and ``--settle-dwell``: what a settled verdict means."""
    g = p.add_argument_group("settling", "a trajectory is settled when it stays below the tolerance from its settle "
                                         "time to the end, for at least the dwell; below at the end for less is "
                                         "'late' (not settled)")
    g.add_argument("--settle-tol", type=positive_float, nargs="+", action=_OneOrTwo, default=None, metavar="TOL",
                   help="TOL: ||x|| < TOL; TOL1 TOL2: ||x1|| < TOL1 and ||x2|| < TOL2 (positions and rates in "
                        "their own units) (default: the model's, else 1e-3 on ||x||)")
    g.add_argument("--settle-dwell", type=nonnegative_float, default=None, metavar="S",
                   help="minimum time below the tolerance before the end, in s (default: 0.5 s or 10 %% of the "
                        "horizon, whichever is smaller)")


def settle_from_args(args, cl) -> tuple:
    """``(tol, dwell)`` from ``--settle-tol`` / ``--settle-dwell``: the model's tolerance where not given.

    ``tol`` is a tuple of one or two numbers; ``dwell`` None means the default of the horizon.
    """
    tol = getattr(args, "settle_tol", None)
    if tol is not None and len(tol) not in (1, 2):
        raise ParameterError(f"--settle-tol takes one value (on ||x||) or two (on ||x1|| and ||x2||), got "
                             f"{len(tol)} values {list(tol)}")
    return resolve_settle_tol(tol, cl.plant), getattr(args, "settle_dwell", None)
