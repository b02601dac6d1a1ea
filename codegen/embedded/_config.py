"""The compile-time configuration header of the static-work controller wrapper.

CasADi's generated header gives the work sizes as macros
(``hps_aftc_step_SZ_ARG`` ... ``_SZ_W``) but the input dimensions and names
only through functions (``_sparsity_in``, ``_name_in``), which a C compiler
cannot use to size a ``struct``. This module writes them, read from the
symbolic Function itself, into ``<model>_config.h`` beside the wrapper, with
the paper's gains, nominal parameters and initial controller state as
initialisers. The wrapper checks at run time (``..._controller_init``) that
the compiled generated code agrees with this header, and the test suite
checks that the committed header equals what this module writes today.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from aftc_sym import ClosedLoop, __version__, controller_step_function
from aftc_sym._controller_step import gain_layout, gain_vector

__all__ = ["config_header", "config_path", "write_config"]

HERE = Path(__file__).resolve().parent


def config_path(cl: ClosedLoop) -> Path:
    """Where the committed configuration header of ``cl`` lives."""
    return HERE / f"{cl.name}_config.h"


def _c_float(v: float) -> str:
    r = repr(float(v))
    return r if ("." in r or "e" in r or "n" in r) else r + ".0"


def _c_list(values) -> str:
    return "{" + ", ".join(_c_float(v) for v in values) + "}"


def config_header(cl: ClosedLoop) -> str:
    """The text of ``<model>_config.h`` for the closed loop ``cl``.

    Examples
    --------
    >>> from aftc_sym import paper_closed_loop
    >>> text = config_header(paper_closed_loop())
    >>> "#define HPS_AFTC_NXC 3" in text, "#define HPS_AFTC_STEP_IN_XC 2" in text
    (True, True)
    """
    f = controller_step_function(cl)
    m, up = cl.name, cl.name.upper()
    pl = cl.plant.name.upper()
    for i in range(f.n_in()):
        if not f.sparsity_in(i).is_dense() or f.size2_in(i) != 1:
            raise ValueError(f"{f.name()} input {f.name_in(i)!r} must be a dense column, got {f.size_in(i)}")
    dims = {name: f.size1_in(name) for name in f.name_in()}
    dims_out = {name: f.size1_out(name) for name in f.name_out()}
    gain_names = []
    for name, size in gain_layout(cl):
        gain_names += [name] if size == 1 else [f"{name}{i}" for i in range(size)]
    xa0 = cl.initial_state()
    lines = [
        f"#define {up}_STEP_N_IN {f.n_in()}",
        *[f"#define {up}_STEP_IN_{name.upper()} {i}" for i, name in enumerate(f.name_in())],
        f"#define {up}_STEP_N_OUT {f.n_out()}",
        *[f"#define {up}_STEP_OUT_{name.upper()} {i}" for i, name in enumerate(f.name_out())],
        "",
        "/* Names the generated function must report (checked at init) */",
        f"#define {up}_STEP_NAMES_IN {{{', '.join(json.dumps(n) for n in f.name_in())}}}",
        f"#define {up}_STEP_NAMES_OUT {{{', '.join(json.dumps(n) for n in f.name_out())}}}",
        "",
        "/* Dimensions (every input and output is a dense column) */",
        f"#define {up}_NX {dims['x']}   /* x: measured plant state {', '.join(cl.state_names[: 2 * cl.n])} */",
        f"#define {up}_NXC {dims['xc']}  /* xc: controller state {', '.join(cl.state_names[2 * cl.n :])} */",
        f"#define {up}_NK {dims['k']}   /* k: gains {', '.join(gain_names)} */",
        f"#define {up}_NP {dims['p']}   /* p: plant parameters {', '.join(cl.plant.param_names)} */",
        f"#define {up}_NU {dims_out['u']}   /* u: control input */",
        f"#define {up}_NS {dims_out['s']}   /* s: sliding variable */",
        "",
        "/* The paper's example: gains, nominal parameters, initial states */",
        f"#define {up}_K_PAPER {_c_list(gain_vector(cl))}",
        f"#define {up}_P_NOMINAL {_c_list(cl.plant.p_nominal)}",
        f"#define {up}_XC0 {_c_list(xa0[2 * cl.n :])}",
        f"#define {up}_X0 {_c_list(xa0[: 2 * cl.n])}",
        "",
        "/* Positions in p, for C code that simulates the plant */",
        *[f"#define {pl}_P_{name.upper()} {i}" for i, name in enumerate(cl.plant.param_names)],
    ]
    body = "\n".join(lines) + "\n"
    digest = hashlib.sha256(body.encode()).hexdigest()[:16]
    guard = f"{up}_CONFIG_H"
    head = (
        f"/* {m}_config.h -- compile-time sizes of {f.name()} and the paper's values.\n"
        f" * Written by aftc {__version__} (python -m codegen.embedded --write-config) from the\n"
        f" * symbolic model; content hash {digest}. Do not edit: the tests regenerate it and\n"
        " * fail on any difference. */\n"
    )
    return f"{head}#ifndef {guard}\n#define {guard}\n\n{body}\n#endif /* {guard} */\n"


def write_config(cl: ClosedLoop, path: Path | None = None) -> Path:
    """Write :func:`config_header` to ``path`` (default :func:`config_path`)."""
    path = config_path(cl) if path is None else Path(path)
    path.write_text(config_header(cl))
    return path
