"""The machine and library versions a run used, recorded beside its results.

DEM trajectories are chaotic: the same code, seeds and thread count give bitwise the same run on
one machine and installation, and a different realization (same statistics) where the CPU or the
compiled kernels' floating-point code differ (numba/LLVM versions, instruction sets). A record that
says where it ran lets a reader tell "another realization" from "another result".
"""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata

#: the packages whose versions can change a run's numbers (the DEM's compiled kernels, the fits)
PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "scikit-fem")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict:
    """``{"cpu": model, "cpus": count, "machine": arch, "python": version, "packages": {name: version}}``."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"cpu": cpu_model(), "cpus": os.cpu_count(), "machine": platform.machine(),
            "python": sys.version.split()[0], "packages": versions}
