"""Models by name: the built-in ones, a user's ``PATH.py:FUNCTION``, and a picklable spec of either.

Every command of the toolkit takes a model the same way:

* a built-in name (:data:`MODELS`: ``hps`` is the paper's example, ``pendulum``
  a plant with an input gain other than 1, ``arm2`` the two-link manipulator
  of Remark 4);
* ``PATH.py:FUNCTION`` -- a Python file whose function (no arguments) returns
  an :class:`~aftc_sym.ClosedLoop` built with the public API (``PATH.py``
  alone means the function ``model``).

On top of the model's own choices, controller options (gains, switching law,
regressors, actuator limits), default plant and model parameters and the name
can be changed. :class:`ModelSpec` records all of it as plain data, so that a
model can be rebuilt in another process (a ``Plant`` holds Python functions,
which do not pickle; a spec does) and written into a manifest.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from ..controllers._baselines import CONTROLLERS, make_controller
from ._arm2 import arm2_model
from ..loop._closed_loop import ClosedLoop
from ..core._catalog import MODEL_TITLES
from ..core._errors import ModelError, ModelTypeError
from ..controllers._law import paper_law
from ..plants._plants import hps, pendulum
from ..plants._reference import reference_from_json

__all__ = ["MODELS", "ModelEntry", "ModelSpec", "build_model", "load_model", "paper_closed_loop",
           "register_model", "parse_model", "replace_controller"]


@dataclass(frozen=True)
class ModelEntry:
    """A built-in model: a function returning its closed loop, and one line about it."""

    builder: Callable
    description: str


def replace_controller(cl: ClosedLoop, name: str, *, options=None) -> ClosedLoop:
    """The same plant under the controller ``name`` of :data:`~aftc_sym.CONTROLLERS`.

    ``options`` are the new controller's own, applied as it is built
    (``replace_controller(cl, "aftc_fixed", options={"bounds": (0.1, 0.2)})``
    on a plant without ``d_bound``) and recorded in the spec.

    The controller is built for ``cl``'s plant with the current controller's
    reaching gain, switch and limits (:func:`~aftc_sym.make_controller`); the
    options of ``cl``'s spec that the new controller shares come along, and the
    spec records the name, so that the result still rebuilds from plain data.
    The registry lives here, above the closed loop:
    :meth:`ClosedLoop.with_controller` takes a controller object only.

    Examples
    --------
    >>> cl = replace_controller(build_model("hps", eta=20), "tsm")
    >>> cl.name, cl.spec.controller, cl.controller.eta.tolist()
    ('hps_tsm', 'tsm', [20.0])
    """
    if not isinstance(name, str):
        raise ModelError(f"controller name must be a str (one of {', '.join(CONTROLLERS)}), got "
                         f"{type(name).__name__}; a Controller object goes to ClosedLoop.with_controller")
    options = dict(options or {})
    ctrl = make_controller(name, cl.controller, cl.plant, options=options)
    # the options the new controller shares with the old (eta, switch, limits) come along
    kept = {k: v for k, v in (cl.spec.options if cl.spec is not None else {}).items() if k in ctrl.option_names}
    return cl._derive({"controller": name, "options": {**kept, **options}}, controller=ctrl)


def _hps_model() -> ClosedLoop:
    return ClosedLoop(hps(), paper_law())


def _pendulum_model() -> ClosedLoop:
    return ClosedLoop(pendulum(), paper_law())


#: Built-in models by name. :func:`register_model` adds one.
MODELS = {
    "hps": ModelEntry(_hps_model, MODEL_TITLES["hps"]),
    "pendulum": ModelEntry(_pendulum_model, MODEL_TITLES["pendulum"]),
    "arm2": ModelEntry(arm2_model, MODEL_TITLES["arm2"]),
}


def register_model(name: str, builder: Callable, description: str) -> None:
    """Add a built-in model (``builder()`` returns a :class:`ClosedLoop`)."""
    MODELS[name] = ModelEntry(builder, description)


def parse_model(text: str) -> tuple:
    """``("builtin", name)`` or ``("file", absolute path, function)`` for a ``--model`` value.

    Examples
    --------
    >>> parse_model("hps")
    ('builtin', 'hps')
    >>> kind, path, fn = parse_model("plants/duffing.py:build")
    >>> kind, Path(path).name, fn
    ('file', 'duffing.py', 'build')
    """
    if not isinstance(text, str) or not text:
        raise ModelError(f"model must be a built-in name ({', '.join(sorted(MODELS))}) or PATH.py:FUNCTION, "
                         f"got {text!r}")
    path, sep, fn = text.rpartition(":")
    if sep and path.endswith(".py"):
        if not fn.isidentifier():
            raise ModelError(f"model {text!r}: {fn!r} is not a Python function name")
        return "file", str(Path(path).expanduser().resolve()), fn
    if text.endswith(".py"):
        return "file", str(Path(text).expanduser().resolve()), "model"
    if text not in MODELS:
        raise ModelError(f"unknown model {text!r}; built-in models: {', '.join(sorted(MODELS))}, "
                         "or give a file as PATH.py:FUNCTION")
    return "builtin", text


_FILE_CACHE: dict = {}


def file_digest(text: str) -> str:
    """SHA-256 (hex) of a model file's text, as a :class:`ModelSpec` records it.

    Examples
    --------
    >>> file_digest("")[:16]
    'e3b0c44298fc1c14'
    """
    return hashlib.sha256(text.encode()).hexdigest()


def _read_file(path: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise ModelError(f"model file {path} does not exist" if not p.exists() else
                         f"model file {path} is not a file")
    try:
        return p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"model file {path} cannot be read: {exc}") from None


def _load_file(path: str, fn: str, text: str | None = None):
    """The builder ``fn`` of the model file ``path``, executed from ``text`` (default: the file's text).

    The module is keyed by path and text, so the same text is imported once per process, wherever the
    text came from (the file, or a spec that carried it to a machine without the file).
    """
    where = f"{path}:{fn}"
    if text is None:
        text = _read_file(path)
    key = (path, file_digest(text))
    module = _FILE_CACHE.get(key)
    if module is None:
        name = "aftc_model_" + hashlib.sha256("\0".join(key).encode()).hexdigest()[:16]
        spec = importlib.util.spec_from_loader(name, loader=None, origin=path)
        module = importlib.util.module_from_spec(spec)
        module.__file__ = path
        sys.modules[name] = module          # dataclasses and pickle look modules up by name
        try:
            code = compile(text, path, "exec")
            exec(code, module.__dict__)
        except Exception as exc:
            sys.modules.pop(name, None)
            raise ModelError(f"model file {path} raised {type(exc).__name__} while being imported: {exc}") from exc
        _FILE_CACHE[key] = module
    builder = getattr(module, fn, None)
    if builder is None:
        defined = sorted(k for k, v in vars(module).items() if callable(v) and not k.startswith("_")
                         and getattr(v, "__module__", None) == module.__name__)
        raise ModelError(f"model file {path} defines no function {fn!r}"
                         + (f" (it defines: {', '.join(defined)})" if defined else ""))
    if not callable(builder):
        raise ModelError(f"{where} is not a function (it is of type {type(builder).__name__})")
    return builder, where


def _call(builder, where: str) -> ClosedLoop:
    try:
        cl = builder()
    except Exception as exc:
        raise ModelError(f"{where}() raised {type(exc).__name__} while building the model: {exc}") from exc
    if not isinstance(cl, ClosedLoop):
        raise ModelError(f"{where}() returned {type(cl).__name__}, expected an aftc_sym.ClosedLoop "
                         "(plant and controller, see the README)")
    return cl


@dataclass(frozen=True)
class ModelSpec:
    """How to build a closed loop, as plain data (picklable, JSON-able).

    Parameters
    ----------
    model : str
        A built-in name (:data:`MODELS`) or ``PATH.py:FUNCTION``.
    options : dict
        Controller options applied on top of the model's own
        (``{"eta": 20, "switch": "boundary"}``).
    name : str, optional
        Name and symbol prefix; default the model's.
    plant_params, model_params : dict
        Default ``p_plant`` / ``p_model`` overrides.
    reference : dict, optional
        ``{"kind": "sine", "params": {...}}`` (:func:`~aftc_sym.make_reference`):
        the reference to track in place of the model's own; ``{"kind": "none"}``
        is regulation. None (default) keeps what the model defines.
    file_sha256, file_text : str, optional
        For a model file: SHA-256 and text of the file. Read from the file
        when not given; ``model`` is made absolute. The model is built from
        the recorded text, so a process that does not have the file (a Dask
        worker on another machine, another working folder) builds the same
        model, and a text that does not match its hash is refused.

    Examples
    --------
    >>> import pickle
    >>> spec = ModelSpec("hps", options={"switch": "boundary"})
    >>> cl = pickle.loads(pickle.dumps(spec)).build()
    >>> cl.name, cl.controller.switch, cl.spec == spec
    ('hps_aftc_bl', 'boundary', True)
    """

    model: str = "hps"
    options: dict = field(default_factory=dict)
    name: str | None = None
    plant_params: dict = field(default_factory=dict)
    model_params: dict = field(default_factory=dict)
    controller: str | None = None
    reference: dict | None = None
    file_sha256: str | None = None
    file_text: str | None = field(default=None, repr=False)

    def __post_init__(self):
        kind, *rest = parse_model(self.model)          # fail early on an unknown name
        if kind == "file":
            self._record_file(*rest)
        elif self.file_sha256 is not None or self.file_text is not None:
            raise ModelError(f"model {self.model!r} is built in: file_sha256 and file_text apply to model files only")
        for attr in ("options", "plant_params", "model_params"):
            object.__setattr__(self, attr, dict(getattr(self, attr) or {}))
        if self.controller is not None and self.controller not in CONTROLLERS:
            raise ModelError(f"unknown controller {self.controller!r}; known: {', '.join(CONTROLLERS)}")
        if self.reference is not None:
            reference_from_json(self.reference)      # fail early on an unknown kind or parameter
            object.__setattr__(self, "reference", _jsonable(self.reference))

    def _record_file(self, path: str, fn: str) -> None:
        # absolute, so that the spec means the same file from any working folder
        object.__setattr__(self, "model", f"{path}:{fn}")
        text, digest = self.file_text, self.file_sha256
        if text is None:
            if digest is not None:
                raise ModelError(f"model {self.model}: file_sha256 given without file_text")
            if not Path(path).is_file():
                return          # build() says the file does not exist
            text = _read_file(path)
        if not isinstance(text, str):
            raise ModelTypeError(f"file_text must be a string, got {type(text).__name__}")
        object.__setattr__(self, "file_text", text)
        object.__setattr__(self, "file_sha256", file_digest(text) if digest is None else digest)
        self._check_text()

    def _check_text(self) -> None:
        actual = file_digest(self.file_text)
        if actual != self.file_sha256:
            raise ModelError(f"model {self.model}: the recorded text does not match its SHA-256 (recorded "
                             f"{str(self.file_sha256)[:16]}..., the text gives {actual[:16]}...); refusing to "
                             "build it")

    def build(self) -> ClosedLoop:
        """The closed loop this spec describes."""
        kind, *rest = parse_model(self.model)
        if kind == "builtin":
            cl = _call(MODELS[rest[0]].builder, rest[0])
        else:
            if self.file_text is not None:
                self._check_text()      # here too: an unpickled spec (a Dask worker's) skips __post_init__
            builder, where = _load_file(*rest, text=self.file_text)
            cl = _call(builder, where)
        if self.controller is not None:
            cl = replace_controller(cl, self.controller, options=self.options)
        elif self.options:
            cl = cl.with_options(**self.options)
        if self.plant_params or self.model_params:
            cl = cl.with_params(plant=self.plant_params, model=self.model_params)
        spec = self
        if self.reference is not None:
            own = cl.reference
            cl = cl.with_reference(reference_from_json(self.reference, n=cl.n))
            # recorded with every parameter per axis, so that one reference written two ways is one model
            # (and "none" on a model that tracks nothing anyway is no change at all)
            record = None if cl.reference is None and own is None else \
                {"kind": "none"} if cl.reference is None else cl.reference.to_json()
            spec = replace(self, reference=record)
        if self.name is not None:
            cl = cl.renamed(self.name)
        # name=None again where the name is the default, so that later variants (with_options(u_max=...),
        # with_reference(...)) still follow it
        return replace(cl, spec=spec, **({"name": None} if cl._default_name else {}))

    def with_changes(self, *, options=None, name=..., plant_params=None, model_params=None,
                     controller=..., reference=None) -> "ModelSpec":
        """A copy with options merged in and the other fields replaced where given.

        With a new ``controller``, ``options`` are that controller's and replace
        the old ones (which belonged to the old controller).
        """
        if controller is not ... and controller != self.controller:
            return replace(self, controller=controller, options=dict(options or {}),
                           name=self.name if name is ... else name,
                           reference=self.reference if reference is None else reference)
        return replace(self, options={**self.options, **(options or {})},
                       name=self.name if name is ... else name,
                       plant_params=self.plant_params if plant_params is None else dict(plant_params),
                       model_params=self.model_params if model_params is None else dict(model_params),
                       reference=self.reference if reference is None else reference)

    def to_json(self) -> dict:
        d = {"model": self.model, "options": _jsonable(self.options), "name": self.name,
             "plant_params": self.plant_params, "model_params": self.model_params}
        if self.controller is not None:      # absent, not null: the specs (and hashes) of AFTC models stay
            d["controller"] = self.controller
        if self.reference is not None:      # absent, not null: specs of regulation models stay as they were
            d["reference"] = self.reference
        if self.file_text is not None:      # absent for built-in models: their specs (and hashes) stay
            d["file_sha256"] = self.file_sha256
            d["file_text"] = self.file_text
        return d

    @classmethod
    def from_json(cls, d: dict) -> "ModelSpec":
        return cls(model=d["model"], options=d.get("options") or {}, name=d.get("name"),
                   plant_params=d.get("plant_params") or {}, model_params=d.get("model_params") or {},
                   controller=d.get("controller"), reference=d.get("reference"),
                   file_sha256=d.get("file_sha256"), file_text=d.get("file_text"))


def _jsonable(v):
    return json.loads(json.dumps(v, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def build_model(model: str = "hps", *, name: str | None = None, plant_params=None, model_params=None,
                controller: str | None = None, reference=None, **options) -> ClosedLoop:
    """Build a model by name or ``PATH.py:FUNCTION``, with controller ``options`` on top.

    ``controller`` replaces the model's own controller by one of
    :data:`~aftc_sym.CONTROLLERS` (``build_model("hps", controller="smc", c=3)``);
    ``reference`` is a reference record ``{"kind": ..., "params": {...}}``
    (or a reference object) to track in place of the model's own.

    Examples
    --------
    >>> cl = build_model("pendulum", eta=20)
    >>> cl.name, cl.controller.eta.tolist()
    ('pendulum_aftc', [20.0])
    """
    if reference is not None and hasattr(reference, "to_json"):
        reference = reference.to_json()
    return ModelSpec(model, options=options, name=name, plant_params=plant_params or {},
                     model_params=model_params or {}, controller=controller, reference=reference).build()


def load_model(text: str) -> ClosedLoop:
    """The model a ``--model`` value names, as the model defines it."""
    return ModelSpec(text).build()


def paper_closed_loop(*, switch: str = "sign", rho: float = 0.01, **law_overrides) -> ClosedLoop:
    """The paper's example: HPS of Eq. (50) with the gains of Section 4.

    ``k1 = 5, k2 = 10, k3 = 10, k4 = 5, alpha1 = 1/2`` (so ``alpha2 = 2/3``),
    ``eta = 15, kappa0 = 1, kappa1 = 0.05`` (printed "alpha1 = 0.05", a typo),
    ``b0_hat(0) = b1_hat(0) = 0``. The paper gives no ``rho``; 0.01 is ours.
    Other keywords are controller options (``eta``, ``u_max``, ...).

    Examples
    --------
    >>> cl = paper_closed_loop(switch="boundary", rho=0.02)
    >>> cl.law.rho, cl.spec.model
    (0.02, 'hps')
    """
    opts = dict(law_overrides)
    if switch != "sign":
        opts["switch"] = switch
    if rho != 0.01:
        opts["rho"] = rho
    opts = {k: v for k, v in opts.items() if v is not None or k not in ("u_min", "u_max")}
    return build_model("hps", **opts)
