"""The machine and library versions a run used, recorded beside its results.

The same code, seeds and thread count give bitwise the same DEM run on one machine and
installation. On another, a chaotic run can become another realization of the same statistics
(the rheometer cells did between the machines of 2026-12-17 and 2026-12-18, the hopper runs did
not; docs/calibration.md). A record that says where it ran lets a reader tell "another
realization" from "another result".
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
