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

from aftc_sym import MODELS, REFERENCES, REGRESSORS, SWITCHES, ModelSpec, ParameterError

from ._argtypes import finite_float, name_value, positive_float

__all__ = ["add_model_options", "add_reference_options", "spec_from_args", "closed_loop_from_args",
           "CONTROLLER_OPTIONS", "name_values"]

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
                                          "s/(|s|+rho) of Remark 2"),
    "rho": dict(type=positive_float, metavar="RHO", help="boundary-layer width rho (units of s), with --switch "
                                                         "boundary"),
    "regressors": dict(choices=sorted(REGRESSORS), help="disturbance-bound regressors: state_norm = (1, ||x||) as "
                                                        "in the paper, split_norm = (1, ||X1||, ||X2||) as in "
                                                        "Remark 4"),
    "u_min": dict(type=finite_float, nargs="+", metavar="U", help="lower actuator limit, one value or one per "
                                                                  "input (the paper has none)"),
    "u_max": dict(type=finite_float, nargs="+", metavar="U", help="upper actuator limit (the paper has none)"),
}


def _model_help(default) -> str:
    names = ", ".join(f"{k} ({v.description})" for k, v in sorted(MODELS.items()))
    return (f"the model: a built-in name -- {names} -- or PATH.py:FUNCTION, a Python file whose function "
            "returns an aftc_sym.ClosedLoop (default: "
            + ("%(default)s)" if default is not None else "every model folder under --generated)"))


def name_values(text: str):
    """``NAME=V`` or ``NAME=V1,V2,...`` (one value for every axis, or one per axis), finite numbers."""
    name, sep, values = text.partition("=")
    if not sep or not name.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE or NAME=V1,V2,..., got {text!r}")
    try:
        vals = [finite_float(v) for v in values.split(",")]
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{name.strip()}: {exc}") from None
    return name.strip(), vals[0] if len(vals) == 1 else vals


def _reference_help() -> str:
    params = "; ".join(f"{k}: {', '.join(c.param_names)}" for k, c in REFERENCES.items())
    return params


def add_reference_options(p: argparse.ArgumentParser) -> None:
    """The reference group: what the closed loop tracks (Remark 4, error coordinates E = X - R)."""
    g = p.add_argument_group("reference", "trajectory tracking: the law of Eq. (46) in E1 = X1 - R, E2 = X2 - R' "
                                          "with the feed-forward R''")
    g.add_argument("--reference", choices=["none", *REFERENCES], default=None,
                   help="what X1 tracks: none = regulation to 0 (the paper's case), setpoint = a constant, sine = "
                        "offset + amplitude sin(2 pi frequency t + phase) per axis (frequency in Hz, phase in rad), "
                        "quintic = a rest-to-rest move from start to end over [t0, t0 + duration] (default: the "
                        "model's own, regulation for the built-in models)")
    g.add_argument("--ref-param", type=name_values, action="append", metavar="NAME=V[,V...]", default=None,
                   help="a parameter of --reference, one value for every axis or one per axis, repeatable, e.g. "
                        "--ref-param amplitude=0.5,0.4; " + _reference_help() + " (default: 0 for amplitude, "
                        "frequency, offset, phase, value, start, end and t0; 1 s for duration)")


def add_model_options(p: argparse.ArgumentParser, *, default_model: str = "hps", params: bool = True) -> None:
    """Add the model option group (and, with ``params``, the reference group) to a command's parser."""
    g = p.add_argument_group("model", "which closed loop; controller options left out keep the model's own values")
    g.add_argument("--model", default=default_model, metavar="NAME|PATH.py:FUNCTION", help=_model_help(default_model))
    g.add_argument("--name", default=None, metavar="NAME",
                   help="model name and C symbol prefix (default: <plant>_<controller>, _sat added with actuator "
                        "limits, e.g. hps_aftc)")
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


def spec_from_args(args) -> ModelSpec:
    """The :class:`~aftc_sym.ModelSpec` of the parsed model options."""
    options = {key: _value(key, getattr(args, f"ctl_{key}")) for key in CONTROLLER_OPTIONS
               if getattr(args, f"ctl_{key}", None) is not None}
    return ModelSpec(args.model, options=options, name=args.name,
                     plant_params=_pairs(getattr(args, "param", None), "param"),
                     model_params=_pairs(getattr(args, "model_param", None), "model-param"),
                     reference=_reference(args))


def closed_loop_from_args(args):
    """Build the closed loop the model options describe (model errors become clear messages)."""
    return spec_from_args(args).build()
