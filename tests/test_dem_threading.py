"""The DEM's parallel kernels run on a threading layer that does not spin (dem._threading)."""

import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import dem, numba
from numba import njit, prange

@njit(parallel=True)
def total(n):
    s = 0
    for i in prange(n):
        s += i
    return s

assert total(1000) == 499500
print(numba.threading_layer())
"""


def _layer_in_fresh_process(**env):
    full = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING_LAYER")}
    full.update(env, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", PROBE], env=full, capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.strip().splitlines()[-1]


def test_importing_dem_keeps_parallel_kernels_off_the_spinning_tbb_layer():
    assert _layer_in_fresh_process() in ("omp", "workqueue")


def _has_tbb():
    try:
        importlib.metadata.distribution("tbb")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


@pytest.mark.skipif(not _has_tbb(), reason="the tbb wheel is not installed")
def test_a_threading_layer_chosen_in_the_environment_is_kept():
    assert _layer_in_fresh_process(NUMBA_THREADING_LAYER="tbb") == "tbb"


# ------------------------------------------------------------------ threads per block, measured
from dem._threading import WorkerPace  # noqa: E402


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _drive(pace, clock, seconds_per_step, total_steps, block=10_000):
    """Run ``total_steps`` through the pace with fake per-step costs; returns steps per count."""
    done = {1: 0, pace.n_threads: 0}
    while sum(done.values()) < total_steps:
        k, steps = pace.choose(block)
        steps = min(steps, total_steps - sum(done.values()))
        clock.now += steps * seconds_per_step[k]
        pace.record(k, steps, steps * seconds_per_step[k])
        done[k] += steps
    return done


def test_pace_runs_on_one_thread_when_the_parallel_blocks_are_slower_and_keeps_probing():
    clock = _Clock()
    pace = WorkerPace(2, clock=clock)
    done = _drive(pace, clock, {1: 1e-3, 2: 8e-3}, 200_000)  # 2 threads 8x slower (other core busy)
    assert pace.best() == 1
    # nearly all steps on one thread; the probes on two cost < 3 % of the time
    assert done[2] * 8e-3 < 0.03 * done[1] * 1e-3
    assert done[2] > 0 and pace.interval > pace.FIRST_INTERVAL  # probed, and backed off
    # the load goes away: the next probe finds 2 threads faster and they take over
    clock.now = pace.next_probe
    done = _drive(pace, clock, {1: 1e-3, 2: 0.55e-3}, 50_000)
    assert pace.best() == 2 and done[2] > 0.97 * 50_000


def test_pace_uses_all_threads_when_they_are_faster():
    clock = _Clock()
    pace = WorkerPace(2, clock=clock)
    done = _drive(pace, clock, {1: 1e-3, 2: 0.55e-3}, 100_000)
    assert pace.best() == 2 and done[1] < 0.02 * 100_000


def test_a_two_thread_run_is_bitwise_the_same_on_one_or_two_threads():
    """The chunks (n_threads) fix the arithmetic; the threads running them do not matter."""
    import numpy as np

    from dem.insertion import Box, random_packing
    from dem.params import Material, SimulationParams
    from dem.simulation import Simulation
    from dem.state import ParticleState
    from dem.walls import WallSet

    glass = Material(youngs_modulus=5e6, poisson_ratio=0.3, particle_density=2500.0)
    lo, hi = (-0.01, -0.01, 0.0), (0.01, 0.01, 0.04)
    x = random_packing(Box((-0.009, -0.009, 0.001), (0.009, 0.009, 0.035)), np.full(150, 0.001), seed=4)
    runs = []
    for forced in (None, 1, 2):
        state = ParticleState.monodisperse(x, radius=0.001, density=glass.particle_density)
        sim = Simulation(state, [glass], SimulationParams(dt=1e-5, box_lo=lo, box_hi=hi, n_threads=2),
                         walls=WallSet.box(lo, hi, open_faces=("z+",)))
        if forced is None:
            sim.pace = None  # always 2 threads
        else:  # the pace pinned to one count
            sim.pace.cost = {2: 1.0 if forced == 1 else 1e-9, 1: 1e-9 if forced == 1 else 1.0}
            sim.pace.next_probe = float("inf")
        sim.run(300)
        runs.append(sim.state.x.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])
