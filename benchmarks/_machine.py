"""What the numbers were measured on: CPU, cores, compiler, library versions, load."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import shutil
import subprocess
import sys

__all__ = ["machine_info", "cores", "format_machine"]


def cores() -> int:
    """Cores this process may run on (the affinity mask, else ``os.cpu_count``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_flags() -> list:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    return [f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f") if f in have]
    except OSError:
        pass
    return []


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        return "no C compiler found"
    out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False).stdout
    return out.splitlines()[0] if out else cc


def _version(module: str) -> str:
    try:
        mod = __import__(module)
    except ImportError:
        return "not installed"
    return getattr(mod, "__version__", "unknown")


def _glibc() -> str:
    name, version = platform.libc_ver()
    return f"{name} {version}".strip() or "unknown"


def machine_info() -> dict:
    """A dict of everything a reader needs to judge the table."""
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {
        "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": _cpu_model(),
        "cpu_flags": _cpu_flags(),
        "cores": cores(),
        "os": f"{platform.system()} {platform.release()}",
        "libc": _glibc(),
        "compiler": _compiler(),
        "python": sys.version.split()[0],
        "versions": {m: _version(m) for m in ("casadi", "numpy", "numba", "scipy", "control")},
        "load_average": [round(v, 2) for v in load],
    }


def format_machine(info: dict) -> str:
    v = info["versions"]
    lines = [
        f"date      {info['date']}",
        f"cpu       {info['cpu']} ({info['cores']} cores; {' '.join(info['cpu_flags'])})",
        f"os        {info['os']}, {info['libc']}",
        f"compiler  {info['compiler']}",
        f"python    {info['python']}; " + ", ".join(f"{k} {val}" for k, val in v.items()),
        f"load avg  {' '.join(str(x) for x in info['load_average'])} (1, 5, 15 min) at start",
    ]
    return "\n".join(lines)
