"""The first-compilation notice: `dem.jit_cache.needs_compile` against numba's real on-disk cache,
and `announce_compilation` speaking once, before a Simulation's first compilation only."""

from __future__ import annotations

import importlib.util
import logging

import numpy as np
import pytest

from dem import jit_cache
from dem.params import Material, SimulationParams
from dem.simulation import Simulation
from dem.state import ParticleState

SOURCE = '''
from numba import njit

@njit(cache=True)
def triple(x):
    return 3 * x
'''


def _load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(autouse=True)
def notice_on(monkeypatch):
    """tests/conftest.py silences the notice for the suite; these tests turn it back on."""
    monkeypatch.delenv("DEM_COMPILE_NOTICE", raising=False)


@pytest.fixture
def fresh_kernel(tmp_path, monkeypatch):
    """A cache=True kernel in its own source file and cache directory (nothing compiled)."""
    import numba

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "kernel_mod.py"
    path.write_text(SOURCE)
    return path


def test_needs_compile_follows_the_on_disk_cache(fresh_kernel):
    first = _load(fresh_kernel, "kernel_mod_a").triple
    assert jit_cache.needs_compile(first)
    assert first(2) == 6  # compiles and writes the cache
    assert not jit_cache.needs_compile(first)  # compiled in this process
    second = _load(fresh_kernel, "kernel_mod_b").triple  # a new dispatcher: nothing in memory
    assert not second.overloads
    assert not jit_cache.needs_compile(second)  # ... but cached on disk
    fresh_kernel.write_text(SOURCE + "\n# edited\n")  # numba keys its cache on the source
    third = _load(fresh_kernel, "kernel_mod_c").triple
    assert jit_cache.needs_compile(third)  # the stale index does not count


def test_plain_functions_never_need_compiling():
    assert not jit_cache.needs_compile(lambda x: x)


def test_notice_is_given_once_and_only_before_a_compilation(fresh_kernel, monkeypatch, caplog):
    monkeypatch.setattr(jit_cache, "_announced", False)
    kernel = _load(fresh_kernel, "kernel_mod_d").triple
    caplog.set_level(logging.INFO, logger="dem")
    assert jit_cache.announce_compilation([kernel], seconds=42)
    assert "dem: compiling numba kernels (first run only, ~42 s)" in caplog.text
    assert not jit_cache.announce_compilation([kernel])  # once per process
    assert caplog.text.count("compiling numba kernels") == 1

    monkeypatch.setattr(jit_cache, "_announced", False)
    kernel(1)
    caplog.clear()
    assert not jit_cache.announce_compilation([kernel])  # nothing left to compile: silent
    assert "compiling" not in caplog.text


def test_notice_can_be_silenced(fresh_kernel, monkeypatch, caplog):
    monkeypatch.setattr(jit_cache, "_announced", False)
    monkeypatch.setenv("DEM_COMPILE_NOTICE", "0")
    caplog.set_level(logging.INFO, logger="dem")
    assert not jit_cache.announce_compilation([_load(fresh_kernel, "kernel_mod_f").triple])
    assert "compiling" not in caplog.text


def test_notice_goes_to_stderr_without_logging_handlers(fresh_kernel, monkeypatch, capsys):
    monkeypatch.setattr(jit_cache, "_announced", False)
    monkeypatch.setattr(jit_cache.log, "hasHandlers", lambda: False)
    assert jit_cache.announce_compilation([_load(fresh_kernel, "kernel_mod_e").triple], seconds=7)
    assert capsys.readouterr().err == "dem: compiling numba kernels (first run only, ~7 s)\n"


def test_a_simulation_announces_before_compiling_its_kernels(monkeypatch, caplog):
    """A Simulation whose kernels are reported uncompiled gives the notice; compiled: silent."""
    lo, hi = (0.0, 0.0, 0.0), (0.01, 0.01, 0.01)
    mat = [Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0)]
    params = SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi)

    def simulation():
        x = np.array([[0.005, 0.005, 0.005]])
        return Simulation(ParticleState.monodisperse(x, radius=0.001, density=2500.0), mat, params)

    caplog.set_level(logging.INFO, logger="dem")
    simulation().run(2)  # compiled (or loaded) now
    monkeypatch.setattr(jit_cache, "_announced", False)
    caplog.clear()
    simulation()
    assert "compiling numba kernels" not in caplog.text
    monkeypatch.setattr(jit_cache, "needs_compile", lambda d: True)
    simulation()
    assert "dem: compiling numba kernels (first run only" in caplog.text


def test_the_pair_kernel_variant_is_chosen_by_type():
    """`dem.forces.pair_chunk`'s overload returns the kernel of the variant's type and none for a
    plain integer flag (which would need every variant compiled)."""
    import numba

    from dem import forces

    args = [numba.float64[:, :]] * 21
    impls = {cls: forces._pair_chunk_variant(numba.typeof(cls()), *args)
             for cls in (forces.PlainPairs, forces.SlidingPairs, forces.AnyPairs)}
    assert [f.__name__ for f in impls.values()] == ["plain", "sliding", "any_codes"]
    assert forces._pair_chunk_variant(numba.int64, *args) is None
    assert isinstance(forces.pair_variant(forces.HERTZ_MINDLIN, forces.ROLL_OFF, False), forces.PlainPairs)
    assert isinstance(forces.pair_variant(forces.HERTZ_MINDLIN, forces.ROLL_OFF, True), forces.SlidingPairs)
    assert isinstance(forces.pair_variant(forces.HERTZ_MINDLIN + 1, forces.ROLL_OFF, False), forces.AnyPairs)
    with pytest.raises(TypeError, match="compiled code only"):
        forces.pair_chunk(forces.PlainPairs(), *range(21))


def test_a_cold_plain_run_compiles_only_the_plain_pair_kernel(tmp_path):
    """On an empty numba cache, one plain hertz_mindlin Simulation (single thread, the step loop
    and the Python pair pass) compiles the plain pair kernel and neither the Lees–Edwards nor the
    run-time-branch one (~25 s CPU: the kernels of one Simulation)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "benchmarks"))
    try:
        from compile_time import SIMULATION_SNIPPET
    finally:
        sys.path.remove(str(root / "benchmarks"))
    probe = SIMULATION_SNIPPET + (
        "\nfrom dem import forces, integrate\n"
        "print('compiled', len(forces._pair_chunk_hertz.overloads), len(forces._pair_chunk_hertz_le.overloads),"
        " len(forces._pair_chunk_any.overloads), len(integrate.serial_advance.overloads))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), NUMBA_NUM_THREADS="1", DEM_COMPILE_NOTICE="0",
               PYTHONPATH=str(root))
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=tmp_path, capture_output=True, text=True,
                         check=True).stdout
    counts = [int(c) for c in out.split("compiled", 1)[1].split()]
    assert counts == [1, 0, 0, 1], out
