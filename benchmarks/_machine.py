"""Description of the machine and software a benchmark ran on, printed with figures."""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (Linux) or platform.processor()."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine_info() -> dict[str, str]:
    """CPU, core count, OS and the versions of the packages that set the figures."""
    import casadi
    import gymnasium
    import mujoco
    import numpy

    return {
        "cpu": cpu_model(),
        "cores": str(os.cpu_count()),
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "mujoco": mujoco.__version__,
        "gymnasium": gymnasium.__version__,
        "casadi": casadi.__version__,
    }


def machine_line() -> str:
    """One line describing the machine, for tables and reports."""
    m = machine_info()
    return (
        f"{m['cpu']}, {m['cores']} cores, {m['os']}, Python {m['python']}, "
        f"MuJoCo {m['mujoco']}, Gymnasium {m['gymnasium']}, CasADi {m['casadi']}"
    )
