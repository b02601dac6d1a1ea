"""The warm start of a batch: the kernel of a model's options found again without CasADi or the SX graph.

A build record (:mod:`codegen.simd._record`) is keyed by the kernel's hash,
which needs the SX graph of the step, which needs CasADi and the closed loop.
For a command whose model is given by its options (``aftc batch --model hps
--eta 14``) this module keeps a second record, keyed by what decides that
hash without building anything:

* the model options as given (model name or file, controller options, plant
  and controller parameters, reference, name) and, for a model file, the
  SHA-256 of its text and the size and modification time of every other
  ``.py`` file in its folder (a file it imports from there);
* the kernel options (precision; the command's kernel varies nothing per
  trajectory and measures nothing) and the build request (portable or
  native, ``$CC``, the CPU), so that a record is written with its build record
  and one found without the other is stale;
* the bytes of the toolkit code that turns them into the kernel: every module
  of :mod:`aftc_sym`, the option resolver, the SIMD generator and batch, this
  module;
* the installed CasADi (its files' sizes and modification times): the SX graph
  is CasADi's.

The record holds the kernel's facts (:class:`RecordedPlan`: hash, sizes,
names, the generator's version) and what a batch reads of the closed loop
(:class:`RecordedLoop`: names, layout, default parameters, ``xc(0)``, box,
horizon, step, settle tolerance, parameter bounds, the controller's
description and run-time gains, the spec), with a checksum of both. With
them, :class:`codegen.SimdBatch` looks up the ordinary build record under the
recorded hash and loads its library, which still proves what it is
(:func:`codegen._cache.library_problem`, its ``_dims`` and ``_digest``).
Nothing here is trusted blindly: a record that does not parse or fails its
checksum, or whose library is gone or is not the kernel, is reported in one
line and the symbolic path builds the kernel again and writes a new record.
"""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

import numpy as np

from aftc_sym.core._catalog import MODEL_TITLES
from aftc_sym.core._layout import Block, StateLayout
from aftc_sym.core._validate import check_bounds

__all__ = ["RecordedLoop", "RecordedPlan", "StaleRecord", "loop_key", "read", "write"]

_FOLDER = "simd-records"          # beside the build records: removing the folder forgets both
_FORMAT = 1
#: Facts of a kernel a record must hold; every other public value of the plan is recorded too.
_PLAN_FIELDS = ("name", "nxa", "n_norm", "state_names", "param_names", "varying", "varying_model", "digest", "tied",
                "precision", "metrics", "n_u", "shared", "shared_model", "dims", "stem", "c_name", "h_name")


class StaleRecord(Exception):
    """A warm-start record that cannot be used (it does not parse, or its library is not the kernel)."""


