"""What machine a benchmark or report ran on: printed with every figure that matters."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {"platform": platform.platform(), "cpu": cpu_model(), "cores": os.cpu_count(),
            "usable_cores": usable, "python": platform.python_version(),
            "numpy": np.__version__}


def describe() -> str:
    m = machine_info()
    return (f"{m['cpu']}, {m['usable_cores']} of {m['cores']} cores usable, {m['platform']}, "
            f"Python {m['python']}, numpy {m['numpy']}")
