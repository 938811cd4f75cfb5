"""Suite-wide settings, also for the command-line child processes the tests start (they inherit
the environment): the DEM's first-compilation notice (dem.jit_cache) stays off, and pypardiso
is told where MKL's runtime library is.

Without ``PYPARDISO_MKL_RT`` every ``pypardiso.PyPardisoSolver()`` (one per
`hopperfem.linalg.PardisoSolver`, i.e. per steady, static or transient solve) looks the library
up again with ``ctypes.util.find_library`` and a recursive glob of the environment's ``lib``
trees: 0.86 s of wall time (0.39 s CPU) each on the 2-core test machine, idle, and a quarter of
the quick outlet study's time under load. The path is found here once, the way pypardiso finds
it; the solver, its MKL and every solve are the same.
"""

import os

os.environ.setdefault("DEM_COMPILE_NOTICE", "0")


def _mkl_runtime() -> str | None:
    """The mkl_rt shared library pypardiso would load (its own search order), or None."""
    import ctypes
    import glob
    import site
    import sys
    from ctypes.util import find_library

    found = find_library("mkl_rt") or find_library("mkl_rt.1")
    if found:
        return found
    for root in (sys.prefix, site.USER_BASE):
        for path in sorted(glob.glob(f"{root}/[Ll]ib*/**/*mkl_rt*", recursive=True), key=len):
            try:
                ctypes.CDLL(path)
            except OSError:
                continue
            return path
    return None


if "PYPARDISO_MKL_RT" not in os.environ:
    _path = _mkl_runtime()
    if _path:
        os.environ["PYPARDISO_MKL_RT"] = _path
