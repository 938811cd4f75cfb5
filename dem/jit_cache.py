"""Whether numba still has to compile a kernel, and the one-line notice before it does.

numba writes compiled kernels to an on-disk cache (``cache=True``: ``__pycache__`` beside the
source, or ``NUMBA_CACHE_DIR``), keyed by the contents of the source file. A fresh install or
checkout starts without one, and the first `dem.simulation.Simulation` of a process then spends a
minute or more compiling before its first step; `announce_compilation` says so beforehand.
"""

from __future__ import annotations

import logging
import os
import sys

log = logging.getLogger("dem")

FIRST_COMPILE_S = 60
"""Typical cold compilation of a first run [s], rounded up: the main job's kernels (DEM hopper,
averaging, continuum) take under a minute of CPU, one single-thread Simulation with box walls
about half of it (benchmarks/results/compile_time.md); slower machines take longer."""

_announced = False


def needs_compile(dispatcher) -> bool:
    """True when calling the numba ``dispatcher`` would compile: nothing compiled in this
    process yet and no entry in its on-disk cache for the current source. False for plain
    Python functions (``NUMBA_DISABLE_JIT=1``)."""
    overloads = getattr(dispatcher, "overloads", None)
    if overloads is None:  # not a numba dispatcher
        return False
    if len(overloads):
        return False
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is None:  # cache=False
        return True
    try:
        return not cache_file._load_index()  # {} when missing or stale (source changed)
    except Exception:  # unreadable index: numba recompiles as well
        return True


def announce_compilation(dispatchers, seconds: float = FIRST_COMPILE_S) -> bool:
    """Once per process: if any of ``dispatchers`` needs compiling, say
    ``dem: compiling numba kernels (first run only, ~N s)``, logged at INFO on the ``dem`` logger
    and, when no logging handler is configured (a plain script or the command line), written to
    stderr. ``DEM_COMPILE_NOTICE=0`` in the environment silences it (the test suite does).
    Returns whether the notice was given."""
    global _announced
    if os.environ.get("DEM_COMPILE_NOTICE", "1") == "0":
        return False
    if _announced or not any(needs_compile(d) for d in dispatchers):
        return False
    _announced = True
    msg = f"dem: compiling numba kernels (first run only, ~{seconds:.0f} s)"
    log.info(msg)
    if not log.hasHandlers():
        print(msg, file=sys.stderr, flush=True)
    return True
