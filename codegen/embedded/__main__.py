"""``python -m codegen.embedded``: the same as ``aftc embedded`` (see ``aftc embedded --help``)."""

import sys

from codegen.cli import main

sys.exit(main(["embedded", *sys.argv[1:]]))
