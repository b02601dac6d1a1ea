"""The import graph of ``aftc_sym`` and ``codegen``: no cycles, and no import up the layering.

Every ``import`` counts, at module level or inside a function (a deferred
import is still a dependency). The layers, bottom to top, are those the
subpackages' docstrings state:

* ``aftc_sym``: core < plants < controllers < loop < simulation < models <
  studies, and the package itself (the public API) on top; a module may import
  its own layer and the ones below, and nothing in ``aftc_sym`` imports
  ``codegen``.
* ``codegen``: its base (build, generation, progress, batch results) < the back
  ends (``casadi_c``, ``simd``) < the tools (``embedded``, ``verify``) < the
  studies (``montecarlo``) < the tuning built on them (``tune``) < the command
  line (``cli`` and the ``__main__`` entry points); the library below ``cli``
  never imports it, and only the studies, the tuning and the command line
  import ``aftc_sym.studies``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

SYM_LAYERS = ("core", "plants", "controllers", "loop", "simulation", "models", "studies")
CODEGEN_LAYERS = {"casadi_c": 1, "simd": 1, "embedded": 2, "verify": 2, "montecarlo": 3, "tune": 4, "cli": 5}
CODEGEN_TOP = len(CODEGEN_LAYERS) and max(CODEGEN_LAYERS.values())


def modules(root: Path, packages) -> dict:
    """``{dotted name: (path, is a package)}`` of every module of ``packages`` under ``root``."""
    out = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            out[".".join(parts[:-1] if is_pkg else parts)] = (f, is_pkg)
    return out


def import_graph(root: Path, packages) -> dict:
    """``{module: {imported module of ours: line}}``, every import statement anywhere in the file.

    ``from P import X`` depends on ``P.X`` where that is a module, else on
    ``P`` (its ``__init__``); importing ``P.X`` is not counted as importing
    ``P``, since every module would otherwise depend on its package.
    """
    mods = modules(root, packages)
    graph = {}
    for name, (path, is_pkg) in mods.items():
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        deps = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[:len(here) - node.level + 1]
                    src = ".".join(base + ([node.module] if node.module else []))
                else:
                    src = node.module
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    targets.append(sub if sub in mods else src)
            for t in targets:
                if t in mods and t != name:
                    deps.setdefault(t, node.lineno)
                elif t.split(".")[0] in packages and t not in mods:
                    deps.setdefault(t, node.lineno)       # of ours but no such module: reported by the caller
        graph[name] = deps
    return graph


def find_cycle(graph: dict):
    """One import cycle as a list ``[a, b, ..., a]``, or None."""
    state = {}

    def visit(v, stack):
        state[v] = 1
        stack.append(v)
        for w in graph.get(v, ()):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state:
                found = visit(w, stack)
                if found:
                    return found
        stack.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state:
            found = visit(v, [])
            if found:
                return found
    return None


def sym_rank(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return len(SYM_LAYERS)              # the public API on top
    return SYM_LAYERS.index(parts[1]) if parts[1] in SYM_LAYERS else -1


def codegen_rank(module: str) -> int:
    parts = module.split(".")
    if parts[-1] == "__main__":
        return CODEGEN_TOP                  # an entry point is the command line
    return CODEGEN_LAYERS.get(parts[1], 0) if len(parts) > 1 else 0


def layering_violations(graph: dict) -> list:
    """Every import that runs up the layering, as ``"a -> b (line n)"``."""
    bad = []
    for a, deps in sorted(graph.items()):
        for b, line in sorted(deps.items()):
            why = None
            if a.startswith("aftc_sym") and b.startswith("codegen"):
                why = "aftc_sym imports codegen"
            elif a.startswith("aftc_sym") and b.startswith("aftc_sym"):
                if sym_rank(a) < 0 or sym_rank(b) < 0:
                    why = "a module outside the layers"
                elif sym_rank(b) > sym_rank(a):
                    why = f"{SYM_LAYERS[sym_rank(a)]} imports a layer above it"
            elif a.startswith("codegen") and b.startswith("codegen"):
                if codegen_rank(b) > codegen_rank(a):
                    why = "imports a layer above it"
            elif a.startswith("codegen") and b.startswith("aftc_sym.studies"):
                if codegen_rank(a) < CODEGEN_LAYERS["montecarlo"]:
                    why = "the codegen library imports aftc_sym's studies"
            if why:
                bad.append(f"{a} -> {b} (line {line}): {why}")
    return bad


@pytest.fixture(scope="module")
def graph():
    return import_graph(ROOT, ("aftc_sym", "codegen"))


def test_every_import_resolves(graph):
    mods = modules(ROOT, ("aftc_sym", "codegen"))
    missing = [f"{a} -> {b}" for a, deps in graph.items() for b in deps if b not in mods]
    assert not missing, missing


def test_no_import_cycle(graph):
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_no_import_up_the_layering(graph):
    assert layering_violations(graph) == []


def test_every_subpackage_is_a_layer():
    found = {p.name for p in (ROOT / "aftc_sym").iterdir() if (p / "__init__.py").is_file()}
    assert found == set(SYM_LAYERS)
    found = {p.name for p in (ROOT / "codegen").iterdir() if (p / "__init__.py").is_file()}
    assert found == set(CODEGEN_LAYERS)


def test_the_checks_fail_on_planted_code(tmp_path):
    # a deferred import closing a cycle, an upward import, and an import of the command line from a back end
    files = {
        "aftc_sym/__init__.py": "from .core._a import A\n",
        "aftc_sym/core/__init__.py": "",
        "aftc_sym/core/_a.py": "A = 1\ndef f():\n    from ..loop._b import B\n",
        "aftc_sym/loop/__init__.py": "",
        "aftc_sym/loop/_b.py": "from ..core import _a\nB = 2\n",
        "codegen/__init__.py": "",
        "codegen/simd/__init__.py": "",
        "codegen/simd/_k.py": "import codegen.cli._x\nfrom aftc_sym.studies import _s\n",
        "codegen/cli/__init__.py": "",
        "codegen/cli/_x.py": "from ..simd import _k\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    g = import_graph(tmp_path, ("aftc_sym", "codegen"))
    assert g["aftc_sym.core._a"] == {"aftc_sym.loop._b": 3}
    assert g["aftc_sym.loop._b"] == {"aftc_sym.core._a": 1}
    cycle = find_cycle(g)
    assert cycle is not None and cycle[0] == cycle[-1] and set(cycle) >= {"aftc_sym.core._a", "aftc_sym.loop._b"}
    bad = layering_violations(g)
    assert "aftc_sym.core._a -> aftc_sym.loop._b (line 3): core imports a layer above it" in bad
    assert "codegen.simd._k -> codegen.cli._x (line 1): imports a layer above it" in bad
    assert any(b.startswith("codegen.simd._k -> aftc_sym.studies") for b in bad)
    # and the clean part of the planted tree passes: the facade may import every layer
    assert not any(b.startswith("aftc_sym ->") for b in bad)
    del g["aftc_sym.core._a"]["aftc_sym.loop._b"]
    g["codegen.cli._x"].clear()
    assert find_cycle(g) is None


def test_the_closed_loop_takes_a_controller_object(graph):
    # the registry of controllers by name sits above the closed loop, which never looks one up
    assert not [m for m in graph["aftc_sym.loop._closed_loop"] if m.startswith("aftc_sym.controllers._baselines")]
    import aftc_sym as A

    cl = A.load_model("hps")
    with pytest.raises(A.ModelTypeError, match=r"got the name 'tsm'; aftc_sym\.replace_controller"):
        cl.with_controller("tsm")
    by_name = A.replace_controller(cl, "tsm")
    assert isinstance(by_name.controller, A.TerminalSMC) and by_name.spec.controller == "tsm"
    by_object = cl.with_controller(A.TerminalSMC())
    assert by_object.name == by_name.name == "hps_tsm" and by_object.spec is None
