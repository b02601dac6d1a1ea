"""Every public callable that takes ``**kwargs`` rejects unknown keywords.

As in python-control's ``kwargs_test.py``: the public API is scanned for
``**kwargs`` (functions, classes and their public methods), and each one found
must appear in ``KWARGS_CALLS`` below with a call that passes an unknown keyword.
A new ``**kwargs`` function without an entry here fails the completeness test.
"""

import inspect
import tempfile

import pytest

import aftc_sym


def _sim(**kw):
    return aftc_sym.simulate(aftc_sym.paper_closed_loop(), t_final=0.01, dt=1e-3, **kw)


def _sim_cvodes(**kw):
    return aftc_sym.simulate(aftc_sym.paper_closed_loop(switch="boundary"), method="cvodes",
                             t_final=0.01, dt=1e-3, **kw)


def _reproduce(**kw):
    with tempfile.TemporaryDirectory() as out:
        return aftc_sym.reproduce(out, lyapunov=False, verbose=False, **kw)


def _lyap_spectrum(**kw):
    return aftc_sym.lyapunov_spectrum(aftc_sym.hps(), t_final=1.0, dt=1e-2, renorm_every=10, transient=0.1, **kw)


def _lyap_largest(**kw):
    return aftc_sym.largest_lyapunov_exponent(aftc_sym.hps(), t_final=1.0, dt=1e-2, renorm_every=10,
                                              transient=0.1, **kw)


# name -> [(call that forwards keywords, a known keyword the call accepts, or None)]
KWARGS_CALLS = {
    "simulate": [(_sim, None), (_sim_cvodes, {"reltol": 1e-8})],
    "paper_closed_loop": [(aftc_sym.paper_closed_loop, {"eta": 10.0})],
    "build_model": [(aftc_sym.build_model, {"eta": 10.0})],
    "ClosedLoop.with_options": [(lambda **kw: aftc_sym.paper_closed_loop().with_options(**kw), {"eta": 10.0})],
    "Controller.replace": [(lambda **kw: aftc_sym.paper_closed_loop().controller.replace(**kw), {"rho": 0.1})],
    "reproduce": [(_reproduce, None)],
    "lyapunov_spectrum": [(_lyap_spectrum, {"params": {"h": 0.0}})],
    "largest_lyapunov_exponent": [(_lyap_largest, {"params": {"h": 0.0}})],
    "make_reference": [(lambda **kw: aftc_sym.make_reference("sine", n=2, **kw), {"amplitude": 0.5})],
}


def _public_callables():
    for name in aftc_sym.__all__:
        obj = getattr(aftc_sym, name)
        if inspect.isclass(obj):
            yield name, obj
            for attr, member in vars(obj).items():
                if not attr.startswith("_") and inspect.isfunction(member):
                    yield f"{name}.{attr}", member
        elif callable(obj):
            yield name, obj


def _takes_var_keyword(fn):
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    return any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())


def test_every_kwargs_callable_is_listed():
    found = {name for name, fn in _public_callables() if _takes_var_keyword(fn)}
    assert found == set(KWARGS_CALLS)


@pytest.mark.parametrize("name", sorted(KWARGS_CALLS))
def test_unknown_keyword_is_rejected(name):
    for call, known in KWARGS_CALLS[name]:
        with pytest.raises(TypeError, match=r"unknown keyword.*'not_an_option'"):
            call(not_an_option=1)
        # the message lists what is allowed
        with pytest.raises(TypeError, match=r"allowed: \["):
            call(not_an_option=1)
        if known is not None:
            call(**known)      # a known keyword goes through


def _resolve(name):
    obj = aftc_sym
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


@pytest.mark.parametrize("name", sorted(KWARGS_CALLS))
def test_options_are_keyword_only(name):
    fn = _resolve(name)
    params = list(inspect.signature(fn).parameters.values())
    positional = [p.name for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    # at most the one subject positionally (simulate(cl, *, ...)); every option keyword-only
    assert len(positional) <= 1
    assert all(p.kind is p.KEYWORD_ONLY for p in params[len(positional):] if p.kind is not p.VAR_KEYWORD)


def test_classes_reject_unknown_keywords():
    # dataclasses without **kwargs: Python's own TypeError, kept that way
    surf = aftc_sym.NTSMSurface()
    for make in (lambda: aftc_sym.NTSMSurface(k5=1.0),
                 lambda: aftc_sym.AFTCLaw(surf, gamma=1.0),
                 lambda: aftc_sym.ClosedLoop(aftc_sym.hps(), aftc_sym.AFTCLaw(surf), dt=1e-3)):
        with pytest.raises(TypeError, match="unexpected keyword"):
            make()
