"""``python -m codegen``: the ``aftc`` command line."""

import sys

from .cli import main

sys.exit(main())
