"""The toolkit's own errors: one root, so that the command line can tell them from bugs.

Every error that the toolkit raises on purpose -- bad input, a model file that
cannot be loaded, a stale generated folder, a failed compiler run -- derives
from :class:`AftcError`. The ``aftc`` command line turns an ``AftcError`` into
one line on stderr and an exit status (2 for usage and input errors, see
:data:`EXIT_USAGE`); any other exception is a bug and keeps its traceback.
Where the input is at fault the error is also a ``ValueError`` (or a
``TypeError`` for a wrong type), so ``except ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = ["AftcError", "ParameterError", "ModelError", "ModelTypeError", "EXIT_USAGE", "EXIT_FAILED", "EXIT_TOOL", "EXIT_DIVERGED"]

#: Exit status of the command line for an ``AftcError``: the input or the set-up is wrong.
EXIT_USAGE = 2
#: Exit status of a check that ran and found a difference (``aftc verify``, ``aftc codegen --check``).
EXIT_FAILED = 1
#: Exit status when a tool the command needs (cross compiler, QEMU) is not installed.
EXIT_TOOL = 3
#: Exit status of a simulation that ran but diverged (a non-finite state); the result is written.
EXIT_DIVERGED = 4


class AftcError(Exception):
    """Root of the toolkit's own errors; ``exit_status`` is what the command line exits with."""

    exit_status = EXIT_USAGE


class ParameterError(AftcError, ValueError):
    """A parameter is outside its allowed range or has the wrong shape.

    Examples
    --------
    >>> isinstance(ParameterError("x"), ValueError), isinstance(ParameterError("x"), AftcError)
    (True, True)
    """


class ModelTypeError(AftcError, TypeError):
    """An argument has the wrong type (a model object where a plant is expected, ...)."""


class ModelError(AftcError, ValueError):
    """A model (built-in name or ``PATH.py:FUNCTION``) cannot be found, imported or built."""
