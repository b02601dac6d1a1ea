"""Names of a package imported from their modules on first use (PEP 562).

The package roots of ``aftc_sym``, ``codegen`` and ``codegen.simd`` export
names whose modules need CasADi; a warm ``aftc batch`` runs without it, so the
roots import nothing until a name is asked for.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: dict, subpackages: tuple = ()):
    """The ``__getattr__`` and ``__dir__`` of ``package`` whose names live in its modules.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (it is being imported: its namespace is in :data:`sys.modules`).
    exports : dict
        ``{".module": (name, ...)}``: where each exported name is defined, relative to ``package``.
    subpackages : tuple of str
        Subpackages returned as attributes after a bare ``import package``.

    Returns
    -------
    (callable, callable)
        ``__getattr__(name)`` imports the module of ``name``, keeps the value in the package's namespace (so
        the next access is a plain lookup) and returns it; ``__dir__()`` lists the namespace and ``__all__``.

    Examples
    --------
    >>> import types
    >>> sys.modules["demo_pkg"] = types.ModuleType("demo_pkg")
    >>> get, _ = lazy_exports("demo_pkg", {"json": ("dumps",)})
    >>> get("dumps")([1])
    '[1]'
    >>> del sys.modules["demo_pkg"]
    """
    namespace = sys.modules[package].__dict__
    module_of = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name):
        module = module_of.get(name)
        if module is None:
            if name in subpackages:
                return importlib.import_module(f".{name}", package)
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(namespace.get("__all__", ())))

    return __getattr__, __dir__
