#!/usr/bin/env python3
"""Instructions per call of newlib's math functions on the Cortex-M4F, counted under QEMU.

Why the generated controller step writes ``|x|^(2/3)`` with ``cbrt`` rather
than ``pow``: on the M4F the choice is newlib's, not glibc's, and the two
differ. A small program (built with the firmware's flags, the same start-up
and linker script as ``aftc embedded``) calls each function on 64 arguments
in ``[0.01, 3.2]`` and reads SysTick around the loop; under
``qemu-system-arm -icount shift=0`` SysTick counts one tick per 40
instructions, so the counts are exact (and repeatable, whatever else the
machine is doing). The loop's own cost is printed as ``loop`` and included
in every row.

Benchmarks, not tests: nothing here asserts.

Examples
--------
    python benchmarks/m4_libm.py
    python benchmarks/m4_libm.py --out m4_libm.json
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from codegen.embedded._toolchain import HERE, M4_CFLAGS, QEMU_ARGS, find_tool  # noqa: E402

CALLS = {
    "float": [("loop", "x[i]"), ("powf(x, 2/3)", "powf(x[i], 0.6666667f)"), ("cbrtf(x*x)", "cbrtf(x[i]*x[i])"),
              ("sqrtf", "sqrtf(x[i])"), ("sinf", "sinf(x[i])"), ("cosf", "cosf(x[i])"),
              ("sinf(30 x)", "sinf(30.0f*x[i])"), ("x / y", "1.0f/x[i]")],
    "double": [("loop", "x[i]"), ("pow(x, 2/3)", "pow(x[i], 0.6666666666666666)"), ("cbrt", "cbrt(x[i])"),
               ("sqrt", "sqrt(x[i])"), ("sin", "sin(x[i])"), ("cos", "cos(x[i])"), ("x * y", "x[i]*x[i]")],
}

PROGRAM = """#include <math.h>
#include <stdint.h>
#include <stdio.h>
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
static unsigned long clk(void) {{ return (0xFFFFFFul - SYST_CVR) & 0xFFFFFFul; }}
volatile {real} sink;
int main(void)
{{
    int i;
    unsigned long c0, t;
    {real} x[64];
    SYST_RVR = 0xFFFFFF; SYST_CVR = 0; SYST_CSR = 5;
    for (i = 0; i < 64; ++i) x[i] = ({real})(0.01 + 0.05 * i);
    /* a loop of 100000 x (subs, bne): instructions per tick */
    c0 = clk();
    {{ uint32_t n = 100000u; __asm__ volatile("1: subs %0, %0, #1\\n\\tbne 1b" : "+r"(n) : : "cc"); }}
    t = (clk() - c0) & 0xFFFFFF;
    printf("calibration %lu\\n", t);
{body}
    return 0;
}}
"""


def measure(precision: str, tmp: Path) -> dict:
    body = "\n".join(f'    c0 = clk(); for (i = 0; i < 64; ++i) sink = {expr}; t = (clk() - c0) & 0xFFFFFF; '
                     f'printf("{name}|%lu\\n", t);' for name, expr in CALLS[precision])
    src = tmp / f"libm_{precision}.c"
    src.write_text(PROGRAM.format(real="float" if precision == "float" else "double", body=body))
    elf = tmp / f"libm_{precision}.elf"
    flags = [f for f in M4_CFLAGS if f != "-Werror"]
    subprocess.run([find_tool("arm-none-eabi-gcc"), *flags, str(src), str(HERE / "startup_m4.c"), "-nostartfiles",
                    "-T", str(HERE / "m4.ld"), "-Wl,--gc-sections", "-lm", "-o", str(elf)], check=True)
    out = subprocess.run([find_tool("qemu-system-arm"), *QEMU_ARGS, "-kernel", str(elf)], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    per_tick = 200000 / int(re.search(r"calibration (\d+)", out).group(1))
    return {name: int(t) * per_tick / 64 for name, t in re.findall(r"^(.+)\|(\d+)$", out, re.M)}, per_tick


def main() -> int:
    ap = argparse.ArgumentParser(description="instructions per call of newlib's math on the Cortex-M4F (QEMU)")
    ap.add_argument("--out", type=Path, default=None, help="also write the counts as JSON (default: print only)")
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory(prefix="aftc-m4-libm-") as tmp:
        for prec in CALLS:
            counts, per_tick = measure(prec, Path(tmp))
            results[prec] = counts
    print(f"newlib on the Cortex-M4F ({' '.join(M4_CFLAGS[:4])}, -O2), qemu-system-arm -M mps2-an386 -icount shift=0;"
          f" instructions per call, the loop included ({per_tick:g} instructions per SysTick tick)")
    print("| precision | call | instructions |\n|---|---|---|")
    for prec, counts in results.items():
        for name, n in counts.items():
            print(f"| {prec} | {name} | {n:,.1f} |")
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