# -- the key ----------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    """SHA-256 of the toolkit code that turns model options into a kernel (read once a process)."""
    import aftc_sym

    sym = Path(aftc_sym.__file__).resolve().parent
    here = Path(__file__).resolve().parent
    files = [(f, f.relative_to(sym.parent)) for f in sorted(sym.rglob("*.py"))]
    files += [(f, f.relative_to(here.parent.parent)) for f in (here.parent / "cli" / "_options.py",
                                                              here / "_generate.py", here / "_batch.py",
                                                              Path(__file__).resolve())]
    h = hashlib.sha256()
    for f, name in files:
        h.update(str(name).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _casadi_identity() -> list:
    """Size and modification time of the installed CasADi's own files (its Python modules, ``_casadi`` and
    ``libcasadi``, not the solvers it ships), found without importing it."""
    import importlib.util

    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.origin:
        return ["casadi not found"]
    folder = Path(spec.origin).parent
    out = []
    for f in sorted(folder.iterdir()):
        if (f.suffix == ".py" or f.name.startswith(("_casadi", "libcasadi."))) and f.is_file():
            st = f.stat()
            out.append([f.name, st.st_size, st.st_mtime_ns])
    return out


def _model_file(model: str):
    """The Python file a ``--model`` value names (``PATH.py:FUNCTION`` or ``PATH.py``), else None."""
    path, sep, _ = model.rpartition(":")
    if sep and path.endswith(".py"):
        return Path(path).expanduser().resolve()
    if model.endswith(".py"):
        return Path(model).expanduser().resolve()
    return None


def loop_key(options: dict, *, precision: str, build: dict) -> str | None:
    """The key of the warm-start record of the model ``options`` (JSON values, ``options["model"]`` the
    model's name or file), a kernel of ``precision`` and the ``build`` request; None where there is none.

    None for a model that is neither built in nor a readable file: the symbolic path says what is wrong.
    """
    model = options.get("model")
    if not isinstance(model, str):
        return None
    source = None
    if model not in MODEL_TITLES:
        path = _model_file(model)
        if path is None:
            return None
        try:
            text = path.read_bytes()
            neighbours = sorted([p.name, p.stat().st_size, p.stat().st_mtime_ns]
                                for p in path.parent.glob("*.py") if p != path)
        except OSError:
            return None
        source = [str(path), hashlib.sha256(text).hexdigest(), neighbours]
    facts = {"format": _FORMAT, "options": options, "source": source, "precision": precision, "build": build,
             "code": _code_digest(), "casadi": _casadi_identity()}
    try:
        return hashlib.sha256(json.dumps(facts, sort_keys=True).encode()).hexdigest()
    except (TypeError, ValueError):
        return None         # an option value that is not JSON: no record


def _checksum(loop, plan) -> str:
    """SHA-256 of the facts as written: a record changed or cut short after writing reads as stale."""
    return hashlib.sha256(json.dumps([loop, plan], sort_keys=True).encode()).hexdigest()


def _path(root, key: str) -> Path:
    return Path(root) / _FOLDER / f"loop-{key[:32]}.json"


# -- what the record holds ------------------------------------------------------------------------

class RecordedPlan:
    """The facts of a :class:`codegen.simd.SimdPlan` as recorded: hash, sizes, names (no SX graph, no C)."""

    def __init__(self, facts: dict):
        missing = [k for k in _PLAN_FIELDS if k not in facts]
        if missing or not isinstance(facts.get("generator_version"), str):
            raise StaleRecord(f"the kernel facts lack {missing or ['generator_version']}")
        for k, v in facts.items():
            setattr(self, k, tuple(v) if isinstance(v, list) else v)

    @staticmethod
    def facts_of(plan) -> dict:
        """Every public value of ``plan`` (fields and derived names) that JSON can hold."""
        from ._generate import SIMD_GENERATOR_VERSION

        out = {}
        for k in dir(plan):
            if k.startswith("_"):
                continue
            v = getattr(plan, k)
            if callable(v):
                continue
            try:
                json.dumps(v)
            except (TypeError, ValueError):
                continue
            out[k] = v
        out["generator_version"] = SIMD_GENERATOR_VERSION
        return out

    def source(self):
        raise StaleRecord("a recorded kernel has no SX graph to generate C from")


class _Namespace:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class _RecordedPlant(_Namespace):
    def check_values(self, name: str, values, *, what: str = "parameter") -> None:
        check_bounds(f"plant {self.name!r}", self.bounds.get(name), name, values, what=what)


class _RecordedController(_Namespace):
    def describe(self) -> str:
        return self.description

    # the run-time gains (Controller.gain_layout order), recorded as the controller gave them
    def _gains(self):
        if self.gain_facts is None:
            raise NotImplementedError(f"controller {self.kind!r} has no run-time gain layout")
        return self.gain_facts

    def gain_layout(self) -> tuple:
        return tuple((nm, int(size)) for nm, size in self._gains()["layout"])

    def gains(self) -> dict:
        return {nm: np.array(v, dtype=float) for nm, v in self._gains()["gains"].items()}

    def gain_vector(self) -> np.ndarray:
        return np.array(self._gains()["vector"], dtype=float)

    def gain_labels(self) -> tuple:
        return tuple(self._gains()["labels"])

    def gain_minimum_vector(self) -> tuple:
        g = self._gains()
        return np.array(g["minimum"], dtype=float), np.array(g["strict"], dtype=bool)

    @property
    def n_gains(self) -> int:
        return len(self._gains()["vector"])

    def tunable_gains(self) -> tuple:
        from aftc_sym.controllers._tunable import TunableGain

        if self.tunable is None:
            raise NotImplementedError(f"controller {self.kind!r} has no tunable gains")
        return tuple(TunableGain(**g) for g in self.tunable)

    def state_blocks(self) -> tuple:
        return self.blocks

    def initial_state(self) -> np.ndarray:
        return np.array(self.xc0, dtype=float)


class _RecordedSpec:
    def __init__(self, d: dict):
        self._d = d

    def to_json(self) -> dict:
        return json.loads(json.dumps(self._d))


class RecordedLoop:
    """What a batch of the command line reads of an :class:`aftc_sym.ClosedLoop`, as recorded from one.

    Names, sizes, the state layout, the default ``p_plant`` and ``p_model``,
    ``xc(0)``, the plant's box, horizon, step, settle tolerance and parameter
    bounds, the controller's kind, switch, ``rho`` and description, and the
    model's spec. Floats are kept as JSON writes them (shortest repr), which
    reads back to the same doubles.
    """

    recorded_plan = None         # the kernel's facts (RecordedPlan), as read(): SimdBatch loads that kernel

    def __init__(self, d: dict):
        try:
            blocks = [Block(b[0], int(b[1]), tuple(b[2])) for b in d["blocks"]]
            self.layout = StateLayout(blocks, groups={k: tuple(v) for k, v in d["groups"].items()})
            self.name = d["name"]
            self.n = int(d["n"])
            self.nx = 2 * self.n
            self.nxa = self.layout.size
            self.param_names = tuple(d["param_names"])
            self.n_params = len(self.param_names)
            self.state_names = tuple(d["state_names"])
            self.p_plant = np.array(d["p_plant"], dtype=float)
            self.p_model = np.array(d["p_model"], dtype=float)
            p = d["plant"]
            self.plant = _RecordedPlant(
                name=p["name"], n=self.n, param_names=self.param_names, box=tuple(tuple(b) for b in p["box"]),
                horizon=float(p["horizon"]), dt=p["dt"], settle_tol=tuple(p["settle_tol"]),
                bounds={k: tuple(v) for k, v in p["bounds"].items()}, x0=np.array(p["x0"], dtype=float),
                description=p["description"])
            c = d["controller"]
            by_name = {b.name: b for b in blocks}
            self.controller = _RecordedController(
                kind=c["kind"], switch=c["switch"], rho=c["rho"], description=c["description"],
                blocks=tuple(by_name[nm] for nm in c["blocks"]), xc0=list(c["xc0"]), n_state=len(c["xc0"]),
                gain_facts=c["gains"], tunable=c["tunable"])
            self.spec = None if d["spec"] is None else _RecordedSpec(d["spec"])
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise StaleRecord(f"the closed loop's facts do not read ({type(exc).__name__}: {exc})") from None
        if len(self.p_plant) != self.n_params or len(self.p_model) != self.n_params:
            raise StaleRecord("the closed loop's facts do not read (parameter vectors of the wrong length)")

    def initial_state(self, x0=None) -> np.ndarray:
        x0 = self.plant.x0 if x0 is None else np.asarray(x0, dtype=float)
        return np.concatenate([x0, self.controller.initial_state()])

    @staticmethod
    def facts_of(cl) -> dict:
        """The JSON facts of a closed loop ``cl`` that :class:`RecordedLoop` reads back."""
        lay = cl.layout
        pl, ctl = cl.plant, cl.controller

        def floats(a):
            return [float(v) for v in np.asarray(a, dtype=float).ravel()]

        return {
            "name": cl.name, "n": int(cl.n), "param_names": list(cl.param_names),
            "state_names": list(cl.state_names),
            "blocks": [[b.name, int(b.size), list(b.labels)] for b in lay.blocks],
            "groups": {"x": [b.name for b in lay.blocks[:2]], "xc": [b.name for b in ctl.state_blocks()]},
            "p_plant": floats(cl.p_plant), "p_model": floats(cl.p_model),
            "plant": {"name": pl.name, "box": [floats(b) for b in np.asarray(pl.box, dtype=float)],
                      "horizon": float(pl.horizon), "dt": None if pl.dt is None else float(pl.dt),
                      "settle_tol": floats(pl.settle_tol),
                      "bounds": {k: [None if v is None else (bool(v) if isinstance(v, bool) else float(v))
                                     for v in b] for k, b in dict(pl.bounds).items()},
                      "x0": floats(pl.x0), "description": pl.description},
            "controller": {"kind": ctl.kind, "switch": getattr(ctl, "switch", None),
                           "rho": getattr(ctl, "rho", None), "description": ctl.describe(),
                           "blocks": [b.name for b in ctl.state_blocks()], "xc0": floats(ctl.initial_state()),
                           "gains": _gain_facts(ctl), "tunable": _tunable_facts(ctl)},
            "spec": cl.spec.to_json() if cl.spec is not None else None,
        }


def _gain_facts(ctl):
    """The controller's run-time gains as JSON (layout, values, packed vector, labels, lower bounds), or None
    for a controller without a gain layout."""
    try:
        layout = ctl.gain_layout()
    except NotImplementedError:
        return None
    low, strict = ctl.gain_minimum_vector()
    return {"layout": [[nm, int(size)] for nm, size in layout],
            "gains": {nm: [float(x) for x in np.atleast_1d(np.asarray(v, dtype=float))]
                      for nm, v in ctl.gains().items()},
            "vector": [float(x) for x in ctl.gain_vector()], "labels": list(ctl.gain_labels()),
            "minimum": [float(x) for x in low], "strict": [bool(x) for x in strict]}


def _tunable_facts(ctl):
    """The controller's tunable gains (:class:`aftc_sym.TunableGain` fields) as JSON, or None without any."""
    import dataclasses

    try:
        tun = ctl.tunable_gains()
    except NotImplementedError:
        return None
    return [dataclasses.asdict(g) for g in tun]


# -- reading and writing --------------------------------------------------------------------------

def read(root, key: str):
    """The :class:`RecordedLoop` stored under ``key``, its kernel's facts as ``recorded_plan``; None if there
    is none.

    Raises :class:`StaleRecord` for a record that is there but cannot be used.
    """
    path = _path(root, key)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StaleRecord(f"{path.name} cannot be read ({exc.strerror or exc})") from None
    try:
        rec = json.loads(text)
    except ValueError:
        raise StaleRecord(f"{path.name} is not JSON") from None
    if not isinstance(rec, dict) or rec.get("key") != key or rec.get("format") != _FORMAT:
        raise StaleRecord(f"{path.name} is a record of another key or format")
    if rec.get("sha256") != _checksum(rec.get("loop"), rec.get("plan")):
        raise StaleRecord(f"{path.name} does not match its checksum (changed since it was written)")
    try:
        loop = RecordedLoop(rec["loop"])
        loop.recorded_plan = RecordedPlan(rec["plan"])
        return loop
    except KeyError as exc:
        raise StaleRecord(f"{path.name} lacks {exc}") from None
    except StaleRecord as exc:
        raise StaleRecord(f"{path.name}: {exc}") from None


def write(root, key: str, cl, plan) -> None:
    """Record the closed loop ``cl`` and the kernel ``plan`` built for the options of ``key`` (atomically;
    a cache that cannot be written is not an error)."""
    from aftc_sym.core._files import atomic_write

    from .._cache import subfolder

    loop, facts = RecordedLoop.facts_of(cl), RecordedPlan.facts_of(plan)
    rec = {"format": _FORMAT, "key": key, "sha256": _checksum(loop, facts), "loop": loop, "plan": facts}
    try:
        subfolder(root, _FOLDER)
        atomic_write(_path(root, key), json.dumps(rec, indent=1).encode())
    except OSError:
        pass

